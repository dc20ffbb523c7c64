"""Where a run's export bundle lives: MEDIA_ROOT/bundles/run-<id>-<random>/ and its .zip beside it.

The one module that turns a run's ``bundle_path`` / ``bundle_archive`` fields into files. The
worker writes bundles to its local MEDIA_ROOT, which the web process must share (see
docs/ARCHITECTURE.md, "Bundle").
"""

import hashlib
import secrets
import zipfile
from pathlib import Path

from django.conf import settings

from reward_models.models import RewardModelRun

#: Folder under MEDIA_ROOT that holds every run's bundle directory and zip.
BUNDLES_DIR = "bundles"


def _media_root() -> Path:
    return Path(settings.MEDIA_ROOT)


def bundle_dir(run: RewardModelRun) -> Path:
    """The directory of a finished run's bundle (model.safetensors, config.json, reward.onnx, README.md)."""
    return _media_root() / run.bundle_path


def bundle_archive(run: RewardModelRun) -> Path | None:
    """The zip of a run's bundle, or None when the run has recorded none (it may still be missing on disk)."""
    return _media_root() / run.bundle_archive if run.bundle_archive else None


def bundle_dir_new(run: RewardModelRun) -> Path:
    """A fresh directory path for one execution of a run (not created yet).

    Fresh per execution: a redelivered run never writes over files being downloaded, and
    test databases (whose ids restart) never share one.
    """
    return _media_root() / BUNDLES_DIR / f"run-{run.pk}-{secrets.token_hex(4)}"


def bundle_archive_write(*, run: RewardModelRun, directory: Path) -> Path:
    """Zip a bundle directory into <directory>.zip, its files under run-<id>/; returns the zip's path."""
    archive = directory.with_suffix(".zip")
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as zf:
        for path in sorted(directory.iterdir()):
            zf.write(path, arcname=f"run-{run.pk}/{path.name}")
    return archive


def bundle_fields(*, directory: Path, archive: Path) -> dict[str, str]:
    """The run fields (bundle_path, bundle_archive) that record a written bundle, relative to MEDIA_ROOT."""
    media = _media_root()
    return {"bundle_path": str(directory.relative_to(media)), "bundle_archive": str(archive.relative_to(media))}


def file_sha256(path: Path) -> str:
    """Hex SHA-256 of a file, read in 1 MiB chunks (a bundle may not fit in memory)."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(1 << 20):
            digest.update(chunk)
    return digest.hexdigest()
