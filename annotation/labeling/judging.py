"""Taking annotators' judgements: the one-statement fast path, the ORM path, and the vote follow-up.

A vote that completes a pair is aggregated at once (in SQL on the fast path, by
annotation.labeling.aggregation otherwise); a honeypot's answer is scored by a worker after the
response (honeypot_follow_up), so that it takes the time a production vote takes; beat's sweeps
finish any follow-up whose process died.
"""

import contextlib
import logging
import random
import uuid
from dataclasses import dataclass
from functools import partial

from django.conf import settings
from django.db import IntegrityError, connection, transaction
from django.db.models import F, Max
from django.utils import timezone

from annotation.access.memberships import membership_check
from annotation.access.roles import user_is_synthetic
from annotation.core.after_response import after_response
from annotation.core.errors import ClipwiseError, Conflict, NotAllowed
from annotation.core.jobs import publish
from annotation.core.signals import honeypot_judged
from annotation.labeling.aggregation import pair_aggregate, pair_aggregated_send
from annotation.labeling.rules import (
    SCREEN_CHOICES,
    SERVED_KINDS,
    answer_too_fast,
    parse_uuid,
    screen_to_segment,
    watching_check,
)
from annotation.labeling.speed import annotator_speed_check
from annotation.labeling.sql import AGGREGATE_SQL, SUBMIT_SQL
from annotation.models import Assignment, Clip, Judgement, Pair, Project, Slot
from config.celery import TASK_VOTE_FOLLOW_UP

log = logging.getLogger(__name__)
#: The honeypot follow-up's delay: from the OS's random source, as the honeypot schedule's gaps.
_random = random.SystemRandom()


@dataclass(frozen=True)
class SubmitResult:
    """The stored judgement's id and whether this call created it (False for a replayed submission)."""

    judgement_id: int
    created: bool

    @property
    def judgement(self) -> Judgement:
        """The stored judgement (one query)."""
        return Judgement.objects.get(pk=self.judgement_id)


def _submit_fast(
    *, annotator, token: uuid.UUID, choice: str, client: uuid.UUID, decision_ms: int | None
) -> SubmitResult | None:
    # Outside a transaction the statement is its own (one round trip, no BEGIN/COMMIT); inside
    # one (a caller's atomic block) a savepoint keeps a refused insert from aborting it.
    guard = transaction.atomic() if connection.in_atomic_block else contextlib.nullcontext()
    try:
        with guard, connection.cursor() as cur:
            cur.execute(
                SUBMIT_SQL,
                {"token": token, "user": annotator.pk, "kinds": list(SERVED_KINDS), "choice": choice,
                 "ms": decision_ms, "client": client},
            )  # fmt: skip
            row = cur.fetchone()
    except IntegrityError:
        return None  # a replay or a second answer: the slow path says which
    if row is None:
        return None
    judgement_id, pair_id, votes, required, kind, project_id, state, too_fast = row
    if too_fast:
        annotator_speed_check(annotator_id=annotator.pk, project=Project.objects.get(pk=project_id))
    if kind == Pair.Kind.HONEYPOT:
        honeypot_follow_up(pair_id=pair_id, judgement_id=judgement_id)
    elif state == Pair.State.COMPLETE or (votes >= required and _aggregate_fast(pair_id)):
        pair_aggregated_send(project_id=project_id)
    elif votes >= required:
        pair_vote_follow_up(pair_id=pair_id, judgement_id=judgement_id)
    return SubmitResult(judgement_id=judgement_id, created=True)


def _aggregate_fast(pair_id: int) -> bool:
    """Close a pair with a clear majority in one statement (see AGGREGATE_SQL); False when it did not."""
    guard = transaction.atomic() if connection.in_atomic_block else contextlib.nullcontext()
    with guard, connection.cursor() as cur:
        cur.execute(AGGREGATE_SQL, {"pair": pair_id})
        return cur.fetchone() is not None


def pair_vote_follow_up(*, pair_id: int, judgement_id: int | None = None) -> None:
    """After a stored vote: score it if the pair is a honeypot, and aggregate the pair if it has its votes.

    Runs in its own transaction after the vote's statement (a honeypot's after the response is
    sent), with the pair locked; it is idempotent, and beat's sweeps (pairs_follow_up_due here,
    qualification.honeypots.honeypot_answers_backfill) repeat it for any vote whose process died
    in between.
    """
    soft = connection.vendor == "postgresql" and not connection.in_atomic_block
    with transaction.atomic():
        if soft:
            # Derived state, repeated by the sweep if lost: commit without waiting for the WAL
            # flush (this transaction only; never inside a caller's). The vote itself is durable.
            with connection.cursor() as cur:
                cur.execute("SET LOCAL synchronous_commit = off")
        pair = Pair.objects.select_for_update(of=("self",)).select_related("project").get(pk=pair_id)
        if pair.kind not in SERVED_KINDS:
            return  # gold pairs are the PM's qualification items: never scored, aggregated or resized here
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


def honeypot_follow_up(*, pair_id: int, judgement_id: int) -> None:
    """A stored honeypot answer's follow-up: in a request, by a worker after the response; elsewhere at once.

    Scored in the request, a honeypot's answer took about three times a production first vote's
    time, and told the annotator which pairs had been honeypots; scored right after the response
    in the web process, it slowed the next-pair the label page sends at once (bench/lease_timing.py).
    So once the response is sent (annotation.core.after_response) the follow-up is queued for a
    worker, to start at a random moment within settings.CLIPWISE_HONEYPOT_SCORE_DELAY_S (ADR 0034).
    """
    if not after_response(partial(_follow_up_queue, pair_id=pair_id, judgement_id=judgement_id)):
        pair_vote_follow_up(pair_id=pair_id, judgement_id=judgement_id)


def _follow_up_queue(*, pair_id: int, judgement_id: int) -> None:
    delay = _random.uniform(0.0, settings.CLIPWISE_HONEYPOT_SCORE_DELAY_S)
    # publish: after a broker failure it does not try again for a few seconds, so an unreachable
    # broker costs one socket timeout, not one per honeypot answer.
    if not publish(TASK_VOTE_FOLLOW_UP, pair_id, judgement_id, countdown=delay):
        log.warning("Could not queue the follow-up of honeypot answer %s; scoring it in the web process", judgement_id)
        pair_vote_follow_up(pair_id=pair_id, judgement_id=judgement_id)


def pairs_follow_up_due() -> int:
    """Aggregate open pairs that have all their votes (a vote's follow-up died with its process); returns how many.

    Only served pairs: a gold pair has no votes and needs none (0 of 0), and its row is the PM's.
    Honeypot scores left undone the same way are backfilled by qualification.honeypots.
    """
    due = list(
        Pair.objects.filter(state=Pair.State.OPEN, votes__gte=F("required_votes"), kind__in=SERVED_KINDS).values_list(
            "pk", flat=True
        )[:1000]
    )
    for pair_id in due:
        pair_vote_follow_up(pair_id=pair_id)
    return len(due)


def _honeypot_judged(*, judgement_id: int, pair_id: int, annotator_id: int, project_id: int) -> None:
    """Tell the receivers of annotation.core.signals.honeypot_judged (in the vote's follow-up transaction)."""
    honeypot_judged.send(
        sender=Judgement, judgement_id=judgement_id, pair_id=pair_id, annotator_id=annotator_id, project_id=project_id
    )


def judgement_submit(
    *, annotator, assignment_token: uuid.UUID | str, choice: str, client_id: uuid.UUID | str, decision_ms: int | None
) -> SubmitResult:
    """Store an annotator's answer to a leased pair, in segment terms.

    ``choice`` is what they pressed, in screen terms (left, right, equal, cant_tell).
    A client_id belongs to one lease: repeated on the same lease it returns the stored
    judgement and changes nothing; on another lease it is refused. An answer after the
    lease expired is kept if the pair still has a free slot.

    Where the project requires watching (``Project.require_watching``), an answer that comes
    before both clips could have played through once since the lease (rules.answer_too_early)
    is refused and not stored; the annotator may answer again once they have. Synthetic
    annotators (the "synthetic annotator" group, reward_models.services.synthetic) are exempt
    from this and from the speed check (annotation.labeling.speed): they are scripts.

    Raises:
        ClipwiseError: bad choice or ids. NotAllowed: not this annotator's lease, or
        they may no longer work here. Conflict: already answered, no slot left, a client_id
        reused on another lease (client_id_reused), or answered too early (answered_too_early).
    """
    token = parse_uuid(assignment_token, field="assignment")
    client = parse_uuid(client_id, field="client_id")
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
    replay = _replay(annotator=annotator, client=client, token=token)
    if replay is not None:
        return replay

    assignment = Assignment.objects.select_related("pair__project").filter(token=token).first()
    if assignment is None or assignment.annotator_id != annotator.pk:
        raise NotAllowed("This pair is not leased to you. Ask for a new pair and answer that one.", code="not_leased")
    pair = assignment.pair
    if pair.kind not in SERVED_KINDS:
        raise NotAllowed("This pair is not production work.", code="not_leased")
    project = pair.project
    membership_check(annotator=annotator, project=project)
    segment_choice = screen_to_segment(choice, left_is_a=assignment.left_is_a)
    timed = project.require_watching or project.too_fast_window > 0
    synthetic = timed and user_is_synthetic(annotator.pk)
    watch_s = _watch_seconds(pair) if timed and not synthetic else None
    if project.require_watching and not synthetic:
        watching_check(served_at=assignment.watch_from or assignment.leased_at, duration_s=watch_s, now=timezone.now())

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
            if slot is None and pair.state == Pair.State.OPEN and _held_by_others(pair=pair, assignment=assignment):
                raise Conflict(
                    "Your lease on this pair expired and the pair's remaining votes are held by other annotators "
                    "right now; your answer was not saved. Carry on with the next pair.",
                    code="lease_expired",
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
            if pair.kind != Pair.Kind.HONEYPOT and pair.votes >= pair.required_votes:
                pair_aggregate(pair=pair)
            if (
                project.too_fast_window > 0
                and not synthetic
                and answer_too_fast(
                    decision_ms=decision_ms,
                    served_at=assignment.watch_from or assignment.leased_at,
                    answered_at=judgement.created_at,
                    duration_s=watch_s,
                    min_decision_ms=project.min_decision_ms,
                )
            ):
                annotator_speed_check(annotator_id=annotator.pk, project=project)
    except IntegrityError as exc:
        replay = _replay(annotator=annotator, client=client, token=token)
        if replay is not None:
            return replay
        raise Conflict("You already answered this pair.", code="already_answered") from exc
    if pair.kind == Pair.Kind.HONEYPOT:
        honeypot_follow_up(pair_id=pair.pk, judgement_id=judgement.pk)
    return SubmitResult(judgement_id=judgement.pk, created=True)


def _replay(*, annotator, client: uuid.UUID, token: uuid.UUID) -> SubmitResult | None:
    """The stored judgement of a submission repeated on the same lease; a client_id used on another lease is refused."""
    stored = (
        Judgement.objects.filter(annotator=annotator, client_id=client).values_list("pk", "assignment__token").first()
    )
    if stored is None:
        return None
    judgement_id, stored_token = stored
    if stored_token != token:
        raise Conflict(
            "This client_id was already used for an answer to another pair; this answer was not saved. "
            "Send each answer with a new client_id (repeat a client_id only to retry the same answer).",
            code="client_id_reused",
        )
    return SubmitResult(judgement_id=judgement_id, created=False)


def _watch_seconds(pair: Pair) -> float | None:
    """How long both clips of the pair take to play once (they play side by side: the longer one)."""
    return Clip.objects.filter(segment_id__in=[pair.segment_a_id, pair.segment_b_id]).aggregate(d=Max("duration_s"))[
        "d"
    ]


def _held_by_others(*, pair: Pair, assignment: Assignment) -> bool:
    """Whether the pair's unfilled slots are held by other annotators' live leases."""
    return (
        Slot.objects.filter(pair=pair, filled=False, holder__isnull=False, lease_expires_at__gte=timezone.now())
        .exclude(holder=assignment)
        .exists()
    )
