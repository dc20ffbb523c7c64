"""Train a Bradley-Terry reward-model ensemble on preference pairs.

Reads top to bottom like a CleanRL script: seed, data (split + bootstrap), model, loop,
evaluate, restore best. What makes it cheap (PERFORMANCE-NOTES: equal work is FLOP-bound):

- every step computes each unique segment of the minibatch once, for all members at once
  (bootstrap resamples become per-member pair weights, so members share minibatches);
- validation computes each unique validation segment once per epoch;
- a frozen base model's segment returns are computed once before training;
- head-only fine-tuning precomputes the frozen trunk's features once;
- early stopping on the ensemble's validation loss (patience), restoring the best epoch.

After early stopping, fresh members are refit on every pair (validation pairs included) for
the epochs the selection pass chose, so the returned model uses every label it was given; its
time is at most 1/(1 - val_fraction) of the selection pass's (fewer epochs over more pairs).
Input standardisation of fresh members is fitted on the segments of the pairs each pass trains
on, never on held-out ones.

Example::

    from reward_models.ml.data import PreferenceData
    from reward_models.ml.train import TrainConfig, ensemble_returns, train_reward_model

    data = PreferenceData(idx_a=ia, idx_b=ib, mu_a=mu, segments_obs=obs, segments_act=act)
    result = train_reward_model(TrainConfig(seed=1), data)
    result.model                 # the returned Ensemble (refit on every pair), eval mode
    result.metrics               # describes result.model: train/accuracy, train/loss, train/pairs
                                 # on the pairs it was trained on; selection/val/accuracy,
                                 # selection/val/loss: the held-out estimate of the selection pass
    result.refit_history         # per-epoch train/loss, train/accuracy of the refit
    result.refit_skipped         # None, or why the returned model did not see every pair
    returns = ensemble_returns(result.model, obs, act)  # (K, S) numpy segment returns

Shapes: ``obs`` (S, L, obs_dim) and ``act`` (S, L, act_dim) hold one observation per action
(trim the observation after the last action); a mismatch raises a ValueError that says so.
"""

from __future__ import annotations

import copy
import logging
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np
import torch
from torch import Tensor, nn

from reward_models.ml.data import PreferenceData, bootstrap_weights, check_segment_shapes, split_pairs
from reward_models.ml.loss import preference_accuracy, preference_loss, preference_nll, preference_probability
from reward_models.ml.models import (
    Ensemble,
    ModelConfig,
    VisionHead,
    VisionReward,
    build_member,
    model_input_kind,
    per_step_reward,
)

logger = logging.getLogger(__name__)

StoppedReason = Literal["early_stopping", "max_epochs", "cancelled"]

#: Head-only training precomputes the trunk features of every segment when they fit in this
#: many bytes (K * S * L * hidden * 4); above it, features are recomputed per step without grad.
FEATURE_CACHE_BYTES = 256 * 2**20


@dataclass
class TrainConfig:
    """Hyperparameters of one reward-model training run (defaults follow the paper)."""

    lr: float = 1e-4
    """Adam learning rate."""
    batch_size: int = 64
    """Pairs per gradient step."""
    max_epochs: int = 100
    """Upper bound on passes over the training pairs."""
    val_fraction: float = 0.2
    """Fraction of pairs held out (seeded, by pair) for validation and early stopping."""
    patience: int = 20
    """Stop when validation has not improved for this many epochs (see select, stop_metric).
    With 60-140 validation pairs (300-700 labels) the loss is noisy: patience 10 stopped one of
    three training seeds at epoch 7 on the reward bench's 300 labels (3-6 points below the others);
    with the refit, 20 moved their mean from 0.895 to 0.913 (bench/RESULTS.md)."""
    min_delta: float = 0.0
    """The stop metric must improve by more than this to count as an improvement."""
    select: Literal["ensemble", "member"] = "ensemble"
    """Early stopping and best-epoch choice on the ensemble's validation metrics (all members
    restored to one epoch), or per member on its own (members may stop at different epochs)."""
    stop_metric: Literal["loss", "accuracy"] = "loss"
    """Early-stopping / best-epoch criterion: "loss" (validation cross-entropy) or "accuracy"
    (validation accuracy on decisive pairs, ties broken by lower loss). Loss is the default:
    with 20% of a few hundred noisy labels, accuracy moves in steps of 1-2% and stopped
    HalfCheetah runs at epoch 4-12, 3-6 points of held-out accuracy below the loss rule."""
    ensemble_size: int = 3
    """Number of ensemble members K (ignored when init_from is an Ensemble: its size is kept)."""
    noise: float = 0.1
    """Random-answer probability of the preference model: P = noise/2 + (1-noise) sigmoid(dR).
    Half of a random answer is right, so labels that are wrong a share e of the time are matched by
    noise = 2e (annotation.quality.figures.label_error suggests it per project). On the reward bench, whose
    labels are 10% wrong, 0.2 instead of 0.1 gained 0.85 points of held-out accuracy at 300 labels
    on the mean of eight training seeds, and nothing beyond noise at 700 (bench/RESULTS.md)."""
    weight_decay: float = 0.0
    """Adam L2 weight decay."""
    seed: int = 0
    """Seeds the split, the bootstrap, the batch order and the initial weights."""
    bootstrap: bool = True
    """Give each member its own bootstrap resample of the training pairs (as pair weights)."""
    head_only: bool = False
    """Train only each member's head (final layer / vision MLP head); everything else is frozen."""
    threads: int | None = None
    """torch intra-op threads for this run (None: leave the process setting); restored after."""
    device: str = "cpu"
    """torch device, e.g. "cpu" or "cuda"."""
    eval_batch_segments: int = 256
    """Segments per forward pass when evaluating without gradients."""
    refit: bool = True
    """After early stopping, train fresh members (same initial weights) on every pair,
    validation pairs included, for the chosen number of epochs, and return those. The
    validation figures stay the selection pass's: they are the held-out estimate, and
    ``TrainResult.selected`` is the model they describe. On the reward bench it gained 1.9
    points of held-out accuracy at 300 labels and 1.0 at 700 on the mean of three training
    seeds, and nothing on the bench's own seed (bench/RESULTS.md). Needs a validation split."""
    refit_max_pairs: int | None = None
    """None (default): always refit, so the returned model is trained on every label. A number
    skips the refit above that many pairs (the refit costs at most 1/(1 - val_fraction) of the
    selection pass); the result then says so in ``refit_skipped`` and a warning is logged."""
    model: ModelConfig = field(default_factory=ModelConfig)
    """Architecture of fresh members (unused when init_from is given)."""

    @classmethod
    def finetune(cls, **overrides: Any) -> TrainConfig:
        """Defaults for training on from a finished model: its head only at lr 1e-5 for 20 epochs.

        ``head_only=False`` trains every layer on from the start model (continual training, as a
        closed loop retrains on its growing labels) at a fresh run's lr, for 20 epochs.
        """
        values: dict[str, Any] = {"head_only": True, "lr": 1e-5, "max_epochs": 20}
        if overrides.get("head_only") is False:
            del values["lr"]
        values.update(overrides)
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form, for bundles and run records."""
        d = asdict(self)
        d["model"] = self.model.to_dict()
        return d


@dataclass
class TrainResult:
    """What a training run produced."""

    model: Ensemble
    """The trained ensemble, each member restored to its best epoch, in eval mode; its
    ``base`` is the frozen base model when one was used (so model(...) is r_new + r_base)."""
    history: list[dict[str, Any]]
    """Per-epoch metrics: epoch, train/loss, train/accuracy, val/accuracy, val/loss,
    val/member_accuracy, val/member_loss, time/epoch_s, time/elapsed_s."""
    best_states: list[dict[str, Tensor]]
    """Per-member state_dict of the returned model (its best validation epoch, or the refit's
    state at that epoch)."""
    best_epochs: list[int]
    """Per-member epoch (1-based) whose state was restored; 0 means the initial weights."""
    best_metrics: dict[str, Any]
    """Validation metrics (val/... keys; empty without validation) of the selection pass's
    restored model, ``selected`` when there was a refit. Kept for callers that read it;
    ``metrics`` describes the returned model and repeats these as selection/val/...."""
    stopped_reason: StoppedReason
    """Why training ended: early_stopping, max_epochs or cancelled (should_stop returned True)."""
    train_idx: np.ndarray
    """Pair indices (into the input data) used for training."""
    val_idx: np.ndarray
    """Pair indices held out for validation."""
    elapsed_s: float
    """Wall time of the run (without time spent in epoch_eval)."""
    counters: dict[str, int] = field(default_factory=dict)
    """Work done: train_segment_steps / eval_segment_steps (per member, forward passes)."""
    selected: Ensemble | None = None
    """With a refit: the selection pass's model (trained on train_idx only, restored to its best
    epoch), which best_metrics and any held-out evaluation on val_idx describe. None otherwise."""
    refit_history: list[dict[str, Any]] = field(default_factory=list)
    """Per-epoch metrics of the refit pass (phase "refit", train/... only); empty without one."""
    metrics: dict[str, Any] = field(default_factory=dict)
    """Figures of the returned ``model``: train/accuracy, train/loss, train/member_accuracy,
    train/member_loss, train/pairs, train/decisive_pairs on the pairs it was trained on (eval
    mode, after training), train/epochs (epochs it trained), train/refit (whether it is the
    refit) and train/all_pairs (whether it saw every pair); plus the selection pass's held-out
    figures as selection/val/accuracy, selection/val/loss, ... (after a refit the returned model
    has seen those pairs, so these are the estimate of its accuracy on new pairs)."""
    trained_idx: np.ndarray | None = None
    """Pair indices the returned model was trained on: every pair after a refit or without a
    validation split, else train_idx."""
    refit_skipped: str | None = None
    """None when the returned model was trained on every pair; otherwise why not (refit off,
    over refit_max_pairs, best epoch 0, cancelled)."""


def train_reward_model(
    config: TrainConfig,
    data: PreferenceData,
    *,
    base_model: nn.Module | None = None,
    init_from: nn.Module | None = None,
    on_epoch: Callable[[int, dict[str, Any]], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    epoch_eval: Callable[[Ensemble], dict[str, Any]] | None = None,
    val_from: np.ndarray | None = None,
) -> TrainResult:
    """Train an ensemble of reward models on preference pairs; see the module docstring.

    Args:
        config: hyperparameters; ``TrainConfig.finetune()`` for head-only fine-tuning.
        data: labeled pairs over unique segments (can't-tell already dropped).
        base_model: a finished model (Ensemble or member) used as a frozen additive bias:
            r_total = r_new + r_base. Its parameters get requires_grad False and never change.
        init_from: a finished model to start from (deep-copied, never modified). With an
            Ensemble its members are copied and its base is kept unless base_model is given;
            a single member is replicated K times.
        on_epoch: called after each epoch with (epoch, metrics), e.g. to report progress.
        should_stop: polled before every step; returning True cancels the run (best states
            so far are still restored, stopped_reason "cancelled").
        epoch_eval: optional extra evaluation after each epoch, called with the live
            (not yet restored) ensemble, base included; its metrics join that epoch's
            history entry. Its time is excluded from time/elapsed_s and elapsed_s and
            reported as time/epoch_eval_s.
        val_from: pair indices the validation pairs are drawn from (default: every pair), as many
            as ``val_fraction`` asks and at most all of them. A model that goes on from
            ``init_from`` should hold out only pairs the start model never saw, or its held-out
            figures describe pairs it has learnt.

    Returns:
        TrainResult with the restored ensemble, history and best states.
    """
    previous_threads = torch.get_num_threads()
    if config.threads:
        torch.set_num_threads(config.threads)
    try:
        return _train(
            config,
            data,
            base_model=base_model,
            init_from=init_from,
            on_epoch=on_epoch,
            should_stop=should_stop,
            epoch_eval=epoch_eval,
            val_from=val_from,
        )
    finally:
        torch.set_num_threads(previous_threads)


def _train(
    config: TrainConfig,
    data: PreferenceData,
    *,
    base_model: nn.Module | None,
    init_from: nn.Module | None,
    on_epoch: Callable[[int, dict[str, Any]], None] | None,
    should_stop: Callable[[], bool] | None,
    epoch_eval: Callable[[Ensemble], dict[str, Any]] | None,
    val_from: np.ndarray | None,
) -> TrainResult:
    t_start = time.perf_counter()
    excluded_s = 0.0  # time spent in epoch_eval
    if data.num_pairs == 0:
        raise ValueError("no training pairs")
    device = torch.device(config.device)

    # --- seed -------------------------------------------------------------------------
    rng = np.random.default_rng(config.seed)

    # --- data: split by pair, bootstrap weights per member ------------------------------
    if base_model is None and isinstance(init_from, Ensemble):
        base_model = init_from.base
    train_idx, val_idx = split_pairs(data.num_pairs, config.val_fraction, rng, candidates=val_from)
    data = data.to(device)
    va_a, va_b, va_mu = data.idx_a[val_idx], data.idx_b[val_idx], data.mu_a[val_idx]
    seg_len = data.segment_length
    counters = {"train_segment_steps": 0, "eval_segment_steps": 0}
    base_returns = torch.zeros(data.num_segments, device=device)
    if base_model is not None:
        base_model.requires_grad_(False)
        base_model.to(device).eval()
        base_returns = _chunked_returns(
            lambda seg: per_step_reward(base_model, *data.segment_inputs(seg)).sum(-1).unsqueeze(0),
            torch.arange(data.num_segments, device=device),
            config.eval_batch_segments,
        )[0]
        counters["eval_segment_steps"] += data.num_segments * seg_len

    # --- model ------------------------------------------------------------------------
    fit = _Fit(config, data, init_from, base_model, base_returns, counters, train_idx, rng)
    members, ensemble = fit.members, fit.ensemble
    k = len(members)

    def validate() -> dict[str, Any]:
        if len(val_idx) == 0:
            return {}
        ensemble.eval()
        ra, rb = _pair_returns(
            fit.segment_returns, base_returns, va_a, va_b, config.eval_batch_segments, counters, seg_len
        )
        return _pair_metrics(ra, rb, va_mu, noise=config.noise, prefix="val")

    # --- loop -------------------------------------------------------------------------
    history: list[dict[str, Any]] = []
    best_key = [(-math.inf, -math.inf)] * k
    best_epochs = [0] * k
    best_states = [_clone_state(m) for m in members]
    since_best = [0] * k
    stopped: StoppedReason = "max_epochs"
    for epoch in range(1, config.max_epochs + 1):
        t_epoch = time.perf_counter()
        metrics = fit.epoch(should_stop)
        if metrics is None:
            stopped = "cancelled"
            break
        metrics = {"epoch": epoch, **metrics}
        val = validate()
        metrics.update(val)
        if val:
            if config.select == "ensemble":  # one decision for all members, on the ensemble's metrics
                keys = [(val["val/accuracy"], -val["val/loss"])] * k
            else:
                keys = [(a, -v) for a, v in zip(val["val/member_accuracy"], val["val/member_loss"], strict=True)]
            for i, key in enumerate(keys):
                if _improved(config, key, best_key[i]):
                    best_key[i], best_epochs[i], since_best[i] = key, epoch, 0
                    best_states[i] = _clone_state(members[i])
                else:
                    since_best[i] += 1
        else:  # no validation pairs: keep the last epoch
            best_epochs = [epoch] * k
            best_states = [_clone_state(mm) for mm in members]
        metrics["time/epoch_s"] = time.perf_counter() - t_epoch
        if epoch_eval is not None:
            t_eval = time.perf_counter()
            metrics.update(epoch_eval(Ensemble(members, base=base_model)))
            ensemble.train()
            metrics["time/epoch_eval_s"] = time.perf_counter() - t_eval
            excluded_s += metrics["time/epoch_eval_s"]
        metrics["time/elapsed_s"] = time.perf_counter() - t_start - excluded_s
        history.append(metrics)
        if on_epoch is not None:
            on_epoch(epoch, metrics)
        if val and all(s >= config.patience for s in since_best):
            stopped = "early_stopping"
            break

    # --- restore best and evaluate --------------------------------------------------------
    fit.restore(best_states)
    best_metrics = validate()
    if best_metrics:
        best_metrics["val/best_epochs"] = list(best_epochs)
    selected = Ensemble(members, base=base_model).eval()

    # --- refit on every pair for the chosen epochs ------------------------------------------
    refit_epochs = max(best_epochs)
    final, final_fit, refit_history = selected, fit, []
    skipped = _refit_skipped(config, stopped, data.num_pairs, len(train_idx), len(val_idx), refit_epochs)
    if skipped is None and len(val_idx) > 0:
        all_idx = np.sort(np.concatenate([train_idx, val_idx]))
        refit = _Fit(config, data, init_from, base_model, base_returns, counters, all_idx, rng)
        states: list[dict[str, Tensor] | None] = [
            None if e else _clone_state(m) for e, m in zip(best_epochs, refit.members, strict=True)
        ]
        for j in range(1, refit_epochs + 1):
            t_epoch = time.perf_counter()
            metrics = refit.epoch(should_stop)
            if metrics is None:
                stopped = "cancelled"
                break
            for i, e in enumerate(best_epochs):  # a member whose best epoch was e stops at e
                if e == j:
                    states[i] = _clone_state(refit.members[i])
            metrics = {
                "epoch": j,
                "phase": "refit",
                "refit/epochs": refit_epochs,
                "refit/pairs": len(all_idx),
                **metrics,
            }
            metrics["time/epoch_s"] = time.perf_counter() - t_epoch
            metrics["time/elapsed_s"] = time.perf_counter() - t_start - excluded_s
            refit_history.append(metrics)
            if on_epoch is not None:
                on_epoch(j, metrics)
        if stopped != "cancelled":
            refit.restore([st for st in states if st is not None])
            final = Ensemble(refit.members, base=base_model).eval()
            final_fit = refit
        else:
            skipped = "cancelled during the refit: the selection pass's model is returned"
    if skipped is not None and stopped != "cancelled":
        level = logging.INFO if not config.refit else logging.WARNING
        logger.log(level, "the returned reward model was not trained on every pair: %s", skipped)

    # --- describe the returned model ---------------------------------------------------------
    trained_idx = np.arange(data.num_pairs) if final is not selected else train_idx
    final_fit.ensemble.eval()
    ra, rb = _pair_returns(
        final_fit.segment_returns,
        base_returns,
        data.idx_a[trained_idx],
        data.idx_b[trained_idx],
        config.eval_batch_segments,
        counters,
        seg_len,
    )
    result_metrics: dict[str, Any] = _pair_metrics(ra, rb, data.mu_a[trained_idx], noise=config.noise, prefix="train")
    result_metrics["train/epochs"] = len(refit_history) if final is not selected else max(best_epochs, default=0)
    result_metrics["train/refit"] = final is not selected
    result_metrics["train/all_pairs"] = len(trained_idx) == data.num_pairs
    result_metrics.update({f"selection/{k}": v for k, v in best_metrics.items()})
    return TrainResult(
        model=final,
        history=history,
        best_states=[_clone_state(m) for m in final.members],
        best_epochs=best_epochs,
        best_metrics=best_metrics,
        stopped_reason=stopped,
        train_idx=train_idx,
        val_idx=val_idx,
        elapsed_s=time.perf_counter() - t_start - excluded_s,
        counters=counters,
        selected=selected if final is not selected else None,
        refit_history=refit_history,
        metrics=result_metrics,
        trained_idx=trained_idx,
        refit_skipped=skipped,
    )


def _refit_skipped(
    config: TrainConfig, stopped: StoppedReason, n_pairs: int, n_train: int, n_val: int, refit_epochs: int
) -> str | None:
    """Why no refit runs (None: it runs, or no validation split kept any pair out)."""
    if n_val == 0:
        return None
    if stopped == "cancelled":
        return "cancelled before the refit: the selection pass's model is returned"
    held_out = f"it was trained on {n_train} of the {n_pairs} pairs ({n_val} held out for validation)"
    if not config.refit:
        return f"refit is off (TrainConfig.refit=False): {held_out}"
    if config.refit_max_pairs is not None and n_pairs > config.refit_max_pairs:
        return f"{n_pairs} pairs exceed refit_max_pairs={config.refit_max_pairs}, so no refit ran: {held_out}"
    if refit_epochs == 0:
        return "the selection pass kept the initial weights (best epoch 0): no epoch to refit"
    return None


@torch.no_grad()
def ensemble_returns(model: nn.Module, obs: Any, actions: Any = None, *, batch_segments: int = 256) -> np.ndarray:
    """Predicted return of each segment for each ensemble member, base model included.

    Args:
        model: TrainResult.model (an Ensemble of K members) or a single state member (K = 1).
        obs: (S, L, obs_dim) observations, numpy or torch; observation t is the one action t
            was taken in.
        actions: (S, L, act_dim) actions, required when the model reads actions.
        batch_segments: segments per forward pass.

    Returns:
        float32 numpy array (K, S): sum over the L steps of each member's per-step reward
        (unnormalised; the bundle's normalisation applies to per-step rewards).

    Raises:
        ValueError: the arrays are not (S, L, ...) or disagree on S or L.
    """
    check_segment_shapes(observations=obs, actions=actions)
    if model_input_kind(model) != "state":
        raise TypeError(f"ensemble_returns scores state models; this one reads {model_input_kind(model)}")
    ensemble = model if isinstance(model, Ensemble) else Ensemble([model])
    device = next(ensemble.parameters()).device
    o = torch.as_tensor(np.asarray(obs), dtype=torch.float32, device=device)
    a = None if actions is None else torch.as_tensor(np.asarray(actions), dtype=torch.float32, device=device)
    was_training = ensemble.training
    ensemble.eval()
    try:
        out = [
            ensemble(o[i : i + batch_segments], None if a is None else a[i : i + batch_segments]).sum(-1)
            for i in range(0, o.shape[0], batch_segments)
        ]
    finally:
        ensemble.train(was_training)
    if not out:
        return np.zeros((ensemble.size, 0), np.float32)
    return torch.cat(out, dim=-1).float().cpu().numpy()


class _Fit:
    """Members, optimizer and one-epoch step over a fixed set of training pairs.

    The selection pass and the refit each make one; the refit's members start from the same
    initial weights (same seed, or copies of init_from) and see every pair.
    """

    def __init__(
        self,
        config: TrainConfig,
        data: PreferenceData,
        init_from: nn.Module | None,
        base_model: nn.Module | None,
        base_returns: Tensor,
        counters: dict[str, int],
        pair_idx: np.ndarray,
        rng: np.random.Generator,
    ) -> None:
        device = torch.device(config.device)
        self.config, self.data, self.base_returns, self.counters, self.rng = config, data, base_returns, counters, rng
        self.members = _initial_members(config, data, init_from, _pair_segments(data, pair_idx))
        k = len(self.members)
        for kind_model in [self.members[0]] + ([base_model] if base_model is not None else []):
            if model_input_kind(kind_model) != data.kind:
                raise ValueError(
                    f"{type(kind_model).__name__} reads {model_input_kind(kind_model)}, data holds {data.kind}"
                )
        self.ensemble = Ensemble(self.members).to(device)
        n = len(pair_idx)
        boot = bootstrap_weights(n, k, rng) if config.bootstrap else np.ones((k, n), np.float32)
        self.boot_w = torch.as_tensor(boot, device=device)
        self.pair_a, self.pair_b, self.pair_mu = data.idx_a[pair_idx], data.idx_b[pair_idx], data.mu_a[pair_idx]
        self.n = n
        head_only = config.head_only or _encoder_frozen(self.members[0])
        if isinstance(self.members[0], VisionHead):
            head_only = False  # a VisionHead is all head: train it whole on the embeddings
        if head_only:
            for m in self.members:
                m.requires_grad_(False)
                m.head.requires_grad_(True)
            self.segment_returns = _head_only_scorer(self.members, data, config, counters)
        else:
            ensemble = self.ensemble

            def segment_returns(seg: Tensor) -> Tensor:
                return ensemble.member_rewards(*data.segment_inputs(seg)).sum(-1)

            self.segment_returns = segment_returns
        params = [p for p in self.ensemble.parameters() if p.requires_grad]
        if not params:
            raise ValueError("nothing to train: every parameter is frozen")
        self.optimizer = torch.optim.Adam(params, lr=config.lr, weight_decay=config.weight_decay)

    def epoch(self, should_stop: Callable[[], bool] | None) -> dict[str, float] | None:
        """One shuffled pass; train/loss and train/accuracy, or None when cancelled."""
        cfg, seg_len = self.config, self.data.segment_length
        self.ensemble.train()
        perm = torch.as_tensor(self.rng.permutation(self.n), device=self.boot_w.device)
        loss_sum = acc_sum = 0.0
        seen = decisive_seen = 0
        for start in range(0, self.n, cfg.batch_size):
            if should_stop is not None and should_stop():
                return None
            b = perm[start : start + cfg.batch_size]
            nb = b.shape[0]
            seg, inverse = torch.unique(torch.cat([self.pair_a[b], self.pair_b[b]]), return_inverse=True)
            returns = self.segment_returns(seg) + self.base_returns[seg]  # (K, U): each unique segment once
            self.counters["train_segment_steps"] += int(seg.shape[0]) * seg_len
            ra, rb = returns[:, inverse[:nb]], returns[:, inverse[nb:]]
            loss, m = preference_loss(ra, rb, self.pair_mu[b], noise=cfg.noise, weights=self.boot_w[:, b])
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.optimizer.step()
            loss_sum += m["train/loss"] * nb
            seen += nb
            if m["train/decisive_pairs"]:
                acc_sum += m["train/accuracy"] * m["train/decisive_pairs"]
                decisive_seen += int(m["train/decisive_pairs"])
        return {
            "train/loss": loss_sum / max(seen, 1),
            "train/accuracy": acc_sum / decisive_seen if decisive_seen else float("nan"),
        }

    def restore(self, states: list[dict[str, Tensor]]) -> None:
        """Load each member's chosen state; parameters trainable again (a frozen encoder stays frozen)."""
        for m, state in zip(self.members, states, strict=True):
            m.load_state_dict(state)
            m.requires_grad_(True)
            if _encoder_frozen(m):
                m.encoder.requires_grad_(False)  # type: ignore[union-attr]


def _pair_segments(data: PreferenceData, pair_idx: np.ndarray) -> Tensor:
    """Sorted unique indices of the segments the selected pairs compare."""
    idx = torch.as_tensor(np.asarray(pair_idx), dtype=torch.int64, device=data.idx_a.device)
    return torch.unique(torch.cat([data.idx_a[idx], data.idx_b[idx]]))


def _initial_members(
    config: TrainConfig, data: PreferenceData, init_from: nn.Module | None, segments: Tensor
) -> list[nn.Module]:
    """Fresh members seeded from config.seed, or deep copies of init_from's members.

    Fresh state members standardise their inputs with the statistics of ``segments`` (those
    of the pairs they train on), never of held-out segments.
    """
    if init_from is None:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(config.seed)
            members = [
                build_member(config.model, obs_dim=data.obs_dim, act_dim=data.act_dim, kind=data.kind)
                for _ in range(config.ensemble_size)
            ]
        if config.model.normalize_inputs and data.kind == "state":
            for m in members:
                m.fit_input_normalization(*data.segment_inputs(segments))  # type: ignore[operator]
        return members
    source = list(init_from.members) if isinstance(init_from, Ensemble) else [init_from]
    if len(source) == 1:
        return [copy.deepcopy(source[0]) for _ in range(config.ensemble_size)]
    return [copy.deepcopy(m) for m in source]


def _improved(config: TrainConfig, key: tuple[float, float], best: tuple[float, float]) -> bool:
    """Whether (accuracy, -loss) beats the best so far under config.stop_metric."""
    acc, neg_loss = key
    best_acc, best_neg_loss = best
    if config.stop_metric == "loss" or math.isnan(acc):  # (NaN: no decisive validation pairs)
        return neg_loss > best_neg_loss + config.min_delta
    if acc > best_acc + config.min_delta:
        return True
    return acc >= best_acc and neg_loss > best_neg_loss


def _encoder_frozen(member: nn.Module) -> bool:
    return isinstance(member, VisionReward) and member.encoder_mode == "frozen"


def _clone_state(module: nn.Module) -> dict[str, Tensor]:
    return {name: t.detach().clone() for name, t in module.state_dict().items()}


def _head_only_scorer(
    members: list[nn.Module], data: PreferenceData, config: TrainConfig, counters: dict[str, int]
) -> Callable[[Tensor], Tensor]:
    """Segment returns through trainable heads on frozen features (cached when they fit)."""
    s, length = data.num_segments, data.segment_length
    all_seg = torch.arange(s, device=data.idx_a.device)

    @torch.no_grad()
    def features(member: nn.Module, seg: Tensor) -> Tensor:
        member.eval()
        return member.features(*data.segment_inputs(seg))  # type: ignore[operator]

    probe = features(members[0], all_seg[:1])
    width = int(probe.shape[-1])
    cache_bytes = len(members) * s * length * width * 4
    if cache_bytes <= FEATURE_CACHE_BYTES:
        cached = [
            torch.cat(
                [
                    features(m, all_seg[i : i + config.eval_batch_segments])
                    for i in range(0, s, config.eval_batch_segments)
                ]
            )
            for m in members
        ]
        counters["eval_segment_steps"] += s * length

        def from_cache(seg: Tensor) -> Tensor:
            return torch.stack([m.head_forward(f[seg]).sum(-1) for m, f in zip(members, cached, strict=True)])  # type: ignore[operator]

        return from_cache

    def recompute(seg: Tensor) -> Tensor:
        return torch.stack([m.head_forward(features(m, seg)).sum(-1) for m in members])  # type: ignore[operator]

    return recompute


@torch.no_grad()
def _chunked_returns(fn: Callable[[Tensor], Tensor], seg: Tensor, chunk: int) -> Tensor:
    """Concatenate fn(seg[i:i+chunk]) (each (K, chunk)) along the segment axis."""
    return torch.cat([fn(seg[i : i + chunk]) for i in range(0, seg.shape[0], chunk)], dim=-1)


def _pair_returns(
    segment_returns: Callable[[Tensor], Tensor],
    base_returns: Tensor,
    idx_a: Tensor,
    idx_b: Tensor,
    chunk: int,
    counters: dict[str, int],
    seg_len: int,
) -> tuple[Tensor, Tensor]:
    """(K, N) returns of both sides of each pair, computing each unique segment once."""
    n = idx_a.shape[0]
    seg, inverse = torch.unique(torch.cat([idx_a, idx_b]), return_inverse=True)
    returns = _chunked_returns(segment_returns, seg, chunk) + base_returns[seg]
    counters["eval_segment_steps"] += int(seg.shape[0]) * seg_len
    return returns[:, inverse[:n]], returns[:, inverse[n:]]


def _pair_metrics(ra: Tensor, rb: Tensor, mu: Tensor, *, noise: float, prefix: str) -> dict[str, Any]:
    """Ensemble and per-member accuracy / loss for (K, N) returns."""
    member_acc, n_decisive = preference_accuracy(ra, rb, mu)
    member_loss = preference_nll(ra, rb, mu, noise=noise).mean(dim=-1)
    p = preference_probability(ra, rb, noise=noise).mean(dim=0)  # ensemble P(A > B), (N,)
    decisive = mu != 0.5
    ens_acc = float(((p[decisive] > 0.5) == (mu[decisive] > 0.5)).float().mean()) if n_decisive else float("nan")
    log_loss = -(mu * torch.log(p) + (1 - mu) * torch.log1p(-p)).mean()
    return {
        f"{prefix}/accuracy": ens_acc,
        f"{prefix}/loss": float(log_loss),
        f"{prefix}/member_accuracy": [float(a) for a in member_acc],
        f"{prefix}/member_loss": [float(v) for v in member_loss],
        f"{prefix}/pairs": int(mu.shape[0]),
        f"{prefix}/decisive_pairs": int(n_decisive),
    }
