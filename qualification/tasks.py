"""Celery tasks of qualification: the backfill of honeypot scores (beat)."""

from celery import shared_task

from config.celery import TASK_HONEYPOT_ANSWERS_BACKFILL
from qualification import honeypots


@shared_task(name=TASK_HONEYPOT_ANSWERS_BACKFILL, acks_late=True, soft_time_limit=60, time_limit=90)
def honeypot_answers_backfill() -> int:
    """Score honeypot answers whose scoring died with its process (beat, every minute); idempotent."""
    return honeypots.honeypot_answers_backfill()
