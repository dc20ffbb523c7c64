"""Celery tasks of reward_models (train queue): thin wrappers that take ids and call one service."""

from celery import shared_task


@shared_task(acks_late=True, reject_on_worker_lost=True, soft_time_limit=2 * 3600, time_limit=2 * 3600 + 120)
def run_train(run_id: int) -> str:
    """Train, evaluate and export one reward-model run; a finished run is left alone."""
    from reward_models.services.training import run_execute

    return run_execute(run_id=run_id)
