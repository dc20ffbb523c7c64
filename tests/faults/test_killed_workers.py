"""kill -9 of a worker's process group mid-render and mid-training: the next worker finishes the work alone."""

import pytest

from annotation.media.trajectories import trajectory_rollout
from annotation.models import Clip
from reward_models.models import RewardModelRun
from reward_models.services.runs import run_cancel, run_start

from factories import make_oracle_preferences, make_project, mark_clips_ready, wait_until

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.worker, pytest.mark.slow]


def test_a_clip_whose_worker_was_killed_mid_render_is_rendered_by_the_next_worker(workers):
    first = workers.start()
    project = make_project(render_width=640, render_height=480)
    trajectory_rollout(project=project, policy="gait", steps=30, seed=1)  # one segment, one clip
    clip = Clip.objects.get(segment__project=project)
    wait_until(
        lambda: Clip.objects.filter(pk=clip.pk, status=Clip.Status.RENDERING).exists(),
        interval=0.02, timeout=60, what="the render to start",
    )  # fmt: skip
    workers.kill(first)
    clip.refresh_from_db()
    assert clip.status == Clip.Status.RENDERING, "the render finished before the kill: nothing was tested"
    workers.start()
    wait_until(
        lambda: Clip.objects.filter(pk=clip.pk, status=Clip.Status.READY).exists(),
        timeout=90, what=lambda: f"the next worker to render the clip\n{workers.logs()}",
    )  # fmt: skip
    clip.refresh_from_db()
    assert clip.attempts >= 2 and clip.n_frames == 45


def _training_project():
    project = make_project(name="Fault training")
    trajectories = [trajectory_rollout(project=project, policy=p, steps=150, seed=s) for p in ("random", "gait")
                    for s in range(2)]  # fmt: skip
    mark_clips_ready(trajectories)  # the renders these queue return at once
    make_oracle_preferences(project, 120)
    return project


def test_a_run_whose_worker_was_killed_mid_training_is_finished_by_the_next_worker(workers):
    project = _training_project()
    first = workers.start()
    run = run_start(project=project, ensemble_size=1, hyperparameters={"max_epochs": 40, "patience": 40})
    wait_until(lambda: RewardModelRun.objects.get(pk=run.pk).epoch >= 2, timeout=60, what="two epochs")
    workers.kill(first)
    run.refresh_from_db()
    assert run.status == RewardModelRun.Status.RUNNING and run.epoch < 40
    killed_claim = run.started_at
    workers.start()
    wait_until(
        lambda: RewardModelRun.objects.get(pk=run.pk).finished,
        timeout=120, what=lambda: f"the next worker to finish the run\n{workers.logs()}",
    )  # fmt: skip
    run.refresh_from_db()
    assert run.status == RewardModelRun.Status.SUCCEEDED, run.error
    assert run.started_at > killed_claim and run.bundle_path


def test_a_run_whose_worker_died_is_cancelled_at_once_and_a_new_run_may_start(workers):
    project = _training_project()
    first = workers.start()
    run = run_start(project=project, ensemble_size=1, hyperparameters={"max_epochs": 5000, "patience": 5000})
    wait_until(lambda: RewardModelRun.objects.get(pk=run.pk).epoch >= 1, timeout=60, what="an epoch")
    workers.kill(first)
    wait_until(
        lambda: run_cancel(run=run).status == RewardModelRun.Status.CANCELLED,
        timeout=20, what="the dead run's claim to expire so cancel ends it",
    )  # fmt: skip
    again = run_start(project=project, ensemble_size=1, hyperparameters={"max_epochs": 3})
    assert again.status == RewardModelRun.Status.QUEUED
