"""Gold pairs and the qualification test: drawn from gold pairs, scored only on the server."""

import secrets
from dataclasses import dataclass
from datetime import datetime, timedelta

import numpy as np
from django.db import IntegrityError, transaction
from django.utils import timezone

from annotation.core.errors import ClipwiseError, Conflict, NotAllowed
from annotation.labeling.pairs import pair_create
from annotation.labeling.rules import screen_to_segment
from annotation.models import Choice, Membership, Pair, Project, Segment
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
    with transaction.atomic():
        # Lock both segments (in id order) so two PMs adding gold pairs at once cannot both use a clip's last use.
        list(Segment.objects.select_for_update(of=("self",)).filter(pk__in=[segment_a.pk, segment_b.pk]).order_by("pk"))
        limit = gold_clip_reuse_for(project=project)
        uses = gold_clip_uses(project=project, segment_ids=[segment_a.pk, segment_b.pk])
        for field, segment in (("segment_a", segment_a), ("segment_b", segment_b)):
            if uses.get(segment.pk, 0) >= limit:
                raise ClipwiseError(
                    f"The clip of segment {segment.pk} is already in {uses[segment.pk]} gold pair"
                    f"{'s' if uses[segment.pk] != 1 else ''}, the project's limit (gold clip reuse {limit}). "
                    "Pick a clip that is in no gold pair yet: a clip that repeats across test items gives the "
                    "answer away.",
                    code="gold_clip_used_up",
                    field=field,
                )
        pair = pair_create(project=project, segment_a=segment_a, segment_b=segment_b, kind=Pair.Kind.GOLD)
        return GoldPair.objects.create(
            pair=pair, correct=correct, explanation=explanation.strip()[:300], use=use, created_by=user
        )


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
    membership = Membership.objects.filter(project=project, user=annotator).first()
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
    gold = list(gold_pool_ready(project=project, use=GoldPair.Use.QUALIFICATION).values_list("pk", flat=True))
    size = project.qualification_size
    if len(gold) < size:
        raise ClipwiseError(
            f"This project has {len(gold)} qualification gold pairs with rendered clips; the test needs {size}. "
            "Your project manager must add more before anyone can qualify.",
            code="not_enough_gold",
        )
    rng = rng or np.random.default_rng(secrets.randbits(64))
    picked = rng.choice(gold, size=size, replace=False)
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


def item_answer(*, annotator, item_token, choice: str, decision_ms: int | None) -> QualificationItem:
    """Record (or change, until submitted) the answer to one test item, given in screen terms."""
    item = QualificationItem.objects.select_related("attempt").filter(token=item_token).first()
    if item is None or item.attempt.annotator_id != annotator.pk:
        raise NotAllowed("This test item is not yours.", code="not_yours")
    if item.attempt.submitted_at:
        raise Conflict("This attempt has been submitted; answers can no longer change.", code="submitted")
    item.choice = screen_to_segment(choice, left_is_a=item.left_is_a)
    item.decision_ms = decision_ms
    item.answered_at = timezone.now()
    item.save(update_fields=["choice", "decision_ms", "answered_at"])
    return item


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
            Membership.objects.filter(project=attempt.project, user=annotator, qualified_at__isnull=True).update(
                qualified_at=attempt.submitted_at
            )
    return attempt
