"""REST endpoints of reward-model runs for ML engineers and PMs: start, status, cancel, bundle download.

Who may call them: a project manager or ML engineer, by API token or session (see
annotation.ml_apis). Listing, status and bundles need the read scope; starting and
cancelling need the write scope.
"""

from django.shortcuts import get_object_or_404
from drf_spectacular.types import OpenApiTypes
from drf_spectacular.utils import OpenApiResponse, extend_schema
from rest_framework import serializers, status
from rest_framework.parsers import JSONParser
from rest_framework.response import Response

from annotation.access.drf import MlWrite
from annotation.api.base import PRESIGNED_REDIRECT, READ_ERRORS, DownloadApi, MlApi, MlListApi, _project, _scoped
from annotation.core.errors import Conflict
from annotation.core.http import error_responses
from annotation.datasets.filters import AGREEMENT_LEVELS, VOTER_KINDS
from annotation.media.delivery import send_download
from reward_models.ml.thresholds import USABLE_ACCURACY
from reward_models.models import RewardModelRun
from reward_models.services.bundles import bundle_archive_name, bundle_sha256
from reward_models.services.runs import RANGES, TUNABLE, run_cancel, run_start

#: The largest id a path or body may name (PostgreSQL bigint).
MAX_ID = 2**63 - 1


class RunSerializer(serializers.Serializer):
    """A training run: its settings, progress, per-epoch metrics and, once it succeeded, its bundle."""

    id = serializers.IntegerField()
    project = serializers.IntegerField()
    architecture = serializers.ChoiceField(choices=RewardModelRun.Architecture.choices)
    encoder_mode = serializers.ChoiceField(choices=RewardModelRun.EncoderMode.choices)
    ensemble_size = serializers.IntegerField()
    hyperparameters = serializers.DictField()
    label_filter = serializers.CharField()
    voters = serializers.CharField(help_text="all, human or synthetic: whose labels the run trains on.")
    base_run = serializers.IntegerField(allow_null=True)
    init_from = serializers.IntegerField(allow_null=True)
    status = serializers.ChoiceField(choices=RewardModelRun.Status.choices)
    cancel_requested = serializers.BooleanField()
    epoch = serializers.IntegerField(help_text="Epochs done so far.")
    max_epochs = serializers.IntegerField()
    progress = serializers.FloatField(
        help_text="epoch / max_epochs while training (early stopping may end sooner); 1 once finished."
    )
    history = serializers.ListField(
        child=serializers.DictField(), help_text="Per-epoch metrics (train/loss, val/accuracy, ...)."
    )
    metrics = serializers.DictField(help_text="Evaluation of the finished run (eval/accuracy, eval/usable, ...).")
    usable = serializers.BooleanField(
        help_text=f"Held-out accuracy above {USABLE_ACCURACY:.0%}, or, for a run from a usable run "
        "(init_from), no worse than that run on the new held-out pairs.",
    )
    n_preferences = serializers.IntegerField()
    label_counts = serializers.DictField()
    error = serializers.CharField(allow_blank=True)
    bundle = serializers.URLField(allow_null=True, help_text="Download link of the bundle zip, once the run succeeded.")
    created_at = serializers.DateTimeField()
    started_at = serializers.DateTimeField(allow_null=True)
    finished_at = serializers.DateTimeField(allow_null=True)


def _run_data(request, run: RewardModelRun) -> dict:
    done = run.finished
    return {
        **{
            f: getattr(run, f)
            for f in (
                "id",
                "architecture",
                "encoder_mode",
                "ensemble_size",
                "hyperparameters",
                "label_filter",
                "voters",
                "status",
            )
        },
        "project": run.project_id,
        "base_run": run.base_run_id,
        "init_from": run.init_from_id,
        "cancel_requested": run.cancel_requested,
        "epoch": run.epoch,
        "max_epochs": run.max_epochs,
        "progress": 1.0 if done else min(1.0, run.epoch / max(run.max_epochs, 1)),
        "history": run.history or [],
        "metrics": run.metrics or {},
        "usable": run.usable,
        "n_preferences": run.n_preferences,
        "label_counts": run.label_counts or {},
        "error": run.error,
        "bundle": request.build_absolute_uri(f"/api/v1/runs/{run.pk}/bundle")
        if run.status == RewardModelRun.Status.SUCCEEDED and run.bundle_archive
        else None,
        "created_at": run.created_at,
        "started_at": run.started_at,
        "finished_at": run.finished_at,
    }


class RunListApi(MlListApi):
    """A project's training runs, newest first (PM or ML engineer; read scope)."""

    @extend_schema(responses={200: RunSerializer(many=True), **error_responses(*READ_ERRORS)}, tags=["runs"])
    def get(self, request, project_id: int):
        project = _project(request, project_id)
        qs = RewardModelRun.objects.filter(project=project).order_by("-created_at", "-id")
        return self.paginate(qs, lambda rows: RunSerializer([_run_data(request, r) for r in rows], many=True).data)


class RunStartApi(MlApi):
    """Queue reward-model training on the project's preferences (PM or ML engineer; write scope); one run at a time."""

    permission_classes = [MlWrite]
    parser_classes = [JSONParser]

    class InputSerializer(serializers.Serializer):
        architecture = serializers.ChoiceField(
            choices=RewardModelRun.Architecture.choices, default=RewardModelRun.Architecture.MLP
        )
        ensemble_size = serializers.IntegerField(min_value=1, max_value=16, default=3)
        label_filter = serializers.ChoiceField(choices=AGREEMENT_LEVELS, default="majority")
        voters = serializers.ChoiceField(
            choices=VOTER_KINDS,
            default="all",
            help_text="Train on pairs labelled by anyone (all), only by people (human), or only by synthetic "
            "annotators (synthetic).",
        )
        encoder_mode = serializers.ChoiceField(
            choices=RewardModelRun.EncoderMode.choices, default=RewardModelRun.EncoderMode.FROZEN
        )
        hyperparameters = serializers.DictField(
            required=False,
            default=dict,
            help_text=f"Overrides of: {', '.join(TUNABLE)}. Bounds: "
            + "; ".join(f"{k} {text}" for k, (_, text) in RANGES.items())
            + ".",
        )
        base_run = serializers.IntegerField(
            required=False,
            allow_null=True,
            min_value=1,
            max_value=MAX_ID,
            help_text="A finished run whose reward is added as a frozen bias.",
        )
        init_from = serializers.IntegerField(
            required=False,
            allow_null=True,
            min_value=1,
            max_value=MAX_ID,
            help_text="A finished run to go on from: its head only, or every layer with hyperparameters "
            '{"head_only": false} (continual training). Only pairs labelled after it are held out.',
        )

    @extend_schema(
        request=InputSerializer,
        responses={
            202: RunSerializer,
            **error_responses(
                400,
                *READ_ERRORS,
                409,
                e400="Bad settings, or too few preferences.",
                e409="Another run of this project is active.",
            ),
        },
        tags=["runs"],
    )
    def post(self, request, project_id: int):
        project = _project(request, project_id)
        data = self.InputSerializer(data=request.data)
        data.is_valid(raise_exception=True)
        values = dict(data.validated_data)
        for key in ("base_run", "init_from"):
            run_id = values.pop(key, None)
            values[key] = (
                get_object_or_404(_scoped(request, RewardModelRun.objects.all()), pk=run_id) if run_id else None
            )
        run = run_start(project=project, user=request.user, **values)
        return Response(RunSerializer(_run_data(request, run)).data, status=status.HTTP_202_ACCEPTED)


class RunDetailApi(MlApi):
    """A run's status, progress and per-epoch metrics (PM or ML engineer; read scope)."""

    @extend_schema(responses={200: RunSerializer, **error_responses(*READ_ERRORS)}, tags=["runs"])
    def get(self, request, run_id: int):
        run = get_object_or_404(_scoped(request, RewardModelRun.objects.all()), pk=run_id)
        return Response(RunSerializer(_run_data(request, run)).data)


class RunCancelApi(MlApi):
    """Cancel a run: a queued one at once, a running one after its current epoch (PM or ML engineer; write scope)."""

    permission_classes = [MlWrite]

    @extend_schema(
        request=None,
        responses={200: RunSerializer, **error_responses(*READ_ERRORS, 409, e409="The run has finished already.")},
        tags=["runs"],
    )
    def post(self, request, run_id: int):
        run = run_cancel(run=get_object_or_404(_scoped(request, RewardModelRun.objects.all()), pk=run_id))
        return Response(RunSerializer(_run_data(request, run)).data)


class RunBundleApi(DownloadApi):
    """Stream a succeeded run's bundle as a zip: model.safetensors, config.json, reward.onnx, README.md (read scope)."""

    @extend_schema(
        responses={
            (200, "application/zip"): OpenApiResponse(
                OpenApiTypes.BINARY, description="The bundle zip; load it with load_bundle()."
            ),
            **PRESIGNED_REDIRECT,
            **error_responses(*READ_ERRORS, 409, e409="The run has not succeeded (no bundle)."),
        },
        tags=["runs"],
    )
    def get(self, request, run_id: int):
        run = get_object_or_404(_scoped(request, RewardModelRun.objects.all()), pk=run_id)
        name = bundle_archive_name(run)
        if name is None:
            raise Conflict(f"Run {run.pk} is {run.status}; only a succeeded run has a bundle.", code="no_bundle")
        digest = bundle_sha256(run, name)
        return send_download(
            name,
            filename=f"clipwise-run-{run.pk}-bundle.zip",
            content_type="application/zip",
            headers={"X-Checksum-SHA256": digest, "ETag": f'"{digest}"'},
        )
