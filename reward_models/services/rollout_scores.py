"""After a run succeeds, its ensemble scores the project's uploaded rollouts: the learned return beside the true one.

Every trajectory with a ``training_step`` (uploaded from a training loop) gets one
``RolloutScore`` per run: the sum over its steps of the ensemble-mean per-step reward,
normalized with the bundle's constants (what the agent's reward wrapper gives it). The Loop
page draws these against training steps beside the environment's return. Runs on the train
queue from the re-scoring task; torch is imported inside, so the web never loads it.
"""

from __future__ import annotations

import logging

from annotation.media.arrays import trajectory_arrays_load
from annotation.models import Trajectory
from reward_models.models import RewardModelRun, RolloutScore
from reward_models.services.bundles import bundle_load

logger = logging.getLogger(__name__)


def rollouts_score(*, run: RewardModelRun) -> int:
    """Score every not yet scored training-loop trajectory of the run's project with its bundle; returns how many.

    Idempotent: a trajectory is scored once per run (a unique constraint; a repeated task
    scores only what is missing). Vision bundles are skipped: their reward reads clip frames,
    which a whole rollout does not have.
    """
    if run.status != RewardModelRun.Status.SUCCEEDED or not run.bundle_path:
        return 0
    todo = list(
        Trajectory.objects.filter(project_id=run.project_id, training_step__isnull=False)
        .exclude(rollout_scores__run=run)
        .order_by("training_step", "pk")
    )
    if not todo:
        return 0

    bundle = bundle_load(run)
    if bundle.config["input_kind"] != "state":
        logger.info("run %s reads %s: rollouts are not scored", run.pk, bundle.config["input_kind"])
        return 0
    rows = []
    for trajectory in todo:
        arrays = trajectory_arrays_load(trajectory.data.name)
        reward = bundle.reward(arrays.observations, arrays.actions)  # (T,), normalized
        rows.append(RolloutScore(run=run, trajectory=trajectory, learned_return=float(reward.sum()), steps=len(reward)))
    made = RolloutScore.objects.bulk_create(rows, ignore_conflicts=True)
    logger.info("run %s scored %s rollouts of project %s", run.pk, len(made), run.project_id)
    return len(made)
