"""The whole loop before any person arrives: rollouts, rendered clips, pairs, synthetic labels, a model, active pairs."""

import numpy as np
import pytest

from annotation.labeling.leasing import pair_next_for
from annotation.labeling.pairs import pairs_sample
from annotation.media.trajectories import trajectory_rollout
from annotation.models import Clip, Judgement, Pair, Preference
from reward_models.models import RewardModelRun, SyntheticAnnotator
from reward_models.services.runs import run_start
from reward_models.services.synthetic import synthetic_labeling_start

from factories import make_project, make_qualified, make_user, wait_until

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.worker, pytest.mark.slow]


def test_rollouts_to_synthetic_labels_to_a_usable_model_that_reorders_the_queue(celery_worker):
    # Small clips (64x64 at 10 fps) keep rendering cheap; 6 rollouts of 5 segments each.
    project = make_project(
        name="Before people", fps=10, render_width=64, render_height=64, selection_strategy="active",
        random_phase_pairs=60, honeypot_rate=0.0,
    )  # fmt: skip
    for seed in range(3):
        trajectory_rollout(project=project, policy="random", steps=150, seed=seed)
        trajectory_rollout(project=project, policy="gait", steps=150, seed=seed)

    def rendered():
        return Clip.objects.filter(segment__project=project, status=Clip.Status.READY).count() == 30

    wait_until(rendered, timeout=300, what="30 clips rendered by the worker")
    random_pairs = pairs_sample(project=project, n=150, rng=np.random.default_rng(0))
    assert len(random_pairs) == 150 and all(p.priority == 0 for p in random_pairs)

    # Three B-Pref teachers label every pair through leasing and the judgement service, in the worker.
    for teacher, params in (("oracle", None), ("mistake", {"eps": 0.1}), ("noisy", {"beta": 1.0})):
        synthetic_labeling_start(project=project, teacher=teacher, params=params, n_labels=150, seed=len(teacher))

    def labeled():
        rows = list(SyntheticAnnotator.objects.all())
        return len(rows) == 3 and not any(s.busy for s in rows)

    wait_until(labeled, timeout=300, what="three synthetic annotators to finish")
    assert Judgement.objects.filter(pair__project=project).count() == 450
    production = Pair.objects.filter(project=project, kind="production")
    assert production.filter(state="complete").count() == production.count()  # 3 votes each: all decided
    preferences = Preference.objects.filter(pair__project=project, pair__kind="production")
    assert preferences.count() == production.count()
    right = sum(
        (p.mu_a == 1.0) == (p.pair.segment_a.true_return > p.pair.segment_b.true_return)
        for p in preferences.select_related("pair__segment_a", "pair__segment_b").exclude(mu_a=None)
    )
    assert right >= 0.85 * preferences.exclude(mu_a=None).count()  # the majority of the three is mostly right

    # A training run through the train worker gives a usable model...
    run = run_start(project=project, ensemble_size=3, hyperparameters={"max_epochs": 60, "seed": 0})

    def trained():
        run.refresh_from_db()
        return run.finished

    wait_until(trained, timeout=300, what="the run to finish")
    assert run.status == RewardModelRun.Status.SUCCEEDED, run.error
    assert run.usable and run.metrics["eval/accuracy"] > 0.75
    assert run.metrics["eval/return_pearson"] > 0.5

    # ...whose ensemble then re-scores the queue (project_rescore, queued after the run).
    wait_until(lambda: RewardModelRun.objects.get(pk=run.pk).rescored_at, timeout=120, what="the queue re-scored")
    active = Pair.objects.filter(project=project, kind="production", state="open", priority__gte=1.0)
    assert active.count() > 0
    assert not active.filter(pk__in=[p.pk for p in random_pairs]).exists()  # new pairs, not the labeled ones
    later = pairs_sample(project=project, n=10, rng=np.random.default_rng(1))  # random pairs sampled afterwards
    assert all(p.priority == 0 for p in later)
    newcomer = make_user("first-person")
    make_qualified(newcomer, project)
    lease = pair_next_for(annotator=newcomer, project=project)
    first = Pair.objects.get(pk=lease.pair_id)
    assert first.priority >= 1.0 and first.priority == max(active.values_list("priority", flat=True))
    assert first.pk not in {p.pk for p in later}
