"""Leasing pairs to annotators and taking their judgements: the hot path of annotation.

A pair's votes live in slots (annotation.models.Slot). Leasing takes one free slot
(not filled, and not held by a live lease) under a row lock with SKIP LOCKED, so
concurrent annotators never wait on each other and never get the same slot. On
PostgreSQL the pick, the lock, the re-check and the insert of the lease are one
statement; other databases (the SQLite demo) take the portable ORM path.
"""

import contextlib
import secrets
import uuid
from dataclasses import dataclass
from datetime import datetime, timedelta
from functools import partial

from django.contrib.auth import get_user_model
from django.db import IntegrityError, connection, transaction
from django.db.models import F
from django.utils import timezone

from annotation.core.errors import ClipwiseError, Conflict, NotAllowed, NotFound
from annotation.core.signals import honeypot_judged
from annotation.models import Assignment, Choice, Clip, Judgement, Membership, Pair, Project, Slot
from annotation.services.aggregation import pair_aggregate
from annotation.services.quality import quality_refresh_soon

#: Kinds of pair that production work serves (gold pairs are for qualification only).
SERVED_KINDS = (Pair.Kind.PRODUCTION, Pair.Kind.OVERLAP, Pair.Kind.HONEYPOT)

#: Screen answers (what the annotator pressed) -> segment terms, by screen order.
SCREEN_CHOICES = ("left", "right", "equal", "cant_tell")


def screen_to_segment(choice: str, *, left_is_a: bool) -> str:
    """Map a screen answer to segment terms (A better, B better, equal, can't tell)."""
    if choice == "left":
        return Choice.A if left_is_a else Choice.B
    if choice == "right":
        return Choice.B if left_is_a else Choice.A
    if choice in (Choice.EQUAL, Choice.CANT_TELL):
        return choice
    raise ClipwiseError(
        f"choice must be one of {', '.join(SCREEN_CHOICES)}, not {choice!r}.", field="choice", code="bad_choice"
    )


def membership_check(*, annotator, project: Project) -> Membership:
    """The annotator's membership, if they may do production work now; else a NotAllowed saying why."""
    if project.status != Project.Status.ACTIVE:
        raise NotAllowed(
            f"Project {project.name!r} is {project.status}; no work is being handed out.", code="project_paused"
        )
    # The row itself, not the request's copy (web processes keep users for a few seconds).
    if not get_user_model().objects.filter(pk=annotator.pk, is_active=True).exists():
        raise NotAllowed(
            "Your account is deactivated. Ask your project manager to reactivate it.", code="account_inactive"
        )
    membership = Membership.objects.filter(project=project, user=annotator).first()
    if membership is None:
        raise NotAllowed(
            f"You are not admitted to project {project.name!r}. Ask its project manager for an invitation.",
            code="not_admitted",
        )
    if membership.status == Membership.Status.REMOVED:
        raise NotAllowed(f"You were removed from project {project.name!r}.", code="removed")
    if membership.status == Membership.Status.PAUSED:
        reason = f" Reason: {membership.status_reason}." if membership.status_reason else ""
        raise NotAllowed(
            f"Your work on {project.name!r} is paused.{reason} Your project manager can lift the pause.", code="paused"
        )
    if membership.qualified_at is None:
        raise NotAllowed(
            f"Pass the qualification test of {project.name!r} before labeling production pairs.", code="not_qualified"
        )
    return membership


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


#: Pick the best free slot, lock it (PostgreSQL re-checks its conditions under the lock),
#: expire the lease it replaces, insert the new lease, take the slot, and return the media:
#: one round trip. The uncorrelated membership test runs once; when it fails nothing is
#: returned and the caller finds out why on the slow path.
#: The slot conditions: not filled, and not held by a lease that is still running.
_FREE_SLOT = "NOT s.filled AND (s.holder_id IS NULL OR s.lease_expires_at < now())"

#: The annotator may do production work on the project now: an active account, an active,
#: qualified membership, and the project handing out work. Checked inside the lease and
#: submit statements, so a pause or a removal takes effect on the very next request.
_MAY_WORK = f"""
    SELECT 1 FROM annotation_membership m
    JOIN {get_user_model()._meta.db_table} u ON u.id = m.user_id
    JOIN annotation_project pr ON pr.id = m.project_id
    WHERE m.project_id = {{project}} AND m.user_id = %(user)s AND m.status = 'active' AND m.qualified_at IS NOT NULL
      AND u.is_active AND pr.status = 'active'
"""

#: The pairs an annotator may be given, in serving order. Pairs are tested once each (not
#: once per slot): never shown to this annotator, a free slot, both clips ready.
#: "Never shown" is a probe of the pair's few assignments for each candidate, whatever the
#: statistics say: OFFSET 0 keeps it a per-candidate subquery and "+ 0" keeps it off the
#: annotator index. With statistics that still counted an empty assignment table (a new
#: deployment before autoanalyze, or this box with autovacuum off), PostgreSQL instead held the
#: annotator's whole history in memory and compared every candidate with all of it: 55 ms a
#: lease for an annotator alone with 900 half-voted pairs ahead of the next new one, 3.5 ms now.
_CANDIDATES = f"""
    SELECT p.id, p.priority, p.kind_rank, p.remaining
    FROM annotation_pair p
    WHERE p.project_id = %(project)s AND p.state = 'open' AND p.kind = ANY(%(kinds)s)
      AND NOT EXISTS (SELECT 1 FROM annotation_assignment a WHERE a.pair_id = p.id AND a.annotator_id + 0 = %(user)s OFFSET 0)
      AND EXISTS (SELECT 1 FROM annotation_slot s WHERE s.pair_id = p.id AND {_FREE_SLOT})
      AND EXISTS (SELECT 1 FROM annotation_clip c WHERE c.segment_id = p.segment_a_id AND c.status = 'ready')
      AND EXISTS (SELECT 1 FROM annotation_clip c WHERE c.segment_id = p.segment_b_id AND c.status = 'ready')
      AND EXISTS ({_MAY_WORK.format(project="%(project)s")})
    ORDER BY p.priority DESC, p.kind_rank, p.remaining, p.id
"""


def _lease_sql(window: int | None, *, soft_commit: bool) -> str:
    """The lease statement over the first `window` candidate pairs (None: all of them).

    soft_commit: the statement is its own transaction and commits without waiting for the
    WAL flush (synchronous_commit off for this transaction only). A lease is soft state: if
    PostgreSQL crashed in the few hundred milliseconds before the flush, the lease would be
    gone and its slot free, and the annotator's answer would be refused as not leased. The
    judgement is committed durably.

    Pick the best free slot among the candidates and lock it (SKIP LOCKED: PostgreSQL
    re-checks its conditions under the lock), expire the lease it replaces, insert the
    new lease, take the slot and return the media: one round trip. The uncorrelated
    membership test runs once; when it fails nothing is returned and the caller finds
    out why on the slow path.
    """
    limit = f"LIMIT {int(window)}" if window else ""
    return f"""
WITH cand AS ({_CANDIDATES} {limit}
), pick AS (
    SELECT s.id AS slot_id, s.pair_id, s.holder_id AS old_holder
    FROM cand JOIN annotation_slot s ON s.pair_id = cand.id
    WHERE {_FREE_SLOT}
    ORDER BY cand.priority DESC, cand.kind_rank, cand.remaining, cand.id, s.number
    LIMIT 1
    FOR UPDATE OF s SKIP LOCKED
)""" + (_LEASE_TAIL.replace("FROM lease\n", "FROM lease\nCROSS JOIN soft\n") if soft_commit else _LEASE_TAIL)


#: A small window finds a slot almost always; when every candidate in it is locked by
#: other annotators' leases in flight, the statement is run again over all candidates.
LEASE_WINDOW = 16

_LEASE_TAIL = """, expire AS (
    UPDATE annotation_assignment a SET state = 'expired'
    FROM pick WHERE a.id = pick.old_holder AND a.state = 'live'
), lease AS (
    INSERT INTO annotation_assignment (pair_id, annotator_id, token, left_is_a, state, leased_at, expires_at)
    SELECT pick.pair_id, %(user)s, %(token)s, %(left_is_a)s, 'live', now(), now() + pr.lease_minutes * interval '1 minute'
    FROM pick JOIN annotation_project pr ON pr.id = %(project)s
    RETURNING id, pair_id, token, left_is_a, expires_at
), hold AS (
    UPDATE annotation_slot s SET holder_id = lease.id, lease_expires_at = lease.expires_at
    FROM lease, pick WHERE s.id = pick.slot_id
), soft AS (
    SELECT set_config('synchronous_commit', 'off', true) AS setting
)
SELECT lease.id, lease.token, lease.pair_id, lease.left_is_a, lease.expires_at,
       ca.video, ca.poster, cb.video, cb.poster, ca.fps, ca.duration_s, ca.n_frames
FROM lease
JOIN annotation_pair p ON p.id = lease.pair_id
JOIN annotation_clip ca ON ca.segment_id = p.segment_a_id
JOIN annotation_clip cb ON cb.segment_id = p.segment_b_id
"""
#: (window, all) statements, by whether the lease may commit without waiting for the flush.
_LEASE_SQL = {
    soft: (_lease_sql(LEASE_WINDOW, soft_commit=soft), _lease_sql(None, soft_commit=soft)) for soft in (True, False)
}


def pair_next_for(*, annotator, project: Project | int) -> Lease | None:
    """Lease the next pair for an annotator, or None when nothing is waiting for them.

    Order: highest priority first, overlap pairs first, then the pairs closest to
    their required votes. A pair the annotator was already shown is never offered.
    ``project`` may be given by id (the API does, so the common case costs one statement).

    Raises:
        NotFound: no such project. NotAllowed: the annotator may not do production work on it.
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
            # Nothing waiting, or they may not work here: say which.
            project = project if isinstance(project, Project) else _project_get(project)
            membership_check(annotator=annotator, project=project)
        return lease
    return None


def _project_get(project_id: int) -> Project:
    try:
        return Project.objects.get(pk=project_id)
    except Project.DoesNotExist:
        raise NotFound(f"There is no project {project_id}.", code="project_not_found") from None


def _lease_postgres(*, annotator, project_id: int) -> Lease | None:
    params = {
        "project": project_id,
        "kinds": list(SERVED_KINDS),
        "user": annotator.pk,
        "token": uuid.uuid4(),
        "left_is_a": bool(secrets.randbits(1)),
    }
    # One statement is its own transaction: no BEGIN/COMMIT round trips around it. Inside a
    # caller's transaction the soft commit would spread to the rest of it, so it is not used.
    window_sql, all_sql = _LEASE_SQL[not connection.in_atomic_block]
    with connection.cursor() as cur:
        cur.execute(window_sql, params)
        row = cur.fetchone()
        if row is None:
            cur.execute(all_sql, params)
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
    if not Membership.objects.filter(
        project=project, user=annotator, status=Membership.Status.ACTIVE, qualified_at__isnull=False
    ).exists():
        return None
    with transaction.atomic():
        seen = Assignment.objects.filter(annotator=annotator).values("pair_id")
        ready = Clip.objects.filter(status=Clip.Status.READY).values("segment_id")
        slot = (
            Slot.objects.select_for_update(skip_locked=True, of=("self",))
            .filter(
                pair__project=project,
                pair__state=Pair.State.OPEN,
                pair__kind__in=SERVED_KINDS,
                filled=False,
                pair__segment_a__in=ready,
                pair__segment_b__in=ready,
            )
            .exclude(pair__in=seen)
            .exclude(holder__isnull=False, lease_expires_at__gte=now)
            .select_related("pair")
            .order_by("-pair__priority", "pair__kind_rank", "pair__remaining", "pair__id", "number")
            .first()
        )
        if slot is None:
            return None
        if slot.holder_id:
            Assignment.objects.filter(pk=slot.holder_id, state=Assignment.State.LIVE).update(
                state=Assignment.State.EXPIRED
            )
        assignment = Assignment.objects.create(
            pair=slot.pair,
            annotator=annotator,
            left_is_a=bool(secrets.randbits(1)),
            leased_at=now,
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


@dataclass(frozen=True)
class SubmitResult:
    """The stored judgement's id and whether this call created it (False for a replayed submission)."""

    judgement_id: int
    created: bool

    @property
    def judgement(self) -> Judgement:
        """The stored judgement (one query)."""
        return Judgement.objects.get(pk=self.judgement_id)


#: The top count and the strict plurality of a pair's vote counts va, vb, ve, vc (NULL on a
#: tie at the top): aggregation.majority in SQL, can't tell winning as 'incomparable'.
_PLURALITY = """greatest(va, vb, ve, vc) AS top,
    CASE WHEN va > greatest(vb, ve, vc) THEN 'a' WHEN vb > greatest(va, ve, vc) THEN 'b'
         WHEN ve > greatest(va, vb, vc) THEN 'equal' WHEN vc > greatest(va, vb, ve) THEN 'incomparable'
    END AS outcome"""

#: Store the Preference of the pairs in {src} (id, outcome, va, vb, ve, vc, top, n) that this
#: statement closed, as pair_aggregate does (a pair aggregated again keeps its row).
_PREFERENCE_UPSERT = """INSERT INTO annotation_preference (pair_id, outcome, mu_a, votes_a, votes_b, votes_equal,
                                       votes_cant_tell, agreement, method, created_at)
    SELECT {src}.id, {src}.outcome, CASE {src}.outcome WHEN 'a' THEN 1.0 WHEN 'b' THEN 0.0 WHEN 'equal' THEN 0.5 END,
           {src}.va, {src}.vb, {src}.ve, {src}.vc, {src}.top::float8 / {src}.n, 'majority', now()
    FROM {src} WHERE {src}.state = 'complete' AND {src}.outcome IS NOT NULL AND {src}.votes = {src}.n
      AND {src}.kind <> 'honeypot'
    ON CONFLICT (pair_id) DO UPDATE SET outcome = EXCLUDED.outcome, mu_a = EXCLUDED.mu_a,
        votes_a = EXCLUDED.votes_a, votes_b = EXCLUDED.votes_b, votes_equal = EXCLUDED.votes_equal,
        votes_cant_tell = EXCLUDED.votes_cant_tell, agreement = EXCLUDED.agreement, method = EXCLUDED.method"""

#: This vote completes the pair, judged on the pair row as updated (the newest version, after
#: waiting for any vote in flight): a production or overlap pair, still open, that reaches its
#: required votes with a strict plurality, and whose votes are exactly the judgements counted
#: (else a vote committed after this statement's snapshot is missing from the tally).
_COMPLETES = (
    "w.outcome IS NOT NULL AND x.kind <> 'honeypot' AND x.state = 'open' "
    "AND x.votes + 1 = w.n AND x.votes + 1 >= x.required_votes"
)

#: The common case in one round trip: the lease is live and still holds its slot, and the
#: annotator may work. Fill the slot, insert the judgement (screen answer mapped to segment
#: terms), close the lease and count the vote; and when this is the vote
#: that completes a production or overlap pair with a clear majority, store its Preference
#: and close the pair in the same statement (the majority rule of aggregation.majority and
#: aggregation.pair_aggregate, in SQL). Anything else returns no row and the caller takes the
#: slow path, which knows how to explain or handle it. A vote that met another one in flight
#: (see _COMPLETES) is aggregated by _AGGREGATE_SQL right after; a split or a honeypot is left to
#: pair_vote_follow_up, which reads again under the pair's lock.
_SUBMIT_SQL = f"""
WITH a AS (
    SELECT a.id, a.pair_id, a.left_is_a, a.expires_at
    FROM annotation_assignment a
    JOIN annotation_pair p ON p.id = a.pair_id
    JOIN annotation_project pr ON pr.id = p.project_id
    WHERE a.token = %(token)s AND a.annotator_id = %(user)s AND a.state = 'live'
      AND p.state = 'open' AND p.kind = ANY(%(kinds)s) AND pr.status = 'active'
      AND EXISTS ({_MAY_WORK.format(project="p.project_id")})
), slot AS (
    UPDATE annotation_slot s SET filled = true, holder_id = NULL, lease_expires_at = NULL
    FROM a WHERE s.holder_id = a.id AND NOT s.filled
    RETURNING s.id, s.pair_id
), j AS (
    INSERT INTO annotation_judgement (pair_id, slot_id, annotator_id, assignment_id, choice, left_is_a,
                                      decision_ms, client_id, late, flagged, created_at)
    SELECT slot.pair_id, slot.id, %(user)s, a.id,
           CASE %(choice)s WHEN 'left' THEN CASE WHEN a.left_is_a THEN 'a' ELSE 'b' END
                           WHEN 'right' THEN CASE WHEN a.left_is_a THEN 'b' ELSE 'a' END
                           ELSE %(choice)s END,
           a.left_is_a, %(ms)s, %(client)s, a.expires_at < now(), false, now()
    FROM slot, a
    RETURNING id, pair_id, assignment_id, choice
), done AS (
    UPDATE annotation_assignment x SET state = 'submitted' FROM j WHERE x.id = j.assignment_id
), tally AS (
    -- The pair's earlier votes in this statement's snapshot (its own judgement is not visible yet).
    SELECT count(*) AS n, count(*) FILTER (WHERE t.choice = 'a') AS va, count(*) FILTER (WHERE t.choice = 'b') AS vb,
           count(*) FILTER (WHERE t.choice = 'equal') AS ve, count(*) FILTER (WHERE t.choice = 'cant_tell') AS vc
    FROM annotation_judgement t WHERE t.pair_id = (SELECT pair_id FROM a)
), v AS (
    SELECT j.pair_id, tally.n + 1 AS n,
           tally.va + (j.choice = 'a')::int AS va, tally.vb + (j.choice = 'b')::int AS vb,
           tally.ve + (j.choice = 'equal')::int AS ve, tally.vc + (j.choice = 'cant_tell')::int AS vc
    FROM j, tally
), w AS (
    SELECT v.*, {_PLURALITY} FROM v
), p AS (
    UPDATE annotation_pair x SET votes = x.votes + 1,
        state = CASE WHEN {_COMPLETES} THEN 'complete' ELSE x.state END,
        completed_at = CASE WHEN {_COMPLETES} THEN now() ELSE x.completed_at END
    FROM w WHERE x.id = w.pair_id
    RETURNING x.id, x.votes, x.required_votes, x.kind, x.project_id, x.state, w.*
), pref AS (
    {_PREFERENCE_UPSERT.format(src="p")}
)
SELECT j.id, p.id, p.votes, p.required_votes, p.kind, p.project_id, p.state FROM j, p
"""


#: Aggregate a pair that has all its votes in one statement, with a fresh snapshot: what the
#: submit statement leaves to pair_vote_follow_up when its tally missed a vote committed while
#: it waited for the pair (votes in flight on one pair are common: its slots are leased together).
#: Closes the pair only under the same conditions as the submit statement, judged on the pair row
#: as updated; a split or a honeypot returns no row and goes to pair_vote_follow_up.
_AGGREGATE_SQL = f"""
WITH v AS (
    SELECT %(pair)s::bigint AS pair_id, count(*) AS n, count(*) FILTER (WHERE t.choice = 'a') AS va,
           count(*) FILTER (WHERE t.choice = 'b') AS vb, count(*) FILTER (WHERE t.choice = 'equal') AS ve,
           count(*) FILTER (WHERE t.choice = 'cant_tell') AS vc
    FROM annotation_judgement t WHERE t.pair_id = %(pair)s
), w AS (
    SELECT v.*, {_PLURALITY} FROM v
), p AS (
    UPDATE annotation_pair x SET state = 'complete', completed_at = now()
    FROM w WHERE x.id = w.pair_id AND w.outcome IS NOT NULL AND x.kind <> 'honeypot' AND x.state = 'open'
      AND x.votes = w.n AND x.votes >= x.required_votes
    RETURNING x.id, x.votes, x.kind, x.state, x.project_id, w.n, w.va, w.vb, w.ve, w.vc, w.top, w.outcome
), pref AS (
    {_PREFERENCE_UPSERT.format(src="p")}
)
SELECT p.project_id FROM p
"""


def _submit_fast(
    *, annotator, token: uuid.UUID, choice: str, client: uuid.UUID, decision_ms: int | None
) -> SubmitResult | None:
    # Outside a transaction the statement is its own (one round trip, no BEGIN/COMMIT); inside
    # one (a caller's atomic block) a savepoint keeps a refused insert from aborting it.
    guard = transaction.atomic() if connection.in_atomic_block else contextlib.nullcontext()
    try:
        with guard, connection.cursor() as cur:
            cur.execute(
                _SUBMIT_SQL,
                {"token": token, "user": annotator.pk, "kinds": list(SERVED_KINDS), "choice": choice,
                 "ms": decision_ms, "client": client},
            )  # fmt: skip
            row = cur.fetchone()
    except IntegrityError:
        return None  # a replay or a second answer: the slow path says which
    if row is None:
        return None
    judgement_id, pair_id, votes, required, kind, project_id, state = row
    if state == Pair.State.COMPLETE or (kind != Pair.Kind.HONEYPOT and votes >= required and _aggregate_fast(pair_id)):
        transaction.on_commit(partial(quality_refresh_soon, project_id=project_id))
    elif kind == Pair.Kind.HONEYPOT or votes >= required:
        pair_vote_follow_up(pair_id=pair_id, judgement_id=judgement_id)
    return SubmitResult(judgement_id=judgement_id, created=True)


def _aggregate_fast(pair_id: int) -> bool:
    """Close a pair with a clear majority in one statement (see _AGGREGATE_SQL); False when it did not."""
    guard = transaction.atomic() if connection.in_atomic_block else contextlib.nullcontext()
    with guard, connection.cursor() as cur:
        cur.execute(_AGGREGATE_SQL, {"pair": pair_id})
        return cur.fetchone() is not None


def pair_vote_follow_up(*, pair_id: int, judgement_id: int | None = None) -> None:
    """After a stored vote: score it if the pair is a honeypot, and aggregate the pair if it has its votes.

    Runs in its own transaction right after the vote's statement, with the pair locked; it
    is idempotent, and pairs_follow_up_due() (beat) repeats it for any vote whose process
    died in between.
    """
    soft = connection.vendor == "postgresql" and not connection.in_atomic_block
    with transaction.atomic():
        if soft:
            # Derived state, repeated by the sweep if lost: commit without waiting for the WAL
            # flush (this transaction only; never inside a caller's). The vote itself is durable.
            with connection.cursor() as cur:
                cur.execute("SET LOCAL synchronous_commit = off")
        pair = Pair.objects.select_for_update(of=("self",)).select_related("project").get(pk=pair_id)
        if pair.kind == Pair.Kind.HONEYPOT and judgement_id is not None:
            judgement = Judgement.objects.only("annotator_id").get(pk=judgement_id)
            _honeypot_judged(
                judgement_id=judgement_id,
                pair_id=pair_id,
                annotator_id=judgement.annotator_id,
                project_id=pair.project_id,
            )
        if pair.state == Pair.State.OPEN and pair.votes >= pair.required_votes:
            pair_aggregate(pair=pair)


def pairs_follow_up_due() -> int:
    """Aggregate open pairs that have all their votes (a vote's follow-up died with its process); returns how many.

    Honeypot scores left undone the same way are backfilled by qualification.honeypots.
    """
    due = list(
        Pair.objects.filter(state=Pair.State.OPEN, votes__gte=F("required_votes")).values_list("pk", flat=True)[:1000]
    )
    for pair_id in due:
        pair_vote_follow_up(pair_id=pair_id)
    return len(due)


def _honeypot_judged(*, judgement_id: int, pair_id: int, annotator_id: int, project_id: int) -> None:
    """Tell the receivers of annotation.core.signals.honeypot_judged (in the vote's follow-up transaction)."""
    honeypot_judged.send(
        sender=Judgement, judgement_id=judgement_id, pair_id=pair_id, annotator_id=annotator_id, project_id=project_id
    )


def _uuid(value, *, field: str) -> uuid.UUID:
    if isinstance(value, uuid.UUID):
        return value
    try:
        return uuid.UUID(str(value))
    except ValueError:
        raise ClipwiseError(f"{field} must be a UUID, not {str(value)[:40]!r}.", field=field, code="bad_id") from None


def judgement_submit(
    *, annotator, assignment_token: uuid.UUID | str, choice: str, client_id: uuid.UUID | str, decision_ms: int | None
) -> SubmitResult:
    """Store an annotator's answer to a leased pair, in segment terms.

    ``choice`` is what they pressed, in screen terms (left, right, equal, cant_tell).
    A repeated client_id returns the stored judgement and changes nothing. An answer
    after the lease expired is kept if the pair still has a free slot.

    Raises:
        ClipwiseError: bad choice or ids. NotAllowed: not this annotator's lease, or
        they may no longer work here. Conflict: already answered, or no slot left.
    """
    token = _uuid(assignment_token, field="assignment")
    client = _uuid(client_id, field="client_id")
    if choice not in SCREEN_CHOICES:
        screen_to_segment(choice, left_is_a=True)  # raises with the message
    if decision_ms is not None and (
        isinstance(decision_ms, bool) or not isinstance(decision_ms, int) or not 0 <= decision_ms <= 24 * 3600 * 1000
    ):
        raise ClipwiseError(
            "decision_ms must be a whole number of milliseconds between 0 and one day, or null.", field="decision_ms"
        )
    if connection.vendor == "postgresql":
        fast = _submit_fast(annotator=annotator, token=token, choice=choice, client=client, decision_ms=decision_ms)
        if fast is not None:
            return fast
    return _submit_slow(annotator=annotator, token=token, choice=choice, client=client, decision_ms=decision_ms)


def _submit_slow(
    *, annotator, token: uuid.UUID, choice: str, client: uuid.UUID, decision_ms: int | None
) -> SubmitResult:
    """Every case through the ORM: replays, refusals with their reasons, late answers."""
    replay = Judgement.objects.filter(annotator=annotator, client_id=client).values_list("pk", flat=True).first()
    if replay is not None:
        return SubmitResult(judgement_id=replay, created=False)

    assignment = Assignment.objects.select_related("pair__project").filter(token=token).first()
    if assignment is None or assignment.annotator_id != annotator.pk:
        raise NotAllowed("This pair is not leased to you. Ask for a new pair and answer that one.", code="not_leased")
    pair = assignment.pair
    if pair.kind not in SERVED_KINDS:
        raise NotAllowed("This pair is not production work.", code="not_leased")
    membership_check(annotator=annotator, project=pair.project)
    segment_choice = screen_to_segment(choice, left_is_a=assignment.left_is_a)

    try:
        with transaction.atomic():
            pair = Pair.objects.select_for_update().get(pk=pair.pk)
            if Judgement.objects.filter(assignment=assignment).exists():
                raise Conflict("You already answered this pair.", code="already_answered")
            now = timezone.now()
            slot = Slot.objects.select_for_update().filter(holder=assignment, filled=False).first()
            late = assignment.expires_at < now
            if slot is None:
                slot = (
                    Slot.objects.select_for_update(skip_locked=True)
                    .filter(pair=pair, filled=False)
                    .exclude(holder__isnull=False, lease_expires_at__gte=now)
                    .order_by("number")
                    .first()
                )
            if slot is None or pair.state != Pair.State.OPEN:
                raise Conflict(
                    "Your lease on this pair expired and it has all its votes now; your answer was not needed. "
                    "Carry on with the next pair.",
                    code="lease_expired",
                )
            judgement = Judgement.objects.create(
                pair=pair,
                slot=slot,
                annotator=annotator,
                assignment=assignment,
                choice=segment_choice,
                left_is_a=assignment.left_is_a,
                decision_ms=decision_ms,
                client_id=client,
                late=late,
            )
            if slot.holder_id and slot.holder_id != assignment.pk:
                Assignment.objects.filter(pk=slot.holder_id, state=Assignment.State.LIVE).update(
                    state=Assignment.State.EXPIRED
                )
            Slot.objects.filter(pk=slot.pk).update(filled=True, holder=None, lease_expires_at=None)
            Slot.objects.filter(holder=assignment).update(holder=None, lease_expires_at=None)
            Assignment.objects.filter(pk=assignment.pk).update(state=Assignment.State.SUBMITTED)
            pair.votes += 1
            Pair.objects.filter(pk=pair.pk).update(votes=pair.votes)
            if pair.kind == Pair.Kind.HONEYPOT:
                _honeypot_judged(
                    judgement_id=judgement.pk, pair_id=pair.pk, annotator_id=annotator.pk, project_id=pair.project_id
                )
            if pair.votes >= pair.required_votes:
                pair_aggregate(pair=pair)
    except IntegrityError as exc:
        replay = Judgement.objects.filter(annotator=annotator, client_id=client).values_list("pk", flat=True).first()
        if replay is not None:
            return SubmitResult(judgement_id=replay, created=False)
        raise Conflict("You already answered this pair.", code="already_answered") from exc
    return SubmitResult(judgement_id=judgement.pk, created=True)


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
    ids = [_uuid(t, field="assignments") for t in tokens]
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
