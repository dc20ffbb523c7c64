"""REST plumbing shared by every app: application errors become 4xx responses with their message."""

from rest_framework.response import Response
from rest_framework.views import exception_handler as drf_exception_handler

from annotation.errors import ClipwiseError


def exception_handler(exc, context):
    """Turn a ClipwiseError into a JSON error a client can show: {"detail", "code", "field"}."""
    if isinstance(exc, ClipwiseError):
        body = {"detail": exc.message, "code": exc.code}
        if exc.field:
            body["field"] = exc.field
        return Response(body, status=exc.status_code)
    return drf_exception_handler(exc, context)
