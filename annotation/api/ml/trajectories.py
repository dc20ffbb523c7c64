"""ML API: trajectory upload and detail."""

from django.shortcuts import get_object_or_404
from drf_spectacular.utils import extend_schema
from rest_framework import serializers, status
from rest_framework.parsers import FormParser, MultiPartParser
from rest_framework.response import Response

from annotation.access.drf import MlWrite
from annotation.api.base import READ_ERRORS, MlApi, _project, _scoped
from annotation.api.ml.projects import ClipCountsSerializer
from annotation.core.errors import ClipwiseError
from annotation.core.http import error_responses
from annotation.media.selectors import clip_counts, trajectory_render_status
from annotation.media.trajectories import (
    METADATA_MAX_BYTES,
    METADATA_MAX_DEPTH,
    TRAINING_STEP_MAX,
    trajectory_create_from_upload,
    trajectory_metadata_check,
)
from annotation.models import Trajectory


class TrajectorySerializer(serializers.Serializer):
    """A stored trajectory, its segments and how far their clips are."""

    id = serializers.IntegerField()
    project = serializers.IntegerField()
    source = serializers.CharField()
    length = serializers.IntegerField()
    sha256 = serializers.CharField()
    policy_name = serializers.CharField()
    training_step = serializers.IntegerField(allow_null=True)
    true_return = serializers.FloatField(allow_null=True)
    segments = serializers.ListField(child=serializers.IntegerField(), help_text="Segment ids, in time order.")
    status = serializers.ChoiceField(
        choices=["rendering", "ready", "failed"],
        help_text="rendering: clips pending; ready: all clips ready; failed: some failed.",
    )
    clips = ClipCountsSerializer()
    created_at = serializers.DateTimeField()


def _trajectory_data(trajectory: Trajectory) -> dict:
    counts = clip_counts(trajectory=trajectory)
    return {
        "id": trajectory.pk,
        "project": trajectory.project_id,
        "source": trajectory.source,
        "length": trajectory.length,
        "sha256": trajectory.sha256,
        "policy_name": trajectory.policy_name,
        "training_step": trajectory.training_step,
        "true_return": trajectory.true_return,
        "segments": list(trajectory.segments.order_by("start").values_list("pk", flat=True)),
        "status": trajectory_render_status(counts),
        "clips": counts,
        "created_at": trajectory.created_at,
    }


class MetadataField(serializers.JSONField):
    """The metadata form field: a JSON object sent as a string; nesting too deep for the parser is a 400."""

    def to_internal_value(self, data):
        try:
            return super().to_internal_value(data)
        except RecursionError:
            raise serializers.ValidationError(
                f"nests deeper than {METADATA_MAX_DEPTH} levels; flatten it.", code="invalid"
            ) from None


class TrajectoryUploadedSerializer(TrajectorySerializer):
    """The stored trajectory, with the plausibility warnings the uploader accepted."""

    warnings = serializers.ListField(
        child=serializers.CharField(),
        help_text="What looked implausible in the states (joints far outside their limits, a body height the "
        "robot never reaches), accepted with accept_warnings; empty when nothing did.",
    )


class TrajectoryUploadApi(MlApi):
    """Upload a trajectory .npz from an RL run (PM or ML engineer; write scope); it is cut and rendered."""

    permission_classes = [MlWrite]
    parser_classes = [MultiPartParser, FormParser]

    class InputSerializer(serializers.Serializer):
        file = serializers.FileField(
            help_text="qpos (T,nq), qvel (T,nv), observations (T,obs_dim), actions (T,act_dim); rewards, successes (T,) optional."
        )
        source = serializers.ChoiceField(choices=Trajectory.Source.choices, default=Trajectory.Source.POLICY)
        policy_name = serializers.CharField(max_length=200, required=False, default="", allow_blank=True)
        training_step = serializers.IntegerField(
            required=False, allow_null=True, min_value=0, max_value=TRAINING_STEP_MAX
        )
        metadata = MetadataField(
            required=False,
            binary=True,
            help_text=f"A JSON object, sent as a string: at most {METADATA_MAX_DEPTH} levels deep and "
            f"{METADATA_MAX_BYTES // 1024} KiB, no NUL characters or lone surrogates.",
        )
        accept_warnings = serializers.BooleanField(
            default=False,
            help_text="Store the trajectory even if its states look implausible; without it such an upload is "
            "refused with code implausible_states and the warnings in detail.",
        )

        def validate_metadata(self, value):
            try:
                return trajectory_metadata_check(value)
            except ClipwiseError as exc:
                raise serializers.ValidationError(exc.message.removeprefix("metadata "), code=exc.code) from None

    @extend_schema(
        request={"multipart/form-data": InputSerializer},
        responses={
            201: TrajectoryUploadedSerializer,
            **error_responses(
                400,
                401,
                403,
                404,
                413,
                422,
                429,
                e400="The file was refused (field names the array or 'file'), a duplicate, or its states look "
                "implausible (code implausible_states: send accept_warnings=true to store it anyway).",
                e413="The file is larger than the project's max_upload_mib, or would make more segments than its "
                "max_segments_per_upload (code quota_exceeded; `quota` names the limit). Nothing was stored.",
                e422="The project would hold more segments than its max_segments (code quota_exceeded). "
                "Nothing was stored.",
                e429="Too many requests for this token (code throttled), or the project's clips waiting for "
                "rendering would go over its max_render_frames_queued (code quota_exceeded): retry after the "
                "Retry-After header's seconds. Nothing was stored.",
            ),
        },
        tags=["trajectories"],
    )
    def post(self, request, project_id: int):
        project = _project(request, project_id)
        data = self.InputSerializer(data=request.data)
        data.is_valid(raise_exception=True)
        trajectory = trajectory_create_from_upload(
            project=project,
            fileobj=data.validated_data["file"],
            source=data.validated_data["source"],
            policy_name=data.validated_data["policy_name"],
            training_step=data.validated_data.get("training_step"),
            metadata=data.validated_data.get("metadata") or {},
            user=request.user,
            accept_warnings=data.validated_data["accept_warnings"],
        )
        body = {**_trajectory_data(trajectory), "warnings": trajectory.warnings}
        return Response(TrajectoryUploadedSerializer(body).data, status=status.HTTP_201_CREATED)


class TrajectoryDetailApi(MlApi):
    """A trajectory's segments and its clips' render status (PM or ML engineer; read scope)."""

    @extend_schema(responses={200: TrajectorySerializer, **error_responses(*READ_ERRORS)}, tags=["trajectories"])
    def get(self, request, trajectory_id: int):
        trajectory = get_object_or_404(_scoped(request, Trajectory.objects.all()), pk=trajectory_id)
        return Response(TrajectorySerializer(_trajectory_data(trajectory)).data)
