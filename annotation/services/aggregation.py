"""Turning a pair's votes into a Preference: majority vote, with more votes asked for on a split."""

from collections import Counter

from django.db import transaction
from django.utils import timezone

from annotation.models import Choice, Judgement, Pair, Preference, Slot

MU = {Choice.A: 1.0, Choice.B: 0.0, Choice.EQUAL: 0.5}


def vote_limit(pair: Pair) -> int:
    """The most votes a pair may collect while it has no majority."""
    project = pair.project
    base = project.overlap_votes if pair.kind == Pair.Kind.OVERLAP else project.votes_per_pair
    return max(project.max_votes_per_pair, base)


def majority(choices: list[str]) -> tuple[str | None, int]:
    """The strict plurality choice and its count, or (None, top count) on a tie at the top."""
    counts = Counter(choices).most_common()
    if not counts:
        return None, 0
    if len(counts) > 1 and counts[0][1] == counts[1][1]:
        return None, counts[0][1]
    return counts[0]


def pair_aggregate(*, pair: Pair) -> Preference | None:
    """Aggregate a pair that has its votes; call with the pair row locked.

    A tie at the top (1-1-1) asks for one more vote, up to the project's limit, instead
    of picking one. A can't-tell majority marks the pair incomparable: kept, never
    used for training (mu empty).
    """
    choices = list(Judgement.objects.filter(pair=pair).values_list("choice", flat=True))
    winner, top = majority(choices)
    if winner is None and pair.required_votes < vote_limit(pair):
        with transaction.atomic():
            pair.required_votes += 1
            Pair.objects.filter(pk=pair.pk).update(required_votes=pair.required_votes)
            Slot.objects.create(pair=pair, number=pair.required_votes - 1)
        return None
    counts = Counter(choices)
    if winner is None:
        outcome = Preference.Outcome.SPLIT
    elif winner == Choice.CANT_TELL:
        outcome = Preference.Outcome.INCOMPARABLE
    else:
        outcome = winner
    preference, _ = Preference.objects.update_or_create(
        pair=pair,
        defaults={
            "outcome": outcome,
            "mu_a": MU.get(outcome),
            "votes_a": counts[Choice.A],
            "votes_b": counts[Choice.B],
            "votes_equal": counts[Choice.EQUAL],
            "votes_cant_tell": counts[Choice.CANT_TELL],
            "agreement": top / len(choices),
            "method": Preference.Method.MAJORITY,
        },
    )
    pair.state = Pair.State.COMPLETE
    pair.completed_at = timezone.now()
    Pair.objects.filter(pk=pair.pk).update(state=pair.state, completed_at=pair.completed_at)
    return preference
