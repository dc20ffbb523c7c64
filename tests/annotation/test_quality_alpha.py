"""Krippendorff's alpha: a published value, the bootstrap, leave-one-out figures, and alpha on a project's overlap set."""

import uuid
from datetime import timedelta

import krippendorff
import numpy as np
import pytest
from django.utils import timezone

from annotation import crowd
from annotation.access.roles import ANNOTATOR
from annotation.labeling.judging import judgement_submit
from annotation.labeling.leasing import pair_next_for
from annotation.labeling.pairs import pair_create
from annotation.models import Judgement, Pair
from annotation.quality.answers import work_answers
from annotation.quality.figures import overlap_agreement

from factories import judgements_backdate, make_project, make_qualified, make_ready_segments, make_user

NAN = np.nan

#: Krippendorff, K. (2011). "Computing Krippendorff's Alpha-Reliability". Departmental Papers (ASC),
#: University of Pennsylvania, section C ("nominal data, any number of observers, missing data"),
#: pp. 3-4 and its table on p. 8: 4 observers x 12 units, values 1-5, nominal alpha = 0.743.
#: The krippendorff package (0.9.0) uses the same matrix in its docstring and tests and gets
#: 0.7434210526315789 (= 1 - 0.2566/... computed there); our own run of that package agrees.
KRIPPENDORFF_2011 = [
    [1, 2, 3, 3, 2, 1, 4, 1, 2, NAN, NAN, NAN],
    [1, 2, 3, 3, 2, 2, 4, 1, 2, 5, NAN, 3],
    [NAN, 3, 3, 3, 2, 3, 4, 2, 2, 5, 1, NAN],
    [1, 2, 3, 3, 2, 4, 4, 1, 2, 5, 1, NAN],
]


def _counts_from_matrix(matrix) -> np.ndarray:
    """Per-unit value counts of a coders x units matrix (NaN missing), built by hand."""
    data = np.array(matrix, dtype=float)
    values = sorted({v for v in data.flatten() if not np.isnan(v)})
    counts = np.zeros((data.shape[1], len(values)), dtype=int)
    for unit in range(data.shape[1]):
        for v in data[:, unit]:
            if not np.isnan(v):
                counts[unit, values.index(v)] += 1
    return counts


def test_alpha_reproduces_krippendorffs_published_example():
    value = crowd.alpha_nominal(_counts_from_matrix(KRIPPENDORFF_2011))
    assert round(value, 3) == 0.743
    assert value == pytest.approx(0.7434210526315789, abs=1e-12)


def test_alpha_is_undefined_without_pairable_or_varied_answers():
    assert crowd.alpha_nominal(np.zeros((0, 3), dtype=int)) is None
    assert crowd.alpha_nominal(np.array([[1, 0, 0], [0, 1, 0]])) is None  # one answer per unit
    assert crowd.alpha_nominal(np.array([[3, 0, 0], [2, 0, 0]])) is None  # everyone always says A
    assert crowd.alpha_nominal(np.array([[3, 0, 0], [0, 3, 0]])) == pytest.approx(1.0)


def test_bootstrap_interval_is_seeded_and_brackets_the_value():
    rng = np.random.default_rng(0)
    truth = rng.integers(0, 3, size=200)
    answers = np.where(rng.random((5, 200)) < 0.8, truth, rng.integers(0, 3, size=(5, 200)))
    counts = _counts_from_matrix(answers)
    value = crowd.alpha_nominal(counts)
    lo, hi = crowd.alpha_bootstrap(counts, rng=np.random.default_rng(7), n_resamples=400)
    again = crowd.alpha_bootstrap(counts, rng=np.random.default_rng(7), n_resamples=400)
    assert (lo, hi) == again
    assert lo < value < hi
    assert 0.02 < hi - lo < 0.25
    small = crowd.alpha_bootstrap(counts[:30], rng=np.random.default_rng(7), n_resamples=400)
    assert small[1] - small[0] > hi - lo  # fewer units, wider interval


def test_alpha_without_each_matches_alpha_of_the_matrix_without_that_row():
    data = np.array(KRIPPENDORFF_2011, dtype=float)
    units, workers, labels = [], [], []
    for coder in range(4):
        for unit in range(12):
            if not np.isnan(data[coder, unit]):
                units.append(unit)
                workers.append(coder)
                labels.append(int(data[coder, unit]) - 1)
    without = crowd.alpha_without_each(
        units=np.array(units), workers=np.array(workers), labels=np.array(labels), n_units=12, n_workers=4, n_values=5
    )
    for coder in range(4):
        rest = np.delete(data, coder, axis=0)
        expected = krippendorff.alpha(
            reliability_data=rest, level_of_measurement="nominal", value_domain=[1, 2, 3, 4, 5]
        )
        assert without[coder] == pytest.approx(expected)


def test_leave_one_out_majority_agreement_by_hand():
    # unit 0: A A B   unit 1: B B B   unit 2: A B equal (the others never have a strict majority)
    units = np.array([0, 0, 0, 1, 1, 1, 2, 2, 2])
    workers = np.array([0, 1, 2, 0, 1, 2, 0, 1, 2])
    labels = np.array([0, 0, 1, 1, 1, 1, 0, 1, 2])
    agreed, compared = crowd.loo_majority_agreement(units=units, workers=workers, labels=labels, n_units=3, n_workers=3)
    # worker 0 on unit 0: others A,B -> tie, not compared; on unit 1: others B,B -> agrees; unit 2: tie.
    # worker 2 on unit 0: others A,A -> disagrees; on unit 1 agrees.
    assert compared.tolist() == [1, 1, 2]
    assert agreed.tolist() == [1, 1, 1]


@pytest.mark.django_db
def test_project_alpha_on_the_overlap_set_equals_alpha_of_its_reliability_matrix():
    """Overlap answers through the real services; the test builds the coders x units matrix itself."""
    project = make_project(votes_per_pair=3, overlap_votes=4)
    segs = make_ready_segments(project, 12)
    overlap = [
        pair_create(project=project, segment_a=segs[i], segment_b=segs[i + 1], kind=Pair.Kind.OVERLAP)
        for i in range(0, 12, 2)
    ]
    production = pair_create(project=project, segment_a=segs[0], segment_b=segs[5])
    users = []
    for i in range(4):
        user = make_user(f"coder{i}", role=ANNOTATOR)
        make_qualified(user, project)
        users.append(user)
    rng = np.random.default_rng(3)
    answers = {}
    for user in users:
        while (lease := pair_next_for(annotator=user, project=project)) is not None:
            key = ("left", "right", "equal", "cant_tell")[int(rng.choice(4, p=[0.5, 0.3, 0.1, 0.1]))]
            judgement_submit(
                annotator=user, assignment_token=lease.token, choice=key, client_id=uuid.uuid4(), decision_ms=900
            )
    assert Judgement.objects.filter(pair__in=overlap).count() == 24
    for j in Judgement.objects.filter(pair__kind=Pair.Kind.OVERLAP):
        answers[(users.index(j.annotator), [p.pk for p in overlap].index(j.pair_id))] = j.choice
    code = {"a": 1, "b": 2, "equal": 3}
    matrix = np.full((4, 6), np.nan)
    for (coder, unit), choice in answers.items():
        if choice in code:
            matrix[coder, unit] = code[choice]
    expected = krippendorff.alpha(reliability_data=matrix, level_of_measurement="nominal")
    figures = overlap_agreement(work_answers(project=project))
    assert figures["value"] == pytest.approx(expected)
    assert figures["answers"] == int((~np.isnan(matrix)).sum())
    assert figures["missing"] == sum(1 for c in answers.values() if c == "cant_tell")
    lo, hi = figures["ci"]
    assert lo <= hi
    assert Judgement.objects.filter(pair=production).count() == 3  # production answers are not in the set
    for coder, user in enumerate(users):
        rest = np.delete(matrix, coder, axis=0)
        assert figures["per_annotator"][str(user.pk)]["alpha_without"] == pytest.approx(
            krippendorff.alpha(reliability_data=rest, level_of_measurement="nominal", value_domain=[1, 2, 3])
        )


@pytest.mark.django_db
def test_alpha_over_time_is_windowed_by_each_pairs_last_answer_and_cumulative():
    project = make_project(votes_per_pair=3, overlap_votes=3)
    segs = make_ready_segments(project, 8)
    pairs = [
        pair_create(project=project, segment_a=segs[i], segment_b=segs[i + 1], kind=Pair.Kind.OVERLAP)
        for i in range(0, 8, 2)
    ]
    users = [make_user(f"t{i}", role=ANNOTATOR) for i in range(3)]
    for u in users:
        make_qualified(u, project)
    # Day 1: pairs 0 and 1 answered unanimously; day 2: pairs 2 and 3 split.
    plan = {0: ["a", "a", "a"], 1: ["b", "b", "b"], 2: ["a", "b", "a"], 3: ["b", "equal", "a"]}
    for u_index, user in enumerate(users):
        while (lease := pair_next_for(annotator=user, project=project)) is not None:
            want = plan[[p.pk for p in pairs].index(lease.pair_id)][u_index]
            key = want if want == "equal" else ("left" if (want == "a") == lease.left_is_a else "right")
            judgement_submit(
                annotator=user, assignment_token=lease.token, choice=key, client_id=uuid.uuid4(), decision_ms=500
            )
    # Noon two days ago, so that the seconds added to keep the answers in order never cross midnight.
    day1 = (timezone.now() - timedelta(days=2)).replace(hour=12, minute=0, second=0, microsecond=0)
    times = {}
    for k, j in enumerate(Judgement.objects.filter(pair__project=project).order_by("pk")):
        day = day1 if j.pair_id in (pairs[0].pk, pairs[1].pk) else day1 + timedelta(days=1)
        times[j.pk] = day + timedelta(seconds=k)
    judgements_backdate(times)
    by_day = overlap_agreement(work_answers(project=project))["by_day"]
    assert [p["label"] for p in by_day] == [day1.date().isoformat(), (day1 + timedelta(days=1)).date().isoformat()]
    assert by_day[0]["alpha"] == pytest.approx(1.0) and by_day[0]["units"] == 2
    second = krippendorff.alpha(reliability_data=[[1, 2], [2, 3], [1, 1]], level_of_measurement="nominal")
    assert by_day[1]["alpha"] == pytest.approx(second)
    everything = krippendorff.alpha(
        reliability_data=[[1, 2, 1, 2], [1, 2, 2, 3], [1, 2, 1, 1]], level_of_measurement="nominal"
    )
    assert by_day[1]["cumulative"] == pytest.approx(everything)
    assert by_day[0]["cumulative"] == pytest.approx(1.0)


def _random_answers(rng, n_units, n_workers):
    truth = rng.integers(0, 3, n_units)
    rows = []
    for u in range(n_units):
        for w in rng.choice(n_workers, size=int(rng.integers(1, min(6, n_workers) + 1)), replace=False):
            rows.append((u, w, truth[u] if rng.random() < 0.8 else rng.integers(0, 3)))
    units, workers, labels = (np.array(col, dtype=np.int64) for col in zip(*rows, strict=True))
    return units, workers, labels


@pytest.mark.parametrize("seed", range(8))
def test_leave_one_out_alpha_from_one_coincidence_matrix_equals_recounting_each_annotator(seed):
    rng = np.random.default_rng(seed)
    n_units, n_workers = int(rng.integers(5, 200)), int(rng.integers(2, 25))
    units, workers, labels = _random_answers(rng, n_units, n_workers)
    fast = crowd.alpha_without_each(units=units, workers=workers, labels=labels, n_units=n_units, n_workers=n_workers)
    counts = crowd.value_counts(units=units, labels=labels, n_units=n_units)
    for w in range(n_workers):
        mine = workers == w
        without = counts.copy()
        np.subtract.at(without, (units[mine], labels[mine]), 1)
        slow = crowd.alpha_nominal(without) if mine.any() else None
        assert (slow is None and np.isnan(fast[w])) or fast[w] == pytest.approx(slow, abs=1e-9), w


@pytest.mark.parametrize("seed", range(4))
def test_the_bootstrap_from_count_patterns_equals_recounting_every_resample(seed):
    rng = np.random.default_rng(seed)
    units, _, labels = _random_answers(rng, 120, 10)
    counts = crowd.value_counts(units=units, labels=labels, n_units=120)
    patterns, weights = crowd.bootstrap_pattern_weights(counts, rng=np.random.default_rng(11), n_resamples=150)
    assert (weights.sum(axis=1) == (counts.sum(axis=1) >= 2).sum()).all()  # each resample has as many units
    slow = [crowd.alpha_nominal(np.repeat(patterns, w.astype(int), axis=0)) for w in weights]
    expected = np.quantile(np.array([v for v in slow if v is not None]), [0.025, 0.975])
    assert crowd.alpha_bootstrap(counts, rng=np.random.default_rng(11), n_resamples=150) == pytest.approx(
        tuple(expected), abs=1e-9
    )


def test_the_bootstrap_from_count_patterns_gives_the_interval_of_resampling_units_one_by_one():
    rng = np.random.default_rng(3)
    truth = rng.integers(0, 3, size=400)
    answers = np.where(rng.random((4, 400)) < 0.75, truth, rng.integers(0, 3, size=(4, 400))).astype(float)
    answers[1:, ::7] = np.nan  # some units with fewer answers, some unpairable
    answers[0, ::5] = np.nan
    counts = _counts_from_matrix(answers)
    pairable = counts[counts.sum(axis=1) >= 2]
    draw = np.random.default_rng(5)
    one_by_one = [
        crowd.alpha_nominal(pairable[draw.integers(0, len(pairable), size=len(pairable))]) for _ in range(3000)
    ]
    expected = np.quantile(np.array(one_by_one), [0.025, 0.975])
    lo, hi = crowd.alpha_bootstrap(counts, rng=np.random.default_rng(6), n_resamples=3000)
    # Two Monte Carlo estimates of the same quantiles: equal within their sampling error (about 0.004 here).
    assert lo == pytest.approx(expected[0], abs=0.012)
    assert hi == pytest.approx(expected[1], abs=0.012)
