"""Files only through Django's storage API: stage a stored file locally, upload a local one, sign a URL.

Web and workers share no disk (docs/adr/0030-object-storage.md): a worker writes what it makes in
a temporary directory of its own and uploads it with ``storage_put``; a worker that needs a stored
file as a path (a bundle's weights) copies it down with ``storage_stage``. Nothing here joins
MEDIA_ROOT or calls ``storage.path()``, so the same code runs on the file system (the demo) and on
an S3-compatible object store (production, and the tests in tests/storage/).
"""

import shutil
from pathlib import Path

from django.conf import settings
from django.core.files import File
from django.core.files.storage import Storage, default_storage, storages

#: One Cache-Control for every checked media answer: private to the browser that asked, briefly.
MEDIA_CACHE_CONTROL = "private, max-age=600"

_CHUNK = 1 << 20


def storage_presigns(storage: Storage | None = None) -> bool:
    """Whether the storage hands out presigned URLs (django-storages' S3 backend) rather than paths."""
    storage = default_storage if storage is None else storage
    return bool(getattr(storage, "querystring_auth", False)) and bool(getattr(storage, "bucket_name", ""))


def storage_put(path: Path, name: str) -> str:
    """Upload the local file at path under the storage name (a free variant of it); returns the name used."""
    with open(path, "rb") as fh:
        return default_storage.save(name, File(fh, name=Path(name).name))


def storage_stage(name: str, path: Path) -> Path:
    """Copy the stored file ``name`` to the local path (its folder must exist); returns path."""
    with default_storage.open(name, "rb") as src, open(path, "wb") as dst:
        shutil.copyfileobj(src, dst, _CHUNK)
    return path


def storage_presigned_url(name: str, *, content_type: str, download_as: str | None = None) -> str:
    """A short-lived GET URL of a stored file on the object store, for a browser or a client to follow.

    The object store answers it with this Content-Type and Cache-Control (and as an attachment
    named ``download_as`` when given), whatever the object was stored with. Valid for
    CLIPWISE_MEDIA_URL_EXPIRY_S seconds; signed for the browser-facing host (the ``media_urls``
    storage, when the store is reached at another address from inside).
    """
    signer = storages["media_urls"] if "media_urls" in settings.STORAGES else default_storage
    params = {"ResponseContentType": content_type, "ResponseCacheControl": MEDIA_CACHE_CONTROL}
    if download_as is not None:
        params["ResponseContentDisposition"] = f'attachment; filename="{download_as}"' if download_as else "attachment"
    return signer.url(name, parameters=params, expire=settings.CLIPWISE_MEDIA_URL_EXPIRY_S)
