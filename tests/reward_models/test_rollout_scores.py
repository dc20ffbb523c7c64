"""After a run succeeds, the train worker scores the uploaded rollouts: their learned return beside the true one."""

import pytest

from annotation.media.trajectories import trajectory_rollout
from annotation.models import Trajectory
from reward_models.models import RewardModelRun, RolloutScore
from reward_models.services.rollout_scores import rollouts_score
from reward_models.services.runs import run_start

from factories import make_oracle_preferences, make_project, wait_until

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.worker, pytest.mark.slow]


def test_a_finished_run_scores_every_training_loop_rollout_once_and_the_better_one_scores_higher(celery_worker):
    project = make_project(name="Rollout scores")
    rollouts = []
    for step, (policy, seed) in enumerate((("random", 0), ("gait", 0), ("random", 1), ("gait", 1))):
        t = trajectory_rollout(project=project, policy=policy, steps=150, seed=seed)
        Trajectory.objects.filter(pk=t.pk).update(training_step=1000 * (step + 1))  # as the upload callback sets it
        rollouts.append(t)
    outside = trajectory_rollout(project=project, policy="gait", steps=150, seed=2)  # not from a training loop
    make_oracle_preferences(project, 120)

    run = run_start(project=project, ensemble_size=2, hyperparameters={"max_epochs": 30, "patience": 8, "seed": 1})
    wait_until(lambda: RolloutScore.objects.filter(run=run).count() == 4, timeout=300, what="the rollouts' scores")
    run.refresh_from_db()
    assert run.status == RewardModelRun.Status.SUCCEEDED
    scores = {s.trajectory_id: s for s in RolloutScore.objects.filter(run=run)}
    assert outside.pk not in scores
    assert all(scores[t.pk].steps == t.length for t in rollouts)
    random_returns = [scores[t.pk].learned_return for t in rollouts[0::2]]
    gait_returns = [scores[t.pk].learned_return for t in rollouts[1::2]]
    assert min(gait_returns) > max(random_returns)  # the gait runs forward: the learned reward says so too

    assert rollouts_score(run=run) == 0  # a redelivered task scores nothing twice
    later = trajectory_rollout(project=project, policy="gait", steps=150, seed=3)
    Trajectory.objects.filter(pk=later.pk).update(training_step=9000)
    assert rollouts_score(run=run) == 1
