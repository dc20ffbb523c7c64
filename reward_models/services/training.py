"""Training runs: start, cancel, and execute (in a train-queue worker) Bradley-Terry reward models.

The pure-PyTorch work is in reward_models.ml; this module turns a project's preferences
into a PreferenceData, records progress on the run row every epoch, evaluates the result,
and writes the export bundle under MEDIA_ROOT/bundles/run-<id>/.
"""

import logging
import os
import shutil
import time
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
from django.conf import settings
from django.db import IntegrityError, transaction
from django.utils import timezone

from annotation.errors import ClipwiseError, Conflict
from annotation.models import Clip, Project
from annotation.services.clips import clip_frames
from reward_models.models import RewardModelRun
from reward_models.selectors import project_segments, segment_arrays, training_preferences

logger = logging.getLogger(__name__)

#: Fewest usable preferences a run accepts (20% of them are held out).
MIN_PREFERENCES = 10
#: Hyperparameters a run may override, with their types.
TUNABLE = {"lr": float, "batch_size": int, "max_epochs": int, "patience": int, "val_fraction": float,
           "noise": float, "weight_decay": float, "seed": int}  # fmt: skip


def run_start(
    *,
    project: Project,
    architecture: str = RewardModelRun.Architecture.MLP,
    user=None,
    ensemble_size: int = 3,
    hyperparameters: dict[str, Any] | None = None,
    label_filter: str = "majority",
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
        raise ClipwiseError(f"architecture must be one of {', '.join(RewardModelRun.Architecture.values)}.", field="architecture")
    if encoder_mode not in RewardModelRun.EncoderMode.values:
        raise ClipwiseError("encoder_mode must be frozen or finetune.", field="encoder_mode")
    if label_filter not in ("majority", "unanimous"):
        raise ClipwiseError("label_filter must be majority or unanimous.", field="label_filter")
    if not 1 <= int(ensemble_size) <= 16:
        raise ClipwiseError("ensemble_size must be between 1 and 16.", field="ensemble_size")
    params = {}
    for key, value in (hyperparameters or {}).items():
        if key not in TUNABLE:
            raise ClipwiseError(f"unknown hyperparameter {key!r}; tunable: {', '.join(TUNABLE)}.", field="hyperparameters")
        try:
            params[key] = TUNABLE[key](value)
        except (TypeError, ValueError) as exc:
            raise ClipwiseError(f"hyperparameter {key} must be a {TUNABLE[key].__name__}.", field="hyperparameters") from exc
    if pretrained_weights and not Path(pretrained_weights).is_file():
        raise ClipwiseError(
            f"No weights file at {pretrained_weights}. Give the local path of a ResNet-18 .pth state dict; nothing is downloaded.",
            field="pretrained_weights",
        )
    for name, other in (("base_run", base_run), ("init_from", init_from)):
        if other is None:
            continue
        if other.project_id != project.pk or other.status != RewardModelRun.Status.SUCCEEDED or not other.bundle_path:
            raise ClipwiseError(f"{name} must be a finished run of this project with a bundle.", field=name)
        if init_from is not None and other is init_from and other.architecture != architecture:
            raise ClipwiseError("Fine-tuning keeps the architecture of the run it starts from.", field="init_from")
    usable = sum(1 for _, _, mu in training_preferences(project=project, label_filter=label_filter) if mu is not None)
    if usable < MIN_PREFERENCES:
        raise ClipwiseError(
            f"The project has {usable} usable preferences ({label_filter}); a run needs at least {MIN_PREFERENCES}. "
            "Collect more labels first.",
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
                base_run=base_run,
                init_from=init_from,
                max_epochs=max_epochs,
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


def _enqueue(run_id: int) -> None:
    from reward_models.tasks import run_train

    run_train.delay(run_id)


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
        run = RewardModelRun.objects.select_for_update(of=("self",)).select_related("project", "base_run", "init_from").get(pk=run_id)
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
    triples = training_preferences(project=project, label_filter=run.label_filter)
    segment_ids = {s for a, b, mu in triples if mu is not None for s in (a, b)}
    all_segments = list(project_segments(project=project, ready_only=run.architecture == "resnet18"))
    arrays = segment_arrays(segments=all_segments)
    true_returns = {s.pk: s.true_return for s in all_segments if s.true_return is not None}
    successes = {s.pk: float(s.success) for s in all_segments if s.success is not None}
    has_truth = segment_ids and all(s in true_returns for s in segment_ids)
    has_success = segment_ids and all(s in successes for s in segment_ids)

    encoder = None
    inputs: dict[str, dict] = {}
    if run.architecture == RewardModelRun.Architecture.MLP:
        inputs = {"obs": {k: v.observations for k, v in arrays.items()}, "actions": {k: v.actions for k, v in arrays.items()}}
    else:
        frames = {c.segment_id: clip_frames(clip=c) for c in Clip.objects.filter(segment__in=all_segments, status="ready")}
        if run.encoder_mode == RewardModelRun.EncoderMode.FROZEN:
            from reward_models.ml.models import ResNetEncoder, load_pretrained_encoder, precompute_embeddings

            encoder = ResNetEncoder()
            if run.pretrained_weights:
                load_pretrained_encoder(encoder, run.pretrained_weights)
            inputs = {"embeddings": {k: precompute_embeddings(encoder, f) for k, f in frames.items()}}  # once per clip
        else:
            inputs = {"frames": frames}
    data = preference_data_from_pairs(
        triples,
        **inputs,
        true_returns=true_returns if has_truth else None,
        successes=successes if has_success else None,
    )
    hp = dict(run.hyperparameters)
    model_cfg = ModelConfig(
        architecture=run.architecture,
        encoder_mode=run.encoder_mode,
        pretrained_path=run.pretrained_weights or None,
    )
    if run.init_from_id:
        config = TrainConfig.finetune(ensemble_size=run.ensemble_size, model=model_cfg, **hp)
    else:
        config = TrainConfig(ensemble_size=run.ensemble_size, model=model_cfg, **hp)
    base = load_bundle(_bundle_dir(run.base_run)).model if run.base_run_id else None
    start = load_bundle(_bundle_dir(run.init_from)).model if run.init_from_id else None
    history: list[dict[str, Any]] = []
    last_check = [0.0]

    def on_epoch(epoch: int, metrics: dict[str, Any]) -> None:
        history.append({k: v for k, v in metrics.items() if isinstance(v, (int, float, str, bool)) or v is None})
        RewardModelRun.objects.filter(pk=run.pk).update(epoch=epoch, history=history)

    def should_stop() -> bool:
        now = time.monotonic()
        if now - last_check[0] < 1.0:
            return False
        last_check[0] = now
        return RewardModelRun.objects.filter(pk=run.pk, cancel_requested=True).exists()

    result = train_reward_model(config, data, base_model=base, init_from=start, on_epoch=on_epoch, should_stop=should_stop)
    if result.stopped_reason == "cancelled":
        RewardModelRun.objects.filter(pk=run.pk).update(status=RewardModelRun.Status.CANCELLED, finished_at=timezone.now())
        return RewardModelRun.Status.CANCELLED

    model = result.model
    metrics = evaluate_model(model, data, pair_index=result.val_idx, noise=config.noise, prefix="eval")
    metrics.update({k: v for k, v in result.best_metrics.items() if isinstance(v, (int, float))})
    metrics["train/epochs"] = len(result.history)
    metrics["train/stopped_reason"] = str(result.stopped_reason)
    metrics["train/elapsed_s"] = round(result.elapsed_s, 2)
    metrics["data/pairs"] = int(data.num_pairs)
    metrics["data/val_pairs"] = int(len(result.val_idx))

    # Normalization and traces over the project's segments, not only the labeled ones.
    reference = preference_data_from_pairs(
        [(s.pk, s.pk, 0.5) for s in all_segments if s.pk in arrays or s.pk in inputs.get("embeddings", {})],
        **{k: v for k, v in inputs.items()},
    )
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
    directory = Path(settings.MEDIA_ROOT) / "bundles" / f"run-{run.pk}"
    if directory.exists():
        shutil.rmtree(directory)
    agreement = _agreement(project)
    save_bundle(
        directory,
        model=model,
        normalization=normalization,
        config={"train": config.to_dict(), "run": run.pk, "project": project.name, "environment": project.environment,
                "label_filter": run.label_filter, "base_run": run.base_run_id, "init_from": run.init_from_id},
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


def _after_success(run_id: int) -> None:
    """Re-score the project with the new ensemble (active selection), when that is wired in."""
    try:
        from reward_models.tasks import project_rescore
    except ImportError:
        return
    project_rescore.delay(run_id)


def _agreement(project: Project) -> dict[str, Any]:
    from django.db.models import Avg, Count, Q

    from annotation.models import Preference

    agg = Preference.objects.filter(pair__project=project).aggregate(
        n=Count("pk"), unanimous=Count("pk", filter=Q(agreement__gte=1.0)), mean=Avg("agreement")
    )
    n = agg["n"] or 0
    return {"preferences": n, "unanimous_fraction": (agg["unanimous"] / n) if n else None, "mean_agreement": agg["mean"]}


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
