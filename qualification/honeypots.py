"""Honeypots during work: gold pairs mixed into production pairs, scored as annotators go, pausing the careless.

How the pieces meet, with imports pointing one way (qualification -> annotation):

- ``pairs_sample_with_honeypots`` picks active gold pairs of the honeypot pool (least used first) and has
  annotation's ``pairs_sample`` spread them through a batch as Pair(kind=honeypot) on the gold
  pair's segments, in the same order; a Honeypot row links each to its gold pair. Annotation
  serves them exactly like other pairs.
- annotation's ``judgement_submit`` sends ``annotation.core.signals.honeypot_judged`` in the vote's
  follow-up transaction, once the answer's response is sent (annotation.core.after_response: the
  answer to a honeypot takes the time of a production vote's, bench/lease_timing.py). ``honeypot_answer_record`` (connected in
  QualificationConfig.ready) scores the answer against the gold pair and checks the
  annotator's recent honeypot accuracy. It is idempotent; ``honeypot_answers_backfill`` (beat,
  with the lease sweep) scores any honeypot answer whose process died before scoring it.
- Below ``project.honeypot_min_accuracy`` over the last HONEYPOT_WINDOW honeypots (once they
  have answered ``project.honeypot_min_count``), the membership is paused with a reason, and
  their judgements since their last correct honeypot are flagged for review (kept, not
  deleted). When a PM lifts the pause, the count starts over from the next honeypot answer.
- Honeypot pairs never become preferences (annotation.labeling.aggregation).
"""

from dataclasses import dataclass

import numpy as np
from django.db import transaction
from django.db.models import Count

from annotation.access.memberships import membership_set_status
from annotation.labeling.judging import pair_vote_follow_up
from annotation.labeling.pairs import pairs_sample
from annotation.models import Judgement, Membership, Pair, Project
from qualification.models import GoldPair, Honeypot, HoneypotAnswer, HoneypotStanding
from qualification.selectors import gold_pool_ready

#: Honeypot accuracy is judged on an annotator's most recent answers, at most this many.
HONEYPOT_WINDOW = 20


def honeypots_for_batch(*, project: Project, n: int) -> int:
    """How many honeypots to mix into a batch of n pairs so that they are project.honeypot_rate of it."""
    rate = project.honeypot_rate
    if n <= 0 or rate <= 0:
        return 0
    return n if rate >= 1 else round(n * rate / (1 - rate))


def pairs_sample_with_honeypots(
    *, project: Project, n: int, rng: np.random.Generator, priority: float = 0.0
) -> list[Pair]:
    """Sample n pairs (annotation.labeling.pairs.pairs_sample) with honeypots mixed in at the project's rate.

    Honeypots repeat the active gold pairs of the project's honeypot pool (never the
    qualification pool, so nobody recognises a test item) whose clips are ready, the least used
    first; with fewer gold pairs than needed, they repeat in turn.
    """
    wanted = honeypots_for_batch(project=project, n=n)
    golds = list(
        gold_pool_ready(project=project, use=GoldPair.Use.HONEYPOT)
        .annotate(used=Count("honeypots"))
        .select_related("pair__segment_a", "pair__segment_b")
        .order_by("used", "pk")
    ) if wanted else []  # fmt: skip
    picked = [golds[i % len(golds)] for i in range(wanted)] if golds else []
    if picked:
        order = rng.permutation(len(picked))
        picked = [picked[i] for i in order]
    with transaction.atomic():
        pairs = pairs_sample(
            project=project,
            n=n,
            rng=rng,
            priority=priority,
            honeypots=[(g.pair.segment_a, g.pair.segment_b) for g in picked],
        )
        made = [p for p in pairs if p.kind == Pair.Kind.HONEYPOT]
        Honeypot.objects.bulk_create([Honeypot(pair=p, gold=g) for p, g in zip(made, picked, strict=False)])
    return pairs


def honeypot_answer_record(
    *, judgement_id: int, pair_id: int, annotator_id: int, project_id: int, **_signal
) -> HoneypotAnswer | None:
    """Score a honeypot judgement against its gold pair, then check the annotator's honeypot accuracy.

    The receiver of annotation.core.signals.honeypot_judged: it runs in the vote's follow-up
    transaction, with the pair locked. A honeypot pair made without a gold link (by hand) is
    not scored. Idempotent: an answer already scored is returned as it is.
    """
    honeypot = Honeypot.objects.select_related("gold", "pair__project").filter(pair_id=pair_id).first()
    if honeypot is None:
        return None
    judgement = Judgement.objects.only("choice", "created_at").get(pk=judgement_id)
    answer, _ = HoneypotAnswer.objects.get_or_create(
        judgement_id=judgement_id,
        defaults={
            "honeypot": honeypot,
            "project_id": project_id,
            "annotator_id": annotator_id,
            "correct": judgement.choice == honeypot.gold.correct,
            "created_at": judgement.created_at,
        },
    )
    honeypot_standing_check(project=honeypot.pair.project, annotator_id=annotator_id, answer=answer)
    return answer


def honeypot_answers_backfill(*, limit: int = 1000) -> int:
    """Score honeypot judgements that were stored but never scored (their process died); returns how many."""
    missing = list(
        Judgement.objects.filter(pair__honeypot__isnull=False, honeypot_answer__isnull=True)
        .order_by("pk")
        .values_list("pk", "pair_id")[:limit]
    )
    for judgement_id, pair_id in missing:
        pair_vote_follow_up(pair_id=pair_id, judgement_id=judgement_id)
    return len(missing)


@dataclass(frozen=True)
class HoneypotStandingResult:
    """An annotator's recent honeypot record and whether this check paused them."""

    answered: int
    correct: int
    paused: bool
    flagged: int

    @property
    def accuracy(self) -> float | None:
        """Share right among the counted answers."""
        return self.correct / self.answered if self.answered else None


def honeypot_standing_check(*, project: Project, annotator_id: int, answer: HoneypotAnswer) -> HoneypotStandingResult:
    """Pause the annotator (and flag their recent work) when their recent honeypot accuracy is too low."""
    standing, _ = HoneypotStanding.objects.get_or_create(project=project, annotator_id=annotator_id)
    standing = HoneypotStanding.objects.select_for_update().get(pk=standing.pk)
    if standing.paused_at is not None:  # they answer again, so a PM lifted the pause: count from here
        standing.counted_from, standing.paused_at = answer.judgement_id, None
        standing.save(update_fields=["counted_from", "paused_at"])
    recent = HoneypotAnswer.objects.filter(project=project, annotator_id=annotator_id)
    if standing.counted_from is not None:
        recent = recent.filter(judgement_id__gte=standing.counted_from)
    last = list(recent.order_by("-judgement_id").values_list("correct", flat=True)[:HONEYPOT_WINDOW])
    answered, correct = len(last), sum(last)
    if answered < project.honeypot_min_count or correct / answered >= project.honeypot_min_accuracy:
        return HoneypotStandingResult(answered=answered, correct=correct, paused=False, flagged=0)
    membership = Membership.objects.select_for_update().filter(project=project, user_id=annotator_id).first()
    if membership is None or membership.status != Membership.Status.ACTIVE:
        return HoneypotStandingResult(answered=answered, correct=correct, paused=False, flagged=0)
    flagged = judgements_flag_since_last_good_honeypot(project=project, annotator_id=annotator_id)
    membership_set_status(
        membership=membership,
        status=Membership.Status.PAUSED,
        reason=(
            f"Honeypot accuracy {correct} of {answered} ({correct / answered:.0%}) is below the project's minimum of "
            f"{project.honeypot_min_accuracy:.0%}; {flagged} judgements since the last correct honeypot are flagged for review."
        ),
    )
    standing.paused_at = answer.created_at
    standing.save(update_fields=["paused_at"])
    return HoneypotStandingResult(answered=answered, correct=correct, paused=True, flagged=flagged)


def judgements_flag_since_last_good_honeypot(*, project: Project, annotator_id: int) -> int:
    """Flag for review the annotator's work judgements after their last correct honeypot (all, if none); returns how many."""
    last_good = (
        HoneypotAnswer.objects.filter(project=project, annotator_id=annotator_id, correct=True)
        .order_by("-judgement_id")
        .values_list("judgement_id", flat=True)
        .first()
    )
    work = Judgement.objects.filter(pair__project=project, annotator_id=annotator_id, flagged=False).exclude(
        pair__kind=Pair.Kind.HONEYPOT
    )
    if last_good is not None:
        work = work.filter(pk__gt=last_good)  # ids follow submission order, even within one second
    return Judgement.objects.filter(pk__in=list(work.values_list("pk", flat=True))).update(flagged=True)
