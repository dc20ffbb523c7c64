"""Publish background work by task name, after the current transaction commits.

Services never import a tasks module (that is what made the services <-> tasks cycles): they
name the task (the constants in ``config.celery``) and this module sends it. The routes in
``config.celery`` still apply to a message sent by name.
"""

from typing import Any

from celery import current_app
from django.db import transaction


def enqueue_now(task_name: str, *args: Any, countdown: float | None = None, **kwargs: Any) -> None:
    """Send ``task_name(*args, **kwargs)`` at once (for callers outside the transaction that wrote the rows)."""
    current_app.send_task(task_name, args=args, kwargs=kwargs, countdown=countdown)


def enqueue(task_name: str, *args: Any, countdown: float | None = None, **kwargs: Any) -> None:
    """Send ``task_name(*args, **kwargs)`` once the current transaction commits (at once outside one)."""
    transaction.on_commit(lambda: enqueue_now(task_name, *args, countdown=countdown, **kwargs))
