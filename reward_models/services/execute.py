"""Execute one training run in a train-queue worker: claim, build data, train, evaluate, write bundle, record.

The steps below run in that order (``_execute``); the pure-PyTorch work is in reward_models.ml.
torch and reward_models.ml are imported inside the steps, so importing this module (the tasks
module does) never loads torch. Every write to a running run's row goes through _RunProgress.
"""

from __future__ import annotations

import logging
import os
import tempfile
import time
from dataclasses import dataclass
from datetime import timedelta
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from django.conf import settings
from django.db import transaction
from django.utils import timezone

from annotation.core.jobs import enqueue
from annotation.media.clips import clip_frames
from annotation.models import Clip, Segment
from config.celery import TASK_PROJECT_RESCORE
from reward_models.models import RewardModelRun
from reward_models.selectors import (
    preference_pairs_since,
    project_agreement,
    project_segments,
    segment_arrays,
    training_preferences,
)
from reward_models.services.bundles import bundle_load, bundle_store

if TYPE_CHECKING:
    from reward_models.ml.bundle import RewardBundle
    from reward_models.ml.data import PreferenceData
    from reward_models.ml.models import ResNetEncoder
    from reward_models.ml.normalize import RewardNormalization
    from reward_models.ml.train import TrainConfig, TrainResult

logger = logging.getLogger(__name__)

Status = RewardModelRun.Status


class ClaimLost(Exception):
    """Another worker took this run over (this one's heartbeat had expired): stop without writing."""


def run_claim_expiry() -> timedelta:
    """A running run whose heartbeat is older than this has lost its worker and is taken over."""
    return timedelta(seconds=settings.CLIPWISE_RUN_CLAIM_EXPIRY_S)


def run_worker_lost(run: RewardModelRun) -> bool:
    """Whether a running run's heartbeat is older than its expiry (its worker died)."""
    beat = run.heartbeat_at or run.started_at
    return run.status == Status.RUNNING and (beat is None or timezone.now() - beat >= run_claim_expiry())


def run_execute(*, run_id: int) -> str:
    """Train, evaluate and export one run; idempotent (a finished run, or one whose worker lives, is left alone)."""
    run = _claim(run_id)
    if run is None:
        return RewardModelRun.objects.filter(pk=run_id).values_list("status", flat=True).first() or "missing"
    progress = _RunProgress(run.pk, claimed_at=run.started_at)
    try:
        return _execute(run, progress)
    except ClaimLost:
        logger.warning("run %s was taken over by another worker; this one stops", run.pk)
        return "taken_over"
    except Exception as exc:
        logger.exception("run %s failed", run.pk)
        try:
            return progress.finish(Status.FAILED, error=f"{type(exc).__name__}: {exc}"[:4000])
        except ClaimLost:
            return "taken_over"


def _execute(run: RewardModelRun, progress: _RunProgress) -> str:
    """The steps after the claim, top to bottom; returns the run's final status."""
    import torch  # torch: lazy so the web never loads it

    torch.set_num_threads(int(os.environ.get("CLIPWISE_TRAIN_THREADS", os.cpu_count() or 1)))
    prepared = _build_data(run)
    progress.beat()
    config, result = _train(run, prepared, progress)
    if result.stopped_reason == "cancelled":
        return progress.finish(Status.CANCELLED)
    progress.beat()
    metrics = _evaluate(result, config, prepared.data)
    if run.init_from_id:
        metrics.update(_against_start(run, metrics, result.val_idx, config, prepared))
    normalization, traces = _normalize_and_trace(result, prepared)
    progress.beat()
    fields = _write_bundle(
        run, prepared=prepared, config=config, result=result, metrics=metrics, normalization=normalization,
        history=progress.history,
    )  # fmt: skip
    return _record_success(
        run, progress, metrics=metrics, traces=traces, n_pairs=int(prepared.data.num_pairs), **fields
    )


class _RunProgress:
    """The one writer of a running run's row: its per-epoch history, heartbeat, the cancel check, how it ended.

    Every write is conditional on the claim (the run is running and started at this worker's claim
    time): a worker whose claim expired and was taken over finds no row to write and stops.
    """

    def __init__(self, run_id: int, *, claimed_at: Any) -> None:
        self.run_id = run_id
        self.claimed_at = claimed_at
        self.history: list[dict[str, Any]] = []
        self._last_check = 0.0
        self._last_beat = time.monotonic()

    def write(self, **fields: Any) -> None:
        """Update the run's row, with the heartbeat (no lock: the claim made this worker its only writer).

        Raises:
            ClaimLost: another worker took the run over.
        """
        fields.setdefault("heartbeat_at", timezone.now())
        self._last_beat = time.monotonic()
        mine = RewardModelRun.objects.filter(pk=self.run_id, status=Status.RUNNING, started_at=self.claimed_at)
        if not mine.update(**fields):
            raise ClaimLost(self.run_id)

    def beat(self) -> None:
        """Refresh the heartbeat (between steps, and within an epoch every CLIPWISE_HEARTBEAT_S)."""
        self.write()

    def on_epoch(self, epoch: int, metrics: dict[str, Any]) -> None:
        """Record one epoch's metrics; run.epoch counts the selection pass (the refit's are in the history)."""
        self.history.append({k: v for k, v in metrics.items() if isinstance(v, (int, float, str, bool)) or v is None})
        counted = {} if metrics.get("phase") == "refit" else {"epoch": epoch}
        self.write(history=self.history, **counted)

    def should_stop(self) -> bool:
        """Whether someone asked to cancel the run (the database is asked at most once a second)."""
        now = time.monotonic()
        if now - self._last_beat >= settings.CLIPWISE_HEARTBEAT_S:
            self.beat()
        if now - self._last_check < 1.0:
            return False
        self._last_check = now
        return RewardModelRun.objects.filter(pk=self.run_id, cancel_requested=True).exists()

    def finish(self, status: str, **fields: Any) -> str:
        """Record the run's final status (and the fields that go with it); returns the status."""
        self.write(status=status, finished_at=timezone.now(), **fields)
        return status


# -- claim --------------------------------------------------------------------------------------


def _claim(run_id: int) -> RewardModelRun | None:
    """Mark a queued run as running; None if it is finished or its worker still beats (a duplicate message).

    A running run whose heartbeat expired lost its worker: it is taken over and starts over (or, if
    someone asked to cancel it, is cancelled).
    """
    with transaction.atomic():
        run = (
            RewardModelRun.objects.select_for_update(of=("self",))
            .select_related("project", "base_run", "init_from")
            .get(pk=run_id)
        )
        if run.finished:
            return None
        if run.status == Status.RUNNING and not run_worker_lost(run):
            return None
        now = timezone.now()
        if run.cancel_requested:
            run.status, run.finished_at = Status.CANCELLED, now
            run.save(update_fields=["status", "finished_at"])
            return None
        if run.status == Status.RUNNING:
            logger.warning("run %s: its worker stopped beating (lost): taking it over and starting it over", run.pk)
        run.status = Status.RUNNING
        run.started_at = run.heartbeat_at = now
        run.epoch = 0
        run.history = []
        run.save(update_fields=["status", "started_at", "heartbeat_at", "epoch", "history"])
        return run


# -- build data ---------------------------------------------------------------------------------


@dataclass
class _Prepared:
    """What the later steps need from the project: the pairs, every segment's model input, the runs reused."""

    data: PreferenceData
    """The usable pairs (decisive or equal) over the segments their inputs exist for."""
    inputs: dict[str, dict[int, Any]]
    """Model inputs by kind (obs and actions, embeddings, or frames), keyed by segment id."""
    segments: list[Segment]
    """The project's segments (for vision runs only those with a ready clip)."""
    true_returns: dict[int, float]
    """True returns of the segments that have one."""
    encoder: ResNetEncoder | None
    """The frozen encoder of a frozen-encoder vision run."""
    base_bundle: RewardBundle | None
    start_bundle: RewardBundle | None
    val_from: np.ndarray | None = None
    """A run that goes on from another: the pairs its start run never saw, which alone are held out."""


#: A run that goes on from another holds out only the pairs its start run never saw, when there
#: are at least this many; with fewer it holds out from every pair and says so (data/val_unseen).
MIN_UNSEEN_VAL_PAIRS = 10


def _build_data(run: RewardModelRun) -> _Prepared:
    """Select the run's preferences and load its segments' inputs (arrays, or embedded or raw clip frames)."""
    from reward_models.ml.data import preference_data_from_pairs  # torch: lazy so the web never loads it

    triples = training_preferences(project=run.project, label_filter=run.label_filter, voters=run.voters)
    labeled = {s for a, b, mu in triples if mu is not None for s in (a, b)}
    segments = list(project_segments(project=run.project, ready_only=run.architecture == "resnet18"))
    true_returns = {s.pk: s.true_return for s in segments if s.true_return is not None}
    successes = {s.pk: float(s.success) for s in segments if s.success is not None}
    base_bundle = bundle_load(run.base_run) if run.base_run_id else None
    start_bundle = bundle_load(run.init_from) if run.init_from_id else None
    inputs, encoder = _model_inputs(run, segments=segments, sources=(start_bundle, base_bundle))
    if run.architecture != RewardModelRun.Architecture.MLP:
        # Pairs whose clips are not rendered (yet) cannot train a vision model.
        available = next(iter(inputs.values()))
        triples = [t for t in triples if t[0] in available and t[1] in available]
    data = preference_data_from_pairs(
        triples,
        **inputs,
        true_returns=true_returns if labeled and labeled <= true_returns.keys() else None,
        successes=successes if labeled and labeled <= successes.keys() else None,
    )
    val_from = _unseen_by_start(run, data) if run.init_from_id else None
    return _Prepared(data, inputs, segments, true_returns, encoder, base_bundle, start_bundle, val_from)


def _unseen_by_start(run: RewardModelRun, data: PreferenceData) -> np.ndarray | None:
    """Indices of the pairs aggregated after the start run began (it read its labels then); None when too few.

    The start model was trained on (refit on) every pair it read, so holding those out again would
    report how well it remembers them, not how it does on new ones.
    """
    new = preference_pairs_since(project=run.project, since=run.init_from.started_at or run.init_from.created_at)
    ids, a, b = data.segment_ids, data.idx_a.tolist(), data.idx_b.tolist()
    unseen = [i for i in range(data.num_pairs) if (ids[a[i]], ids[b[i]]) in new]
    return np.asarray(unseen, dtype=np.int64) if len(unseen) >= MIN_UNSEEN_VAL_PAIRS else None


def _model_inputs(
    run: RewardModelRun, *, segments: list[Segment], sources: tuple[RewardBundle | None, ...]
) -> tuple[dict[str, dict[int, Any]], ResNetEncoder | None]:
    """The segments' model inputs by kind, and the frozen encoder that embedded them (vision, frozen only)."""
    if run.architecture == RewardModelRun.Architecture.MLP:
        arrays = segment_arrays(segments=segments)
        return {
            "obs": {k: v.observations for k, v in arrays.items()},
            "actions": {k: v.actions for k, v in arrays.items()},
        }, None
    frames = {c.segment_id: clip_frames(clip=c) for c in Clip.objects.filter(segment__in=segments, status="ready")}
    if run.encoder_mode != RewardModelRun.EncoderMode.FROZEN:
        return {"frames": frames}, None
    from reward_models.ml.models import precompute_embeddings  # torch: lazy so the web never loads it

    encoder = _frozen_encoder(run, seed=int(run.hyperparameters.get("seed", 0)), sources=sources)
    return {"embeddings": {k: precompute_embeddings(encoder, f) for k, f in frames.items()}}, encoder  # once per clip


def _frozen_encoder(run: RewardModelRun, *, seed: int, sources: tuple[RewardBundle | None, ...]) -> ResNetEncoder:
    """The frozen ResNet-18 of a vision run: the start or base run's encoder, ImageNet weights, or a seeded init.

    A head trained on one encoder's embeddings means nothing on another's, so a fine-tune
    and a composite reuse the encoder their other run was trained with.
    """
    import torch  # torch: lazy so the web never loads it

    from reward_models.ml.models import ResNetEncoder, load_pretrained_encoder  # torch: lazy, as above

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


# -- train --------------------------------------------------------------------------------------


def _train(run: RewardModelRun, prepared: _Prepared, progress: _RunProgress) -> tuple[TrainConfig, TrainResult]:
    """Train the ensemble (a fine-tune when the run starts from another), recording each epoch."""
    from reward_models.ml.models import ModelConfig  # torch: lazy so the web never loads it
    from reward_models.ml.train import TrainConfig, train_reward_model  # torch: lazy, as above

    model_cfg = ModelConfig(
        architecture=run.architecture, encoder_mode=run.encoder_mode, pretrained_path=run.pretrained_weights or None
    )
    make = TrainConfig.finetune if run.init_from_id else TrainConfig
    config = make(ensemble_size=run.ensemble_size, model=model_cfg, device=train_device(), **dict(run.hyperparameters))
    result = train_reward_model(
        config,
        prepared.data,
        base_model=prepared.base_bundle.model if prepared.base_bundle else None,
        init_from=prepared.start_bundle.model if prepared.start_bundle else None,
        on_epoch=progress.on_epoch,
        should_stop=progress.should_stop,
        val_from=prepared.val_from,
    )
    # Evaluation, normalisation and the bundle run on the CPU, where the data and the exporters are.
    result.model.cpu()
    if result.selected is not None:
        result.selected.cpu()
    return config, result


def train_device(setting: str | None = None) -> str:
    """The torch device this train worker uses: CLIPWISE_TRAIN_DEVICE, "auto" (default) being CUDA when the host has it.

    The same code on every host: a GPU host runs the train queue on CUDA by itself, a CPU host on
    its cores. An explicit "cuda" (or "cuda:1") on a host without CUDA is an error that says so,
    rather than a silent fall back to the CPU.
    """
    import torch  # torch: lazy so the web never loads it

    setting = (setting or getattr(settings, "CLIPWISE_TRAIN_DEVICE", "auto")).strip().lower()
    if setting == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if setting.startswith("cuda") and not torch.cuda.is_available():
        raise RuntimeError(
            f"CLIPWISE_TRAIN_DEVICE={setting} but this host has no CUDA device torch can use; "
            "set it to auto or cpu, or route the train queue to a GPU host."
        )
    return setting


# -- evaluate -----------------------------------------------------------------------------------


def _evaluate(result: TrainResult, config: TrainConfig, data: PreferenceData) -> dict[str, Any]:
    """Held-out metrics, plus how training went (epochs, why it stopped, time) and the data's size."""
    from reward_models.ml.evaluate import evaluate_model  # torch: lazy so the web never loads it

    # Held-out figures describe the model that did not see the validation pairs: the selection
    # pass's when the exported model was refit on every pair.
    metrics = evaluate_model(
        result.selected or result.model, data, pair_index=result.val_idx, noise=config.noise, prefix="eval"
    )
    metrics.update({k: v for k, v in result.best_metrics.items() if isinstance(v, (int, float))})
    metrics["train/epochs"] = len(result.history)
    if result.refit_history:
        metrics["train/refit_epochs"] = len(result.refit_history)
        metrics["train/refit_pairs"] = int(data.num_pairs)
    metrics["train/stopped_reason"] = str(result.stopped_reason)
    metrics["train/elapsed_s"] = round(result.elapsed_s, 2)
    metrics["train/device"] = config.device
    metrics["data/pairs"] = int(data.num_pairs)
    metrics["data/val_pairs"] = int(len(result.val_idx))
    return metrics


def _against_start(
    run: RewardModelRun, metrics: dict[str, Any], val_idx: np.ndarray, config: TrainConfig, prepared: _Prepared
) -> dict[str, Any]:
    """A run from another: whether it held out only new pairs, and how its start model does on them.

    The new pairs of a loop with active selection are the ones the models disagreed on, so their
    accuracy is below a random split's (0.68-0.77 where random new pairs scored 0.87-0.95). A run
    above chance and no worse on them than its usable start model is usable too: of the two, it is
    the better model of the policy's newest behaviour (``eval/usable_by_start`` says so).
    """
    from reward_models.ml.evaluate import evaluate_model, is_usable_after_start  # torch: lazy so the web never loads it

    figures: dict[str, Any] = {"data/val_unseen": prepared.val_from is not None}
    if prepared.val_from is None or prepared.start_bundle is None or not len(val_idx):
        return figures
    start = evaluate_model(
        prepared.start_bundle.model, prepared.data, pair_index=val_idx, noise=config.noise, prefix="start"
    )["start/accuracy"]
    figures["eval/start_accuracy"] = start
    accuracy = metrics.get("eval/accuracy", float("nan"))
    if not metrics.get("eval/usable") and is_usable_after_start(accuracy, start, start_usable=run.init_from.usable):
        figures["eval/usable"] = figures["eval/usable_by_start"] = True
    return figures


def _normalize_and_trace(result: TrainResult, prepared: _Prepared) -> tuple[RewardNormalization, list[dict[str, Any]]]:
    """Reward normalization over the project's segments (not only the labeled ones), and 20 per-step traces."""
    import torch  # torch: lazy so the web never loads it

    from reward_models.ml.data import preference_data_from_pairs  # torch: lazy, as above
    from reward_models.ml.evaluate import pick_trace_segments, segment_returns  # torch: lazy, as above
    from reward_models.ml.models import per_step_reward  # torch: lazy, as above
    from reward_models.ml.normalize import compute_normalization  # torch: lazy, as above

    model, inputs = result.model, prepared.inputs
    available = next(iter(inputs.values()))
    reference = preference_data_from_pairs(
        [(s.pk, s.pk, 0.5) for s in prepared.segments if s.pk in available], **inputs
    )
    normalization = compute_normalization(model, reference.segment_inputs())
    returns = segment_returns(model, reference.segment_inputs()).mean(axis=0)
    traces = []
    with torch.no_grad():
        for i in pick_trace_segments(returns, n=20):
            seg_id = reference.segment_ids[int(i)]
            one = tuple(t[int(i) : int(i) + 1] for t in reference.segment_inputs())
            per_step = per_step_reward(model, *one)[0].cpu().numpy()
            per_step = (per_step - normalization.mean) / normalization.std
            traces.append(
                {"segment": seg_id, "predicted_return": float(per_step.sum()),
                 "true_return": prepared.true_returns.get(seg_id), "rewards": [round(float(x), 4) for x in per_step]}
            )  # fmt: skip
    return normalization, traces


# -- write bundle -------------------------------------------------------------------------------


def _write_bundle(
    run: RewardModelRun,
    *,
    prepared: _Prepared,
    config: TrainConfig,
    result: TrainResult,
    metrics: dict[str, Any],
    normalization: RewardNormalization,
    history: list[dict[str, Any]],
) -> dict[str, Any]:
    """Save the bundle in a temporary directory, zip it and upload both to storage; returns the run fields that record it."""
    from reward_models.ml.bundle import save_bundle  # torch: lazy so the web never loads it
    from reward_models.ml.data import data_hash, label_counts  # torch: lazy, as above

    project, data = run.project, prepared.data
    counts, digest = label_counts(data), data_hash(data)
    with tempfile.TemporaryDirectory(prefix="clipwise-bundle-") as tmp:  # staged here, then uploaded
        directory = save_bundle(
            Path(tmp) / "bundle",
            model=result.model,
            normalization=normalization,
            config={"train": config.to_dict(), "run": run.pk, "project": project.name, "environment": project.environment,
                    "label_filter": run.label_filter, "voters": run.voters, "base_run": run.base_run_id, "init_from": run.init_from_id},
            metrics=metrics,
            label_counts=counts,
            data_hash=digest,
            agreement=project_agreement(project=project),
            segment_length=int(data.segment_length),
            noise=config.noise,
            encoder=prepared.encoder,
            history=history,
            name=f"Clipwise reward model: {project.name}, run {run.pk}",
        )  # fmt: skip
        stored = bundle_store(run=run, directory=directory)
    return {"label_counts": counts, "data_hash": digest, **stored}


# -- record -------------------------------------------------------------------------------------


def _record_success(
    run: RewardModelRun,
    progress: _RunProgress,
    *,
    metrics: dict[str, Any],
    traces: list[dict[str, Any]],
    n_pairs: int,
    **bundle: Any,
) -> str:
    """Mark the run succeeded with its figures and bundle, then queue the project's re-scoring (active selection)."""
    status = progress.finish(
        Status.SUCCEEDED,
        metrics=_jsonable(metrics),
        traces=traces,
        usable=bool(metrics.get("eval/usable")),
        n_preferences=n_pairs,
        **bundle,
    )
    enqueue(TASK_PROJECT_RESCORE, run.pk)
    logger.info("run %s finished: %s", run.pk, {k: metrics[k] for k in metrics if k.startswith("eval/")})
    return status


def _jsonable(metrics: dict[str, Any]) -> dict[str, Any]:
    """The metrics a JSON field can hold: numpy scalars as Python numbers, non-finite floats as None."""
    out = {}
    for k, v in metrics.items():
        if isinstance(v, (np.floating, np.integer)):
            v = v.item()
        if isinstance(v, float) and not np.isfinite(v):
            v = None
        if isinstance(v, (int, float, str, bool)) or v is None:
            out[k] = v
    return out
