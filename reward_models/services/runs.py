"""Training runs: queue one (settings checked, one run per project at a time) and cancel one.

The run itself executes in a train-queue worker (reward_models.services.execute.run_execute).
"""

import logging
from datetime import timedelta
from pathlib import Path
from typing import Any

from django.conf import settings
from django.db import IntegrityError, transaction
from django.db.models import Q
from django.utils import timezone

from annotation.core.errors import ClipwiseError, Conflict
from annotation.core.jobs import broker_queue_length, enqueue, publish
from annotation.datasets.filters import AGREEMENT_LEVELS, VOTER_KINDS
from annotation.models import Clip, Project
from config.celery import QUEUE_TRAIN, TASK_RUN_TRAIN
from reward_models.models import RewardModelRun
from reward_models.selectors import training_preferences
from reward_models.services.execute import run_claim_expiry, run_worker_lost

logger = logging.getLogger(__name__)

#: Fewest usable preferences a run accepts (20% of them are held out).
MIN_PREFERENCES = 10


def boolean(value: Any) -> bool:
    """true/false (JSON booleans, or the strings a form sends); anything else is a ValueError."""
    if isinstance(value, bool):
        return value
    if str(value).lower() in ("true", "false"):
        return str(value).lower() == "true"
    raise ValueError(value)


#: Hyperparameters a run may override, with their types.
TUNABLE = {"lr": float, "batch_size": int, "max_epochs": int, "patience": int, "val_fraction": float,
           "noise": float, "weight_decay": float, "seed": int, "refit": boolean, "head_only": boolean}  # fmt: skip

#: Bounds of the numeric hyperparameters: a test, and how the refusal states it.
RANGES = {
    "lr": (lambda v: 0 < v <= 1, "above 0 and at most 1"),
    "batch_size": (lambda v: v >= 1, "at least 1"),
    "max_epochs": (lambda v: 1 <= v <= 10_000, "between 1 and 10000"),
    "patience": (lambda v: v >= 1, "at least 1"),
    "val_fraction": (lambda v: 0 <= v < 1, "at least 0 and below 1"),
    "noise": (lambda v: 0 <= v < 1, "at least 0 and below 1 (the share of answers taken as random)"),
    "weight_decay": (lambda v: v >= 0, "at least 0"),
}


def run_start(
    *,
    project: Project,
    architecture: str = RewardModelRun.Architecture.MLP,
    user=None,
    ensemble_size: int = 3,
    hyperparameters: dict[str, Any] | None = None,
    label_filter: str = "majority",
    voters: str = "all",
    encoder_mode: str = RewardModelRun.EncoderMode.FROZEN,
    pretrained_weights: str = "",
    base_run: RewardModelRun | None = None,
    init_from: RewardModelRun | None = None,
) -> RewardModelRun:
    """Queue a training run; one run per project at a time.

    Raises:
        ClipwiseError: bad settings, too few preferences, an unusable base or start run.
        Conflict: another run of this project is queued or running.
    """
    if architecture not in RewardModelRun.Architecture.values:
        raise ClipwiseError(
            f"architecture must be one of {', '.join(RewardModelRun.Architecture.values)}.", field="architecture"
        )
    if encoder_mode not in RewardModelRun.EncoderMode.values:
        raise ClipwiseError("encoder_mode must be frozen or finetune.", field="encoder_mode")
    if label_filter not in AGREEMENT_LEVELS:
        raise ClipwiseError(f"label_filter must be {' or '.join(AGREEMENT_LEVELS)}.", field="label_filter")
    if voters not in VOTER_KINDS:
        raise ClipwiseError(f"voters must be one of {', '.join(VOTER_KINDS)}.", field="voters")
    if not 1 <= int(ensemble_size) <= 16:
        raise ClipwiseError("ensemble_size must be between 1 and 16.", field="ensemble_size")
    params = {}
    for key, value in (hyperparameters or {}).items():
        if key not in TUNABLE:
            raise ClipwiseError(
                f"unknown hyperparameter {key!r}; tunable: {', '.join(TUNABLE)}.", field="hyperparameters"
            )
        try:
            params[key] = TUNABLE[key](value)
        except (TypeError, ValueError) as exc:
            raise ClipwiseError(
                f"hyperparameter {key} must be a {TUNABLE[key].__name__}.", field="hyperparameters"
            ) from exc
        if key in RANGES and not RANGES[key][0](params[key]):
            raise ClipwiseError(f"hyperparameter {key} must be {RANGES[key][1]}; got {value}.", field="hyperparameters")
    vision = architecture == RewardModelRun.Architecture.RESNET18
    pretrained_weights = (pretrained_weights or "").strip()
    if pretrained_weights and not vision:
        raise ClipwiseError("ImageNet weights are for the resnet18 architecture only.", field="pretrained_weights")
    if pretrained_weights and not Path(pretrained_weights).is_file():
        raise ClipwiseError(
            f"No weights file at {pretrained_weights}. Give the local path of a ResNet-18 .pth state dict "
            "(torchvision's resnet18 state_dict saved with torch.save); nothing is downloaded.",
            field="pretrained_weights",
        )
    for name, other in (("base_run", base_run), ("init_from", init_from)):
        if other is None:
            continue
        if other.project_id != project.pk or other.status != RewardModelRun.Status.SUCCEEDED or not other.bundle_path:
            raise ClipwiseError(f"{name} must be a finished run of this project with a bundle.", field=name)
        if other.architecture != architecture or (vision and other.encoder_mode != encoder_mode):
            what = "Fine-tuning keeps" if name == "init_from" else "A frozen base must have"
            raise ClipwiseError(
                f"{what} the model of run {other.pk} ({other.architecture}"
                f"{', ' + other.encoder_mode + ' encoder' if other.architecture == 'resnet18' else ''}); "
                f"choose the same model for this run.",
                field=name,
            )
        if vision and pretrained_weights:
            raise ClipwiseError(
                f"This run reuses the encoder of run {other.pk} ({name}); leave the ImageNet weights empty.",
                field="pretrained_weights",
            )
    if "head_only" in params and init_from is None:
        raise ClipwiseError(
            "head_only says how a run goes on from another (init_from): only its head (true, the default) or "
            "every layer (false). Choose the run to start from, or leave head_only out.",
            field="hyperparameters",
        )
    if init_from is not None:
        ensemble_size = init_from.ensemble_size  # a fine-tune keeps the start model's members
    usable = usable_preference_count(project=project, label_filter=label_filter, voters=voters, vision=vision)
    if usable < MIN_PREFERENCES:
        clips = " with both clips rendered" if vision else ""
        who = {"all": "", "human": ", labelled by people only", "synthetic": ", labelled by synthetic annotators only"}
        raise ClipwiseError(
            f"The project has {usable} usable preferences ({label_filter}{who[voters]}{clips}); a run needs at least "
            f"{MIN_PREFERENCES}. Collect more labels first.",
            code="too_few_preferences",
        )
    max_epochs = params.get("max_epochs", 20 if init_from else 100)
    try:
        with transaction.atomic():
            run = RewardModelRun.objects.create(
                project=project,
                architecture=architecture,
                encoder_mode=encoder_mode,
                pretrained_weights=pretrained_weights,
                ensemble_size=ensemble_size,
                hyperparameters=params,
                label_filter=label_filter,
                voters=voters,
                base_run=base_run,
                init_from=init_from,
                max_epochs=max_epochs,
                n_preferences=usable,
                created_by=user if getattr(user, "is_authenticated", False) else None,
            )
            enqueue(TASK_RUN_TRAIN, run.pk)
    except IntegrityError as exc:
        active = RewardModelRun.objects.filter(project=project, status__in=RewardModelRun.ACTIVE_STATUSES).first()
        raise Conflict(
            f"Run {active.pk if active else '?'} of this project is still {active.status if active else 'going'}; "
            "wait for it to finish or cancel it.",
            code="run_active",
        ) from exc
    return run


def usable_preference_count(
    *, project: Project, label_filter: str = "majority", voters: str = "all", vision: bool = False
) -> int:
    """Preferences a run could train on: decisive or equal; for vision runs only pairs whose clips are ready."""
    triples = [
        t for t in training_preferences(project=project, label_filter=label_filter, voters=voters) if t[2] is not None
    ]
    if not vision or not triples:
        return len(triples)
    ready = set(
        Clip.objects.filter(segment__project=project, status=Clip.Status.READY).values_list("segment_id", flat=True)
    )
    return sum(1 for a, b, _ in triples if a in ready and b in ready)


def run_cancel(*, run: RewardModelRun) -> RewardModelRun:
    """Cancel a run: a queued one, or a running one whose worker died, at once; a live one at its next step.

    Raises:
        Conflict: the run has finished (succeeded, failed or cancelled) already.
    """
    with transaction.atomic():
        run = RewardModelRun.objects.select_for_update().get(pk=run.pk)
        if run.status == RewardModelRun.Status.QUEUED or run_worker_lost(run):
            run.status = RewardModelRun.Status.CANCELLED
            run.cancel_requested = True
            run.finished_at = timezone.now()
            run.save(update_fields=["status", "cancel_requested", "finished_at"])
        elif run.status == RewardModelRun.Status.RUNNING:
            run.cancel_requested = True
            run.save(update_fields=["cancel_requested"])
        else:
            raise Conflict(f"Run {run.pk} has {run.status} already; there is nothing to cancel.", code="run_finished")
    return run


def runs_republish_due() -> int:
    """Outbox sweep of runs: publish again the runs whose message was lost; returns how many.

    A running run whose heartbeat is older than CLIPWISE_RUN_CLAIM_EXPIRY_S lost its worker: it goes
    back to queued (cancelled, if a cancel was asked for) and is published at once. A run queued
    longer than CLIPWISE_OUTBOX_REPUBLISH_AFTER_S while the train queue is empty is published again
    (the broker was down when it was started). The claim takes a run once, so a duplicate is harmless.
    """
    now = timezone.now()
    Status = RewardModelRun.Status
    expired = now - run_claim_expiry()
    lost = RewardModelRun.objects.filter(
        Q(heartbeat_at__lt=expired) | Q(heartbeat_at__isnull=True, started_at__lt=expired), status=Status.RUNNING
    )
    stale = []
    for run_id in lost.values_list("pk", flat=True)[: settings.CLIPWISE_OUTBOX_BATCH]:
        with transaction.atomic():
            run = RewardModelRun.objects.select_for_update().filter(pk=run_id).first()
            if run is None or not run_worker_lost(run):
                continue
            if run.cancel_requested:
                run.status, run.finished_at = Status.CANCELLED, now
                run.save(update_fields=["status", "finished_at"])
                logger.warning("run %s lost its worker after a cancel was asked: cancelled", run.pk)
                continue
            run.status = Status.QUEUED
            run.save(update_fields=["status"])
            stale.append(run.pk)
    if stale:
        logger.warning("runs lost their worker (no heartbeat), published again: runs %s", stale)
    due = stale
    if broker_queue_length(QUEUE_TRAIN) == 0:
        after = now - timedelta(seconds=settings.CLIPWISE_OUTBOX_REPUBLISH_AFTER_S)
        waiting = RewardModelRun.objects.filter(status=Status.QUEUED, created_at__lt=after).exclude(pk__in=stale)
        due = stale + list(waiting.order_by("pk").values_list("pk", flat=True)[: settings.CLIPWISE_OUTBOX_BATCH])
    sent = sum(publish(TASK_RUN_TRAIN, pk) for pk in due)
    if due:
        logger.info("outbox sweep: published %s of %s waiting runs", sent, len(due))
    return sent
