"""Serves media files with HTTP Range support, so browsers can seek and loop clips.

In production nginx serves /media/ itself (deploy/nginx/clipwise.conf, with the same rule);
this view is for the demo and the tests. Only rendered clip media (clips/: video, poster, frames)
is sent inline, with its own type; every other file (an uploaded MJCF model, a trajectory) is
sent as an attachment of type application/octet-stream, so no upload is ever shown as a page
of this site.
"""

import mimetypes
import os
import re

from django.conf import settings
from django.http import FileResponse, Http404, HttpResponse
from django.utils._os import safe_join

_RANGE = re.compile(r"bytes=(\d*)-(\d*)$")
#: The extensions of rendered clip media, the only files sent inline.
_INLINE_CLIP_SUFFIXES = (".mp4", ".jpg", ".npy")


def serve_media(request, path: str):
    """Return the file under MEDIA_ROOT, honouring a single byte range."""
    try:
        full = safe_join(str(settings.MEDIA_ROOT), path)
    except Exception as exc:
        raise Http404("No such file.") from exc
    if not os.path.isfile(full):
        raise Http404("No such file.")
    size = os.path.getsize(full)
    inline = path.startswith("clips/") and path.endswith(_INLINE_CLIP_SUFFIXES)
    content_type = (mimetypes.guess_type(full)[0] if inline else None) or "application/octet-stream"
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
    if not inline:
        resp["Content-Disposition"] = f'attachment; filename="{os.path.basename(full)}"'
    resp["X-Content-Type-Options"] = "nosniff"
    resp["Accept-Ranges"] = "bytes"
    resp["Cache-Control"] = "private, max-age=3600"
    return resp
