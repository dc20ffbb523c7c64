"""ML API: segments and clips."""

from django.shortcuts import get_object_or_404
from drf_spectacular.types import OpenApiTypes
from drf_spectacular.utils import OpenApiResponse, extend_schema
from rest_framework import serializers
from rest_framework.response import Response

from annotation.api.base import (
    PRESIGNED_REDIRECT,
    READ_ERRORS,
    DownloadApi,
    MlApi,
    MlListApi,
    _clip_file_url,
    _project,
    _scoped,
)
from annotation.core.errors import NotFound
from annotation.core.http import error_responses
from annotation.media.delivery import send_download
from annotation.media.selectors import segments_of
from annotation.models import Clip, Segment

# --- segments and clips ---------------------------------------------------------------


class ClipSerializer(serializers.Serializer):
    """A segment's rendered media (absolute URLs of the checked download endpoint once ready)."""

    id = serializers.IntegerField()
    segment = serializers.IntegerField()
    status = serializers.ChoiceField(choices=Clip.Status.choices)
    video = serializers.URLField(allow_null=True, help_text="H.264 MP4.")
    poster = serializers.URLField(allow_null=True, help_text="First-frame image.")
    frames = serializers.URLField(allow_null=True, help_text=".npy uint8 (N, 96, 96, 3) frames for vision models.")
    fps = serializers.IntegerField(allow_null=True)
    n_frames = serializers.IntegerField(allow_null=True)
    duration_s = serializers.FloatField(allow_null=True)
    error = serializers.CharField(allow_blank=True)


class SegmentSerializer(serializers.Serializer):
    """A window of a trajectory, with its clip."""

    id = serializers.IntegerField()
    project = serializers.IntegerField()
    trajectory = serializers.IntegerField()
    start = serializers.IntegerField()
    length = serializers.IntegerField()
    true_return = serializers.FloatField(allow_null=True)
    success = serializers.BooleanField(allow_null=True)
    clip = ClipSerializer(allow_null=True)


def _clip_data(request, clip: Clip) -> dict:
    return {
        "id": clip.pk,
        "segment": clip.segment_id,
        "status": clip.status,
        "video": _clip_file_url(request, clip, "video"),
        "poster": _clip_file_url(request, clip, "poster"),
        "frames": _clip_file_url(request, clip, "frames"),
        "fps": clip.fps,
        "n_frames": clip.n_frames,
        "duration_s": clip.duration_s,
        "error": clip.error,
    }


def _segment_data(request, segment: Segment) -> dict:
    clip = getattr(segment, "clip", None)
    return {
        "id": segment.pk,
        "project": segment.project_id,
        "trajectory": segment.trajectory_id,
        "start": segment.start,
        "length": segment.length,
        "true_return": segment.true_return,
        "success": segment.success,
        "clip": _clip_data(request, clip) if clip else None,
    }


class SegmentListApi(MlListApi):
    """A project's segments with clip status and media links (PM or ML engineer; read scope)."""

    class FilterSerializer(serializers.Serializer):
        trajectory = serializers.IntegerField(required=False, min_value=1)
        clip_status = serializers.ChoiceField(choices=Clip.Status.choices, required=False)

    @extend_schema(
        parameters=[FilterSerializer],
        responses={200: SegmentSerializer(many=True), **error_responses(400, *READ_ERRORS)},
        tags=["segments"],
    )
    def get(self, request, project_id: int):
        project = _project(request, project_id)
        f = self.FilterSerializer(data=request.query_params.dict())
        f.is_valid(raise_exception=True)
        qs = segments_of(
            project=project,
            trajectory_id=f.validated_data.get("trajectory"),
            clip_status=f.validated_data.get("clip_status"),
        )
        return self.paginate(
            qs, lambda rows: SegmentSerializer([_segment_data(request, s) for s in rows], many=True).data
        )


class SegmentDetailApi(MlApi):
    """One segment with its clip (PM or ML engineer; read scope)."""

    @extend_schema(responses={200: SegmentSerializer, **error_responses(*READ_ERRORS)}, tags=["segments"])
    def get(self, request, segment_id: int):
        segment = get_object_or_404(_scoped(request, Segment.objects.select_related("clip")), pk=segment_id)
        return Response(SegmentSerializer(_segment_data(request, segment)).data)


class ClipDetailApi(MlApi):
    """One clip: status, error, media links (PM or ML engineer; read scope)."""

    @extend_schema(responses={200: ClipSerializer, **error_responses(*READ_ERRORS)}, tags=["segments"])
    def get(self, request, clip_id: int):
        clip = get_object_or_404(_scoped(request, Clip.objects.all(), field="segment__project"), pk=clip_id)
        return Response(ClipSerializer(_clip_data(request, clip)).data)


#: The files of a clip the ML API sends, with their content types.
CLIP_FILES = {"video": "video/mp4", "poster": "image/jpeg", "frames": "application/octet-stream"}
_EXTENSIONS = {"video": "mp4", "poster": "jpg", "frames": "npy"}


class ClipFileApi(DownloadApi):
    """Download one file of a ready clip: video (MP4), poster (JPEG) or frames (.npy) (PM or ML engineer; read scope)."""

    @extend_schema(
        responses={
            (200, "application/octet-stream"): OpenApiResponse(OpenApiTypes.BINARY, description="The file."),
            **PRESIGNED_REDIRECT,
            **error_responses(*READ_ERRORS),
        },
        operation_id="clips_file_retrieve",
        tags=["segments"],
    )
    def get(self, request, clip_id: int, file: str):
        clip = get_object_or_404(
            _scoped(request, Clip.objects.all(), field="segment__project"), pk=clip_id, status=Clip.Status.READY
        )
        name = getattr(clip, file).name if file in CLIP_FILES else ""
        if not name:
            raise NotFound(f"A clip has no file {file!r}; ask for one of {', '.join(CLIP_FILES)}.", code="no_such_file")
        return send_download(name, filename=f"clip-{clip.pk}-{file}.{_EXTENSIONS[file]}", content_type=CLIP_FILES[file])
