"""REST plumbing shared by every API: the uniform error body and handler, and the schema class.

Every API answer that is an error is JSON with the uniform body, a 500 included: an exception
no handler knows is logged with its traceback and answered {"detail", "code": "server_error"}
(``unexpected_error_response`` inside DRF views, ``server_error`` as Django's handler500 and
``bad_request`` as its handler400 for the paths under /api/).
"""

import logging

from django.core.exceptions import PermissionDenied as DjangoPermissionDenied
from django.http import Http404, HttpRequest, HttpResponse, JsonResponse
from django.views import defaults
from drf_spectacular.openapi import AutoSchema
from drf_spectacular.utils import OpenApiResponse
from rest_framework import exceptions, serializers
from rest_framework.response import Response
from rest_framework.views import exception_handler as drf_exception_handler
from rest_framework.views import set_rollback

from annotation.core.errors import ClipwiseError, QuotaExceeded

logger = logging.getLogger(__name__)

#: The body of every API 500: it says what to do and names nothing of the server.
SERVER_ERROR_BODY = {
    "detail": "Something went wrong on the server; the error was logged. Try again, "
    "and tell the site's administrator if it keeps happening.",
    "code": "server_error",
}
#: Paths whose Django-level errors are answered as JSON.
API_PREFIX = "/api/"


def unexpected_error_response(exc: BaseException, context) -> Response:
    """A 500 with the uniform body for an exception no handler knows; logged with its traceback."""
    request = (context or {}).get("request")
    logger.error(
        "unexpected error in %s %s", getattr(request, "method", "?"), getattr(request, "path", "?"), exc_info=exc
    )
    set_rollback()
    return Response(dict(SERVER_ERROR_BODY), status=500)


def server_error(request: HttpRequest) -> HttpResponse:
    """Django's handler500: the uniform JSON body under /api/, Django's own page elsewhere."""
    if request.path.startswith(API_PREFIX):
        return JsonResponse(SERVER_ERROR_BODY, status=500)
    return defaults.server_error(request)


def bad_request(request: HttpRequest, exception: Exception) -> HttpResponse:
    """Django's handler400 (a suspicious or oversized request): JSON under /api/, Django's page elsewhere."""
    if request.path.startswith(API_PREFIX):
        return JsonResponse(
            {"detail": "The request was refused as malformed or too large.", "code": "bad_request"}, status=400
        )
    return defaults.bad_request(request, exception)


def exception_handler(exc, context):
    """Turn a ClipwiseError into a JSON error a client can show: {"detail", "code", "field"}."""
    if isinstance(exc, ClipwiseError):
        return Response(error_body(exc), status=exc.status_code, headers=error_headers(exc))
    response = drf_exception_handler(exc, context)
    if response is None:
        return unexpected_error_response(exc, context)
    return response


def error_body(exc: ClipwiseError) -> dict:
    """The uniform body of a refusal: {"detail", "code"}, "field" when one is at fault, "quota" for a quota."""
    body = {"detail": exc.message, "code": exc.code}
    if exc.field:
        body["field"] = exc.field
    if isinstance(exc, QuotaExceeded):
        body["quota"] = dict(exc.quota)
    return body


def error_headers(exc: ClipwiseError) -> dict[str, str]:
    """Headers of a refusal: Retry-After when the caller should wait for queued work to drain."""
    retry_after = getattr(exc, "retry_after", None)
    return {"Retry-After": str(retry_after)} if retry_after else {}


def _first_error(detail, path: str = "") -> tuple[str, str, str]:
    """The first (field path, message, code) of a DRF ValidationError's nested detail."""
    if isinstance(detail, dict):
        for key, value in detail.items():
            sub = key if key == "non_field_errors" or not path else f"{path}.{key}"
            return _first_error(value, sub if key != "non_field_errors" else path)
    if isinstance(detail, list) and detail:
        return _first_error(detail[0], path)
    return path, str(detail), getattr(detail, "code", "invalid") or "invalid"


def uniform_exception_handler(exc, context):
    """Every error as {"detail", "code", "field"}: the ML API's one error body (validation errors included)."""
    if isinstance(exc, ClipwiseError):
        return exception_handler(exc, context)
    if isinstance(exc, Http404):
        exc = exceptions.NotFound()
    elif isinstance(exc, DjangoPermissionDenied):
        exc = exceptions.PermissionDenied()
    response = drf_exception_handler(exc, context)
    if response is None:
        return unexpected_error_response(exc, context)
    if isinstance(exc, exceptions.ValidationError):
        field, message, code = _first_error(exc.detail)
        body = {"detail": f"{field}: {message}" if field else message, "code": code}
        if field:
            body["field"] = field
    else:
        codes = exc.get_codes() if isinstance(exc, exceptions.APIException) else "error"
        body = {"detail": str(getattr(exc, "detail", exc)), "code": codes if isinstance(codes, str) else "error"}
    response.data = body
    return response


class QuotaSerializer(serializers.Serializer):
    """Which quota a refused request would have gone over, and by how much."""

    name = serializers.CharField(help_text="The project setting, e.g. max_segments_per_upload.")
    limit = serializers.IntegerField(help_text="Its value: the most the project allows.")
    requested = serializers.IntegerField(help_text="What this request asked for.")
    in_use = serializers.IntegerField(
        allow_null=True, help_text="What the project holds already (null for a per-upload limit)."
    )
    unit = serializers.CharField(help_text="What the numbers count: bytes, segments or frames.")

    class Meta:
        ref_name = "ApiQuota"


class ErrorSerializer(serializers.Serializer):
    """The error body of every ML API refusal."""

    detail = serializers.CharField(help_text="What is wrong and what to do, for a person.")
    code = serializers.CharField(
        help_text="A stable machine-readable code, e.g. not_found, throttled, invalid_trajectory."
    )
    field = serializers.CharField(required=False, help_text="The input field at fault, when there is one.")
    quota = QuotaSerializer(required=False, help_text="The limit that was reached (code quota_exceeded only).")

    class Meta:
        ref_name = "ApiError"


def error_responses(*codes: int, **descriptions: str) -> dict[int, OpenApiResponse]:
    """Schema responses for the given error status codes, with default or given descriptions (key e400=...)."""
    defaults = {
        400: "Invalid input; `field` names the input at fault.",
        401: "No credentials, or an unknown, revoked or expired token.",
        403: "Authenticated, but this role or token scope may not do this.",
        404: "No such object.",
        409: "The object is not in a state that allows this (e.g. not ready yet).",
        413: "Too large for the project's quota by itself (code quota_exceeded; `quota` names the limit).",
        422: "The project's total would go over its quota (code quota_exceeded; `quota` names the limit).",
        429: "Too many requests for this token; retry after the Retry-After header's seconds.",
    }
    return {c: OpenApiResponse(ErrorSerializer, description=descriptions.get(f"e{c}", defaults[c])) for c in codes}


class ClipwiseAutoSchema(AutoSchema):
    """drf-spectacular schema that names a view's nested serializers after the view (PairNextOutput)."""

    def get_serializer_name(self, serializer, direction) -> str:
        """`FooApi.OutputSerializer` becomes `FooOutput`, so the nested classes of two views never collide."""
        qualname = serializer.__class__.__qualname__
        if "." in qualname:
            outer, _, inner = qualname.rpartition(".")
            return outer.replace(".", "").removesuffix("Api") + inner
        return super().get_serializer_name(serializer, direction)
