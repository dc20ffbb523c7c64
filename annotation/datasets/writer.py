"""The dataset file format: zip with JSON Lines, npz and Parquet tables and a manifest (no ORM)."""

import hashlib
import io
import json
import tempfile
import zipfile
from collections import Counter
from collections.abc import Callable, Iterable
from datetime import UTC, datetime
from typing import BinaryIO

import numpy as np

from annotation.core.errors import ClipwiseError

#: Version of the dataset layout described in docs/API.md; bumped on any incompatible change.
EXPORT_FORMAT_VERSION = 1
#: Segments per Parquet row group (each row holds a segment's arrays).
SEGMENT_ROW_GROUP = 256
#: The two layouts (DatasetExport.Format's values).
FORMAT_JSONL, FORMAT_PARQUET = "jsonl", "parquet"
#: Preference outcomes, in the order the manifest counts them (Preference.Outcome's values).
OUTCOMES = ("a", "b", "equal", "incomparable", "split")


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
            "by_outcome": {o: self.outcomes.get(o, 0) for o in OUTCOMES},
            "judgements": self.judgements,
            "annotators": len(self.annotators),
            "segments": self.segments,
        }


def dataset_write(
    *,
    fmt: str,
    out: BinaryIO,
    rows: Iterable[dict],
    segments: Iterable[tuple[dict, dict[str, np.ndarray]]],
    n_preferences: int,
    n_segments: int,
    snapshot_at: datetime,
    manifest: dict,
    progress: Callable[[float], None] | None = None,
    chunk_size: int = 2000,
) -> dict:
    """Stream a dataset's zip into out (a binary file) and return its counts; memory stays flat.

    rows are preference rows (docs/API.md's layout), segments are (metadata, arrays) pairs;
    both are consumed once, as they come. manifest gives the project, export and filters parts
    of manifest.json; chunk_size is the preference rows per Parquet row group. Progress goes from 0 to 1: the first half over preferences, the second
    over segments.
    """
    progress = progress or (lambda _f: None)
    n_prefs, n_segs = max(n_preferences, 1), max(n_segments, 1)
    tally = _Tally()
    tables: dict[str, str] = {}
    with zipfile.ZipFile(out, "w", allowZip64=True) as zf:
        if fmt == FORMAT_JSONL:
            tables["preferences.jsonl"] = _write_jsonl(
                zf, "preferences.jsonl", rows, tally, snapshot_at, lambda i: progress(0.5 * i / n_prefs)
            )
            tables["segments.jsonl"] = _write_segments_npz(
                zf, segments, tally, snapshot_at, lambda i: progress(0.5 + 0.5 * i / n_segs)
            )
        elif fmt == FORMAT_PARQUET:
            tables["preferences.parquet"] = _write_parquet_preferences(
                zf, rows, tally, snapshot_at, chunk_size, lambda i: progress(0.5 * i / n_prefs)
            )
            tables["segments.parquet"] = _write_parquet_segments(
                zf, segments, tally, snapshot_at, lambda i: progress(0.5 + 0.5 * i / n_segs)
            )
        else:
            raise ClipwiseError(f"format: unknown format {fmt!r}.", field="format")
        counts = tally.as_dict()
        full = {
            "format": "clipwise-preferences",
            "format_version": EXPORT_FORMAT_VERSION,
            "layout": fmt,
            **manifest,
            "counts": counts,
            "sha256": tables,
            "mu": "[mu_a, mu_b]: (1, 0) A better, (0, 1) B better, (0.5, 0.5) equal, null for incomparable/split",
        }
        zf.writestr(
            _zip_info("manifest.json", snapshot_at),
            json.dumps(full, indent=2, sort_keys=True, default=_json_default),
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


def _write_segments_npz(zf, segments, tally: _Tally, when, tick) -> str:
    """segments/<id>.npz members, then segments.jsonl (its index, spooled to disk meanwhile)."""
    with tempfile.TemporaryFile(prefix="clipwise-index-") as index:
        for i, (segment_meta, arrays) in enumerate(segments, 1):
            path = f"segments/{segment_meta['segment_id']}.npz"
            payload = _npz_bytes(arrays, when)
            zf.writestr(_zip_info(path, when, zipfile.ZIP_STORED), payload)
            meta = {**segment_meta, "file": path, "sha256": hashlib.sha256(payload).hexdigest()}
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


def _write_parquet_segments(zf, segments, tally: _Tally, when, tick) -> str:
    import pyarrow.parquet as pq

    schema = _segment_schema()
    with tempfile.TemporaryFile(prefix="clipwise-parquet-") as tmp:
        with pq.ParquetWriter(tmp, schema, compression="zstd") as writer:
            batch: list[dict] = []
            for i, (segment_meta, arrays) in enumerate(segments, 1):
                row = dict(segment_meta)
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
