"""REST endpoints for ML engineers and project managers: projects, uploads, segments, labels, datasets.

Who may call them: a project manager or ML engineer, by API token (`Authorization: Token
<secret>`) or by session. Read endpoints need a token with the read scope; uploads (and
training, in reward_models.apis) need the write scope. Annotators are refused, by session
and by token. Every refusal is {"detail", "code", "field"}; requests are throttled per token.
"""

from django.core.files.storage import default_storage
from django.http import FileResponse
from django.shortcuts import get_object_or_404
from drf_spectacular.types import OpenApiTypes
from drf_spectacular.utils import OpenApiResponse, extend_schema
from rest_framework import serializers, status
from rest_framework.authentication import SessionAuthentication
from rest_framework.pagination import LimitOffsetPagination
from rest_framework.parsers import FormParser, JSONParser, MultiPartParser
from rest_framework.response import Response
from rest_framework.views import APIView

from annotation.api import error_responses, uniform_exception_handler
from annotation.api_auth import MlRead, MlWrite, TokenAuthentication, TokenRateThrottle
from annotation.models import Choice, Clip, DatasetExport, Judgement, Pair, Project, Segment, Trajectory
from annotation.selectors_ml import (
    judgements_of,
    ml_projects,
    pairs_of,
    queries_next,
    segments_of,
    trajectory_clip_counts,
    trajectory_render_status,
)
from annotation.services.datasets import (
    AGREEMENT_LEVELS,
    VOTER_KINDS,
    annotator_anon_id,
    dataset_filters_parse,
    preference_rows,
    preference_values,
    preferences_filtered,
    quality_metrics,
)
from annotation.services.exports import export_create, export_filename, export_open
from annotation.services.trajectories import segment_steps, trajectory_create_from_upload
from annotation.sim.envs import env_spec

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


def _project(project_id: int) -> Project:
    return get_object_or_404(Project, pk=project_id)


def _media_url(request, name: str) -> str | None:
    return request.build_absolute_uri(default_storage.url(name)) if name else None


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
            ml_projects(), lambda rows: ProjectSerializer([_project_data(p) for p in rows], many=True).data
        )


class ProjectDetailApi(MlApi):
    """One project with its environment's array sizes (PM or ML engineer; read scope)."""

    @extend_schema(responses={200: ProjectSerializer, **error_responses(*READ_ERRORS)}, tags=["projects"])
    def get(self, request, project_id: int):
        project = get_object_or_404(ml_projects(), pk=project_id)
        return Response(ProjectSerializer(_project_data(project)).data)


# --- trajectories ---------------------------------------------------------------------


class ClipCountsSerializer(serializers.Serializer):
    """Clips by status."""

    pending = serializers.IntegerField()
    rendering = serializers.IntegerField()
    ready = serializers.IntegerField()
    failed = serializers.IntegerField()
    total = serializers.IntegerField()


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
    counts = trajectory_clip_counts(trajectory=trajectory)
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
        training_step = serializers.IntegerField(required=False, allow_null=True, min_value=0)
        metadata = serializers.JSONField(required=False, binary=True, help_text="A JSON object, sent as a string.")

        def validate_metadata(self, value):
            if not isinstance(value, dict):
                raise serializers.ValidationError("must be a JSON object")
            return value

    @extend_schema(
        request={"multipart/form-data": InputSerializer},
        responses={
            201: TrajectorySerializer,
            **error_responses(
                400, 401, 403, 404, 429, e400="The file was refused (field names the array or 'file'), or a duplicate."
            ),
        },
        tags=["trajectories"],
    )
    def post(self, request, project_id: int):
        project = _project(project_id)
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
        )
        return Response(TrajectorySerializer(_trajectory_data(trajectory)).data, status=status.HTTP_201_CREATED)


class TrajectoryDetailApi(MlApi):
    """A trajectory's segments and its clips' render status (PM or ML engineer; read scope)."""

    @extend_schema(responses={200: TrajectorySerializer, **error_responses(*READ_ERRORS)}, tags=["trajectories"])
    def get(self, request, trajectory_id: int):
        trajectory = get_object_or_404(Trajectory, pk=trajectory_id)
        return Response(TrajectorySerializer(_trajectory_data(trajectory)).data)


# --- segments and clips ---------------------------------------------------------------


class ClipSerializer(serializers.Serializer):
    """A segment's rendered media (absolute URLs once ready)."""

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
        "video": _media_url(request, clip.video.name),
        "poster": _media_url(request, clip.poster.name),
        "frames": _media_url(request, clip.frames.name),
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
        project = _project(project_id)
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
        segment = get_object_or_404(Segment.objects.select_related("clip"), pk=segment_id)
        return Response(SegmentSerializer(_segment_data(request, segment)).data)


class ClipDetailApi(MlApi):
    """One clip: status, error, media links (PM or ML engineer; read scope)."""

    @extend_schema(responses={200: ClipSerializer, **error_responses(*READ_ERRORS)}, tags=["segments"])
    def get(self, request, clip_id: int):
        clip = get_object_or_404(Clip, pk=clip_id)
        return Response(ClipSerializer(_clip_data(request, clip)).data)


# --- pairs, judgements, preferences ---------------------------------------------------


class VotesSerializer(serializers.Serializer):
    """Votes by answer, in segment terms."""

    a = serializers.IntegerField()
    b = serializers.IntegerField()
    equal = serializers.IntegerField()
    cant_tell = serializers.IntegerField()


class PreferenceSerializer(serializers.Serializer):
    """The aggregate of a complete pair: one line of a dataset."""

    pair_id = serializers.IntegerField()
    kind = serializers.CharField()
    segment_a = serializers.IntegerField()
    segment_b = serializers.IntegerField()
    outcome = serializers.CharField(help_text="a, b, equal, incomparable (can't-tell majority) or split.")
    mu = serializers.ListField(
        child=serializers.FloatField(),
        allow_null=True,
        help_text="[mu_a, mu_b]: [1,0], [0,1], [0.5,0.5]; null when unusable for training.",
    )
    votes = VotesSerializer()
    agreement = serializers.FloatField(help_text="Share of votes for the outcome (1.0 is unanimous).")
    annotators = serializers.ListField(child=serializers.CharField(), help_text="Per-project pseudonyms of the voters.")
    method = serializers.CharField()
    created_at = serializers.DateTimeField()


class PairSerializer(serializers.Serializer):
    """A pair to compare, its votes and (once complete) its preference."""

    id = serializers.IntegerField()
    kind = serializers.CharField()
    segment_a = serializers.IntegerField()
    segment_b = serializers.IntegerField()
    state = serializers.CharField()
    votes = serializers.IntegerField()
    required_votes = serializers.IntegerField()
    priority = serializers.FloatField()
    outcome = serializers.CharField(allow_null=True)
    mu = serializers.ListField(child=serializers.FloatField(), allow_null=True)
    agreement = serializers.FloatField(allow_null=True)
    created_at = serializers.DateTimeField()
    completed_at = serializers.DateTimeField(allow_null=True)


def _pair_data(pair: Pair) -> dict:
    preference = getattr(pair, "preference", None)
    mu = None if preference is None or preference.mu_a is None else [preference.mu_a, 1.0 - preference.mu_a]
    return {
        "id": pair.pk,
        "kind": pair.kind,
        "segment_a": pair.segment_a_id,
        "segment_b": pair.segment_b_id,
        "state": pair.state,
        "votes": pair.votes,
        "required_votes": pair.required_votes,
        "priority": pair.priority,
        "outcome": preference.outcome if preference else None,
        "mu": mu,
        "agreement": preference.agreement if preference else None,
        "created_at": pair.created_at,
        "completed_at": pair.completed_at,
    }


class PairListApi(MlListApi):
    """A project's pairs, gold pairs excepted (PM or ML engineer; read scope)."""

    class FilterSerializer(serializers.Serializer):
        state = serializers.ChoiceField(choices=Pair.State.choices, required=False)
        kind = serializers.ChoiceField(choices=[c for c in Pair.Kind.choices if c[0] != Pair.Kind.GOLD], required=False)

    @extend_schema(
        parameters=[FilterSerializer],
        responses={200: PairSerializer(many=True), **error_responses(400, *READ_ERRORS)},
        tags=["labels"],
    )
    def get(self, request, project_id: int):
        project = _project(project_id)
        f = self.FilterSerializer(data=request.query_params.dict())
        f.is_valid(raise_exception=True)
        qs = pairs_of(project=project, state=f.validated_data.get("state"), kind=f.validated_data.get("kind"))
        return self.paginate(qs, lambda rows: PairSerializer([_pair_data(p) for p in rows], many=True).data)


class QueryNextApi(MlListApi):
    """The next batch of queries annotators will be served, highest active-selection priority first (read scope)."""

    @extend_schema(responses={200: PairSerializer(many=True), **error_responses(*READ_ERRORS)}, tags=["labels"])
    def get(self, request, project_id: int):
        project = _project(project_id)
        return self.paginate(
            queries_next(project=project), lambda rows: PairSerializer([_pair_data(p) for p in rows], many=True).data
        )


class JudgementListApi(MlListApi):
    """A project's individual votes, annotators pseudonymised per project (PM or ML engineer; read scope)."""

    class FilterSerializer(serializers.Serializer):
        pair = serializers.IntegerField(required=False, min_value=1)
        created_after = serializers.DateTimeField(required=False, help_text="Only votes cast after this instant.")

    class OutputSerializer(serializers.Serializer):
        id = serializers.IntegerField()
        pair = serializers.IntegerField()
        annotator = serializers.CharField(help_text="A stable per-project pseudonym, never the user id or name.")
        choice = serializers.ChoiceField(choices=Choice.choices, help_text="In segment terms.")
        left_is_a = serializers.BooleanField(help_text="Screen order: segment A was shown on the left.")
        decision_ms = serializers.IntegerField(allow_null=True)
        late = serializers.BooleanField()
        created_at = serializers.DateTimeField()

    @extend_schema(
        parameters=[FilterSerializer],
        responses={200: OutputSerializer(many=True), **error_responses(400, *READ_ERRORS)},
        tags=["labels"],
    )
    def get(self, request, project_id: int):
        project = _project(project_id)
        f = self.FilterSerializer(data=request.query_params.dict())
        f.is_valid(raise_exception=True)
        qs = judgements_of(
            project=project, pair_id=f.validated_data.get("pair"), created_after=f.validated_data.get("created_after")
        )

        def to_data(rows: list[Judgement]) -> list:
            return self.OutputSerializer(
                [
                    {
                        "id": j.pk,
                        "pair": j.pair_id,
                        "annotator": annotator_anon_id(project_id=project.pk, user_id=j.annotator_id),
                        "choice": j.choice,
                        "left_is_a": j.left_is_a,
                        "decision_ms": j.decision_ms,
                        "late": j.late,
                        "created_at": j.created_at,
                    }
                    for j in rows
                ],
                many=True,
            ).data

        return self.paginate(qs, to_data)


def _one_of(choices) -> str:
    """A ChoiceField's refusal that names the choices."""
    return '"{input}" is not a valid choice; use one of ' + ", ".join(choices) + "."


class DatasetFilterSerializer(serializers.Serializer):
    """Which preferences a dataset holds (the same filters for the list and for exports)."""

    agreement = serializers.ChoiceField(
        choices=AGREEMENT_LEVELS,
        default="majority",
        error_messages={"invalid_choice": _one_of(AGREEMENT_LEVELS)},
        help_text="majority: every plurality outcome; unanimous: only pairs where every vote agreed.",
    )
    include_equal = serializers.BooleanField(default=True, help_text="Keep 'about equal' outcomes (mu [0.5, 0.5]).")
    include_incomparable = serializers.BooleanField(
        default=False, help_text="Keep can't-tell majorities and splits (mu null): for analysis, never for training."
    )
    min_annotator_quality = serializers.FloatField(
        required=False,
        allow_null=True,
        min_value=0,
        max_value=1,
        help_text="Keep only pairs whose every voter's quality is at least this.",
    )
    quality_metric = serializers.ChoiceField(
        choices=quality_metrics(),
        default="agreement",
        error_messages={"invalid_choice": _one_of(quality_metrics())},
        help_text="agreement: share of the annotator's votes matching the pair's outcome (as of the snapshot); "
        "loo_agreement: the dashboard's agreement with the other voters' majority; honeypot: honeypot accuracy.",
    )
    voters = serializers.ChoiceField(
        choices=VOTER_KINDS,
        default="all",
        error_messages={"invalid_choice": _one_of(VOTER_KINDS)},
        help_text="all: every pair; human: only pairs no synthetic annotator voted on; "
        "synthetic: only pairs labelled by synthetic annotators alone.",
    )
    created_after = serializers.DateTimeField(
        required=False, allow_null=True, help_text="Preferences aggregated at or after this."
    )
    created_before = serializers.DateTimeField(
        required=False, allow_null=True, help_text="Preferences aggregated before this."
    )


class PreferenceListApi(MlListApi):
    """A project's preferences, filtered as an export would be (PM or ML engineer; read scope)."""

    @extend_schema(
        parameters=[DatasetFilterSerializer],
        responses={200: PreferenceSerializer(many=True), **error_responses(400, *READ_ERRORS)},
        tags=["labels"],
    )
    def get(self, request, project_id: int):
        project = _project(project_id)
        f = DatasetFilterSerializer(data=request.query_params.dict())
        f.is_valid(raise_exception=True)
        filters = dataset_filters_parse(data={k: v for k, v in f.validated_data.items() if v is not None})
        qs = preference_values(preferences_filtered(project=project, filters=filters))
        return self.paginate(
            qs,
            lambda rows: (
                PreferenceSerializer(list(preference_rows(preferences=rows, project_id=project.pk)), many=True).data
            ),
        )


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
        project = _project(project_id)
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
        project = _project(project_id)
        data = self.InputSerializer(data=request.data)
        data.is_valid(raise_exception=True)
        values = {k: v for k, v in data.validated_data.items() if v is not None}
        fmt = values.pop("format")
        export = export_create(project=project, user=request.user, filters=dataset_filters_parse(data=values), fmt=fmt)
        return Response(ExportSerializer(_export_data(request, export)).data, status=status.HTTP_202_ACCEPTED)


class ExportDetailApi(MlApi):
    """One export: build status and progress, then counts and checksum (PM or ML engineer; read scope)."""

    @extend_schema(responses={200: ExportSerializer, **error_responses(*READ_ERRORS)}, tags=["datasets"])
    def get(self, request, export_id: int):
        export = get_object_or_404(DatasetExport.objects.select_related("created_by"), pk=export_id)
        return Response(ExportSerializer(_export_data(request, export)).data)


class DownloadApi(MlApi):
    """An endpoint that streams a file; its errors are JSON whatever the Accept header."""

    def perform_content_negotiation(self, request, force=False):
        return super().perform_content_negotiation(request, force=True)


class ExportDownloadApi(DownloadApi):
    """Stream a ready export's zip; X-Checksum-SHA256 carries its checksum (PM or ML engineer; read scope)."""

    @extend_schema(
        responses={
            (200, "application/zip"): OpenApiResponse(
                OpenApiTypes.BINARY, description="The dataset zip (see docs/API.md)."
            ),
            **error_responses(*READ_ERRORS, 409, e409="The export is pending, running or failed."),
        },
        tags=["datasets"],
    )
    def get(self, request, export_id: int):
        export = get_object_or_404(DatasetExport, pk=export_id)
        response = FileResponse(
            export_open(export=export),
            as_attachment=True,
            filename=export_filename(export),
            content_type="application/zip",
        )
        response["X-Checksum-SHA256"] = export.sha256
        response["ETag"] = f'"{export.sha256}"'
        return response
