"""Sends a stored media file once a view has checked who asks: HTTP Range in Django, or X-Accel-Redirect to nginx.

Nothing under MEDIA_ROOT is public. A view that has decided the request may have a file calls
``send_media``. With ``CLIPWISE_MEDIA_ACCEL_PREFIX`` set (production) the answer is empty and
carries ``X-Accel-Redirect: <prefix><stored name>``: nginx sends the file from an internal
location (deploy/nginx/clipwise.conf), with Range support and without ETag or Last-Modified.
Otherwise (the demo, the tests) Django streams it and answers a single byte range, so browsers
can seek and loop clips.

Every answer for the same kind of file carries the same headers: its Content-Type, one
Cache-Control, Accept-Ranges and the length; no ETag, no Last-Modified, no file name. With clips
padded to one size per project (annotation.rendering.encode) two clips of a project cannot be
told apart by their headers. Every answer carries ``X-Content-Type-Options: nosniff``, and a view
sends anything that is not rendered clip media as an attachment (``attachment=True``), so no upload
is ever shown as a page of this site.
"""

import os
import re

from django.conf import settings
from django.core.files.storage import default_storage
from django.http import FileResponse, Http404, HttpRequest, HttpResponse

_RANGE = re.compile(r"bytes=(\d*)-(\d*)$")

#: One Cache-Control for every checked media answer: private to the browser that asked, briefly.
MEDIA_CACHE_CONTROL = "private, max-age=600"


def send_media(request: HttpRequest, name: str, *, content_type: str, attachment: bool = False) -> HttpResponse:
    """Answer with the stored file ``name``, honouring a single byte range; 404 if it is not there.

    attachment: send it as a download (Content-Disposition: attachment), never shown inline.
    """
    if not name:
        raise Http404("No such file.")
    prefix = getattr(settings, "CLIPWISE_MEDIA_ACCEL_PREFIX", "")
    if prefix:
        resp = HttpResponse(content_type=content_type)
        resp["X-Accel-Redirect"] = prefix.rstrip("/") + "/" + name.lstrip("/")
        return _common_headers(resp, attachment=attachment)
    try:
        full = default_storage.path(name)
    except Exception as exc:  # noqa: BLE001 - a name outside MEDIA_ROOT or a storage without paths
        raise Http404("No such file.") from exc
    if not os.path.isfile(full):
        raise Http404("No such file.")
    size = os.path.getsize(full)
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
        with open(full, "rb") as fh:
            fh.seek(start)
            body = fh.read(end - start + 1)
        resp = HttpResponse(body, status=206, content_type=content_type)
        resp["Content-Range"] = f"bytes {start}-{end}/{size}"
    else:
        resp = FileResponse(open(full, "rb"), content_type=content_type)  # noqa: SIM115 (FileResponse closes it)
        resp["Content-Length"] = str(size)
        if "Content-Disposition" in resp:
            del resp["Content-Disposition"]  # FileResponse names the file; the name says nothing anyone needs
    resp["Accept-Ranges"] = "bytes"
    return _common_headers(resp, attachment=attachment)


def _common_headers(resp: HttpResponse, *, attachment: bool) -> HttpResponse:
    resp["Cache-Control"] = MEDIA_CACHE_CONTROL
    resp["X-Content-Type-Options"] = "nosniff"
    if attachment:
        resp["Content-Disposition"] = "attachment"
    return resp
