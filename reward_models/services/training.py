"""Training runs: start, cancel, and execute (in a train-queue worker) Bradley-Terry reward models.

The pure-PyTorch work is in reward_models.ml; this module turns a project's preferences
into a PreferenceData, records progress on the run row every epoch, evaluates the result,
and writes the export bundle under MEDIA_ROOT/bundles/run-<id>-<random>/ (and a .zip of it).
"""

import logging
import os
import secrets
import time
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
from django.conf import settings
from django.db import IntegrityError, transaction
from django.utils import timezone

from annotation.core.errors import ClipwiseError, Conflict
from annotation.core.jobs import enqueue_now
from annotation.datasets.filters import VOTER_KINDS
from annotation.media.clips import clip_frames
from annotation.models import Clip, Project
from config.celery import TASK_PROJECT_RESCORE, TASK_RUN_TRAIN
from reward_models.models import RewardModelRun
from reward_models.selectors import project_segments, segment_arrays, training_preferences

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
           "noise": float, "weight_decay": float, "seed": int, "refit": boolean}  # fmt: skip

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
    if label_filter not in ("majority", "unanimous"):
        raise ClipwiseError("label_filter must be majority or unanimous.", field="label_filter")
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
            transaction.on_commit(lambda: _enqueue(run.pk))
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


def _enqueue(run_id: int) -> None:
    enqueue_now(TASK_RUN_TRAIN, run_id)


def run_cancel(*, run: RewardModelRun) -> RewardModelRun:
    """Cancel a run: a queued one at once, a running one at the end of its current epoch."""
    with transaction.atomic():
        run = RewardModelRun.objects.select_for_update().get(pk=run.pk)
        if run.status == RewardModelRun.Status.QUEUED:
            run.status = RewardModelRun.Status.CANCELLED
            run.finished_at = timezone.now()
            run.save(update_fields=["status", "finished_at"])
        elif run.status == RewardModelRun.Status.RUNNING:
            run.cancel_requested = True
            run.save(update_fields=["cancel_requested"])
        else:
            raise Conflict(f"Run {run.pk} has {run.status} already; there is nothing to cancel.", code="run_finished")
    return run


def _claim(run_id: int) -> RewardModelRun | None:
    """Mark a queued run as running; None if it is cancelled or finished (a redelivered task)."""
    with transaction.atomic():
        run = (
            RewardModelRun.objects.select_for_update(of=("self",))
            .select_related("project", "base_run", "init_from")
            .get(pk=run_id)
        )
        if run.finished:
            return None
        if run.status == RewardModelRun.Status.RUNNING:
            logger.warning("run %s was running when its task came again (worker lost?): starting it over", run.pk)
        run.status = RewardModelRun.Status.RUNNING
        run.started_at = timezone.now()
        run.epoch = 0
        run.history = []
        run.save(update_fields=["status", "started_at", "epoch", "history"])
        return run


def run_execute(*, run_id: int) -> str:
    """Train, evaluate and export one run; idempotent (a finished run is left as it is)."""
    run = _claim(run_id)
    if run is None:
        return RewardModelRun.objects.filter(pk=run_id).values_list("status", flat=True).first() or "missing"
    try:
        status = _train_and_export(run)
    except Exception as exc:
        logger.exception("run %s failed", run.pk)
        RewardModelRun.objects.filter(pk=run.pk).update(
            status=RewardModelRun.Status.FAILED, error=f"{type(exc).__name__}: {exc}"[:4000], finished_at=timezone.now()
        )
        return RewardModelRun.Status.FAILED
    return status


def _train_and_export(run: RewardModelRun) -> str:
    import torch

    from reward_models.ml.bundle import load_bundle, save_bundle
    from reward_models.ml.data import data_hash, label_counts, preference_data_from_pairs
    from reward_models.ml.evaluate import evaluate_model, pick_trace_segments, segment_returns
    from reward_models.ml.models import ModelConfig, per_step_reward
    from reward_models.ml.normalize import compute_normalization
    from reward_models.ml.train import TrainConfig, train_reward_model

    torch.set_num_threads(int(os.environ.get("CLIPWISE_TRAIN_THREADS", os.cpu_count() or 1)))
    project = run.project
    triples = training_preferences(project=project, label_filter=run.label_filter, voters=run.voters)
    segment_ids = {s for a, b, mu in triples if mu is not None for s in (a, b)}
    all_segments = list(project_segments(project=project, ready_only=run.architecture == "resnet18"))
    arrays = segment_arrays(segments=all_segments)
    true_returns = {s.pk: s.true_return for s in all_segments if s.true_return is not None}
    successes = {s.pk: float(s.success) for s in all_segments if s.success is not None}
    has_truth = segment_ids and all(s in true_returns for s in segment_ids)
    has_success = segment_ids and all(s in successes for s in segment_ids)

    hp = dict(run.hyperparameters)
    base_bundle = load_bundle(_bundle_dir(run.base_run)) if run.base_run_id else None
    start_bundle = load_bundle(_bundle_dir(run.init_from)) if run.init_from_id else None
    encoder = None
    inputs: dict[str, dict] = {}
    if run.architecture == RewardModelRun.Architecture.MLP:
        inputs = {
            "obs": {k: v.observations for k, v in arrays.items()},
            "actions": {k: v.actions for k, v in arrays.items()},
        }
    else:
        frames = {
            c.segment_id: clip_frames(clip=c) for c in Clip.objects.filter(segment__in=all_segments, status="ready")
        }
        if run.encoder_mode == RewardModelRun.EncoderMode.FROZEN:
            from reward_models.ml.models import precompute_embeddings

            encoder = _frozen_encoder(run, seed=int(hp.get("seed", 0)), sources=(start_bundle, base_bundle))
            inputs = {"embeddings": {k: precompute_embeddings(encoder, f) for k, f in frames.items()}}  # once per clip
        else:
            inputs = {"frames": frames}
        # Pairs whose clips are not rendered (yet) cannot train a vision model.
        triples = [t for t in triples if t[0] in frames and t[1] in frames]
    data = preference_data_from_pairs(
        triples,
        **inputs,
        true_returns=true_returns if has_truth else None,
        successes=successes if has_success else None,
    )
    model_cfg = ModelConfig(
        architecture=run.architecture,
        encoder_mode=run.encoder_mode,
        pretrained_path=run.pretrained_weights or None,
    )
    if run.init_from_id:
        config = TrainConfig.finetune(ensemble_size=run.ensemble_size, model=model_cfg, **hp)
    else:
        config = TrainConfig(ensemble_size=run.ensemble_size, model=model_cfg, **hp)
    base = base_bundle.model if base_bundle else None
    start = start_bundle.model if start_bundle else None
    history: list[dict[str, Any]] = []
    last_check = [0.0]

    def on_epoch(epoch: int, metrics: dict[str, Any]) -> None:
        history.append({k: v for k, v in metrics.items() if isinstance(v, (int, float, str, bool)) or v is None})
        # run.epoch counts the selection pass; the refit's progress is in its history entries.
        counted = {} if metrics.get("phase") == "refit" else {"epoch": epoch}
        RewardModelRun.objects.filter(pk=run.pk).update(history=history, **counted)

    def should_stop() -> bool:
        now = time.monotonic()
        if now - last_check[0] < 1.0:
            return False
        last_check[0] = now
        return RewardModelRun.objects.filter(pk=run.pk, cancel_requested=True).exists()

    result = train_reward_model(
        config, data, base_model=base, init_from=start, on_epoch=on_epoch, should_stop=should_stop
    )
    if result.stopped_reason == "cancelled":
        RewardModelRun.objects.filter(pk=run.pk).update(
            status=RewardModelRun.Status.CANCELLED, finished_at=timezone.now()
        )
        return RewardModelRun.Status.CANCELLED

    model = result.model
    # Held-out figures describe the model that did not see the validation pairs: the selection
    # pass's when the exported model was refit on every pair.
    metrics = evaluate_model(
        result.selected or model, data, pair_index=result.val_idx, noise=config.noise, prefix="eval"
    )
    metrics.update({k: v for k, v in result.best_metrics.items() if isinstance(v, (int, float))})
    metrics["train/epochs"] = len(result.history)
    if result.refit_history:
        metrics["train/refit_epochs"] = len(result.refit_history)
        metrics["train/refit_pairs"] = int(data.num_pairs)
    metrics["train/stopped_reason"] = str(result.stopped_reason)
    metrics["train/elapsed_s"] = round(result.elapsed_s, 2)
    metrics["data/pairs"] = int(data.num_pairs)
    metrics["data/val_pairs"] = int(len(result.val_idx))

    # Normalization and traces over the project's segments, not only the labeled ones.
    available = next(iter(inputs.values()))
    reference = preference_data_from_pairs([(s.pk, s.pk, 0.5) for s in all_segments if s.pk in available], **inputs)
    normalization = compute_normalization(model, reference.segment_inputs())
    returns = segment_returns(model, reference.segment_inputs()).mean(axis=0)
    picked = pick_trace_segments(returns, n=20)
    traces = []
    with torch.no_grad():
        for i in picked:
            seg_id = reference.segment_ids[int(i)]
            one = tuple(t[int(i) : int(i) + 1] for t in reference.segment_inputs())
            per_step = per_step_reward(model, *one)[0].cpu().numpy()
            per_step = (per_step - normalization.mean) / normalization.std
            traces.append(
                {"segment": seg_id, "predicted_return": float(per_step.sum()), "true_return": true_returns.get(seg_id),
                 "rewards": [round(float(x), 4) for x in per_step]}
            )  # fmt: skip

    usable = bool(metrics.get("eval/usable"))
    counts = label_counts(data)
    digest = data_hash(data)
    # A fresh directory per execution: a redelivered run never writes over files being
    # downloaded, and test databases (whose ids restart) never share one.
    directory = Path(settings.MEDIA_ROOT) / "bundles" / f"run-{run.pk}-{secrets.token_hex(4)}"
    agreement = _agreement(project)
    save_bundle(
        directory,
        model=model,
        normalization=normalization,
        config={"train": config.to_dict(), "run": run.pk, "project": project.name, "environment": project.environment,
                "label_filter": run.label_filter, "voters": run.voters, "base_run": run.base_run_id, "init_from": run.init_from_id},
        metrics=metrics,
        label_counts=counts,
        data_hash=digest,
        agreement=agreement,
        segment_length=int(data.segment_length),
        noise=config.noise,
        encoder=encoder,
        history=history,
        name=f"Clipwise reward model: {project.name}, run {run.pk}",
    )  # fmt: skip
    archive = directory.with_suffix(".zip")
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as zf:
        for path in sorted(directory.iterdir()):
            zf.write(path, arcname=f"run-{run.pk}/{path.name}")
    media = Path(settings.MEDIA_ROOT)
    RewardModelRun.objects.filter(pk=run.pk).update(
        status=RewardModelRun.Status.SUCCEEDED,
        metrics=_jsonable(metrics),
        traces=traces,
        usable=usable,
        label_counts=counts,
        data_hash=digest,
        n_preferences=int(data.num_pairs),
        bundle_path=str(directory.relative_to(media)),
        bundle_archive=str(archive.relative_to(media)),
        finished_at=timezone.now(),
    )
    transaction.on_commit(lambda: _after_success(run.pk))
    logger.info("run %s finished: %s", run.pk, {k: metrics[k] for k in metrics if k.startswith("eval/")})
    return RewardModelRun.Status.SUCCEEDED


def _frozen_encoder(run: RewardModelRun, *, seed: int, sources: tuple):
    """The frozen ResNet-18 of a vision run: the start or base run's encoder, ImageNet weights, or a seeded init.

    A head trained on one encoder's embeddings means nothing on another's, so a fine-tune
    and a composite reuse the encoder their other run was trained with.
    """
    import torch

    from reward_models.ml.models import ResNetEncoder, load_pretrained_encoder

    encoders = [(b, b.encoder) for b in sources if b is not None]
    if encoders:
        (first, encoder), *others = encoders
        if encoder is None:
            raise ValueError(
                f"the bundle in {first.directory} has no encoder; it cannot be used with a frozen-encoder run"
            )
        for _other, enc in others:
            if enc is None or any(
                not torch.equal(a, b)
                for a, b in zip(encoder.state_dict().values(), enc.state_dict().values(), strict=True)
            ):
                raise ValueError("base_run and init_from were trained on different encoders; they cannot be combined")
        return encoder
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        encoder = ResNetEncoder()
    if run.pretrained_weights:
        load_pretrained_encoder(encoder, run.pretrained_weights)
    return encoder.eval()


def _after_success(run_id: int) -> None:
    """Re-score the project with the new ensemble (active selection) on the train queue."""
    enqueue_now(TASK_PROJECT_RESCORE, run_id)


def _agreement(project: Project) -> dict[str, Any]:
    from django.db.models import Avg, Count, Q

    from annotation.models import Preference

    agg = Preference.objects.filter(pair__project=project).aggregate(
        n=Count("pk"), unanimous=Count("pk", filter=Q(agreement__gte=1.0)), mean=Avg("agreement")
    )
    n = agg["n"] or 0
    return {
        "preferences": n,
        "unanimous_fraction": (agg["unanimous"] / n) if n else None,
        "mean_agreement": agg["mean"],
    }


def _jsonable(metrics: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for k, v in metrics.items():
        if isinstance(v, (np.floating, np.integer)):
            v = v.item()
        if isinstance(v, float) and not np.isfinite(v):
            v = None
        if isinstance(v, (int, float, str, bool)) or v is None:
            out[k] = v
    return out


def _bundle_dir(run: RewardModelRun) -> Path:
    return Path(settings.MEDIA_ROOT) / run.bundle_path
