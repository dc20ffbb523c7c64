"""Turning a pair's votes into a Preference: majority vote (more votes asked for on a split), or Dawid-Skene.

Honeypot pairs never become preferences: their answer is known (qualification scores each
vote against its gold pair), and a gold pair repeated in training would count twice. A
honeypot pair that has its votes is closed without a Preference.
"""

from collections import Counter
from functools import partial

import numpy as np
from django.db import connection, transaction
from django.db.models import F, FloatField
from django.db.models.functions import Cast, Greatest
from django.utils import timezone

from annotation import crowd
from annotation.models import AggregationMethod, Choice, Judgement, Pair, Preference, Project, Slot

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
    if pair.kind == Pair.Kind.HONEYPOT:
        pair.state, pair.completed_at = Pair.State.COMPLETE, timezone.now()
        Pair.objects.filter(pk=pair.pk).update(state=pair.state, completed_at=pair.completed_at)
        return None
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
    transaction.on_commit(partial(_quality_refresh_soon, project_id=pair.project_id))
    return preference


def _quality_refresh_soon(*, project_id: int) -> None:
    from annotation.services.quality import quality_refresh_soon

    quality_refresh_soon(project_id=project_id)


#: Choice codes of annotation.crowd (can't tell is a missing value there).
CODE = {Choice.A: 0, Choice.B: 1, Choice.EQUAL: 2}
OUTCOME_OF_CODE = {0: Preference.Outcome.A, 1: Preference.Outcome.B, 2: Preference.Outcome.EQUAL}


def crowd_judgements(*, project: Project) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The A/B/equal answers on a project's complete production and overlap pairs, coded for annotation.crowd.

    Returns (pair_ids, annotator_ids, units, workers, labels): pair and annotator ids in unit and
    worker order, and per answer its unit index, worker index and value code. One query.
    """
    sql = """
        SELECT j.pair_id, j.annotator_id,
               CASE j.choice WHEN 'a' THEN 0 WHEN 'b' THEN 1 ELSE 2 END
        FROM annotation_judgement j JOIN annotation_pair p ON p.id = j.pair_id
        WHERE p.project_id = %s AND p.kind IN ('production', 'overlap') AND p.state = 'complete'
          AND j.choice IN ('a', 'b', 'equal')
    """
    with connection.cursor() as cur:
        cur.execute(sql, [project.pk])
        rows = np.array(cur.fetchall(), dtype=np.int64).reshape(-1, 3)
    pair_ids, units = np.unique(rows[:, 0], return_inverse=True)
    annotator_ids, workers = np.unique(rows[:, 1], return_inverse=True)
    return pair_ids, annotator_ids, units.astype(np.int64), workers.astype(np.int64), rows[:, 2]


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
    outcome_of = {
        int(pid): OUTCOME_OF_CODE[int(label)] for pid, label in zip(pair_ids, fit.labels, strict=True) if label >= 0
    }
    return _preferences_store(project=project, outcome_of=outcome_of, method=Preference.Method.DAWID_SKENE)


def preferences_apply_majority(*, project: Project) -> int:
    """Put every preference of the project back to its majority-vote outcome; returns how many changed."""
    outcome_of = {}
    for pref in Preference.objects.filter(pair__project=project).exclude(method=Preference.Method.MAJORITY):
        counts = Counter(
            {
                Choice.A: pref.votes_a,
                Choice.B: pref.votes_b,
                Choice.EQUAL: pref.votes_equal,
                Choice.CANT_TELL: pref.votes_cant_tell,
            }
        )
        winner, _ = majority(list(counts.elements()))
        outcome_of[pref.pair_id] = Preference.Outcome.SPLIT if winner is None else (
            Preference.Outcome.INCOMPARABLE if winner == Choice.CANT_TELL else winner
        )  # fmt: skip
    return _preferences_store(project=project, outcome_of=outcome_of, method=Preference.Method.MAJORITY, force=True)


def _preferences_store(*, project: Project, outcome_of: dict[int, str], method: str, force: bool = False) -> int:
    """Write outcomes (by pair id) with one UPDATE per outcome; mu and agreement follow it in SQL."""
    current = Preference.objects.filter(pair__project=project, pair_id__in=list(outcome_of)).exclude(
        outcome=Preference.Outcome.INCOMPARABLE, method=Preference.Method.MAJORITY
    )
    groups: dict[str, list[int]] = {}
    for pk, pair_id, outcome, stored_method in current.values_list("pk", "pair_id", "outcome", "method"):
        new = outcome_of[pair_id]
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


def project_aggregation_apply(*, project: Project) -> int:
    """Bring the project's preferences in line with its aggregation method; returns how many changed."""
    if project.aggregation_method == AggregationMethod.DAWID_SKENE:
        return preferences_apply_dawid_skene(project=project)
    return preferences_apply_majority(project=project)
