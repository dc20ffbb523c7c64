"""Publish background work by task name, after the current transaction commits.

Services never import a tasks module (that is what made the services <-> tasks cycles): they
name the task (the constants in ``config.celery``) and this module sends it. The routes in
``config.celery`` still apply to a message sent by name.

Work that must not be lost is a row with a status (a clip ``pending``, an export ``pending``, a
run ``queued``): the row is the outbox. Publishing after the commit is best effort: a broker that
cannot be reached is logged, never raised, so a request never fails after its write; the beat
sweeps (``*_republish_due`` in the services, scheduled in ``config.celery``) publish again what is
still waiting. After a failed publish this process does not try the broker again for
BROKER_RETRY_SECONDS (an upload that queues a thousand renders waits for one failure, not a
thousand).
"""

import logging
import time
from typing import Any

from celery import current_app
from django.db import transaction

logger = logging.getLogger(__name__)

#: After a failed publish, publishes skip the broker for this long (seconds); the sweep catches up.
BROKER_RETRY_SECONDS = 5.0

#: The monotonic time until which this process takes the broker as down.
_broker_down_until = 0.0


def enqueue_now(task_name: str, *args: Any, countdown: float | None = None, **kwargs: Any) -> None:
    """Send ``task_name(*args, **kwargs)`` at once; raises when the broker cannot be reached."""
    current_app.send_task(
        task_name,
        args=args,
        kwargs=kwargs,
        countdown=countdown,
        ignore_result=True,  # nothing reads a by-name task's result; and no wait on a result store
        retry_policy={"max_retries": 1, "interval_start": 0, "interval_step": 0.2, "interval_max": 0.2},
    )


def publish(task_name: str, *args: Any, countdown: float | None = None, **kwargs: Any) -> bool:
    """Send ``task_name(*args, **kwargs)`` at once if the broker takes it; False (and a log line) if not.

    For work whose row is its outbox: a message that is not sent is sent again by a sweep.
    """
    global _broker_down_until
    if time.monotonic() < _broker_down_until:
        logger.info("Not publishing %s%s: the broker was unreachable moments ago; a sweep will.", task_name, args)
        return False
    try:
        enqueue_now(task_name, *args, countdown=countdown, **kwargs)
    except Exception as exc:  # noqa: BLE001 - kombu/redis raise many types; the row is the record
        _broker_down_until = time.monotonic() + BROKER_RETRY_SECONDS
        logger.warning(
            "Could not publish %s%s (%s: %s); the row waits and a sweep publishes it again.",
            task_name,
            args,
            type(exc).__name__,
            exc,
        )
        return False
    return True


def enqueue(task_name: str, *args: Any, countdown: float | None = None, **kwargs: Any) -> None:
    """Publish ``task_name(*args, **kwargs)`` once the current transaction commits (at once outside one).

    Never raises for the broker: see ``publish``.
    """
    transaction.on_commit(lambda: publish(task_name, *args, countdown=countdown, **kwargs))


def broker_queue_length(queue: str) -> int | None:
    """Messages waiting in a broker queue (not those a worker holds), or None when the broker cannot say."""
    try:
        with current_app.connection_for_read() as conn:
            conn.ensure_connection(max_retries=1)
            channel = conn.default_channel
            if hasattr(channel, "_size"):  # kombu's virtual transports (Redis, file system): 0 for a missing queue
                return int(channel._size(queue))
            return int(channel.queue_declare(queue=queue, passive=True).message_count)
    except Exception as exc:  # noqa: BLE001 - missing queue or broker down
        logger.warning("Could not read the length of queue %s (%s: %s).", queue, type(exc).__name__, exc)
        return None
