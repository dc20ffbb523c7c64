"""The Celery application, its queues and routing, configured from Django settings."""

import os

from celery import Celery
from kombu import Queue

from config.native_libs import preload

preload()  # before any worker child renders: see config/native_libs.py

# Production by default, for the reason given in config/wsgi.py: a worker started without the
# variable refuses (naming the missing value) rather than running on the demo's SQLite. Importing
# the `config` package runs this line, so it is the default for every entry point but manage.py.
os.environ.setdefault("DJANGO_SETTINGS_MODULE", "config.settings.production")

#: The queues, named in one place. Workers subscribe with ``-Q``. Quality refreshes read every
#: judgement of a project, so they have a queue of their own: the default queue's beat sweeps
#: (lease expiry every minute) never wait behind them.
QUEUE_RENDER = "render"
QUEUE_TRAIN = "train"
QUEUE_DEFAULT = "default"
QUEUE_QUALITY = "quality"
#: Every queue, for a single worker that does all the work (the demo, the tests): ``-Q`` + ",".join(...).
ALL_QUEUES = (QUEUE_DEFAULT, QUEUE_QUALITY, QUEUE_RENDER, QUEUE_TRAIN)

#: Task names, published by name (annotation.core.jobs.enqueue) so no service imports a tasks
#: module. Each task declares the same name with ``@shared_task(name=...)``.
TASK_CLIP_RENDER = "annotation.tasks.clip_render"
TASK_TRAJECTORY_ROLLOUT = "annotation.tasks.trajectory_rollout"
TASK_LEASES_EXPIRE = "annotation.tasks.leases_expire"
TASK_DATASET_EXPORT_BUILD = "annotation.tasks.dataset_export_build"
TASK_PROJECT_QUALITY_REFRESH = "annotation.tasks.project_quality_refresh"
TASK_VOTE_FOLLOW_UP = "annotation.tasks.vote_follow_up"
TASK_HONEYPOT_ANSWERS_BACKFILL = "qualification.tasks.honeypot_answers_backfill"
TASK_RUN_TRAIN = "reward_models.tasks.run_train"
TASK_SYNTHETIC_LABEL = "reward_models.tasks.synthetic_label"
TASK_PROJECT_RESCORE = "reward_models.tasks.project_rescore"
TASK_RETRAIN_CHECK = "reward_models.tasks.retrain_check"
TASK_OUTBOX_SWEEP = "annotation.tasks.outbox_sweep"
TASK_RUNS_OUTBOX_SWEEP = "reward_models.tasks.runs_outbox_sweep"

app = Celery("clipwise")
app.config_from_object("django.conf:settings", namespace="CELERY")
app.conf.task_queues = tuple(Queue(name) for name in ALL_QUEUES)
app.conf.task_default_queue = QUEUE_DEFAULT
app.conf.task_routes = {
    TASK_CLIP_RENDER: {"queue": QUEUE_RENDER},
    TASK_PROJECT_QUALITY_REFRESH: {"queue": QUEUE_QUALITY},
    TASK_SYNTHETIC_LABEL: {"queue": QUEUE_DEFAULT},
    TASK_RETRAIN_CHECK: {"queue": QUEUE_DEFAULT},
    TASK_RUNS_OUTBOX_SWEEP: {"queue": QUEUE_DEFAULT},  # not behind a long training run
    "reward_models.tasks.*": {"queue": QUEUE_TRAIN},
}
app.autodiscover_tasks()
#: The outbox sweeps: publish again the work whose message was lost (broker down at publish time)
#: and take over the claims whose worker died (docs/OPERATIONS.md). Read from the settings when
#: beat starts (CLIPWISE_OUTBOX_SWEEP_S).
_SWEEP_S = float(os.environ.get("CLIPWISE_OUTBOX_SWEEP_S", "60"))
app.conf.beat_schedule = {
    "outbox-sweep": {"task": TASK_OUTBOX_SWEEP, "schedule": _SWEEP_S},
    "runs-outbox-sweep": {"task": TASK_RUNS_OUTBOX_SWEEP, "schedule": _SWEEP_S},
    "leases-expire": {"task": TASK_LEASES_EXPIRE, "schedule": 60.0},
    "honeypot-answers-backfill": {"task": TASK_HONEYPOT_ANSWERS_BACKFILL, "schedule": 60.0},
    "retrain-check": {"task": TASK_RETRAIN_CHECK, "schedule": 300.0},
}
