"""Base classes of the ML engineers' API: token or session auth, uniform errors, pagination, downloads."""

from django.db.models import QuerySet
from django.shortcuts import get_object_or_404
from django.urls import reverse
from drf_spectacular.utils import OpenApiResponse
from rest_framework.authentication import SessionAuthentication
from rest_framework.pagination import LimitOffsetPagination
from rest_framework.response import Response
from rest_framework.views import APIView

from annotation.access.drf import MlRead, TokenAuthentication, TokenRateThrottle
from annotation.access.tenancy import scope_to_projects
from annotation.core.http import uniform_exception_handler
from annotation.models import Project

READ_ERRORS = (401, 403, 404, 429)


class MlPagination(LimitOffsetPagination):
    """?limit= (default 100, at most 1000) and ?offset=; the body has count, next, previous, results."""

    default_limit = 100
    max_limit = 1000


class MlApi(APIView):
    """Base of the ML endpoints: token or session auth, PM/ML-engineer roles, per-token throttle, one error body."""

    authentication_classes = [TokenAuthentication, SessionAuthentication]
    permission_classes = [MlRead]
    throttle_classes = [TokenRateThrottle]

    def get_exception_handler(self):
        return uniform_exception_handler


class MlListApi(MlApi):
    """An ML endpoint that returns one page of a list."""

    pagination_class = MlPagination

    def paginate(self, queryset, to_data) -> Response:
        """One page of queryset, each page's rows turned into data by to_data(list_of_rows)."""
        paginator = self.pagination_class()
        page = paginator.paginate_queryset(queryset, self.request, view=self)
        return paginator.get_paginated_response(to_data(page))


def _scoped(request, queryset: QuerySet, *, field: str = "project") -> QuerySet:
    """queryset narrowed to the caller's projects (and their token's list): others answer 404, like missing rows."""
    return scope_to_projects(queryset, user=request.user, token=request.auth, field=field)


def _project(request, project_id: int) -> Project:
    """A project of the caller's (PM or ML engineer, within their token's list), else 404."""
    return get_object_or_404(_scoped(request, Project.objects.all(), field="pk"), pk=project_id)


def _clip_file_url(request, clip, file: str) -> str | None:
    """The absolute URL of a clip's file on the ML API's checked download endpoint (nothing under /media/ is public)."""
    if not getattr(clip, file).name:
        return None
    return request.build_absolute_uri(reverse("api-clip-file", args=[clip.pk, file]))


#: The answer of a download endpoint when media live on an object store (docs/adr/0030-object-storage.md).
PRESIGNED_REDIRECT = {
    302: OpenApiResponse(
        description="On object storage: a redirect to a presigned URL of the file, valid for a short time "
        "(CLIPWISE_MEDIA_URL_EXPIRY_S). Follow it without the Authorization header; X-Checksum-SHA256, "
        "where the endpoint sends one, is on this answer."
    )
}


class DownloadApi(MlApi):
    """An endpoint that streams a file; its errors are JSON whatever the Accept header."""

    def perform_content_negotiation(self, request, force=False):
        return super().perform_content_negotiation(request, force=True)
