"""Serves media files with HTTP Range support, so browsers can seek and loop clips.

In production nginx serves /media/ itself; this view is for the demo and the tests.
"""

import mimetypes
import os
import re

from django.conf import settings
from django.http import FileResponse, Http404, HttpResponse
from django.utils._os import safe_join

_RANGE = re.compile(r"bytes=(\d*)-(\d*)$")


def serve_media(request, path: str):
    """Return the file under MEDIA_ROOT, honouring a single byte range."""
    try:
        full = safe_join(str(settings.MEDIA_ROOT), path)
    except Exception as exc:
        raise Http404("No such file.") from exc
    if not os.path.isfile(full):
        raise Http404("No such file.")
    size = os.path.getsize(full)
    content_type = mimetypes.guess_type(full)[0] or "application/octet-stream"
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
            return resp
        with open(full, "rb") as fh:
            fh.seek(start)
            body = fh.read(end - start + 1)
        resp = HttpResponse(body, status=206, content_type=content_type)
        resp["Content-Range"] = f"bytes {start}-{end}/{size}"
    else:
        resp = FileResponse(open(full, "rb"), content_type=content_type)  # noqa: SIM115 (FileResponse closes it)
        resp["Content-Length"] = str(size)
    resp["Accept-Ranges"] = "bytes"
    resp["Cache-Control"] = "private, max-age=3600"
    return resp
