"""Dataset exports: create one (a versioned, immutable snapshot), build its file in the worker, open it."""

import hashlib
import logging
import tempfile
import time
import uuid
from collections.abc import Callable
from datetime import datetime, timedelta
from typing import BinaryIO

from celery import current_app
from django.conf import settings
from django.core.files import File
from django.core.files.storage import default_storage
from django.db import transaction
from django.db.models import Max, Q, QuerySet
from django.utils import timezone

from annotation.core.errors import ClipwiseError, Conflict
from annotation.core.jobs import broker_queue_length, enqueue, publish
from annotation.datasets.filters import DatasetFilters
from annotation.datasets.selectors import (
    annotator_anon_id,
    annotator_quality,
    preference_rows,
    preference_values,
    preferences_filtered,
)
from annotation.datasets.writer import dataset_write
from annotation.media.arrays import segments_with_arrays
from annotation.models import DatasetExport, ExportCounter, Preference, Project, Segment
from config.celery import QUEUE_DEFAULT, TASK_DATASET_EXPORT_BUILD

logger = logging.getLogger(__name__)


def build_claim_expiry() -> timedelta:
    """A build whose heartbeat is older than this is taken over (its worker died)."""
    return timedelta(seconds=settings.CLIPWISE_EXPORT_CLAIM_EXPIRY_S)


#: Progress is written to the database at most this often (seconds).
PROGRESS_INTERVAL = 1.0


def export_create(
    *, project: Project, user, filters: DatasetFilters, fmt: str = DatasetExport.Format.JSONL
) -> DatasetExport:
    """Record a new export (the project's next version) of the preferences as of now, and queue its build."""
    if fmt not in DatasetExport.Format.values:
        raise ClipwiseError(
            f"format: must be one of {', '.join(DatasetExport.Format.values)}, not {fmt!r}.", field="format"
        )
    with transaction.atomic():
        export = DatasetExport.objects.create(
            project=project,
            version=export_version_next(project=project),
            format=fmt,
            filters=filters.to_json(),
            snapshot_at=timezone.now(),
            created_by=user if getattr(user, "is_authenticated", False) else None,
        )
        enqueue(TASK_DATASET_EXPORT_BUILD, export.pk)
    return export


def export_version_next(*, project: Project) -> int:
    """Take the project's next export version; call inside a transaction. Versions are never handed out twice.

    The project's ExportCounter row is created once (from the highest version stored, for projects
    that exported before it existed) and then locked FOR UPDATE, so racing exports take turns; a
    deleted export's version stays used.
    """
    highest = DatasetExport.objects.filter(project=project).aggregate(v=Max("version"))["v"] or 0
    ExportCounter.objects.bulk_create([ExportCounter(project=project, last_version=highest)], ignore_conflicts=True)
    counter = ExportCounter.objects.select_for_update().get(project=project)
    counter.last_version = max(counter.last_version, highest) + 1
    counter.save(update_fields=["last_version"])
    return counter.last_version


def _claim(export_id: int) -> DatasetExport | None:
    """Mark the export as building unless it is ready or another worker holds a fresh claim."""
    with transaction.atomic():
        export = DatasetExport.objects.select_for_update(of=("self",)).select_related("project").get(pk=export_id)
        if export.status == DatasetExport.Status.READY:
            return None
        now = timezone.now()
        beat = export.heartbeat_at or export.started_at
        if export.status == DatasetExport.Status.RUNNING and beat is not None and now - beat < build_claim_expiry():
            return None
        if export.status == DatasetExport.Status.RUNNING:
            logger.warning("dataset export %s: the build's claim expired (worker lost); taking it over", export.pk)
        export.status = DatasetExport.Status.RUNNING
        export.started_at = export.heartbeat_at = now
        export.progress = 0.0
        export.error = ""
        export.save(update_fields=["status", "started_at", "heartbeat_at", "progress", "error"])
        return export


def export_build(*, export_id: int, chunk_size: int = 2000) -> str:
    """Build an export's file if it is still missing; safe to call again (a redelivered task does nothing).

    Returns:
        "built", "already_ready" or "in_progress". A failure is recorded on the export and re-raised.
    """
    export = _claim(export_id)
    if export is None:
        status = DatasetExport.objects.filter(pk=export_id).values_list("status", flat=True).first()
        return "already_ready" if status == DatasetExport.Status.READY else "in_progress"
    last_write = [0.0]
    claimed_at = export.started_at

    def progress(fraction: float) -> None:
        """Write the progress and the heartbeat (at most every PROGRESS_INTERVAL s), while the claim is ours."""
        now = time.monotonic()
        if now - last_write[0] >= PROGRESS_INTERVAL:
            last_write[0] = now
            DatasetExport.objects.filter(pk=export_id, started_at=claimed_at).update(
                progress=min(max(fraction, 0.0), 0.99), heartbeat_at=timezone.now()
            )

    name = None
    try:
        filters = DatasetFilters(**_filters_from_json(export.filters))
        with tempfile.TemporaryFile(prefix="clipwise-export-") as tmp:
            counts = write_dataset(
                project=export.project,
                filters=filters,
                snapshot_at=export.snapshot_at,
                fmt=export.format,
                out=tmp,
                progress=progress,
                chunk_size=chunk_size,
                export_meta={"id": export.pk, "version": export.version},
            )
            tmp.seek(0)
            digest, size = _sha256_of(tmp)
            tmp.seek(0)
            name = default_storage.save(
                f"exports/{export.project_id}/{export_filename(export)[:-4]}-{uuid.uuid4().hex[:8]}.zip", File(tmp)
            )
    except Exception as exc:
        if name:
            default_storage.delete(name)
        DatasetExport.objects.filter(pk=export_id).update(
            status=DatasetExport.Status.FAILED, error=f"{type(exc).__name__}: {exc}"[:4000], finished_at=timezone.now()
        )
        logger.exception("dataset export %s failed", export_id)
        raise
    with transaction.atomic():
        locked = DatasetExport.objects.select_for_update().get(pk=export_id)
        if locked.status == DatasetExport.Status.READY:  # another worker finished first: keep its file
            transaction.on_commit(lambda: default_storage.delete(name))
            return "already_ready"
        locked.status = DatasetExport.Status.READY
        locked.file = name
        locked.sha256 = digest
        locked.size_bytes = size
        locked.counts = counts
        locked.progress = 1.0
        locked.finished_at = timezone.now()
        locked.save()
    logger.info("built dataset export %s (%s preferences, %s bytes)", export_id, counts["preferences"], size)
    return "built"


def exports_republish_due() -> int:
    """Outbox sweep of exports: publish again the builds whose message was lost; returns how many.

    A build whose heartbeat is older than its expiry (its worker died) goes back to pending and is
    published at once; exports pending longer than CLIPWISE_OUTBOX_REPUBLISH_AFTER_S while nothing
    but beat's periodic tasks waits in the default queue are published again (the broker was down
    when they were created).
    """
    now = timezone.now()
    expired = Q(status=DatasetExport.Status.RUNNING, heartbeat_at__lt=now - build_claim_expiry())
    stale = list(DatasetExport.objects.filter(expired).values_list("pk", flat=True)[: settings.CLIPWISE_OUTBOX_BATCH])
    if stale:
        DatasetExport.objects.filter(expired, pk__in=stale).update(status=DatasetExport.Status.PENDING)
        logger.warning("export builds' claims expired (worker lost), published again: exports %s", stale)
    due = stale
    waiting_messages = broker_queue_length(QUEUE_DEFAULT)
    # "Nothing waits" allows for one tick of beat's periodic tasks: they travel through the default
    # queue and are sent together, so the other sweeps of this tick are often still in it. Requiring
    # zero never republished here while beat ran (each tick saw the tick's other sweeps), and an
    # export whose message was lost stayed pending. A duplicate build message is harmless: builds
    # are claimed.
    if waiting_messages is not None and waiting_messages <= len(current_app.conf.beat_schedule):
        after = now - timedelta(seconds=settings.CLIPWISE_OUTBOX_REPUBLISH_AFTER_S)
        waiting = DatasetExport.objects.filter(status=DatasetExport.Status.PENDING, created_at__lt=after).filter(
            Q(heartbeat_at__isnull=True) | Q(heartbeat_at__lt=after)
        )
        due = stale + list(
            waiting.exclude(pk__in=stale).order_by("pk").values_list("pk", flat=True)[: settings.CLIPWISE_OUTBOX_BATCH]
        )
    sent = sum(publish(TASK_DATASET_EXPORT_BUILD, pk) for pk in due)
    if due:
        logger.info("outbox sweep: published %s of %s waiting export builds", sent, len(due))
    return sent


def _filters_from_json(data: dict) -> dict:
    out = dict(data)
    for key in ("created_after", "created_before"):
        if out.get(key):
            out[key] = datetime.fromisoformat(out[key])
    return out


def _sha256_of(fh: BinaryIO) -> tuple[str, int]:
    digest = hashlib.sha256()
    size = 0
    while chunk := fh.read(1 << 20):
        digest.update(chunk)
        size += len(chunk)
    return digest.hexdigest(), size


def export_filename(export: DatasetExport) -> str:
    """The file name a download is saved under, e.g. clipwise-project-3-v2.zip."""
    return f"clipwise-project-{export.project_id}-v{export.version}.zip"


def export_open(*, export: DatasetExport):
    """Open a ready export's file for streaming.

    Raises:
        Conflict: the export is not ready (pending, running or failed).
    """
    return default_storage.open(export_stored_name(export=export), "rb")


def export_stored_name(*, export: DatasetExport) -> str:
    """The storage name of a ready export's file (to send it: annotation.media.delivery.send_download).

    Raises:
        Conflict: the export is not ready (pending, running or failed).
    """
    if export.status != DatasetExport.Status.READY:
        hint = (
            f" It failed: {export.error}"
            if export.status == DatasetExport.Status.FAILED
            else " Poll its status until it is ready."
        )
        raise Conflict(f"Export v{export.version} is {export.status}, not ready.{hint}", code="not_ready")
    return export.file.name


def dataset_segments(*, preferences: QuerySet[Preference]) -> QuerySet[Segment]:
    """The segments the preferences compare, by trajectory and start (a subquery, nothing held in memory)."""
    return (
        Segment.objects.filter(
            Q(pk__in=preferences.values("pair__segment_a_id")) | Q(pk__in=preferences.values("pair__segment_b_id"))
        )
        .select_related("trajectory")
        .order_by("trajectory_id", "start")
    )


def write_dataset(
    *,
    project: Project,
    filters: DatasetFilters,
    snapshot_at: datetime,
    fmt: str,
    out: BinaryIO,
    progress: Callable[[float], None] | None = None,
    chunk_size: int = 2000,
    export_meta: dict | None = None,
) -> dict:
    """Stream the project's dataset (as of snapshot_at, filtered) into out as a zip; returns its counts.

    The rows are read with ``.iterator(chunk_size)`` and written as they come
    (annotation.datasets.writer), so memory stays flat however large the dataset.
    """
    quality = None
    if filters.min_annotator_quality is not None:
        quality = annotator_quality(project=project, metric=filters.quality_metric, as_of=snapshot_at)
    preferences = preferences_filtered(project=project, filters=filters, as_of=snapshot_at, quality=quality)
    segments = dataset_segments(preferences=preferences)
    rows = preference_rows(
        preferences=preference_values(preferences).iterator(chunk_size=chunk_size),
        project_id=project.pk,
        batch_size=chunk_size,
    )
    manifest = {
        "project": {"id": project.pk, "name": project.name, "environment": project.environment},
        "export": {**(export_meta or {}), "snapshot_at": snapshot_at.isoformat()},
        "filters": filters.to_json(),
        "annotator_quality": None
        if quality is None
        else {annotator_anon_id(project_id=project.pk, user_id=uid): round(q, 6) for uid, q in sorted(quality.items())},
    }
    return dataset_write(
        fmt=fmt,
        out=out,
        rows=rows,
        segments=(
            (_segment_meta(segment), arrays.as_dict())
            for segment, arrays in segments_with_arrays(segments.iterator(chunk_size=chunk_size))
        ),
        n_preferences=preferences.count(),
        n_segments=segments.count(),
        snapshot_at=snapshot_at,
        manifest=manifest,
        progress=progress,
        chunk_size=chunk_size,
    )


def _segment_meta(segment: Segment) -> dict:
    return {
        "segment_id": segment.pk,
        "trajectory_id": segment.trajectory_id,
        "start": segment.start,
        "length": segment.length,
        "true_return": segment.true_return,
        "success": segment.success,
        "policy_name": segment.trajectory.policy_name,
        "training_step": segment.trajectory.training_step,
    }
