"""The exports' outbox sweep republishes a lost build even while beat's other sweeps of the tick wait in the queue."""

from datetime import timedelta

import pytest
from django.utils import timezone

from annotation.access.roles import ANNOTATOR
from annotation.core import jobs
from annotation.datasets.exports import export_create, exports_republish_due
from annotation.datasets.filters import DatasetFilters
from annotation.models import DatasetExport
from config.celery import QUEUE_DEFAULT, TASK_LEASES_EXPIRE, TASK_RUNS_OUTBOX_SWEEP

from factories import make_judged_pairs, make_project, make_ready_segments, make_user

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.slow]


def test_a_lost_export_build_is_published_again_beside_the_ticks_other_sweeps(own_redis, monkeypatch, settings):
    project = make_project()
    ann = make_user("ann", role=ANNOTATOR)
    make_judged_pairs(project, make_ready_segments(project, 4), [[(ann, "a")], [(ann, "b")]])
    own_redis.stop()
    export = export_create(project=project, user=None, filters=DatasetFilters())  # its message is lost
    own_redis.start()
    monkeypatch.setattr(jobs, "_broker_down_until", 0.0)  # this process may publish again at once
    DatasetExport.objects.filter(pk=export.pk).update(
        created_at=timezone.now() - timedelta(seconds=settings.CLIPWISE_OUTBOX_REPUBLISH_AFTER_S + 5)
    )
    # Beat sends its periodic tasks together: the tick's other sweeps are still in the default queue.
    for task in (TASK_RUNS_OUTBOX_SWEEP, TASK_LEASES_EXPIRE):
        jobs.enqueue_now(task)
    assert jobs.broker_queue_length(QUEUE_DEFAULT) == 2

    assert exports_republish_due() == 1
    assert jobs.broker_queue_length(QUEUE_DEFAULT) == 3  # the build's message, beside the sweeps
