"""ML API: projects."""

from django.shortcuts import get_object_or_404
from drf_spectacular.utils import extend_schema
from rest_framework import serializers
from rest_framework.response import Response

from annotation.api.base import READ_ERRORS, MlApi, MlListApi, _scoped
from annotation.core.http import error_responses
from annotation.media.segments import segment_steps
from annotation.media.selectors import ml_projects
from annotation.models import Project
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


# --- trajectories ---------------------------------------------------------------------


class ClipCountsSerializer(serializers.Serializer):
    """Clips by status."""

    pending = serializers.IntegerField()
    rendering = serializers.IntegerField()
    ready = serializers.IntegerField()
    failed = serializers.IntegerField()
    total = serializers.IntegerField()
