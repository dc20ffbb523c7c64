"""Keeping a project's quality figures at hand: the QualitySnapshot, its refresh, and the PM's settings.

The figures that read every judgement are computed together (annotation.quality) and stored
as one QualitySnapshot row. After a pair is aggregated, ``quality_refresh_soon`` queues one
default-queue refresh per project and QUALITY_REFRESH_DELAY_S (the cache debounces the rest),
so a busy project is refreshed about that often and the last votes of a burst are always
included. The dashboard reads the snapshot; it computes one itself only when there is none or
the one there is older than QUALITY_STALE_OK_S and out of date.
"""

import logging
import time
from datetime import timedelta
from decimal import Decimal, InvalidOperation

from django.core.cache import cache
from django.db import transaction
from django.utils import timezone

from annotation.core.errors import ClipwiseError
from annotation.core.jobs import enqueue_now
from annotation.models import AggregationMethod, Judgement, Project, QualitySnapshot
from annotation.quality import SNAPSHOT_VERSION, project_judgement_count, project_quality_compute
from annotation.services.aggregation import project_aggregation_apply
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


def project_quality_settings_update(
    *, project: Project, price_per_comparison: str | Decimal | None = None, aggregation_method: str | None = None
) -> Project:
    """Set a project's price per comparison and/or aggregation method (the PM's dashboard form)."""
    fields = []
    if price_per_comparison is not None:
        try:
            price = Decimal(str(price_per_comparison).strip())
        except InvalidOperation as exc:
            raise ClipwiseError(
                "Enter the price per comparison as a number, for example 0.05.", field="price_per_comparison"
            ) from exc
        if not price.is_finite() or price < 0 or price >= Decimal("10000"):
            raise ClipwiseError(
                "The price per comparison must be between 0 and 9999.9999.", field="price_per_comparison"
            )
        project.price_per_comparison = price.quantize(Decimal("0.0001"))
        fields.append("price_per_comparison")
    if aggregation_method is not None:
        if aggregation_method not in AggregationMethod.values:
            raise ClipwiseError(
                f"aggregation_method must be one of {', '.join(AggregationMethod.values)}.", field="aggregation_method"
            )
        changed = aggregation_method != project.aggregation_method
        project.aggregation_method = aggregation_method
        fields.append("aggregation_method")
    with transaction.atomic():
        if fields:
            project.save(update_fields=fields)
        if aggregation_method is not None and changed:
            project_aggregation_apply(project=project)
            transaction.on_commit(lambda: quality_refresh_soon(project_id=project.pk))
    return project
