"""Turning a pair's votes into a Preference: majority vote (more votes asked for on a split), or Dawid-Skene.

Honeypot pairs never become preferences: their answer is known (qualification scores each
vote against its gold pair), and a gold pair repeated in training would count twice. A
honeypot pair that has its votes is closed without a Preference.
"""

from collections import Counter
from functools import partial

import numpy as np
from django.db import transaction
from django.db.models import F, FloatField, Max
from django.db.models.functions import Cast, Greatest
from django.utils import timezone

from annotation import crowd
from annotation.core.signals import pair_aggregated
from annotation.labeling.rules import MU, OUTCOME_OF_CODE, majority, majority_outcome, outcome_for
from annotation.labeling.selectors import crowd_judgements
from annotation.models import Choice, Judgement, Pair, Preference, Project, Slot


def vote_limit(pair: Pair) -> int:
    """The most votes a pair may collect while it has no majority."""
    project = pair.project
    base = project.overlap_votes if pair.kind == Pair.Kind.OVERLAP else project.votes_per_pair
    return max(project.max_votes_per_pair, base)


def pair_aggregate(*, pair: Pair) -> Preference | None:
    """Aggregate a pair that has its votes; call with the pair row locked. Gold pairs are left as they are.

    A tie at the top (1-1-1) asks for one more vote, up to the project's limit, instead
    of picking one. A can't-tell majority marks the pair incomparable: kept, never
    used for training (mu empty).
    """
    if pair.kind == Pair.Kind.GOLD:
        return None  # a gold pair is never voted on here; its row (votes, slots, state) is the PM's
    if pair.kind == Pair.Kind.HONEYPOT:
        pair.state, pair.completed_at = Pair.State.COMPLETE, timezone.now()
        Pair.objects.filter(pk=pair.pk).update(state=pair.state, completed_at=pair.completed_at)
        return None
    choices = list(Judgement.objects.filter(pair=pair).values_list("choice", flat=True))  # voided ones do not count
    winner, top = majority(choices)
    if winner is None and pair.required_votes < vote_limit(pair):
        with transaction.atomic():
            pair.required_votes += 1
            Pair.objects.filter(pk=pair.pk).update(required_votes=pair.required_votes)
            # The next number, not required_votes - 1: a voided vote keeps its slot and its replacement has one more.
            last = Slot.objects.filter(pair=pair).aggregate(n=Max("number"))["n"]
            Slot.objects.create(pair=pair, number=(-1 if last is None else last) + 1)
        return None
    counts = Counter(choices)
    outcome = outcome_for(winner)
    # One INSERT ... ON CONFLICT: a pair aggregated again (a split that got its extra vote,
    # a method switch) keeps its row and creation time.
    fields = {
        "outcome": outcome,
        "mu_a": MU.get(outcome),
        "votes_a": counts[Choice.A],
        "votes_b": counts[Choice.B],
        "votes_equal": counts[Choice.EQUAL],
        "votes_cant_tell": counts[Choice.CANT_TELL],
        "agreement": top / len(choices),
        "method": Preference.Method.MAJORITY,
    }
    (preference,) = Preference.objects.bulk_create(
        [Preference(pair=pair, **fields)], update_conflicts=True, unique_fields=["pair"], update_fields=list(fields)
    )
    pair.state = Pair.State.COMPLETE
    pair.completed_at = timezone.now()
    Pair.objects.filter(pk=pair.pk).update(state=pair.state, completed_at=pair.completed_at)
    pair_aggregated_send(project_id=pair.project_id)
    return preference


def pair_aggregated_send(*, project_id: int) -> None:
    """Tell the receivers of annotation.core.signals.pair_aggregated once the transaction commits."""
    transaction.on_commit(partial(pair_aggregated.send, sender=Pair, project_id=project_id))


def preferences_apply_dawid_skene(*, project: Project) -> int:
    """Refit Dawid-Skene on the project's complete pairs and store its outcomes; returns how many changed.

    Pairs whose majority is can't tell stay incomparable (whether a pair can be compared is
    not a question of which annotator is right). mu and agreement follow the new outcome;
    agreement stays the share of votes for it.
    """
    pair_ids, _, units, workers, labels = crowd_judgements(project=project)
    if len(pair_ids) == 0:
        return 0
    fit = crowd.dawid_skene(
        units=units, workers=workers, labels=labels, n_units=len(pair_ids), n_workers=int(workers.max()) + 1
    )
    return preferences_store_dawid_skene(project=project, pair_ids=pair_ids, labels=fit.labels)


def preferences_store_dawid_skene(*, project: Project, pair_ids: np.ndarray, labels: np.ndarray) -> int:
    """Store a Dawid-Skene fit's labels (value codes by pair id, -1 for none) as the outcomes; returns how many changed.

    For a caller that has fitted already (the quality refresh fits once for the preferences and
    its figures).
    """
    outcome_of = {
        int(pid): OUTCOME_OF_CODE[int(label)] for pid, label in zip(pair_ids, labels, strict=True) if label >= 0
    }
    return _preferences_store(project=project, outcome_of=outcome_of, method=Preference.Method.DAWID_SKENE)


def preferences_apply_majority(*, project: Project) -> int:
    """Put every preference of the project back to its majority-vote outcome; returns how many changed."""
    outcome_of = {}
    for pref in Preference.objects.filter(pair__project=project).exclude(method=Preference.Method.MAJORITY):
        counts = {
            Choice.A: pref.votes_a,
            Choice.B: pref.votes_b,
            Choice.EQUAL: pref.votes_equal,
            Choice.CANT_TELL: pref.votes_cant_tell,
        }
        outcome_of[pref.pair_id], _ = majority_outcome(counts)
    return _preferences_store(project=project, outcome_of=outcome_of, method=Preference.Method.MAJORITY, force=True)


def _preferences_store(*, project: Project, outcome_of: dict[int, str], method: str, force: bool = False) -> int:
    """Write outcomes (by pair id) with one UPDATE per outcome; mu and agreement follow it in SQL."""
    # The project's preferences, matched to outcome_of here: an IN list of its pairs would pass
    # one parameter per pair, and PostgreSQL takes at most 65,535.
    current = Preference.objects.filter(pair__project=project).exclude(
        outcome=Preference.Outcome.INCOMPARABLE, method=Preference.Method.MAJORITY
    )
    groups: dict[str, list[int]] = {}
    for pk, pair_id, outcome, stored_method in current.values_list("pk", "pair_id", "outcome", "method"):
        new = outcome_of.get(pair_id)
        if new is None:
            continue
        if force or new != outcome or stored_method != method:
            groups.setdefault(new, []).append(pk)
    total = Cast(F("votes_a") + F("votes_b") + F("votes_equal") + F("votes_cant_tell"), FloatField())
    share = {
        Preference.Outcome.A: F("votes_a"),
        Preference.Outcome.B: F("votes_b"),
        Preference.Outcome.EQUAL: F("votes_equal"),
        Preference.Outcome.INCOMPARABLE: F("votes_cant_tell"),
        Preference.Outcome.SPLIT: Greatest("votes_a", "votes_b", "votes_equal", "votes_cant_tell"),
    }
    changed = 0
    with transaction.atomic():
        for outcome, pks in groups.items():
            for start in range(0, len(pks), 5000):
                changed += Preference.objects.filter(pk__in=pks[start : start + 5000]).update(
                    outcome=outcome,
                    mu_a=MU.get(outcome),
                    method=method,
                    agreement=Cast(share[outcome], FloatField()) / total,
                )
    return changed
