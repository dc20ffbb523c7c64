"""Leasing pairs to annotators: one free slot per lease, under a row lock with SKIP LOCKED.

A pair's votes live in slots (annotation.models.Slot). Leasing takes one free slot (not filled,
and not held by a live lease), so concurrent annotators never wait on each other and never get
the same slot. On PostgreSQL the pick, the lock, the re-check and the insert of the lease are one
statement (annotation.labeling.sql); other databases (the SQLite demo) take the portable ORM path.

Honeypots come on each annotator's own random schedule, at the project's honeypot rate from their
first answers on (see pair_next_for), not at a place in the serving order.

An annotator holds at most ``Project.max_live_leases`` live leases on a project (2: the pair on
screen and the one the page fetched ahead). Both paths count them under a per-annotator lock, so
racing requests of one account take turns instead of both passing the count.
"""

import secrets
import uuid
from dataclasses import dataclass
from datetime import datetime, timedelta

from django.db import IntegrityError, connection, transaction
from django.utils import timezone

from annotation.access.memberships import membership_check, not_admitted
from annotation.core.errors import ClipwiseError, Conflict
from annotation.labeling.rules import (
    WORK_KINDS,
    honeypot_due,
    honeypot_due_in_after,
    honeypot_gap,
    parse_uuid,
    watch_from_after,
)
from annotation.labeling.sql import LEASE_SQL
from annotation.models import Assignment, Clip, Membership, Pair, Project, Slot


@dataclass(frozen=True)
class Lease:
    """A leased pair as the annotator's page needs it: no kind, no answer, opaque media names."""

    assignment_id: int
    token: uuid.UUID
    pair_id: int
    left_is_a: bool
    expires_at: datetime
    left_video: str
    left_poster: str
    right_video: str
    right_poster: str
    fps: int
    duration_s: float
    n_frames: int


def pair_next_for(*, annotator, project: Project | int) -> Lease | None:
    """Lease the next pair for an annotator, or None when nothing is waiting for them.

    Order: highest priority first, overlap pairs first, then the pairs closest to
    their required votes. A pair the annotator was already shown is never offered. On
    PostgreSQL the search reads a bounded number of pairs (docs/adr/0036-lease-walks-are-bounded.md):
    an annotator who has seen the whole front of the order gets the best pair of the order's end
    or of a random stretch, and may be told nothing is waiting while a few pairs elsewhere are left.
    Honeypots are not in that order: each annotator has a countdown (Membership.honeypot_due_in,
    rules.honeypot_gap: a random gap around 1 / honeypot_rate, the first within
    FIRST_HONEYPOT_WITHIN pairs), and when it has run out the next pair is a honeypot if one is
    free for them. Otherwise a honeypot is served only when no work is left. The lease looks the
    same either way: same statement, same fields, same media URLs.
    ``project`` may be given by id (the API does, so the common case costs one statement).

    At most ``project.max_live_leases`` leases per annotator are live at once. A request beyond
    that is refused (409 ``too_many_leases``) rather than expiring the oldest lease: expiring would
    let one account page through any number of pairs without answering (the harvesting finding 7
    is about), and would turn the answer of a page whose answer and next request cross on the
    network into a late one. The refused annotator keeps their pairs; a lease they never answer
    ends when they leave the page (release) or when it runs out, so none is kept forever.

    Raises:
        NotFound: no such project. NotAllowed: the annotator may not do production work on it.
        Conflict: they already hold max_live_leases unanswered pairs (code too_many_leases).
    """
    postgres = connection.vendor == "postgresql"
    if not postgres and not isinstance(project, Project):
        project = _project_get(project)
    for _ in range(3):
        try:
            if postgres:
                lease = _lease_postgres(annotator=annotator, project_id=getattr(project, "pk", project))
            else:
                lease = _lease_portable(annotator=annotator, project=project)
        except IntegrityError:
            continue  # the same annotator raced themselves onto one pair: pick again
        if lease is None:
            # Nothing waiting, they may not work here, or they hold all the leases they may: say which.
            project = project if isinstance(project, Project) else _project_get(project)
            membership_check(annotator=annotator, project=project)
            held = _live_leases(annotator=annotator, project=project)
            if held >= project.max_live_leases:
                raise Conflict(
                    f"You already hold {held} pairs you have not answered; {project.name!r} allows "
                    f"{project.max_live_leases} at a time. Answer or leave the pair you have before asking for another.",
                    code="too_many_leases",
                )
        return lease
    return None


def _live_watching(*, annotator, project: Project, now: datetime) -> list[tuple[datetime, float | None]]:
    """The annotator's live leases on the project as (when each could start playing, its longer clip's duration)."""
    rows = Assignment.objects.filter(
        annotator=annotator, pair__project=project, state=Assignment.State.LIVE, expires_at__gte=now
    ).values_list("watch_from", "leased_at", "pair__segment_a__clip__duration_s", "pair__segment_b__clip__duration_s")
    return [(watch_from or leased_at, max(da or 0.0, db or 0.0)) for watch_from, leased_at, da, db in rows]


def _live_leases(*, annotator, project: Project) -> int:
    """The annotator's live leases on the project (the ORM form of sql.LIVE_LEASES)."""
    return Assignment.objects.filter(
        annotator=annotator, pair__project=project, state=Assignment.State.LIVE, expires_at__gte=timezone.now()
    ).count()


#: First key of the per-annotator advisory lock that serialises their lease requests.
LEASE_LOCK_KEY = 15


def _lease_lock(cur, annotator_id: int) -> None:
    """Wait for (and hold until commit) the annotator's lease lock, on PostgreSQL.

    Taken in its own statement before the lease's, so the lease statement's snapshot sees a
    racing lease of the same annotator that committed while this one waited.
    """
    cur.execute("SELECT pg_advisory_xact_lock(%s, (%s::bigint %% 2147483647)::int)", [LEASE_LOCK_KEY, annotator_id])


#: Draws of the honeypot schedule: from the OS, so that nobody can work out the next honeypot.
_draw = secrets.SystemRandom()


def _project_get(project_id: int) -> Project:
    try:
        return Project.objects.get(pk=project_id)
    except Project.DoesNotExist:
        raise not_admitted(project_id) from None


def _lease_postgres(*, annotator, project_id: int) -> Lease | None:
    params = {
        "project": project_id,
        "kinds": list(WORK_KINDS),
        "user": annotator.pk,
        "token": uuid.uuid4(),
        "left_is_a": bool(secrets.randbits(1)),
        "first_u": _draw.random(),
        "gap_u": _draw.random(),
        "sample_u": _draw.random(),  # where the wide statement's random stretch starts
    }
    # The lease commits softly in a transaction of its own: the lock, then the lease statement.
    # Inside a caller's transaction the soft commit would spread to the rest of it, so it is not used.
    window_sql, wide_sql = LEASE_SQL[not connection.in_atomic_block]
    with transaction.atomic(), connection.cursor() as cur:
        _lease_lock(cur, annotator.pk)
        cur.execute(window_sql, params)
        row = cur.fetchone()
        if row is None:
            cur.execute(wide_sql, params)
            row = cur.fetchone()
    if row is None:
        return None
    aid, token, pair_id, left_is_a, expires_at, a_video, a_poster, b_video, b_poster, fps, duration, n_frames = row
    return Lease(
        assignment_id=aid,
        token=token,
        pair_id=pair_id,
        left_is_a=left_is_a,
        expires_at=expires_at,
        left_video=a_video if left_is_a else b_video,
        left_poster=a_poster if left_is_a else b_poster,
        right_video=b_video if left_is_a else a_video,
        right_poster=b_poster if left_is_a else a_poster,
        fps=fps,
        duration_s=duration,
        n_frames=n_frames,
    )


def _lease_portable(*, annotator, project: Project) -> Lease | None:
    """The same lease through the ORM, for databases without the one-statement form (SQLite)."""
    now = timezone.now()
    if project.status != Project.Status.ACTIVE or not annotator.is_active:
        return None
    with transaction.atomic():
        if connection.vendor == "postgresql":
            with connection.cursor() as cur:
                _lease_lock(cur, annotator.pk)
        membership = (
            Membership.objects.select_for_update()
            .filter(project=project, user=annotator, status=Membership.Status.ACTIVE, qualified_at__isnull=False)
            .first()
        )
        if membership is None:
            return None
        if _live_leases(annotator=annotator, project=project) >= project.max_live_leases:
            return None  # pair_next_for says why
        rate = project.honeypot_rate
        due_in = membership.honeypot_due_in
        if due_in is None:
            due_in = honeypot_gap(rate=rate, u=_draw.random(), first=True)
        slot = _free_slot_portable(
            annotator=annotator, project=project, now=now, due=honeypot_due(due_in=due_in, rate=rate)
        )
        if slot is None:
            return None
        if rate > 0:
            membership.honeypot_due_in = honeypot_due_in_after(
                due_in=due_in, rate=rate, honeypot=slot.pair.kind == Pair.Kind.HONEYPOT, u=_draw.random()
            )
            membership.save(update_fields=["honeypot_due_in"])
        if slot.holder_id:
            Assignment.objects.filter(pk=slot.holder_id, state=Assignment.State.LIVE).update(
                state=Assignment.State.EXPIRED
            )
        assignment = Assignment.objects.create(
            pair=slot.pair,
            annotator=annotator,
            left_is_a=bool(secrets.randbits(1)),
            leased_at=now,
            watch_from=watch_from_after(now=now, live=_live_watching(annotator=annotator, project=project, now=now)),
            expires_at=now + timedelta(minutes=project.lease_minutes),
        )
        slot.holder = assignment
        slot.lease_expires_at = assignment.expires_at
        slot.save(update_fields=["holder", "lease_expires_at"])
    pair = slot.pair
    clips = {c.segment_id: c for c in Clip.objects.filter(segment_id__in=[pair.segment_a_id, pair.segment_b_id])}
    a, b = clips[pair.segment_a_id], clips[pair.segment_b_id]
    left, right = (a, b) if assignment.left_is_a else (b, a)
    return Lease(
        assignment_id=assignment.pk,
        token=assignment.token,
        pair_id=pair.pk,
        left_is_a=assignment.left_is_a,
        expires_at=assignment.expires_at,
        left_video=left.video.name,
        left_poster=left.poster.name,
        right_video=right.video.name,
        right_poster=right.poster.name,
        fps=a.fps,
        duration_s=a.duration_s,
        n_frames=a.n_frames,
    )


def _free_slot_portable(*, annotator, project: Project, now: datetime, due: bool) -> Slot | None:
    """The free slot the lease statement would pick, locked: a due honeypot, else work, else any honeypot."""
    seen = Assignment.objects.filter(annotator=annotator).values("pair_id")
    ready = Clip.objects.filter(status=Clip.Status.READY).values("segment_id")
    free = (
        Slot.objects.select_for_update(skip_locked=True, of=("self",))
        .filter(
            pair__project=project,
            pair__state=Pair.State.OPEN,
            filled=False,
            pair__segment_a__in=ready,
            pair__segment_b__in=ready,
        )
        .exclude(pair__in=seen)
        .exclude(holder__isnull=False, lease_expires_at__gte=now)
        .select_related("pair")
    )
    honeypots = free.filter(pair__kind=Pair.Kind.HONEYPOT).order_by(
        "-pair__priority", "pair__remaining", "pair__id", "number"
    )
    work = free.filter(pair__kind__in=WORK_KINDS).order_by(
        "-pair__priority", "pair__kind_rank", "pair__remaining", "pair__id", "number"
    )
    for candidates in (honeypots, work) if due else (work, honeypots):
        slot = candidates.first()
        if slot is not None:
            return slot
    return None


#: Most leases one release request may name (a page holds two: the pair on screen and the next).
MAX_RELEASE = 20


def leases_release(*, annotator, tokens) -> int:
    """Give back the annotator's unanswered leases with these tokens (they left the page); returns how many.

    Their slots are free at once instead of after the lease time. A released lease counts as
    expired: its pair is never offered to this annotator again, and an answer that arrives
    after all is kept if the pair still has a free slot, as for any expired lease. Leases that
    are answered, expired or someone else's are left as they are, so a release racing the
    answer to the same lease changes nothing the answer did.

    Raises:
        ClipwiseError: tokens is not a list of at most MAX_RELEASE UUIDs.
    """
    if not isinstance(tokens, list) or len(tokens) > MAX_RELEASE:
        raise ClipwiseError(
            f"assignments must be a list of at most {MAX_RELEASE} lease ids.", field="assignments", code="bad_body"
        )
    ids = [parse_uuid(t, field="assignments") for t in tokens]
    if not ids:
        return 0
    live = Assignment.objects.filter(annotator=annotator, token__in=ids, state=Assignment.State.LIVE)
    # Slots first, then assignments: the order the submit statement takes its locks in. Locking the
    # assignments first deadlocked against an answer to the same lease (the test of that race).
    # A slot the answer filled meanwhile no longer matches, and that lease is no longer live.
    with transaction.atomic():
        Slot.objects.filter(holder__in=live, filled=False).update(holder=None, lease_expires_at=None)
        return live.update(state=Assignment.State.EXPIRED)


def leases_expire() -> int:
    """Free the slots of leases that ran out and mark those leases expired; returns how many."""
    now = timezone.now()
    with transaction.atomic():
        slots = Slot.objects.select_for_update(skip_locked=True).filter(holder__isnull=False, lease_expires_at__lt=now)
        holder_ids = list(slots.values_list("holder_id", flat=True))
        Slot.objects.filter(holder_id__in=holder_ids).update(holder=None, lease_expires_at=None)
        Assignment.objects.filter(pk__in=holder_ids, state=Assignment.State.LIVE).update(state=Assignment.State.EXPIRED)
    Assignment.objects.filter(state=Assignment.State.LIVE, expires_at__lt=now, held_slot__isnull=True).update(
        state=Assignment.State.EXPIRED
    )
    return len(holder_ids)
