"""The stored quality snapshot of a project: refreshed in the worker after votes, read by the dashboard."""

import logging
import time
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import timedelta

from django.core.cache import cache
from django.utils import timezone

from annotation.core.jobs import enqueue_now
from annotation.labeling.aggregation import project_aggregation_apply
from annotation.models import AggregationMethod, Judgement, Project, QualitySnapshot
from annotation.quality.figures import SNAPSHOT_VERSION, project_judgement_count, project_quality_compute
from config.celery import TASK_PROJECT_QUALITY_REFRESH

log = logging.getLogger(__name__)

#: Seconds between a pair's aggregation and the refresh it queues (one per project in that time).
QUALITY_REFRESH_DELAY_S = 20
#: An out-of-date snapshot younger than this is shown as it is (a refresh is queued or running).
QUALITY_STALE_OK_S = 120


def quality_snapshot_refresh(*, project: Project, force: bool = False) -> QualitySnapshot:
    """Recompute and store the project's quality figures unless the stored ones are current.

    For a Dawid-Skene project the preferences are refitted first, so the figures describe them.
    """
    count = project_judgement_count(project=project)
    current = QualitySnapshot.objects.filter(project=project).first()
    if current is not None and _is_current(current, count) and not force:
        return current
    started = time.perf_counter()
    if project.aggregation_method == AggregationMethod.DAWID_SKENE:
        project_aggregation_apply(project=project)
    data = project_quality_compute(project=project)
    last_id = Judgement.objects.filter(pair__project=project).order_by("-id").values_list("id", flat=True).first()
    snapshot, _ = QualitySnapshot.objects.update_or_create(
        project=project,
        defaults={
            "judgement_count": count,
            "last_judgement_id": last_id,
            "data": data,
            "compute_ms": round((time.perf_counter() - started) * 1000),
            "computed_at": timezone.now(),
        },
    )
    return snapshot


def quality_snapshot_for_page(*, project: Project) -> tuple[QualitySnapshot, int]:
    """The snapshot a page should show, and the project's judgement count now.

    Current, or out of date but younger than QUALITY_STALE_OK_S (then a refresh is queued);
    otherwise, or when stored in an older layout (SNAPSHOT_VERSION), computed here and now.
    """
    count = project_judgement_count(project=project)
    snapshot = QualitySnapshot.objects.filter(project=project).first()
    if snapshot is not None and _is_current(snapshot, count):
        return snapshot, count
    if (
        snapshot is not None
        and snapshot.data.get("version") == SNAPSHOT_VERSION
        and timezone.now() - snapshot.computed_at < timedelta(seconds=QUALITY_STALE_OK_S)
    ):
        quality_refresh_soon(project_id=project.pk)
        return snapshot, count
    return quality_snapshot_refresh(project=project), count


def _is_current(snapshot: QualitySnapshot, count: int) -> bool:
    """Whether the snapshot holds every judgement, in the layout this code reads."""
    return snapshot.judgement_count == count and snapshot.data.get("version") == SNAPSHOT_VERSION


#: Per process: when this process last saw a refresh queued for a project (monotonic seconds).
_refresh_seen: dict[int, float] = {}


def quality_refresh_soon(*, project_id: int) -> bool:
    """Queue a refresh of the project's figures in QUALITY_REFRESH_DELAY_S, unless one is queued already.

    Called after commit; a broker that cannot be reached is logged, never raised: the votes are
    stored and the dashboard computes the figures itself when they are too old. A process that
    queued or saw a queued refresh for the project in the last QUALITY_REFRESH_DELAY_S does not
    even ask Redis again (the hot path aggregates a pair every third vote).
    """
    now = time.monotonic()
    if now - _refresh_seen.get(project_id, -1e9) < QUALITY_REFRESH_DELAY_S:
        return False
    try:
        queued = cache.add(f"quality-refresh:{project_id}", 1, timeout=QUALITY_REFRESH_DELAY_S)
        _refresh_seen[project_id] = now
        if not queued:
            return False
        enqueue_now(TASK_PROJECT_QUALITY_REFRESH, project_id, countdown=QUALITY_REFRESH_DELAY_S)
    except Exception:  # noqa: BLE001 - the judgement is stored; the figures can wait
        log.exception("Could not queue a quality refresh of project %s", project_id)
        return False
    return True


def pair_aggregated_receiver(sender, *, project_id: int, **kwargs) -> None:
    """Receiver of annotation.core.signals.pair_aggregated: the project's figures are out of date."""
    quality_refresh_soon(project_id=project_id)


@contextmanager
def quality_refresh_running(*, project_id: int, lease_s: float) -> Iterator[bool]:
    """Hold the project's refresh lock while the block runs; yields False when another holder has it.

    The lock is a cache key with a timeout (lease_s, the task's hard limit), so a worker that
    died holding it frees it by itself. A cache that cannot be reached yields True (run anyway):
    two refreshes at once waste work but store the same figures.
    """
    key = f"quality-refresh-running:{project_id}"
    try:
        alone = cache.add(key, 1, timeout=lease_s)
    except Exception:  # noqa: BLE001 - no cache: run without the lock
        log.warning("No cache for the quality refresh lock of project %s; refreshing without it", project_id)
        yield True
        return
    try:
        yield alone
    finally:
        if alone:
            try:
                cache.delete(key)
            except Exception:  # noqa: BLE001 - the timeout frees it
                log.warning("Could not free the quality refresh lock of project %s", project_id)
