"""REST endpoints of annotation work: lease the next pair, submit a judgement, give leases back. Annotators only.

The first two endpoints are the hot path of annotation (one of each per comparison, every
annotator). They are DRF views, and their serializers describe the bodies for the OpenAPI
schema; at run time a POST takes a shorter road (AnnotationApi.dispatch) with the same
contract: signed in by session, CSRF checked, a JSON body, the uniform error body
{"detail", "code", "field"}. The views build and read plain dicts, because judgement_submit
validates every field itself, and DRF's serializer machinery, request wrapping, content
negotiation and renderer were a large share of the request's CPU time in a profile of the two
endpoints (bench/RESULTS.md#annotate_load, docs/adr/0006-lean-post-dispatch.md).
"""

import json

from django.http import HttpResponse
from drf_spectacular.utils import OpenApiResponse, extend_schema
from rest_framework import exceptions, serializers, status
from rest_framework.authentication import SessionAuthentication
from rest_framework.parsers import JSONParser
from rest_framework.permissions import IsAuthenticated
from rest_framework.renderers import JSONRenderer
from rest_framework.request import Request
from rest_framework.response import Response
from rest_framework.views import APIView

from annotation.core.errors import ClipwiseError
from annotation.core.http import ErrorSerializer, uniform_exception_handler
from annotation.labeling.judging import judgement_submit
from annotation.labeling.leasing import leases_release, pair_next_for
from annotation.labeling.rules import SCREEN_CHOICES
from annotation.media.presentations import LEASE, presentation_urls


class AnnotationApi(APIView):
    """An annotator's endpoint: signed in (session), errors as {"detail", "code", "field"}.

    A POST is dispatched without DRF's Request, negotiation and renderer, doing what DRF
    would for this configuration, in its order: a signed-out caller gets 403
    not_authenticated, a signed-in one without a valid CSRF token 403 "CSRF Failed: ...";
    a body that is not JSON is 415 (another media type) or 400 parse_error; errors are
    rendered by uniform_exception_handler. Handlers read the body with self.body(request)
    and return a DRF Response, whose data is written out as JSON. Other methods take DRF's
    own dispatch (405, OPTIONS).
    """

    permission_classes = [IsAuthenticated]
    # JSON only: no content negotiation over the browsable API on the hot path.
    parser_classes = [JSONParser]
    renderer_classes = [JSONRenderer]

    def get_exception_handler(self):
        return uniform_exception_handler

    def dispatch(self, request, *args, **kwargs):
        if request.method != "POST":
            return super().dispatch(request, *args, **kwargs)
        self.args, self.kwargs, self.request = args, kwargs, request
        try:
            if not request.user.is_authenticated:
                raise exceptions.NotAuthenticated()
            SessionAuthentication().enforce_csrf(request)  # raises PermissionDenied("CSRF Failed: ...")
            response = self.post(request, *args, **kwargs)
        except Exception as exc:  # noqa: BLE001 - what the handler does not know is re-raised below
            if isinstance(exc, exceptions.NotAuthenticated):
                exc.status_code = status.HTTP_403_FORBIDDEN  # as DRF does for session authentication
            response = uniform_exception_handler(
                exc, {"view": self, "args": args, "kwargs": kwargs, "request": request}
            )
            if response is None:
                raise
        return _json_response(response)

    def body(self, request):
        """The request's JSON body ({} when empty), or a 415/400 the uniform handler renders."""
        if isinstance(request, Request):
            return request.data  # DRF's own dispatch
        if not request.body:
            return {}
        if request.content_type != "application/json":
            raise exceptions.UnsupportedMediaType(request.content_type)
        try:
            return json.loads(request.body)
        except ValueError as exc:
            raise exceptions.ParseError(f"JSON parse error - {exc}") from None


def _json_response(response: Response) -> HttpResponse:
    """A DRF Response's status, headers and data as a plain JSON HttpResponse."""
    if response.data is None:
        out = HttpResponse(status=response.status_code)
    else:
        out = HttpResponse(
            json.dumps(response.data, ensure_ascii=False, separators=(",", ":")),
            content_type="application/json",
            status=response.status_code,
        )
    for header, value in response.items():
        if header.lower() != "content-type":
            out[header] = value
    return out


class ClipMediaSerializer(serializers.Serializer):
    """Media URLs of one side of a pair: opaque, for this lease and this annotator only, until the lease ends."""

    video = serializers.CharField()
    poster = serializers.CharField()


class PairNextApi(AnnotationApi):
    """Lease the next pair to compare (an annotator admitted to the project and qualified)."""

    class OutputSerializer(serializers.Serializer):
        assignment = serializers.UUIDField()
        expires_at = serializers.DateTimeField()
        left = ClipMediaSerializer()
        right = ClipMediaSerializer()
        fps = serializers.IntegerField()
        duration_s = serializers.FloatField()
        n_frames = serializers.IntegerField()

    @extend_schema(
        request=None,
        responses={
            200: OutputSerializer,
            204: OpenApiResponse(description="No pair is waiting for this annotator right now."),
            403: OpenApiResponse(ErrorSerializer, description="Not qualified, paused or removed."),
            404: OpenApiResponse(
                ErrorSerializer,
                description="not_admitted: not on this project, or no such project (the two read the same).",
            ),
            409: OpenApiResponse(
                ErrorSerializer,
                description="too_many_leases: the annotator already holds the project's max_live_leases unanswered "
                "pairs; answer or leave one first.",
            ),
        },
        tags=["annotation"],
    )
    def post(self, request, project_id: int):
        lease = pair_next_for(annotator=request.user, project=project_id)
        if lease is None:
            return Response(status=status.HTTP_204_NO_CONTENT)
        # Opaque URLs of this presentation only: they open for this user while this lease is live.
        media = presentation_urls(kind=LEASE, holder=lease.token, user_id=request.user.pk, expires_at=lease.expires_at)
        body = {
            "assignment": str(lease.token),
            "expires_at": lease.expires_at.isoformat().replace("+00:00", "Z"),
            "left": media["left"],
            "right": media["right"],
            "fps": lease.fps,
            "duration_s": lease.duration_s,
            "n_frames": lease.n_frames,
        }
        return Response(body)


class JudgementSubmitApi(AnnotationApi):
    """Answer a leased pair in screen terms; a client_id repeated on the same lease is a no-op."""

    class InputSerializer(serializers.Serializer):
        assignment = serializers.UUIDField()
        choice = serializers.ChoiceField(choices=SCREEN_CHOICES)
        client_id = serializers.UUIDField()
        decision_ms = serializers.IntegerField(min_value=0, max_value=24 * 3600 * 1000, required=False, allow_null=True)

    class OutputSerializer(serializers.Serializer):
        status = serializers.ChoiceField(choices=["stored", "duplicate"])

    @extend_schema(
        request=InputSerializer,
        responses={
            201: OutputSerializer,
            200: OpenApiResponse(
                OutputSerializer, description="The same client_id was submitted before for this lease: nothing changed."
            ),
            400: OpenApiResponse(ErrorSerializer, description="Bad choice or ids."),
            403: OpenApiResponse(ErrorSerializer, description="Not your lease, or you may not work on this project."),
            409: OpenApiResponse(
                ErrorSerializer,
                description="already_answered; lease_expired (the pair has all its votes, or its remaining votes are "
                "held by other annotators); client_id_reused (the client_id was used for another lease); "
                "answered_too_early (the project requires watching and the clips have not played through once).",
            ),
        },
        tags=["annotation"],
    )
    def post(self, request):
        data = self.body(request)
        if not isinstance(data, dict):
            raise ClipwiseError("Send a JSON object with assignment, choice and client_id.", code="bad_body")
        for field in ("assignment", "choice", "client_id"):
            if data.get(field) in (None, ""):
                raise ClipwiseError(f"{field} is required.", field=field, code="required")
        result = judgement_submit(
            annotator=request.user,
            assignment_token=data["assignment"],
            choice=data["choice"],
            client_id=data["client_id"],
            decision_ms=data.get("decision_ms"),
        )
        if result.created:
            return Response({"status": "stored"}, status=status.HTTP_201_CREATED)
        return Response({"status": "duplicate"}, status=status.HTTP_200_OK)


class LeaseReleaseApi(AnnotationApi):
    """Give back leases not answered, e.g. when the annotator leaves the page: their slots are free at once."""

    class InputSerializer(serializers.Serializer):
        assignments = serializers.ListField(child=serializers.UUIDField(), max_length=20)

    class OutputSerializer(serializers.Serializer):
        released = serializers.IntegerField(help_text="Leases given back; answered, expired or others' are skipped.")

    @extend_schema(
        request=InputSerializer,
        responses={
            200: OutputSerializer,
            400: OpenApiResponse(ErrorSerializer, description="Not a list of lease ids."),
        },
        tags=["annotation"],
    )
    def post(self, request):
        data = self.body(request)
        if not isinstance(data, dict) or "assignments" not in data:
            raise ClipwiseError("Send a JSON object with assignments, a list of lease ids.", code="bad_body")
        return Response({"released": leases_release(annotator=request.user, tokens=data["assignments"])})
