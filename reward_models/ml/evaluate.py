"""Evaluate a reward model: pair accuracy, log-loss, calibration, and return correlations.

- ``segment_returns``: predicted per-member returns (K, S) of every segment, computed once.
- ``pair_metrics``: accuracy on decisive pairs, log-loss, expected calibration error (10 bins).
- ``return_correlations`` / ``success_correlation``: predicted vs true returns / success flags.
- ``evaluate_model``: all of the above for a PreferenceData, with ``usable`` (accuracy > 0.75).
- ``pick_trace_segments``: segments spanning bad to good predictions, for the dashboard.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from reward_models.ml.data import PreferenceData
from reward_models.ml.loss import preference_probability
from reward_models.ml.models import Ensemble
from reward_models.ml.thresholds import USABLE_ACCURACY


@torch.no_grad()
def segment_returns(model: nn.Module, segment_inputs: tuple[Tensor, ...], *, batch_size: int = 256) -> np.ndarray:
    """Predicted segment returns per member (total reward, base included), shape (K, S).

    Args:
        model: an Ensemble (K members) or a single reward model (K = 1).
        segment_inputs: PreferenceData.segment_inputs(), each tensor (S, L, ...).
        batch_size: segments per forward pass.
    """
    was_training = model.training
    model.eval()
    s = segment_inputs[0].shape[0]
    device = next(model.parameters()).device
    out = []
    try:
        for i in range(0, s, batch_size):
            chunk = tuple(t[i : i + batch_size].to(device) for t in segment_inputs)
            r = model(*chunk)
            if not isinstance(model, Ensemble):
                r = r.unsqueeze(0)
            out.append(r.sum(dim=-1).float().cpu())
    finally:
        model.train(was_training)
    k = model.size if isinstance(model, Ensemble) else 1
    return torch.cat(out, dim=-1).numpy() if out else np.zeros((k, 0), np.float32)


def expected_calibration_error(prob_a: np.ndarray, outcome_a: np.ndarray, *, n_bins: int = 10) -> float:
    """ECE of predicted P(A > B) against outcomes (1: A preferred, 0: B, 0.5: equal).

    Pairs are binned by predicted P(A > B) into n_bins equal-width bins on [0, 1]; ECE is
    the pair-weighted mean of |mean predicted - mean observed| over non-empty bins.
    """
    p = np.asarray(prob_a, dtype=np.float64).ravel()
    y = np.asarray(outcome_a, dtype=np.float64).ravel()
    if p.size == 0:
        return float("nan")
    bins = np.minimum((p * n_bins).astype(int), n_bins - 1)
    ece = 0.0
    for b in range(n_bins):
        sel = bins == b
        if sel.any():
            ece += sel.mean() * abs(p[sel].mean() - y[sel].mean())
    return float(ece)


def pair_metrics(
    member_returns: np.ndarray,
    idx_a: np.ndarray,
    idx_b: np.ndarray,
    mu_a: np.ndarray,
    *,
    noise: float = 0.1,
    prefix: str = "eval",
) -> dict[str, Any]:
    """Accuracy (decisive pairs), log-loss and ECE of the ensemble-mean P(A > B).

    Args:
        member_returns: (K, S) predicted segment returns (segment_returns output).
        idx_a, idx_b: (N,) segment indices; mu_a: (N,) labels (1, 0, 0.5 for equal).
        noise: the preference model's random-answer probability.
        prefix: metric namespace.
    """
    r = torch.as_tensor(np.asarray(member_returns, dtype=np.float32))
    ia = torch.as_tensor(np.asarray(idx_a), dtype=torch.int64)
    ib = torch.as_tensor(np.asarray(idx_b), dtype=torch.int64)
    mu = np.asarray(mu_a, dtype=np.float64)
    p = preference_probability(r[:, ia], r[:, ib], noise=noise).mean(dim=0).double().numpy()
    decisive = mu != 0.5
    eps = 1e-12
    log_loss = -(mu * np.log(np.clip(p, eps, 1)) + (1 - mu) * np.log(np.clip(1 - p, eps, 1)))
    return {
        f"{prefix}/accuracy": float(((p[decisive] > 0.5) == (mu[decisive] > 0.5)).mean())
        if decisive.any()
        else float("nan"),
        f"{prefix}/log_loss": float(log_loss.mean()) if mu.size else float("nan"),
        f"{prefix}/ece": expected_calibration_error(p, mu),
        f"{prefix}/pairs": int(mu.size),
        f"{prefix}/decisive_pairs": int(decisive.sum()),
    }


def _rank(x: np.ndarray) -> np.ndarray:
    """Ranks with ties averaged (as scipy.stats.rankdata 'average')."""
    order = np.argsort(x, kind="mergesort")
    ranks = np.empty(len(x), dtype=np.float64)
    ranks[order] = np.arange(len(x), dtype=np.float64)
    _, inverse, counts = np.unique(x, return_inverse=True, return_counts=True)
    sums = np.bincount(inverse, weights=ranks)
    return sums[inverse] / counts[inverse]


def _pearson(x: np.ndarray, y: np.ndarray) -> float:
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if x.size < 2 or x.std() == 0 or y.std() == 0:
        return float("nan")
    return float(np.corrcoef(x, y)[0, 1])


def return_correlations(
    pred_returns: np.ndarray, true_returns: np.ndarray, *, prefix: str = "eval"
) -> dict[str, float]:
    """Pearson and Spearman correlation of predicted vs true segment returns, both (S,)."""
    pred = np.asarray(pred_returns, dtype=np.float64).ravel()
    true = np.asarray(true_returns, dtype=np.float64).ravel()
    assert pred.shape == true.shape, (pred.shape, true.shape)
    return {
        f"{prefix}/return_pearson": _pearson(pred, true),
        f"{prefix}/return_spearman": _pearson(_rank(pred), _rank(true)) if pred.size > 1 else float("nan"),
    }


def success_correlation(pred_returns: np.ndarray, successes: np.ndarray, *, prefix: str = "eval") -> dict[str, float]:
    """Point-biserial (Pearson) correlation and AUROC of predicted returns vs 0/1 success flags."""
    pred = np.asarray(pred_returns, dtype=np.float64).ravel()
    succ = np.asarray(successes, dtype=np.float64).ravel() > 0.5
    assert pred.shape == succ.shape, (pred.shape, succ.shape)
    n_pos, n_neg = int(succ.sum()), int((~succ).sum())
    auroc = float("nan")
    if n_pos and n_neg:
        ranks = _rank(pred)
        auroc = float((ranks[succ].sum() - n_pos * (n_pos - 1) / 2) / (n_pos * n_neg))
    return {f"{prefix}/success_pearson": _pearson(pred, succ.astype(np.float64)), f"{prefix}/success_auroc": auroc}


def evaluate_model(
    model: nn.Module,
    data: PreferenceData,
    *,
    pair_index: np.ndarray | None = None,
    noise: float = 0.1,
    prefix: str = "eval",
    batch_size: int = 256,
) -> dict[str, Any]:
    """Held-out evaluation of a reward model on a PreferenceData.

    Computes every segment's return once, then pair metrics on ``pair_index`` (all pairs
    when None), correlations with ``data.true_returns`` / ``data.successes`` when present
    (over all segments), and ``{prefix}/usable`` (accuracy > USABLE_ACCURACY).
    """
    returns = segment_returns(model, data.segment_inputs(), batch_size=batch_size)
    ia, ib, mu = data.idx_a.cpu().numpy(), data.idx_b.cpu().numpy(), data.mu_a.cpu().numpy()
    if pair_index is not None:
        ia, ib, mu = ia[pair_index], ib[pair_index], mu[pair_index]
    metrics = pair_metrics(returns, ia, ib, mu, noise=noise, prefix=prefix)
    mean_returns = returns.mean(axis=0)
    if data.true_returns is not None:
        metrics.update(return_correlations(mean_returns, data.true_returns.cpu().numpy(), prefix=prefix))
    if data.successes is not None:
        metrics.update(success_correlation(mean_returns, data.successes.cpu().numpy(), prefix=prefix))
    metrics[f"{prefix}/usable"] = is_usable(metrics[f"{prefix}/accuracy"])
    return metrics


def is_usable(accuracy: float) -> bool:
    """True when held-out accuracy on decisive pairs is above USABLE_ACCURACY (0.75)."""
    return bool(np.isfinite(accuracy) and accuracy > USABLE_ACCURACY)


def is_usable_after_start(accuracy: float, start_accuracy: float, *, start_usable: bool) -> bool:
    """A model trained on from a usable one, held out on pairs neither saw: usable when it beats chance there and its start.

    Such pairs are the newest labels; under active selection, the ones the models disagreed on, so
    both score below a random split's accuracy and the 0.75 of ``is_usable`` says little. A model
    no worse than its usable start on them is the better of the two on the newest behaviour.
    """
    if is_usable(accuracy):
        return True
    return bool(start_usable and np.isfinite(accuracy) and accuracy > 0.5 and accuracy >= start_accuracy)


def pick_trace_segments(pred_returns: np.ndarray, n: int = 20) -> np.ndarray:
    """Indices of up to n segments at evenly spaced quantiles of predicted return.

    Returns distinct indices ordered from the lowest to the highest prediction, always
    including the worst and the best segment, so a trace shows bad, middling and good clips.
    """
    pred = np.asarray(pred_returns, dtype=np.float64).ravel()
    if pred.size == 0 or n <= 0:
        return np.zeros(0, dtype=np.int64)
    order = np.argsort(pred, kind="mergesort")
    if n >= pred.size:
        return order.astype(np.int64)
    positions = np.unique(np.round(np.linspace(0, pred.size - 1, n)).astype(np.int64))
    return order[positions].astype(np.int64)
