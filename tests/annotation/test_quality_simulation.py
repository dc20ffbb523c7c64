"""Simulated annotators of known accuracy: the figures single out a random one; Dawid-Skene beats majority vote."""

import json

import numpy as np
import pytest
from django.core.cache import cache
from quality_fixtures import build_quality_project

from annotation import crowd
from annotation.labeling.aggregation import preferences_apply_dawid_skene, preferences_apply_majority
from annotation.models import AggregationMethod, Pair, Preference
from annotation.quality.figures import CrowdStart, project_quality_compute
from annotation.quality.flags import annotator_flags
from annotation.quality.project_settings import project_quality_settings_update
from annotation.quality.snapshot import quality_snapshot_refresh


def _simulate_answers(*, seed: int, accuracies: list[float], n_items: int, votes: int):
    """Truth A/B/equal (45/45/10); each item answered by ``votes`` distinct annotators; errors uniform."""
    rng = np.random.default_rng(seed)
    truth = rng.choice(3, size=n_items, p=[0.45, 0.45, 0.10])
    units, workers, labels = [], [], []
    for item in range(n_items):
        for w in rng.choice(len(accuracies), size=votes, replace=False):
            right = rng.random() < accuracies[w]
            units.append(item)
            workers.append(int(w))
            labels.append(int(truth[item]) if right else int(rng.choice([c for c in range(3) if c != truth[item]])))
    return truth, np.array(units), np.array(workers), np.array(labels)


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("votes", [3, 5])
def test_dawid_skene_recovers_more_true_labels_than_majority_vote(seed, votes):
    """One good annotator (95%) among six mediocre ones (55%): majority vote follows the mediocre pair."""
    accuracies = [0.95] + [0.55] * 6
    truth, units, workers, labels = _simulate_answers(seed=seed, accuracies=accuracies, n_items=400, votes=votes)
    majority = crowd.majority_labels(crowd.value_counts(units=units, labels=labels, n_units=400))
    fit = crowd.dawid_skene(units=units, workers=workers, labels=labels, n_units=400, n_workers=len(accuracies))
    assert (fit.labels == truth).sum() > (majority == truth).sum() + 5
    # It also finds out who is good: the good annotator's estimated accuracy is the highest, well above the rest.
    estimated = np.einsum("wkk,k->w", fit.confusion, fit.priors)
    assert estimated.argmax() == 0 and estimated[0] - np.median(estimated[1:]) > 0.15


def test_dawid_skene_equals_majority_vote_when_everyone_agrees():
    units = np.repeat(np.arange(50), 3)
    labels = np.repeat(np.random.default_rng(0).integers(0, 3, size=50), 3)
    workers = np.tile(np.arange(3), 50)
    fit = crowd.dawid_skene(units=units, workers=workers, labels=labels, n_units=50, n_workers=3)
    assert (fit.labels == labels[::3]).all()
    assert fit.posteriors.max(axis=1).min() > 0.99


@pytest.mark.django_db
def test_per_annotator_figures_single_out_the_random_annotator():
    """Three annotators right 95% of the time and one answering at random, through the real services.

    Honeypots at 0.3, so that each annotator answers enough of them (their schedule comes from the
    OS's random source): at the default 0.1 the random one saw about 4, and got them all right in
    about one run in 16.
    """
    qp = build_quality_project(
        seed=11, n_pairs=48, accuracies=(0.95, 0.95, 0.95, None), project_fields={"honeypot_rate": 0.3}
    )
    data = project_quality_compute(project=qp.project)
    random_one = str(qp.annotators[3].user.pk)
    good = [str(s.user.pk) for s in qp.annotators[:3]]
    figures = data["annotators"]

    def agreement(uid):
        return figures[uid]["agreed"] / figures[uid]["compared"]

    assert agreement(random_one) < 0.5 < 0.8 < min(agreement(uid) for uid in good)
    assert figures[random_one]["ds_accuracy"] < 0.5 < 0.85 < min(figures[uid]["ds_accuracy"] for uid in good)
    # Leaving the random annotator out raises the overlap set's alpha the most (and a lot).
    alpha = data["alpha"]["value"]
    gains = {uid: figures[uid]["alpha_without"] - alpha for uid in figures}
    assert max(gains, key=gains.get) == random_one and gains[random_one] > 0.1
    assert all(gains[uid] < 0.05 for uid in good)
    # The flags say the same, and only about them.
    from qualification.selectors import honeypot_accuracy_by_annotator

    honeypots = honeypot_accuracy_by_annotator(project=qp.project)
    flags = {
        uid: {
            f.code
            for f in annotator_flags(
                figures=figures[uid],
                project_alpha=alpha,
                honeypot_answered=honeypots.get(int(uid), (0, 0))[0],
                honeypot_correct=honeypots.get(int(uid), (0, 0))[1],
                project=qp.project,
                flagged=0,
            )
        }  # fmt: skip
        for uid in figures
    }
    assert {"agreement", "alpha"} <= flags[random_one]
    assert all(not flags[uid] for uid in good)
    assert min(answered for answered, _ in honeypots.values()) >= 10
    assert honeypots[int(random_one)][1] / honeypots[int(random_one)][0] < min(
        honeypots[int(u)][1] / honeypots[int(u)][0] for u in good
    )


@pytest.mark.django_db
def test_dawid_skene_preferences_recover_more_truth_than_majority_on_a_project():
    """One good annotator and five mediocre ones, five votes a pair; the project switches to Dawid-Skene."""
    specs = [{"accuracy": 0.95}] + [{"accuracy": 0.5}] * 5
    qp = build_quality_project(
        seed=5, n_pairs=80, specs=specs, n_segments=40,
        project_fields={"votes_per_pair": 5, "max_votes_per_pair": 5, "overlap_fraction": 0.0, "honeypot_rate": 0.0},
    )  # fmt: skip
    project = qp.project
    prefs = Preference.objects.filter(pair__project=project, pair__kind=Pair.Kind.PRODUCTION)
    assert prefs.count() == 80 and set(prefs.values_list("method", flat=True)) == {"majority"}

    def recovered():
        return sum(p.outcome == qp.truth[p.pair_id] for p in prefs.all())

    by_majority = recovered()
    project_quality_settings_update(project=project, aggregation_method=AggregationMethod.DAWID_SKENE)
    # The PM's request only saves the method; the quality worker's refresh rewrites the preferences.
    assert set(prefs.values_list("method", flat=True)) == {"majority"}
    quality_snapshot_refresh(project=project)  # not current any more: its method is majority's
    assert set(prefs.values_list("method", flat=True)) == {"dawid_skene"}
    by_ds = recovered()
    assert by_ds > by_majority
    for p in prefs.all():  # mu and agreement follow the new outcome
        assert p.mu_a == {"a": 1.0, "b": 0.0, "equal": 0.5}[p.outcome]
        assert p.agreement == pytest.approx(
            {"a": p.votes_a, "b": p.votes_b, "equal": p.votes_equal}[p.outcome] / p.n_votes
        )
    assert preferences_apply_dawid_skene(project=project) == 0  # idempotent
    # The dashboard's comparison counts the same difference.
    methods = project_quality_compute(project=project)["methods"]
    assert methods["compared"] == 80 and methods["differ"] > 0
    # A refresh fits once for the preferences and its figures: they equal figures read afresh.
    preferences_apply_majority(project=project)  # outcomes the refit must rewrite
    assert recovered() == by_majority
    stored = quality_snapshot_refresh(project=project, force=True).data
    assert stored.pop("aggregation_method") == "dawid_skene"
    assert set(prefs.values_list("method", flat=True)) == {"dawid_skene"} and recovered() == by_ds
    # Figures read afresh fit Dawid-Skene from the vote shares; the refresh started from its last fit
    # (a warm start): the same optimum, to EM's tolerance, in fewer rounds.
    _assert_close(json.loads(json.dumps(stored)), json.loads(json.dumps(project_quality_compute(project=project))))
    project_quality_settings_update(project=project, aggregation_method=AggregationMethod.MAJORITY)
    assert set(prefs.values_list("method", flat=True)) == {"dawid_skene"}
    assert quality_snapshot_refresh(project=project).data["aggregation_method"] == "majority"
    assert set(prefs.values_list("method", flat=True)) == {"majority"}
    assert recovered() == by_majority


def _assert_close(got, want, path="") -> None:
    """JSON values equal, counts exactly, floats to 1% (two EM runs stop at slightly different points of a
    flat optimum: Dawid-Skene's estimates moved by 3e-4), Dawid-Skene's round count aside."""
    if isinstance(want, dict):
        assert set(got) == set(want), path
        for key in want:
            if key != "iterations":
                _assert_close(got[key], want[key], f"{path}.{key}")
    elif isinstance(want, list):
        assert len(got) == len(want), path
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            _assert_close(g, w, f"{path}[{i}]")
    elif isinstance(want, float):
        assert got == pytest.approx(want, rel=1e-2, abs=1e-4), path
    else:
        assert got == want, path


def test_a_warm_started_dawid_skene_reaches_the_cold_fit_in_fewer_rounds():
    """The refresh starts EM from the project's last fit: with 5% more answers since, the same labels."""
    accuracies = [0.95] + [0.55] * 6 + [0.8] * 5
    truth, units, workers, labels = _simulate_answers(seed=3, accuracies=accuracies, n_items=2000, votes=3)
    earlier = units < 1900  # the fit of the last refresh saw the first 1,900 pairs; one annotator is new since
    earlier &= workers != 11
    old_workers = np.unique(workers[earlier])
    remap = np.searchsorted(old_workers, workers[earlier])
    old = crowd.dawid_skene(units=units[earlier], workers=remap, labels=labels[earlier], n_units=1900,
                            n_workers=len(old_workers))  # fmt: skip
    start = CrowdStart(old_workers, old.confusion, old.priors)
    cold = crowd.dawid_skene(units=units, workers=workers, labels=labels, n_units=2000, n_workers=len(accuracies))
    warm = crowd.dawid_skene(units=units, workers=workers, labels=labels, n_units=2000, n_workers=len(accuracies),
                             start=start.for_annotators(np.arange(len(accuracies))))  # fmt: skip
    assert warm.iterations < cold.iterations / 2, (warm.iterations, cold.iterations)
    assert (warm.labels == cold.labels).mean() > 0.998
    assert warm.log_likelihood == pytest.approx(cold.log_likelihood, rel=1e-5)
    np.testing.assert_allclose(warm.confusion, cold.confusion, atol=5e-3)  # EM stops on a flat ridge
    # The new annotator started from the others' mean and was estimated like the rest.
    assert np.einsum("kk,k->", warm.confusion[11], warm.priors) == pytest.approx(
        np.einsum("kk,k->", cold.confusion[11], cold.priors), abs=2e-3
    )


@pytest.mark.django_db
def test_a_dawid_skene_projects_refresh_starts_from_its_last_fit_and_stores_the_same_outcomes():
    specs = [{"accuracy": 0.95}] + [{"accuracy": 0.6}] * 4
    qp = build_quality_project(
        seed=7, n_pairs=60, specs=specs, n_segments=30,
        project_fields={"votes_per_pair": 3, "max_votes_per_pair": 3, "overlap_fraction": 0.0, "honeypot_rate": 0.0},
    )  # fmt: skip
    project = qp.project
    outcomes = lambda: dict(Preference.objects.filter(pair__project=project).values_list("pair_id", "outcome"))  # noqa: E731
    key = f"quality:crowd-start:{project.pk}"
    quality_snapshot_refresh(project=project)  # majority: its figures compare with a Dawid-Skene fit, kept
    assert cache.get(key) is not None
    cache.delete(key)
    project_quality_settings_update(project=project, aggregation_method=AggregationMethod.DAWID_SKENE)
    first = quality_snapshot_refresh(project=project).data["methods"]["iterations"]
    from_vote_shares = outcomes()
    second = quality_snapshot_refresh(project=project, force=True).data["methods"]["iterations"]
    assert second < first and outcomes() == from_vote_shares
    cache.delete(key)  # evicted, or the cache was down: a cold start
    assert quality_snapshot_refresh(project=project, force=True).data["methods"]["iterations"] == first
    cache.set(key, b"not an npz", timeout=60)  # unreadable: cold, not an error
    assert quality_snapshot_refresh(project=project, force=True).data["methods"]["iterations"] == first
    assert outcomes() == from_vote_shares


def _wrong_label_rate(qp) -> tuple[float, int]:
    """Share of the A/B outcomes that disagree with the simulated truth, and how many there are."""
    rows = list(
        Preference.objects.filter(pair__project=qp.project, outcome__in=["a", "b"]).values_list("pair_id", "outcome")
    )
    return float(np.mean([qp.truth[pid] != outcome for pid, outcome in rows])), len(rows)


@pytest.mark.django_db
def test_label_error_estimate_follows_the_annotators_accuracy_and_suggests_a_noise_setting():
    """Careful annotators (97%) and sloppy ones (80%): the estimated error of the A/B labels tracks the true one.

    No honeypots among the work: each annotator's honeypot schedule is drawn from the OS's random
    source, so whether and when the sloppy ones were paused changed from run to run (one full run
    in two failed here: estimate 0.200 against a measured 0.0097).
    """
    no_honeypots = {"honeypot_rate": 0.0}
    careful = build_quality_project(
        seed=5, n_pairs=120, accuracies=(0.97,) * 4, pm_username="pm-careful", project_fields=no_honeypots
    )
    sloppy = build_quality_project(
        seed=5, n_pairs=120, accuracies=(0.8,) * 4, pm_username="pm-sloppy", project_fields=no_honeypots
    )
    figures = {}
    for name, qp in (("careful", careful), ("sloppy", sloppy)):
        estimate = project_quality_compute(project=qp.project)["methods"]["label_error"]
        actual, n = _wrong_label_rate(qp)
        assert estimate["pairs"] == n > 80 and estimate["multi_answer_pairs"] == n
        assert abs(estimate["error"] - actual) < 0.04, (name, estimate, actual)
        assert estimate["suggested_noise"] == round(max(0.02, 2 * estimate["error"]), 2)
        figures[name] = estimate
    assert figures["sloppy"]["error"] > figures["careful"]["error"] + 0.02
    assert figures["sloppy"]["suggested_noise"] > figures["careful"]["suggested_noise"]


@pytest.mark.django_db
def test_no_noise_is_suggested_while_pairs_have_single_answers():
    """One answer per pair shows no disagreement, so the labels' error cannot be estimated."""
    qp = build_quality_project(
        seed=3, n_pairs=40, accuracies=(0.8, 0.8, 0.8), project_fields={"votes_per_pair": 1, "overlap_fraction": 0}
    )
    estimate = project_quality_compute(project=qp.project)["methods"]["label_error"]
    assert estimate["pairs"] > 20 and estimate["multi_answer_pairs"] == 0
    assert estimate["suggested_noise"] is None


@pytest.mark.django_db
def test_dawid_skene_outcomes_for_more_pairs_than_postgresql_takes_parameters_are_stored():
    """A 600,000-pair project's refit failed: its outcomes went into one IN list, one parameter per pair."""
    from annotation.labeling.aggregation import _preferences_store

    qp = build_quality_project(seed=6, n_pairs=12, project_fields={"overlap_fraction": 0.0, "honeypot_rate": 0.0})
    prefs = Preference.objects.filter(pair__project=qp.project, outcome__in=["a", "b"])
    flipped = {p.pair_id: "b" if p.outcome == "a" else "a" for p in prefs}
    # Outcomes for 70,000 more pairs than the project has (the fit's pairs beyond 65,535 parameters).
    outcome_of = {**{10**9 + i: "a" for i in range(70_000)}, **flipped}
    changed = _preferences_store(project=qp.project, outcome_of=outcome_of, method=Preference.Method.DAWID_SKENE)
    assert changed == len(flipped) > 0
    assert {p.pair_id: p.outcome for p in prefs.model.objects.filter(pair_id__in=list(flipped))} == flipped
