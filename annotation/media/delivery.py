"""Sends a stored file once a view has checked who asks: a presigned redirect, X-Accel-Redirect, or Django streams it.

Nothing in storage is public. A view that has decided the request may have a file calls
``send_media`` (clip media, shown inline) or ``send_download`` (exports, bundles, a clip's files
for the ML API). How the bytes travel depends on the storage (docs/adr/0030-object-storage.md):

- an S3-compatible object store (django-storages' S3 backend, production across machines): for
  downloads and for staff's clip media, a 302 to a presigned URL valid CLIPWISE_MEDIA_URL_EXPIRY_S
  seconds; the redirect itself is never cached, so every fetch is checked again by Django.
  Annotators' clip media are never redirected: Django reads the requested range from the store and
  sends it. A presigned URL holds the object's key, and the store answers with the object's ETag
  and Last-Modified; a clip has one key in every lease, so a gold clip seen in the qualification
  test would be known again in a honeypot by its URL alone;
- the file system with ``CLIPWISE_MEDIA_ACCEL_PREFIX`` set (production on one machine): an empty
  answer with ``X-Accel-Redirect: <prefix><stored name>``; nginx sends the file from an internal
  location (deploy/nginx/clipwise.conf), with Range support and without ETag or Last-Modified;
- otherwise (the demo, most tests): Django streams it through the storage API and answers a single
  byte range, so browsers can seek and loop clips.

Every answer for the same kind of file carries the same headers: its Content-Type, one
Cache-Control, Accept-Ranges and the length; no ETag, no Last-Modified, no file name. With clips
padded to one size per project (annotation.rendering.encode) two clips of a project cannot be
told apart by their headers. Every answer carries ``X-Content-Type-Options: nosniff``, and
anything that is not rendered clip media goes as an attachment, so no upload is ever shown as a
page of this site.
"""

import re

from django.conf import settings
from django.core.files.storage import default_storage
from django.http import FileResponse, Http404, HttpRequest, HttpResponse, HttpResponseRedirect

from annotation.media.storage import MEDIA_CACHE_CONTROL, storage_presigned_url, storage_presigns

_RANGE = re.compile(r"bytes=(\d*)-(\d*)$")


def send_media(
    request: HttpRequest, name: str, *, content_type: str, attachment: bool = False, may_redirect: bool = False
) -> HttpResponse:
    """Answer with the stored file ``name``, honouring a single byte range; 404 if it is not there.

    attachment: send it as a download (Content-Disposition: attachment), never shown inline.
    may_redirect: the answer may point at the stored object (a presigned redirect on the object
    store), for people who may know which file it is; annotators' media leave it False.
    """
    if not name:
        raise Http404("No such file.")
    if may_redirect and storage_presigns():
        url = storage_presigned_url(name, content_type=content_type, download_as="" if attachment else None)
        return _redirect(url)
    prefix = getattr(settings, "CLIPWISE_MEDIA_ACCEL_PREFIX", "")
    if prefix:
        resp = HttpResponse(content_type=content_type)
        resp["X-Accel-Redirect"] = prefix.rstrip("/") + "/" + name.lstrip("/")
        return _common_headers(resp, attachment=attachment)
    size = _stored_size(name)
    match = _RANGE.match(request.headers.get("Range", "").strip())
    if match and (match.group(1) or match.group(2)):
        first, last = match.groups()
        if first:
            start, end = int(first), int(last) if last else size - 1
        else:
            start, end = max(0, size - int(last)), size - 1
        end = min(end, size - 1)
        if start > end or start >= size:
            resp = HttpResponse(status=416)
            resp["Content-Range"] = f"bytes */{size}"
            return _common_headers(resp, attachment=attachment)
        with default_storage.open(name, "rb") as fh:
            fh.seek(start)
            body = fh.read(end - start + 1)
        resp = HttpResponse(body, status=206, content_type=content_type)
        resp["Content-Range"] = f"bytes {start}-{end}/{size}"
    else:
        resp = FileResponse(default_storage.open(name, "rb"), content_type=content_type)
        resp["Content-Length"] = str(size)
        if "Content-Disposition" in resp:
            del resp["Content-Disposition"]  # FileResponse names the file; the name says nothing anyone needs
    resp["Accept-Ranges"] = "bytes"
    return _common_headers(resp, attachment=attachment)


def send_download(
    name: str, *, filename: str, content_type: str, headers: dict[str, str] | None = None
) -> HttpResponse:
    """Send a stored file as a download saved under ``filename``: a presigned redirect, or streamed.

    headers: added to the answer (a checksum, say); on a redirect they ride on the 302, which is
    where a client that follows it reads them (clipwise_client does).
    """
    if storage_presigns():
        resp = _redirect(storage_presigned_url(name, content_type=content_type, download_as=filename))
    else:
        _stored_size(name)
        resp = FileResponse(
            default_storage.open(name, "rb"), as_attachment=True, filename=filename, content_type=content_type
        )
    for key, value in (headers or {}).items():
        resp[key] = value
    return resp


def _stored_size(name: str) -> int:
    """The stored file's size; 404 when it is not there (or the name is not one the storage accepts)."""
    try:
        if default_storage.exists(name):
            return default_storage.size(name)
    except Exception as exc:  # noqa: BLE001 - a name outside the storage (SuspiciousFileOperation) is not there
        raise Http404("No such file.") from exc
    raise Http404("No such file.")


def _redirect(url: str) -> HttpResponse:
    resp = HttpResponseRedirect(url)
    resp["Cache-Control"] = "no-store"  # every fetch comes back here to be checked; the URL expires anyway
    resp["X-Content-Type-Options"] = "nosniff"
    resp["Referrer-Policy"] = "no-referrer"
    return resp


def _common_headers(resp: HttpResponse, *, attachment: bool) -> HttpResponse:
    resp["Cache-Control"] = MEDIA_CACHE_CONTROL
    resp["X-Content-Type-Options"] = "nosniff"
    if attachment:
        resp["Content-Disposition"] = "attachment"
    return resp
