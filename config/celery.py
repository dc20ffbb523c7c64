"""The Celery application, its queues and routing, configured from Django settings."""

import os

from celery import Celery
from kombu import Queue

from config.native_libs import preload

preload()  # before any worker child renders: see config/native_libs.py

os.environ.setdefault("DJANGO_SETTINGS_MODULE", "config.settings.dev")

#: The three queues, named in one place. Workers subscribe with ``-Q``.
QUEUE_RENDER = "render"
QUEUE_TRAIN = "train"
QUEUE_DEFAULT = "default"

app = Celery("clipwise")
app.config_from_object("django.conf:settings", namespace="CELERY")
app.conf.task_queues = (Queue(QUEUE_DEFAULT), Queue(QUEUE_RENDER), Queue(QUEUE_TRAIN))
app.conf.task_default_queue = QUEUE_DEFAULT
app.conf.task_routes = {
    "annotation.tasks.clip_render": {"queue": QUEUE_RENDER},
    "reward_models.tasks.synthetic_label": {"queue": QUEUE_DEFAULT},
    "reward_models.tasks.retrain_check": {"queue": QUEUE_DEFAULT},
    "reward_models.tasks.*": {"queue": QUEUE_TRAIN},
}
app.autodiscover_tasks()
app.conf.beat_schedule = {
    "leases-expire": {"task": "annotation.tasks.leases_expire", "schedule": 60.0},
    "honeypot-answers-backfill": {"task": "qualification.tasks.honeypot_answers_backfill", "schedule": 60.0},
    "retrain-check": {"task": "reward_models.tasks.retrain_check", "schedule": 300.0},
}
