"""Media that only the right person can fetch: a presentation's signed URLs, and a PM's clip view.

``/m/<token>``: one file (video or poster) of one side of a lease or a qualification item
(annotation.media.presentations makes the token). It is sent only to the signed-in user the
token names, while the lease is live (or the test item is served and unanswered in an open
attempt) and they are still admitted. Anything else is a 404 that says nothing about why, so a
refused URL looks like one that never existed.

``/projects/<pk>/clips/<clip_id>/<file>``: a clip's video or poster for project managers (the
project page, the admin previews).
"""

from django.http import Http404, HttpRequest, HttpResponse
from django.shortcuts import get_object_or_404
from django.views.decorators.http import require_safe

from annotation.access.tenancy import scope_to_projects
from annotation.media.delivery import send_media
from annotation.media.presentations import FILES, ITEM, LEASE, lease_media_name, media_grant_read
from annotation.models import Clip
from frontend.permissions import pm_or_ml_required
from qualification.selectors import item_media_name

#: The one Content-Type of each kind of file.
CONTENT_TYPES = {"video": "video/mp4", "poster": "image/jpeg"}


@require_safe
def presented_media(request: HttpRequest, token: str) -> HttpResponse:
    """Send one file of a presentation to the user holding it; 404 for anyone and anything else."""
    grant = media_grant_read(token)
    user = request.user
    if grant is None or not user.is_authenticated or grant.user_id != user.pk:
        raise Http404("No such file.")
    if grant.kind == LEASE:
        name = lease_media_name(grant=grant, user=user)
    elif grant.kind == ITEM:
        name = item_media_name(grant=grant, user=user)
    else:  # pragma: no cover - media_grant_read accepts only these kinds
        name = None
    if not name:
        raise Http404("No such file.")
    return send_media(request, name, content_type=CONTENT_TYPES[FILES[grant.file]])


@require_safe
@pm_or_ml_required
def pm_clip_media(request: HttpRequest, pk: int, clip_id: int, file: str) -> HttpResponse:
    """A clip's video or poster, for project managers and ML engineers (the project and Loop pages)."""
    if file not in CONTENT_TYPES:
        raise Http404("No such file.")
    clip = get_object_or_404(
        scope_to_projects(Clip.objects.all(), user=request.user, field="segment__project"),
        pk=clip_id,
        segment__project_id=pk,
        status=Clip.Status.READY,
    )
    return send_media(request, getattr(clip, file).name, content_type=CONTENT_TYPES[file], may_redirect=True)
