"""ML API: dataset exports (list, start, detail, download)."""

from django.shortcuts import get_object_or_404
from drf_spectacular.types import OpenApiTypes
from drf_spectacular.utils import OpenApiResponse, extend_schema
from rest_framework import serializers, status
from rest_framework.parsers import JSONParser
from rest_framework.response import Response

from annotation.api.base import PRESIGNED_REDIRECT, READ_ERRORS, DownloadApi, MlApi, MlListApi, _project, _scoped
from annotation.api.ml.labels import DatasetFilterSerializer
from annotation.core.errors import ClipwiseError
from annotation.core.http import error_responses
from annotation.datasets.exports import export_create, export_filename, export_stored_name
from annotation.datasets.filters import dataset_filters_parse
from annotation.media.delivery import send_download
from annotation.models import DatasetExport

# --- dataset exports ------------------------------------------------------------------


class ExportSerializer(serializers.Serializer):
    """A dataset export: its filters, build status and, once ready, counts, checksum and download link."""

    id = serializers.IntegerField()
    project = serializers.IntegerField()
    version = serializers.IntegerField(help_text="1, 2, 3 … per project; an export never changes once ready.")
    format = serializers.ChoiceField(choices=DatasetExport.Format.choices)
    filters = serializers.DictField(help_text="The normalized filters it was built with.")
    snapshot_at = serializers.DateTimeField(help_text="Preferences created after this are not in it.")
    status = serializers.ChoiceField(choices=DatasetExport.Status.choices)
    progress = serializers.FloatField(help_text="0 to 1.")
    counts = serializers.DictField(help_text="preferences, by_outcome, judgements, annotators, segments.")
    sha256 = serializers.CharField(allow_blank=True, help_text="Of the whole zip.")
    size_bytes = serializers.IntegerField(allow_null=True)
    error = serializers.CharField(allow_blank=True)
    download = serializers.URLField(allow_null=True)
    created_by = serializers.CharField(allow_null=True)
    created_at = serializers.DateTimeField()
    finished_at = serializers.DateTimeField(allow_null=True)


def _export_data(request, export: DatasetExport) -> dict:
    ready = export.status == DatasetExport.Status.READY
    return {
        **{
            f: getattr(export, f)
            for f in ("id", "version", "format", "filters", "snapshot_at", "status", "progress", "counts")
        },
        "project": export.project_id,
        "sha256": export.sha256,
        "size_bytes": export.size_bytes,
        "error": export.error,
        "download": request.build_absolute_uri(f"/api/v1/exports/{export.pk}/download") if ready else None,
        "created_by": export.created_by.username if export.created_by else None,
        "created_at": export.created_at,
        "finished_at": export.finished_at,
    }


class ExportListApi(MlListApi):
    """A project's dataset exports, newest first (PM or ML engineer; read scope)."""

    @extend_schema(responses={200: ExportSerializer(many=True), **error_responses(*READ_ERRORS)}, tags=["datasets"])
    def get(self, request, project_id: int):
        project = _project(request, project_id)
        qs = DatasetExport.objects.filter(project=project).select_related("created_by").order_by("-version")
        return self.paginate(
            qs, lambda rows: ExportSerializer([_export_data(request, e) for e in rows], many=True).data
        )


class ExportStartApi(MlApi):
    """Start building a new dataset version from the preferences as of now (PM or ML engineer; read scope)."""

    parser_classes = [JSONParser]

    class InputSerializer(DatasetFilterSerializer):
        format = serializers.ChoiceField(choices=DatasetExport.Format.choices, default=DatasetExport.Format.JSONL)

    @extend_schema(
        request=InputSerializer,
        responses={202: ExportSerializer, **error_responses(400, *READ_ERRORS)},
        tags=["datasets"],
    )
    def post(self, request, project_id: int):
        project = _project(request, project_id)
        # InputSerializer documents the body; dataset_filters_parse and export_create check it.
        if not isinstance(request.data, dict):
            raise ClipwiseError("The body must be a JSON object of filters and a format.", code="bad_body")
        values = {k: v for k, v in request.data.items() if v is not None}
        fmt = values.pop("format", DatasetExport.Format.JSONL)
        export = export_create(project=project, user=request.user, filters=dataset_filters_parse(data=values), fmt=fmt)
        return Response(ExportSerializer(_export_data(request, export)).data, status=status.HTTP_202_ACCEPTED)


class ExportDetailApi(MlApi):
    """One export: build status and progress, then counts and checksum (PM or ML engineer; read scope)."""

    @extend_schema(responses={200: ExportSerializer, **error_responses(*READ_ERRORS)}, tags=["datasets"])
    def get(self, request, export_id: int):
        export = get_object_or_404(_scoped(request, DatasetExport.objects.select_related("created_by")), pk=export_id)
        return Response(ExportSerializer(_export_data(request, export)).data)


class ExportDownloadApi(DownloadApi):
    """Stream a ready export's zip; X-Checksum-SHA256 carries its checksum (PM or ML engineer; read scope)."""

    @extend_schema(
        responses={
            (200, "application/zip"): OpenApiResponse(
                OpenApiTypes.BINARY, description="The dataset zip (see docs/API.md)."
            ),
            **PRESIGNED_REDIRECT,
            **error_responses(*READ_ERRORS, 409, e409="The export is pending, running or failed."),
        },
        tags=["datasets"],
    )
    def get(self, request, export_id: int):
        export = get_object_or_404(_scoped(request, DatasetExport.objects.all()), pk=export_id)
        return send_download(
            export_stored_name(export=export),
            filename=export_filename(export),
            content_type="application/zip",
            headers={"X-Checksum-SHA256": export.sha256, "ETag": f'"{export.sha256}"'},
        )
