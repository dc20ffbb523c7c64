"""REST endpoints of annotation work: lease the next pair, submit a judgement. Annotators only."""

from django.core.files.storage import default_storage
from django.shortcuts import get_object_or_404
from drf_spectacular.utils import OpenApiResponse, extend_schema, inline_serializer
from rest_framework import serializers, status
from rest_framework.permissions import IsAuthenticated
from rest_framework.response import Response
from rest_framework.views import APIView

from annotation.models import Project
from annotation.services.assignment import SCREEN_CHOICES, judgement_submit, pair_next_for

ERROR = inline_serializer("Error", {"detail": serializers.CharField(), "code": serializers.CharField()})


class ClipMediaSerializer(serializers.Serializer):
    """Opaque media URLs of one side of a pair."""

    video = serializers.CharField()
    poster = serializers.CharField()


class PairNextApi(APIView):
    """Lease the next pair to compare (an annotator admitted to the project and qualified)."""

    permission_classes = [IsAuthenticated]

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
            403: OpenApiResponse(ERROR, description="Not admitted, not qualified, paused or removed."),
        },
        tags=["annotation"],
    )
    def post(self, request, project_id: int):
        project = get_object_or_404(Project, pk=project_id)
        lease = pair_next_for(annotator=request.user, project=project)
        if lease is None:
            return Response(status=status.HTTP_204_NO_CONTENT)
        url = default_storage.url
        body = {
            "assignment": lease.token,
            "expires_at": lease.expires_at,
            "left": {"video": url(lease.left_video), "poster": url(lease.left_poster)},
            "right": {"video": url(lease.right_video), "poster": url(lease.right_poster)},
            "fps": lease.fps,
            "duration_s": lease.duration_s,
            "n_frames": lease.n_frames,
        }
        return Response(self.OutputSerializer(body).data)


class JudgementSubmitApi(APIView):
    """Answer a leased pair in screen terms; a repeated client_id is a no-op."""

    permission_classes = [IsAuthenticated]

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
            200: OpenApiResponse(OutputSerializer, description="The same client_id was submitted before: nothing changed."),
            400: OpenApiResponse(ERROR, description="Bad choice or ids."),
            403: OpenApiResponse(ERROR, description="Not your lease, or you may not work on this project."),
            409: OpenApiResponse(ERROR, description="Already answered, or the lease expired and the pair is full."),
        },
        tags=["annotation"],
    )
    def post(self, request):
        data = self.InputSerializer(data=request.data)
        data.is_valid(raise_exception=True)
        result = judgement_submit(
            annotator=request.user,
            assignment_token=data.validated_data["assignment"],
            choice=data.validated_data["choice"],
            client_id=data.validated_data["client_id"],
            decision_ms=data.validated_data.get("decision_ms"),
        )
        if result.created:
            return Response({"status": "stored"}, status=status.HTTP_201_CREATED)
        return Response({"status": "duplicate"}, status=status.HTTP_200_OK)
