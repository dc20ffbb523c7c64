"""Celery tasks of reward_models: thin wrappers that take ids and call one service (queues in config/celery.py)."""

import logging

from celery import shared_task

from annotation.core.errors import ClipwiseError
from annotation.models import Project
from config.celery import (
    TASK_PROJECT_RESCORE,
    TASK_RETRAIN_CHECK,
    TASK_RUN_TRAIN,
    TASK_RUNS_OUTBOX_SWEEP,
    TASK_SYNTHETIC_LABEL,
)
from reward_models.models import RewardModelRun, SyntheticAnnotator
from reward_models.services import active, execute, retrain, rollout_scores, runs, synthetic

logger = logging.getLogger(__name__)


@shared_task(
    name=TASK_RUN_TRAIN, acks_late=True, reject_on_worker_lost=True, soft_time_limit=2 * 3600, time_limit=2 * 3600 + 120
)
def run_train(run_id: int) -> str:
    """Train, evaluate and export one reward-model run; a finished run is left alone."""
    return execute.run_execute(run_id=run_id)


@shared_task(name=TASK_SYNTHETIC_LABEL, acks_late=True, soft_time_limit=1800, time_limit=1860)
def synthetic_label(synthetic_id: int, project_id: int, n: int) -> int:
    """Let a synthetic annotator answer up to n pairs (default queue); returns how many it answered.

    A repeated message answers more pairs, never one twice (the database allows one
    judgement per annotator and pair); a refusal (no true rewards) is logged, not retried.
    """
    annotator = SyntheticAnnotator.objects.select_related("user").get(pk=synthetic_id)
    try:
        return synthetic.synthetic_label(synthetic=annotator, project=Project.objects.get(pk=project_id), n=n)
    except ClipwiseError as exc:
        logger.warning("synthetic annotator %s cannot label project %s: %s", synthetic_id, project_id, exc.message)
        return 0


@shared_task(name=TASK_PROJECT_RESCORE, acks_late=True, reject_on_worker_lost=True, soft_time_limit=900, time_limit=960)
def project_rescore(run_id: int) -> int:
    """Re-score the run's project with its ensemble (active selection, once per run), then score its rollouts.

    Returns the pairs queued. Scoring the uploaded rollouts (their learned return, for the Loop
    page) does only what is missing, so a redelivered message is harmless.
    """
    run = RewardModelRun.objects.select_related("project").get(pk=run_id)
    queued = active.project_rescore(run=run)
    rollout_scores.rollouts_score(run=run)
    return queued


@shared_task(name=TASK_RETRAIN_CHECK, acks_late=True, soft_time_limit=120, time_limit=180)
def retrain_check() -> int:
    """Beat: start a run for every project with retrain_every new preferences since its last run."""
    return retrain.retrain_due_projects()


@shared_task(name=TASK_RUNS_OUTBOX_SWEEP, acks_late=True, soft_time_limit=60, time_limit=90)
def runs_outbox_sweep() -> int:
    """Beat (default queue): publish again the runs whose message was lost or whose worker died."""
    return runs.runs_republish_due()
