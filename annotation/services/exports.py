"""Dataset exports: versioned, immutable snapshots of a project's preferences, streamed into one zip.

Two formats, both one zip with a ``manifest.json`` (format version, project, filters,
counts, sha256 of every table):

- ``jsonl``: ``preferences.jsonl`` (one preference a line), ``segments.jsonl`` (one
  segment a line) and ``segments/<segment id>.npz`` (that segment's arrays);
- ``parquet``: ``preferences.parquet`` and ``segments.parquet`` (arrays flattened, one
  row a segment), written in row groups.

The worker writes rows as it reads them (``.iterator(chunk_size)``, a zip stream, a
ParquetWriter), so its memory does not grow with the size of the dataset.
"""

import hashlib
import io
import json
import logging
import tempfile
import time
import uuid
import zipfile
from collections import Counter
from collections.abc import Callable, Iterator
from datetime import UTC, datetime, timedelta
from typing import BinaryIO

import numpy as np
from django.core.files import File
from django.core.files.storage import default_storage
from django.db import transaction
from django.db.models import Q, QuerySet
from django.utils import timezone

from annotation.core.errors import ClipwiseError, Conflict
from annotation.core.jobs import enqueue
from annotation.models import DatasetExport, Preference, Project, Segment
from annotation.services.datasets import (
    DatasetFilters,
    annotator_anon_id,
    annotator_quality,
    preference_rows,
    preference_values,
    preferences_filtered,
)
from annotation.sim.rollout import from_npz
from config.celery import TASK_DATASET_EXPORT_BUILD

logger = logging.getLogger(__name__)

#: Version of the dataset layout described in docs/API.md; bumped on any incompatible change.
EXPORT_FORMAT_VERSION = 1
#: A build claimed longer ago than this is taken over (its worker died): longer than the task's hard limit.
BUILD_CLAIM_TIMEOUT = timedelta(minutes=40)
#: Segments per Parquet row group (each row holds a segment's arrays).
SEGMENT_ROW_GROUP = 256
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
        Project.objects.select_for_update().filter(pk=project.pk).first()  # serialises version numbers
        last = (
            DatasetExport.objects.filter(project=project).order_by("-version").values_list("version", flat=True).first()
        )
        export = DatasetExport.objects.create(
            project=project,
            version=(last or 0) + 1,
            format=fmt,
            filters=filters.to_json(),
            snapshot_at=timezone.now(),
            created_by=user if getattr(user, "is_authenticated", False) else None,
        )
        enqueue(TASK_DATASET_EXPORT_BUILD, export.pk)
    return export


def _claim(export_id: int) -> DatasetExport | None:
    """Mark the export as building unless it is ready or another worker holds a fresh claim."""
    with transaction.atomic():
        export = DatasetExport.objects.select_for_update(of=("self",)).select_related("project").get(pk=export_id)
        if export.status == DatasetExport.Status.READY:
            return None
        if (
            export.status == DatasetExport.Status.RUNNING
            and export.started_at is not None
            and timezone.now() - export.started_at < BUILD_CLAIM_TIMEOUT
        ):
            return None
        export.status = DatasetExport.Status.RUNNING
        export.started_at = timezone.now()
        export.progress = 0.0
        export.error = ""
        export.save(update_fields=["status", "started_at", "progress", "error"])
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

    def progress(fraction: float) -> None:
        now = time.monotonic()
        if now - last_write[0] >= PROGRESS_INTERVAL:
            last_write[0] = now
            DatasetExport.objects.filter(pk=export_id).update(progress=min(max(fraction, 0.0), 0.99))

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
    if export.status != DatasetExport.Status.READY:
        hint = (
            f" It failed: {export.error}"
            if export.status == DatasetExport.Status.FAILED
            else " Poll its status until it is ready."
        )
        raise Conflict(f"Export v{export.version} is {export.status}, not ready.{hint}", code="not_ready")
    return default_storage.open(export.file.name, "rb")


def dataset_segments(*, preferences: QuerySet[Preference]) -> QuerySet[Segment]:
    """The segments the preferences compare, by trajectory and start (a subquery, nothing held in memory)."""
    return (
        Segment.objects.filter(
            Q(pk__in=preferences.values("pair__segment_a_id")) | Q(pk__in=preferences.values("pair__segment_b_id"))
        )
        .select_related("trajectory")
        .order_by("trajectory_id", "start")
    )


def _segment_arrays(segments: QuerySet[Segment], chunk_size: int) -> Iterator[tuple[Segment, dict[str, np.ndarray]]]:
    """Each segment with its window of arrays, loading each trajectory once."""
    current_id, arrays = None, None
    for segment in segments.iterator(chunk_size=chunk_size):
        if segment.trajectory_id != current_id:
            with default_storage.open(segment.trajectory.data.name, "rb") as fh:
                arrays = from_npz(fh)
            current_id = segment.trajectory_id
        window = slice(segment.start, segment.start + segment.length)
        out = {k: getattr(arrays, k)[window] for k in ("observations", "actions", "qpos", "qvel")}
        for k in ("rewards", "successes"):
            value = getattr(arrays, k)
            if value is not None:
                out[k] = value[window]
        yield segment, out


def _zip_info(name: str, when: datetime, compress: int = zipfile.ZIP_DEFLATED) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name, date_time=when.astimezone(UTC).timetuple()[:6])
    info.compress_type = compress
    info.external_attr = 0o644 << 16
    return info


def _npz_bytes(arrays: dict[str, np.ndarray], when: datetime) -> bytes:
    """A deterministic .npz (fixed member times), loadable with np.load."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for key, value in arrays.items():
            with zf.open(_zip_info(f"{key}.npy", when), "w") as fh:
                np.lib.format.write_array(fh, np.ascontiguousarray(value), allow_pickle=False)
    return buf.getvalue()


def _json_default(value):
    if isinstance(value, datetime):
        return value.isoformat()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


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


class _Tally:
    """Counts of what went into a dataset."""

    def __init__(self) -> None:
        self.preferences = 0
        self.outcomes: Counter = Counter()
        self.judgements = 0
        self.annotators: set[str] = set()  # pseudonyms: bounded by the project's annotators, not its size
        self.segments = 0

    def add(self, row: dict) -> None:
        self.preferences += 1
        self.outcomes[row["outcome"]] += 1
        self.judgements += sum(row["votes"].values())
        self.annotators.update(row["annotators"])

    def as_dict(self) -> dict:
        return {
            "preferences": self.preferences,
            "by_outcome": {o: self.outcomes.get(o, 0) for o in Preference.Outcome.values},
            "judgements": self.judgements,
            "annotators": len(self.annotators),
            "segments": self.segments,
        }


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
    """Stream the dataset's zip into out (a binary file) and return its counts; memory stays flat.

    Progress goes from 0 to 1: the first half over preferences, the second over segments.
    """
    progress = progress or (lambda _f: None)
    quality = None
    if filters.min_annotator_quality is not None:
        quality = annotator_quality(project=project, metric=filters.quality_metric, as_of=snapshot_at)
    preferences = preferences_filtered(project=project, filters=filters, as_of=snapshot_at, quality=quality)
    segments = dataset_segments(preferences=preferences)
    n_prefs = max(preferences.count(), 1)
    n_segs = max(segments.count(), 1)
    tally = _Tally()
    tables: dict[str, str] = {}
    rows = preference_rows(
        preferences=preference_values(preferences).iterator(chunk_size=chunk_size),
        project_id=project.pk,
        batch_size=chunk_size,
    )
    with zipfile.ZipFile(out, "w", allowZip64=True) as zf:
        if fmt == DatasetExport.Format.JSONL:
            tables["preferences.jsonl"] = _write_jsonl(
                zf, "preferences.jsonl", rows, tally, snapshot_at, lambda i: progress(0.5 * i / n_prefs)
            )
            tables["segments.jsonl"] = _write_segments_npz(
                zf, segments, tally, snapshot_at, chunk_size, lambda i: progress(0.5 + 0.5 * i / n_segs)
            )
        elif fmt == DatasetExport.Format.PARQUET:
            tables["preferences.parquet"] = _write_parquet_preferences(
                zf, rows, tally, snapshot_at, chunk_size, lambda i: progress(0.5 * i / n_prefs)
            )
            tables["segments.parquet"] = _write_parquet_segments(
                zf, segments, tally, snapshot_at, chunk_size, lambda i: progress(0.5 + 0.5 * i / n_segs)
            )
        else:
            raise ClipwiseError(f"format: unknown format {fmt!r}.", field="format")
        counts = tally.as_dict()
        manifest = {
            "format": "clipwise-preferences",
            "format_version": EXPORT_FORMAT_VERSION,
            "layout": fmt,
            "project": {"id": project.pk, "name": project.name, "environment": project.environment},
            "export": {**(export_meta or {}), "snapshot_at": snapshot_at.isoformat()},
            "filters": filters.to_json(),
            "counts": counts,
            "sha256": tables,
            "annotator_quality": None
            if quality is None
            else {
                annotator_anon_id(project_id=project.pk, user_id=uid): round(q, 6) for uid, q in sorted(quality.items())
            },
            "mu": "[mu_a, mu_b]: (1, 0) A better, (0, 1) B better, (0.5, 0.5) equal, null for incomparable/split",
        }
        zf.writestr(
            _zip_info("manifest.json", snapshot_at),
            json.dumps(manifest, indent=2, sort_keys=True, default=_json_default),
        )
    progress(1.0)
    return counts


class _HashingWriter:
    """Writes through to a zip member while hashing what it writes."""

    def __init__(self, fh) -> None:
        self.fh = fh
        self.digest = hashlib.sha256()

    def write(self, data: bytes) -> None:
        self.fh.write(data)
        self.digest.update(data)


def _write_jsonl(zf, name, rows, tally: _Tally, when, tick) -> str:
    with zf.open(_zip_info(name, when), "w", force_zip64=True) as member:
        writer = _HashingWriter(member)
        for i, row in enumerate(rows, 1):
            tally.add(row)
            writer.write(json.dumps(row, sort_keys=True, separators=(",", ":"), default=_json_default).encode() + b"\n")
            if i % 1000 == 0:
                tick(i)
    return writer.digest.hexdigest()


def _write_segments_npz(zf, segments, tally: _Tally, when, chunk_size, tick) -> str:
    """segments/<id>.npz members, then segments.jsonl (its index, spooled to disk meanwhile)."""
    with tempfile.TemporaryFile(prefix="clipwise-index-") as index:
        for i, (segment, arrays) in enumerate(_segment_arrays(segments, chunk_size), 1):
            path = f"segments/{segment.pk}.npz"
            payload = _npz_bytes(arrays, when)
            zf.writestr(_zip_info(path, when, zipfile.ZIP_STORED), payload)
            meta = {**_segment_meta(segment), "file": path, "sha256": hashlib.sha256(payload).hexdigest()}
            index.write(json.dumps(meta, sort_keys=True, separators=(",", ":")).encode() + b"\n")
            tally.segments += 1
            if i % 100 == 0:
                tick(i)
        return _copy_into_zip(zf, "segments.jsonl", index, when, zipfile.ZIP_DEFLATED)


def _preference_schema():
    import pyarrow as pa

    return pa.schema(
        [
            ("pair_id", pa.int64()),
            ("kind", pa.string()),
            ("segment_a", pa.int64()),
            ("segment_b", pa.int64()),
            ("outcome", pa.string()),
            ("mu_a", pa.float64()),
            ("mu_b", pa.float64()),
            ("votes_a", pa.int16()),
            ("votes_b", pa.int16()),
            ("votes_equal", pa.int16()),
            ("votes_cant_tell", pa.int16()),
            ("agreement", pa.float64()),
            ("annotators", pa.list_(pa.string())),
            ("method", pa.string()),
            ("created_at", pa.timestamp("us", tz="UTC")),
        ]
    )


def _flat_preference(row: dict) -> dict:
    mu = row["mu"]
    return {
        "pair_id": row["pair_id"],
        "kind": row["kind"],
        "segment_a": row["segment_a"],
        "segment_b": row["segment_b"],
        "outcome": row["outcome"],
        "mu_a": None if mu is None else mu[0],
        "mu_b": None if mu is None else mu[1],
        "votes_a": row["votes"]["a"],
        "votes_b": row["votes"]["b"],
        "votes_equal": row["votes"]["equal"],
        "votes_cant_tell": row["votes"]["cant_tell"],
        "agreement": row["agreement"],
        "annotators": row["annotators"],
        "method": row["method"],
        "created_at": row["created_at"],
    }


def _copy_into_zip(zf, name: str, src, when, compress: int = zipfile.ZIP_STORED) -> str:
    """Copy a finished temp file into the zip (stored by default: Parquet is compressed already); its sha256."""
    src.seek(0)
    digest = hashlib.sha256()
    with zf.open(_zip_info(name, when, compress), "w", force_zip64=True) as member:
        while chunk := src.read(1 << 20):
            member.write(chunk)
            digest.update(chunk)
    return digest.hexdigest()


def _write_parquet_preferences(zf, rows, tally: _Tally, when, chunk_size, tick) -> str:
    import pyarrow as pa
    import pyarrow.parquet as pq

    schema = _preference_schema()
    with tempfile.TemporaryFile(prefix="clipwise-parquet-") as tmp:
        with pq.ParquetWriter(tmp, schema, compression="zstd") as writer:
            batch: list[dict] = []
            done = 0
            for row in rows:
                tally.add(row)
                batch.append(_flat_preference(row))
                if len(batch) >= chunk_size:
                    writer.write_table(pa.Table.from_pylist(batch, schema=schema))
                    done += len(batch)
                    batch = []
                    tick(done)
            if batch or done == 0:
                writer.write_table(pa.Table.from_pylist(batch, schema=schema))
        return _copy_into_zip(zf, "preferences.parquet", tmp, when)


def _segment_schema():
    import pyarrow as pa

    return pa.schema(
        [
            ("segment_id", pa.int64()),
            ("trajectory_id", pa.int64()),
            ("start", pa.int64()),
            ("length", pa.int64()),
            ("true_return", pa.float64()),
            ("success", pa.bool_()),
            ("policy_name", pa.string()),
            ("training_step", pa.int64()),
            ("obs_dim", pa.int32()),
            ("act_dim", pa.int32()),
            ("nq", pa.int32()),
            ("nv", pa.int32()),
            ("observations", pa.list_(pa.float32())),
            ("actions", pa.list_(pa.float32())),
            ("qpos", pa.list_(pa.float64())),
            ("qvel", pa.list_(pa.float64())),
            ("rewards", pa.list_(pa.float64())),
            ("successes", pa.list_(pa.bool_())),
        ]
    )


def _write_parquet_segments(zf, segments, tally: _Tally, when, chunk_size, tick) -> str:
    import pyarrow.parquet as pq

    schema = _segment_schema()
    with tempfile.TemporaryFile(prefix="clipwise-parquet-") as tmp:
        with pq.ParquetWriter(tmp, schema, compression="zstd") as writer:
            batch: list[dict] = []
            for i, (segment, arrays) in enumerate(_segment_arrays(segments, chunk_size), 1):
                row = _segment_meta(segment)
                row.update(
                    obs_dim=arrays["observations"].shape[1],
                    act_dim=arrays["actions"].shape[1],
                    nq=arrays["qpos"].shape[1],
                    nv=arrays["qvel"].shape[1],
                    **{k: arrays[k].ravel() for k in ("observations", "actions", "qpos", "qvel")},
                    rewards=arrays.get("rewards"),
                    successes=arrays.get("successes"),
                )
                batch.append(row)
                tally.segments += 1
                if len(batch) >= SEGMENT_ROW_GROUP:
                    writer.write_table(_segments_table(batch, schema))
                    batch = []
                    tick(i)
            if batch or tally.segments == 0:
                writer.write_table(_segments_table(batch, schema))
        return _copy_into_zip(zf, "segments.parquet", tmp, when)


def _segments_table(batch: list[dict], schema):
    import pyarrow as pa

    columns = {}
    for field in schema:
        values = [row[field.name] for row in batch]
        if pa.types.is_list(field.type):
            columns[field.name] = _list_array(values, field.type)
        else:
            columns[field.name] = pa.array(values, type=field.type)
    return pa.table(columns, schema=schema)


def _list_array(values: list, list_type):
    """A list column from numpy arrays (None for a missing one) without going through Python lists."""
    import pyarrow as pa

    dtype = list_type.value_type.to_pandas_dtype()
    offsets, parts, mask = [0], [], []
    for value in values:
        if value is None:
            mask.append(True)
            offsets.append(offsets[-1])
        else:
            flat = np.asarray(value, dtype=dtype).ravel()
            parts.append(flat)
            mask.append(False)
            offsets.append(offsets[-1] + flat.size)
    flat_values = np.concatenate(parts) if parts else np.zeros(0, dtype=dtype)
    return pa.ListArray.from_arrays(
        pa.array(offsets, type=pa.int32()),
        pa.array(flat_values, type=list_type.value_type),
        mask=pa.array(mask, type=pa.bool_()),
    )
