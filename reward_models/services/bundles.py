"""Where a run's export bundle lives: storage names bundles/run-<id>-<random>/<file> and bundles/run-<id>-<random>.zip.

The one module that turns a run's ``bundle_path`` / ``bundle_archive`` fields into files, and only
through Django's storage API (docs/adr/0030-object-storage.md): the train worker writes a bundle
into a temporary directory of its own, zips it there and uploads the files and the zip
(``bundle_store``); whoever needs a bundle as files later (a run built on it, re-scoring, on any
host) stages it into a temporary directory again (``bundle_load``). No worker's disk is shared.
"""

from __future__ import annotations

import hashlib
import secrets
import tempfile
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

from django.core.files.storage import default_storage

from annotation.media.storage import storage_put, storage_stage
from reward_models.models import RewardModelRun

if TYPE_CHECKING:
    from reward_models.ml.bundle import RewardBundle

#: Prefix of every run's bundle files and zip in storage.
BUNDLES_DIR = "bundles"


def bundle_store(*, run: RewardModelRun, directory: Path) -> dict[str, str]:
    """Upload the bundle written in the local directory, and its zip (files under run-<id>/).

    Stored under a fresh prefix per execution: a redelivered run never writes over files being
    downloaded, and test databases (whose ids restart) never share one.

    Returns:
        The run fields that record it: bundle_path (the files' prefix), bundle_archive (the zip's
        name) and bundle_sha256 (the zip's checksum, sent with every download).
    """
    prefix = f"{BUNDLES_DIR}/run-{run.pk}-{secrets.token_hex(4)}"
    files = sorted(p for p in directory.iterdir() if p.is_file())
    with tempfile.TemporaryDirectory(prefix="clipwise-bundle-zip-") as tmp:
        archive = Path(tmp) / "bundle.zip"
        with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as zf:
            for path in files:
                zf.write(path, arcname=f"run-{run.pk}/{path.name}")
        digest = file_sha256(archive)
        for path in files:
            name = storage_put(path, f"{prefix}/{path.name}")
            if name != f"{prefix}/{path.name}":
                raise RuntimeError(f"bundle file {path.name} was stored as {name}: the prefix {prefix} was in use")
        archive_name = storage_put(archive, f"{prefix}.zip")
    return {"bundle_path": prefix, "bundle_archive": archive_name, "bundle_sha256": digest}


@contextmanager
def bundle_staged(run: RewardModelRun) -> Iterator[Path]:
    """The run's bundle files copied into a temporary local directory, removed when the block ends."""
    with tempfile.TemporaryDirectory(prefix="clipwise-bundle-") as tmp:
        directory = Path(tmp)
        if run.bundle_path:
            _dirs, names = default_storage.listdir(run.bundle_path)
            for name in names:
                storage_stage(f"{run.bundle_path}/{name}", directory / name)
        yield directory


def bundle_load(run: RewardModelRun) -> RewardBundle:
    """Load a finished run's bundle from storage (weights in memory, on CPU).

    The staged files are gone when this returns (the bundle's ``directory`` and ``onnx_path`` name
    nothing): to use the files themselves, read them inside ``bundle_staged``.

    Raises:
        FileNotFoundError: the run has no bundle in storage.
    """
    from reward_models.ml.bundle import load_bundle  # torch: lazy so the web never loads it

    with bundle_staged(run) as directory:
        return load_bundle(directory)


def bundle_archive_name(run: RewardModelRun) -> str | None:
    """The storage name of a succeeded run's bundle zip, or None when it has none (or it is not in storage)."""
    name = run.bundle_archive
    if run.status != RewardModelRun.Status.SUCCEEDED or not name or not default_storage.exists(name):
        return None
    return name


def bundle_sha256(run: RewardModelRun, name: str) -> str:
    """Hex SHA-256 of the run's bundle zip: recorded when it was stored, else read through storage once."""
    if run.bundle_sha256:
        return run.bundle_sha256
    digest = hashlib.sha256()
    with default_storage.open(name, "rb") as fh:
        while chunk := fh.read(1 << 20):
            digest.update(chunk)
    RewardModelRun.objects.filter(pk=run.pk, bundle_archive=name).update(bundle_sha256=digest.hexdigest())
    return digest.hexdigest()


def file_sha256(path: Path) -> str:
    """Hex SHA-256 of a local file, read in 1 MiB chunks (a bundle may not fit in memory)."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(1 << 20):
            digest.update(chunk)
    return digest.hexdigest()
