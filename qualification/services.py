"""Gold pairs and the qualification test: drawn from gold pairs, scored only on the server."""

import secrets
from dataclasses import dataclass
from datetime import datetime, timedelta

import numpy as np
from django.db import IntegrityError, transaction
from django.db.models import Q
from django.utils import timezone

from annotation.core.errors import ClipwiseError, Conflict, NotAllowed
from annotation.labeling.pairs import pair_create
from annotation.labeling.rules import screen_to_segment, watching_check
from annotation.models import Choice, Clip, Membership, Pair, Project, Segment
from qualification.models import GoldPair, GoldPoolSettings, QualificationAttempt, QualificationItem
from qualification.selectors import gold_clip_reuse_for, gold_clip_uses, gold_pool_ready


def gold_pair_create(
    *,
    project: Project,
    segment_a: Segment,
    segment_b: Segment,
    correct: str,
    explanation: str,
    use: str = GoldPair.Use.QUALIFICATION,
    user=None,
) -> GoldPair:
    """Mark a pair of segments as gold in one pool (qualification or honeypot), with its answer and explanation.

    A clip may be in at most the project's ``gold_clip_reuse`` gold pairs (1 by default), across
    both pools: a clip that repeats in a test is a shortcut (the repeated one was always the loser).
    """
    if use not in GoldPair.Use.values:
        raise ClipwiseError(f"use must be one of {', '.join(GoldPair.Use.values)}.", field="use")
    if correct not in (Choice.A, Choice.B, Choice.EQUAL):
        raise ClipwiseError("correct must be a, b or equal.", field="correct")
    if not explanation.strip():
        raise ClipwiseError(
            "Write a one-line explanation of the answer; annotators see it after the test.", field="explanation"
        )
    if segment_a.project_id != project.pk or segment_b.project_id != project.pk:
        raise ClipwiseError("Both segments must belong to the project.", field="segment_a")
    if segment_a.pk == segment_b.pk:
        raise ClipwiseError(
            "Pick two different clips: a clip compared with itself has no better side.", field="segment_b"
        )
    with transaction.atomic():
        # Lock both segments (in id order) so two PMs adding gold pairs at once cannot both use a clip's last use.
        list(Segment.objects.select_for_update(of=("self",)).filter(pk__in=[segment_a.pk, segment_b.pk]).order_by("pk"))
        limit = gold_clip_reuse_for(project=project)
        uses = gold_clip_uses(project=project, segment_ids=[segment_a.pk, segment_b.pk])
        for field, segment in (("segment_a", segment_a), ("segment_b", segment_b)):
            if uses.get(segment.pk, 0) >= limit:
                raise ClipwiseError(
                    f"This clip (segment {segment.pk}) is already in {uses[segment.pk]} gold pair"
                    f"{'s' if uses[segment.pk] != 1 else ''}, the project's limit (gold clip reuse {limit}). "
                    "Pick a clip that is in no gold pair yet: a clip that repeats across test items gives the "
                    "answer away.",
                    code="gold_clip_used_up",
                    field=field,
                )
        same = Pair.objects.filter(project=project, kind=Pair.Kind.GOLD).filter(
            Q(segment_a=segment_a, segment_b=segment_b) | Q(segment_a=segment_b, segment_b=segment_a)
        )
        if same.exists():
            raise ClipwiseError(
                "These two clips are a gold pair already (perhaps a retired one); pick another clip.",
                code="gold_pair_exists",
                field="segment_b",
            )
        pair = pair_create(project=project, segment_a=segment_a, segment_b=segment_b, kind=Pair.Kind.GOLD)
        return GoldPair.objects.create(
            pair=pair, correct=correct, explanation=explanation.strip()[:300], use=use, created_by=user
        )


@dataclass(frozen=True)
class RetireResult:
    """A retired gold pair and what was taken out of circulation with it."""

    gold: GoldPair
    honeypots_closed: int
    """Open honeypot pairs of it that were closed, so they are never leased again."""
    items_replaced: int
    """Unserved items of open qualification attempts given another gold pair of the pool."""
    items_dropped: int
    """Unserved items of open attempts dropped because the pool had no other pair to give (the test is shorter)."""


def gold_pair_retire(*, gold: GoldPair, user=None) -> RetireResult:
    """Retire a gold pair: it is never served again, and its row, test items and honeypot answers are kept.

    Its open honeypot pairs are closed (a lease already on screen can no longer be answered), and
    an open attempt's items that drew it but were not shown yet get another active gold pair of
    the qualification pool that the attempt does not hold and whose answer the annotator has not
    seen; with none left the item is dropped and the attempt is one item shorter. An item on
    screen stays: the annotator has seen its clips already. Its clips stay counted against
    ``gold_clip_reuse``: annotators may have seen them. Retiring twice changes nothing.
    """
    with transaction.atomic():
        gold = GoldPair.objects.select_for_update(of=("self",)).select_related("pair__project").get(pk=gold.pk)
        if gold.retired_at is not None:
            return RetireResult(gold=gold, honeypots_closed=0, items_replaced=0, items_dropped=0)
        now = timezone.now()
        gold.active, gold.retired_at, gold.retired_by = False, now, user
        gold.save(update_fields=["active", "retired_at", "retired_by"])
        closed = Pair.objects.filter(honeypot__gold=gold, state=Pair.State.OPEN).update(
            state=Pair.State.COMPLETE, completed_at=now
        )
        replaced = dropped = 0
        pending = list(
            QualificationItem.objects.select_for_update(of=("self",))
            .filter(gold=gold, served_at__isnull=True, attempt__submitted_at__isnull=True)
            .select_related("attempt")
        )
        for item in pending:
            # The attempt's lock keeps two retirements from giving its items the same replacement.
            attempt = QualificationAttempt.objects.select_for_update(of=("self",)).get(pk=item.attempt_id)
            if _item_replace(item=item, project=gold.pair.project):
                replaced += 1
                continue
            item.delete()
            for later in attempt.items.filter(position__gt=item.position).order_by("position"):
                later.position -= 1  # one at a time, in order: each moves into the place just freed
                later.save(update_fields=["position"])
            QualificationAttempt.objects.filter(pk=attempt.pk).update(total=attempt.total - 1)
            dropped += 1
    return RetireResult(gold=gold, honeypots_closed=closed, items_replaced=replaced, items_dropped=dropped)


def _item_replace(*, item: QualificationItem, project: Project) -> bool:
    """Give an unserved item another gold pair of the pool: one the attempt lacks and whose answer they never saw."""
    attempt = item.attempt
    held = QualificationItem.objects.filter(attempt=attempt).values("gold_id")
    shown = QualificationItem.objects.filter(
        attempt__project=project, attempt__annotator_id=attempt.annotator_id, answer_shown_at__isnull=False
    ).values("gold_id")
    served = set(
        QualificationItem.objects.filter(
            attempt__project=project, attempt__annotator_id=attempt.annotator_id, served_at__isnull=False
        ).values_list("gold_id", flat=True)
    )
    candidates = list(
        gold_pool_ready(project=project, use=GoldPair.Use.QUALIFICATION)
        .exclude(pk__in=held)
        .exclude(pk__in=shown)
        .values_list("pk", flat=True)
    )
    if not candidates:
        return False
    fresh = [g for g in candidates if g not in served] or candidates  # unseen ones first, as a new attempt draws
    item.gold_id = secrets.choice(fresh)
    item.save(update_fields=["gold"])
    return True


def gold_pool_settings_set(*, project: Project, gold_clip_reuse: int) -> GoldPoolSettings:
    """Set how many gold pairs one clip may appear in (the project's gold pool settings)."""
    if not isinstance(gold_clip_reuse, int) or isinstance(gold_clip_reuse, bool) or not 1 <= gold_clip_reuse <= 100:
        raise ClipwiseError("gold_clip_reuse must be a whole number from 1 to 100.", field="gold_clip_reuse")
    settings_row, _ = GoldPoolSettings.objects.update_or_create(
        project=project, defaults={"gold_clip_reuse": gold_clip_reuse}
    )
    return settings_row


@dataclass(frozen=True)
class QualificationStatus:
    """Where an annotator stands with a project's test."""

    state: str  # not_admitted | qualified | in_progress | can_start | cooldown | no_attempts_left
    attempts_used: int
    attempts_max: int
    open_attempt: QualificationAttempt | None = None
    retry_at: datetime | None = None
    last: QualificationAttempt | None = None


def qualification_status(*, annotator, project: Project) -> QualificationStatus:
    """Whether the annotator is qualified, mid-test, may start, or must wait."""
    membership = Membership.objects.filter(project=project, user=annotator, role=Membership.Role.ANNOTATOR).first()
    attempts = list(QualificationAttempt.objects.filter(project=project, annotator=annotator).order_by("-number"))
    used = len([a for a in attempts if a.submitted_at])
    common = {
        "attempts_used": used,
        "attempts_max": project.qualification_max_attempts,
        "last": attempts[0] if attempts else None,
    }
    if membership is None or membership.status == Membership.Status.REMOVED:
        return QualificationStatus(state="not_admitted", **common)
    if membership.qualified_at:
        return QualificationStatus(state="qualified", **common)
    open_attempt = next((a for a in attempts if a.submitted_at is None), None)
    if open_attempt:
        return QualificationStatus(state="in_progress", open_attempt=open_attempt, **common)
    if used >= project.qualification_max_attempts:
        return QualificationStatus(state="no_attempts_left", **common)
    last = common["last"]
    if last and last.submitted_at:
        retry_at = last.submitted_at + timedelta(minutes=project.qualification_cooldown_minutes)
        if retry_at > timezone.now():
            return QualificationStatus(state="cooldown", retry_at=retry_at, **common)
    return QualificationStatus(state="can_start", **common)


def attempt_start(*, annotator, project: Project, rng: np.random.Generator | None = None) -> QualificationAttempt:
    """Start (or resume) a qualification attempt: the project's size of gold pairs in random order."""
    status = qualification_status(annotator=annotator, project=project)
    if status.state == "in_progress":
        return status.open_attempt
    if status.state == "not_admitted":
        raise NotAllowed(f"You are not admitted to project {project.name!r}.", code="not_admitted")
    if status.state == "qualified":
        raise Conflict("You have passed this project's qualification test already.", code="qualified")
    if status.state == "no_attempts_left":
        raise NotAllowed(
            f"You have used all {project.qualification_max_attempts} attempts at this test. "
            "Contact your project manager if you think you should get another.",
            code="no_attempts_left",
        )
    if status.state == "cooldown":
        minutes = max(1, round((status.retry_at - timezone.now()).total_seconds() / 60))
        raise Conflict(f"You can retry the test in about {minutes} minutes.", code="cooldown")
    rng = rng or np.random.default_rng(secrets.randbits(64))
    picked = _draw_items(annotator=annotator, project=project, rng=rng)
    size = len(picked)
    try:
        with transaction.atomic():
            attempt = QualificationAttempt.objects.create(
                project=project, annotator=annotator, number=status.attempts_used + 1, total=size
            )
            QualificationItem.objects.bulk_create(
                [
                    QualificationItem(attempt=attempt, gold_id=int(g), position=i + 1, left_is_a=bool(rng.integers(2)))
                    for i, g in enumerate(picked)
                ]
            )
    except IntegrityError:  # two tabs started at once: resume the one that won
        return QualificationAttempt.objects.get(project=project, annotator=annotator, submitted_at__isnull=True)
    return attempt


def _draw_items(*, annotator, project: Project, rng: np.random.Generator) -> list[int]:
    """The gold pair ids of a new attempt: never one whose answer a result page showed them, unseen ones first.

    A retry draws gold pairs this annotator has not been served while the pool allows, then fills
    up with ones they were served but never saw the answer to. Gold pairs whose right answer was
    shown on a result page (their wrong items) are retired for this annotator.
    """
    gold = set(gold_pool_ready(project=project, use=GoldPair.Use.QUALIFICATION).values_list("pk", flat=True))
    mine = QualificationItem.objects.filter(attempt__project=project, attempt__annotator=annotator)
    retired = set(mine.filter(answer_shown_at__isnull=False).values_list("gold_id", flat=True))
    seen = set(mine.filter(served_at__isnull=False).values_list("gold_id", flat=True)) - retired
    size = project.qualification_size
    usable = gold - retired
    if len(usable) < size:
        if retired & gold:
            raise ClipwiseError(
                f"This project has {len(usable)} gold pairs you have not seen the answers to; the test needs {size}. "
                "Ask your project manager to add gold pairs before you retry.",
                code="not_enough_gold",
            )
        raise ClipwiseError(
            f"This project has {len(gold)} qualification gold pairs with rendered clips; the test needs {size}. "
            "Your project manager must add more before anyone can qualify.",
            code="not_enough_gold",
        )
    fresh = sorted(usable - seen)
    picked = [int(g) for g in rng.permutation(fresh)[:size]] if fresh else []
    if len(picked) < size:
        again = sorted(usable & seen)
        picked += [int(g) for g in rng.permutation(again)[: size - len(picked)]]
    return [int(g) for g in rng.permutation(picked)]


@dataclass(frozen=True)
class ServedItem:
    """The one test item the page may show now, or done (every item answered, ready to submit)."""

    item: QualificationItem | None
    answered: int
    total: int

    @property
    def done(self) -> bool:
        return self.item is None


def item_next(*, annotator, attempt: QualificationAttempt) -> ServedItem:
    """Serve the attempt's next item: the one served and not answered yet, else the next in order (now served).

    Items are given one at a time, each only after the previous one is answered, so the page never
    holds an item (or its clips' URLs) ahead of time. ``served_at`` records when the page got it:
    the clips' URLs open from then until it is answered, and the answer-time check starts there.

    Raises:
        NotAllowed: not their attempt. Conflict: the attempt is submitted.
    """
    with transaction.atomic():
        attempt = QualificationAttempt.objects.select_for_update(of=("self",)).get(pk=attempt.pk)
        if attempt.annotator_id != annotator.pk:
            raise NotAllowed("This attempt is not yours.", code="not_yours")
        if attempt.submitted_at:
            raise Conflict("This attempt has been submitted; see your result.", code="submitted")
        items = list(attempt.items.order_by("position"))
        answered = sum(1 for i in items if i.choice)
        item = next((i for i in items if i.served_at and not i.choice), None)
        if item is None:
            item = next((i for i in items if not i.choice), None)
            if item is not None:
                item.served_at = timezone.now()
                item.save(update_fields=["served_at"])
    return ServedItem(item=item, answered=answered, total=attempt.total)


def item_answer(*, annotator, item_token, choice: str, decision_ms: int | None) -> QualificationItem:
    """Record the answer to the test item being shown, in screen terms; it is final.

    Only a served item can be answered, once: the same answer again (a retried request) changes
    nothing; another answer to an answered item is refused.
    """
    with transaction.atomic():
        item = (
            QualificationItem.objects.select_for_update(of=("self",))
            .select_related("attempt__project")
            .filter(token=item_token)
            .first()
        )
        if item is None or item.attempt.annotator_id != annotator.pk:
            raise NotAllowed("This test item is not yours.", code="not_yours")
        if item.attempt.submitted_at:
            raise Conflict("This attempt has been submitted; answers can no longer change.", code="submitted")
        if item.served_at is None:
            raise Conflict("This item has not been shown yet; answer the item on screen.", code="not_served")
        segment_choice = screen_to_segment(choice, left_is_a=item.left_is_a)
        if item.choice:
            if item.choice == segment_choice:
                return item  # the same answer sent again
            raise Conflict("This item is answered already; answers are final.", code="answered")
        now = timezone.now()
        if item.attempt.project.require_watching:
            watching_check(served_at=item.served_at, duration_s=_item_duration(item), now=now)
        item.choice = segment_choice
        item.decision_ms = decision_ms
        item.answered_at = now
        item.save(update_fields=["choice", "decision_ms", "answered_at"])
    return item


def _item_duration(item: QualificationItem) -> float | None:
    """The longer of the item's two clips, in seconds (they play side by side)."""
    pair = GoldPair.objects.select_related("pair").get(pk=item.gold_id).pair
    durations = Clip.objects.filter(segment_id__in=(pair.segment_a_id, pair.segment_b_id)).values_list(
        "duration_s", flat=True
    )
    return max((d for d in durations if d), default=None)


def attempt_answers_shown(*, attempt: QualificationAttempt, items: list[QualificationItem]) -> None:
    """Record that a result page showed these items' right answers: their gold pairs retire for this annotator."""
    ids = [i.pk for i in items if i.answer_shown_at is None]
    if ids:
        QualificationItem.objects.filter(attempt=attempt, pk__in=ids).update(answer_shown_at=timezone.now())


def attempt_submit(*, annotator, attempt: QualificationAttempt) -> QualificationAttempt:
    """Score an attempt on the server. It passes only with accuracy strictly above the pass mark."""
    with transaction.atomic():
        attempt = (
            QualificationAttempt.objects.select_for_update(of=("self",)).select_related("project").get(pk=attempt.pk)
        )
        if attempt.annotator_id != annotator.pk:
            raise NotAllowed("This attempt is not yours.", code="not_yours")
        if attempt.submitted_at:
            return attempt
        items = list(attempt.items.select_related("gold"))
        missing = [i.position for i in items if not i.choice]
        if missing:
            raise ClipwiseError(
                f"Answer every item before submitting; items {', '.join(map(str, missing))} have no answer.",
                code="unanswered",
            )
        for item in items:
            item.correct = item.choice == item.gold.correct
        QualificationItem.objects.bulk_update(items, ["correct"])
        attempt.correct_count = sum(i.correct for i in items)
        attempt.accuracy = attempt.correct_count / len(items)
        attempt.passed = attempt.accuracy > attempt.project.qualification_pass_mark
        attempt.submitted_at = timezone.now()
        attempt.save(update_fields=["correct_count", "accuracy", "passed", "submitted_at"])
        if attempt.passed:
            Membership.objects.filter(
                project=attempt.project, user=annotator, role=Membership.Role.ANNOTATOR, qualified_at__isnull=True
            ).update(qualified_at=attempt.submitted_at)
    return attempt
