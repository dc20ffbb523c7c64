"""ML API: projects."""

from django.shortcuts import get_object_or_404
from drf_spectacular.utils import extend_schema
from rest_framework import serializers
from rest_framework.parsers import JSONParser
from rest_framework.response import Response

from annotation.access.drf import PmWrite
from annotation.access.tenancy import PM, scope_to_projects
from annotation.api.base import READ_ERRORS, MlApi, MlListApi, _project, _scoped
from annotation.core.http import error_responses
from annotation.media.quotas import QUOTA_FIELDS, QUOTA_MAXIMA, quota_usage, site_max_upload_mib
from annotation.media.segments import segment_steps
from annotation.media.selectors import ml_projects
from annotation.models import Project
from annotation.quality.project_settings import project_quotas_update
from annotation.sim.envs import env_spec

# --- projects -------------------------------------------------------------------------


class EnvSpecSerializer(serializers.Serializer):
    """Array sizes an uploaded trajectory of this project must have."""

    nq = serializers.IntegerField(help_text="Columns of qpos.")
    nv = serializers.IntegerField(help_text="Columns of qvel.")
    obs_dim = serializers.IntegerField(help_text="Columns of observations.")
    act_dim = serializers.IntegerField(help_text="Columns of actions.")
    dt = serializers.FloatField(help_text="Simulated seconds per step.")
    segment_steps = serializers.IntegerField(help_text="Steps per segment: the shortest trajectory accepted.")


class ProjectSerializer(serializers.Serializer):
    """A project with its sizes."""

    id = serializers.IntegerField()
    name = serializers.CharField()
    environment = serializers.CharField()
    status = serializers.CharField()
    segment_seconds = serializers.FloatField()
    fps = serializers.IntegerField()
    votes_per_pair = serializers.IntegerField()
    selection_strategy = serializers.CharField()
    spec = EnvSpecSerializer()
    n_trajectories = serializers.IntegerField()
    n_segments = serializers.IntegerField()
    n_clips_ready = serializers.IntegerField()
    n_pairs = serializers.IntegerField()
    n_preferences = serializers.IntegerField()
    created_at = serializers.DateTimeField()


def _project_data(project: Project) -> dict:
    spec = env_spec(project.environment)
    return {
        **{f: getattr(project, f) for f in ("id", "name", "environment", "status", "segment_seconds", "fps")},
        "votes_per_pair": project.votes_per_pair,
        "selection_strategy": project.selection_strategy,
        "spec": {
            "nq": spec.nq,
            "nv": spec.nv,
            "obs_dim": spec.obs_dim,
            "act_dim": spec.act_dim,
            "dt": spec.dt,
            "segment_steps": segment_steps(project),
        },
        **{
            f: getattr(project, f) or 0
            for f in ("n_trajectories", "n_segments", "n_clips_ready", "n_pairs", "n_preferences")
        },
        "created_at": project.created_at,
    }


class ProjectListApi(MlListApi):
    """List projects (PM or ML engineer; read scope)."""

    @extend_schema(responses={200: ProjectSerializer(many=True), **error_responses(401, 403, 429)}, tags=["projects"])
    def get(self, request):
        return self.paginate(
            _scoped(request, ml_projects(), field="pk"),
            lambda rows: ProjectSerializer([_project_data(p) for p in rows], many=True).data,
        )


class ProjectDetailApi(MlApi):
    """One project with its environment's array sizes (PM or ML engineer; read scope)."""

    @extend_schema(responses={200: ProjectSerializer, **error_responses(*READ_ERRORS)}, tags=["projects"])
    def get(self, request, project_id: int):
        project = get_object_or_404(_scoped(request, ml_projects(), field="pk"), pk=project_id)
        return Response(ProjectSerializer(_project_data(project)).data)


# --- quotas ---------------------------------------------------------------------------


class QuotaUsageSerializer(serializers.Serializer):
    """What the project holds against its totals now."""

    segments = serializers.IntegerField(help_text="Segments in the project (against max_segments).")
    render_frames_queued = serializers.IntegerField(
        help_text="Video frames of clips pending or rendering (against max_render_frames_queued)."
    )


def _quota_field(name: str, **kwargs) -> serializers.IntegerField:
    field = Project._meta.get_field(name)
    return serializers.IntegerField(help_text=f"{field.help_text} Default {field.default:,}.", **kwargs)


class ProjectQuotasSerializer(serializers.Serializer):
    """A project's quotas, the site's upload limit and what the project uses now."""

    max_upload_mib = _quota_field("max_upload_mib")
    max_segments_per_upload = _quota_field("max_segments_per_upload")
    max_segments = _quota_field("max_segments")
    max_render_frames_queued = _quota_field("max_render_frames_queued")
    site_max_upload_mib = serializers.IntegerField(
        help_text="The most max_upload_mib may be (CLIPWISE_UPLOAD_MAX_BYTES)."
    )
    usage = QuotaUsageSerializer()


def _quotas_data(project: Project) -> dict:
    return {
        **{name: getattr(project, name) for name in QUOTA_FIELDS},
        "site_max_upload_mib": site_max_upload_mib(),
        "usage": quota_usage(project=project),
    }


class ProjectQuotasApi(MlApi):
    """A project's quotas: read them (PM or ML engineer; read scope), change them (PM; write scope)."""

    parser_classes = [JSONParser]

    class InputSerializer(serializers.Serializer):
        max_upload_mib = serializers.IntegerField(required=False, min_value=1)
        max_segments_per_upload = serializers.IntegerField(
            required=False, min_value=1, max_value=QUOTA_MAXIMA["max_segments_per_upload"]
        )
        max_segments = serializers.IntegerField(required=False, min_value=1, max_value=QUOTA_MAXIMA["max_segments"])
        max_render_frames_queued = serializers.IntegerField(
            required=False, min_value=1, max_value=QUOTA_MAXIMA["max_render_frames_queued"]
        )

        def validate(self, attrs):
            unknown = sorted(set(self.initial_data) - set(self.fields))
            if unknown:
                raise serializers.ValidationError(
                    {unknown[0]: f"is not a quota; the quotas are {', '.join(QUOTA_FIELDS)}."}, code="invalid"
                )
            return attrs

    def get_permissions(self):
        return [PmWrite()] if self.request.method == "PATCH" else super().get_permissions()

    @extend_schema(responses={200: ProjectQuotasSerializer, **error_responses(*READ_ERRORS)}, tags=["projects"])
    def get(self, request, project_id: int):
        return Response(ProjectQuotasSerializer(_quotas_data(_project(request, project_id))).data)

    @extend_schema(
        request=InputSerializer,
        responses={200: ProjectQuotasSerializer, **error_responses(400, 401, 403, 404, 429)},
        tags=["projects"],
    )
    def patch(self, request, project_id: int):
        # Only the project's own PMs change its quotas (an ML engineer of it, or a PM of another, gets 404).
        project = get_object_or_404(
            scope_to_projects(Project.objects.all(), user=request.user, roles=(PM,), token=request.auth, field="pk"),
            pk=project_id,
        )
        data = self.InputSerializer(data=request.data)
        data.is_valid(raise_exception=True)
        project_quotas_update(project=project, values=dict(data.validated_data))
        return Response(ProjectQuotasSerializer(_quotas_data(project)).data)


# --- trajectories ---------------------------------------------------------------------


class ClipCountsSerializer(serializers.Serializer):
    """Clips by status."""

    pending = serializers.IntegerField()
    rendering = serializers.IntegerField()
    ready = serializers.IntegerField()
    failed = serializers.IntegerField()
    total = serializers.IntegerField()
