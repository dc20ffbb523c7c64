"""Bradley-Terry preference model with a noise floor, and its cross-entropy loss.

Christiano et al. 2017: P(A > B) = noise/2 + (1 - noise) * sigmoid(R_A - R_B), where R is a
segment's summed predicted reward and noise (0.1 in the paper) is the chance that the
person answers at random. Labels are mu_a = P_label(A preferred): 1 (A), 0 (B), 0.5 (equal).
"Can't tell" and incomparable pairs are never passed in: the dataset builder drops them.

Shapes: returns_a and returns_b broadcast together, typically (N,) or (K, N) for an
ensemble of K members; mu_a is (N,) and broadcasts against them.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor


def _check_noise(noise: float) -> None:
    if not 0.0 <= noise < 1.0:
        raise ValueError(f"noise must be in [0, 1), got {noise}")


def preference_log_probs(returns_a: Tensor, returns_b: Tensor, *, noise: float = 0.1) -> tuple[Tensor, Tensor]:
    """log P(A > B) and log P(B > A), computed stably from the return difference.

    log(noise/2 + (1-noise) sigmoid(d)) = logaddexp(log(noise/2), log(1-noise) + logsigmoid(d)),
    which stays finite for any d (and reduces to logsigmoid(d) when noise is 0).
    """
    _check_noise(noise)
    d = torch.as_tensor(returns_a) - torch.as_tensor(returns_b)
    d = d.float() if not d.is_floating_point() else d
    log_keep = math.log1p(-noise)
    log_a = F.logsigmoid(d) + log_keep
    log_b = F.logsigmoid(-d) + log_keep
    if noise > 0.0:
        floor = torch.full_like(d, math.log(noise / 2.0))
        log_a = torch.logaddexp(floor, log_a)
        log_b = torch.logaddexp(floor, log_b)
    return log_a, log_b


def preference_probability(returns_a: Tensor | float, returns_b: Tensor | float, *, noise: float = 0.1) -> Tensor:
    """P(A > B) = noise/2 + (1 - noise) * sigmoid(R_A - R_B).

    Examples: R_A == R_B gives 0.5; R_A - R_B large gives 1 - noise/2 (0.95 for noise 0.1).
    """
    _check_noise(noise)
    d = torch.as_tensor(returns_a, dtype=torch.float32) - torch.as_tensor(returns_b, dtype=torch.float32)
    return noise / 2.0 + (1.0 - noise) * torch.sigmoid(d)


def preference_nll(returns_a: Tensor, returns_b: Tensor, mu_a: Tensor, *, noise: float = 0.1) -> Tensor:
    """Per-pair cross-entropy -(mu_a log P(A>B) + (1-mu_a) log P(B>A)), broadcast shape."""
    mu = torch.as_tensor(mu_a, dtype=returns_a.dtype, device=returns_a.device)
    if torch.isnan(mu).any():
        raise ValueError("mu_a contains NaN: drop can't-tell pairs before computing the loss")
    if ((mu < 0) | (mu > 1)).any():
        raise ValueError("mu_a must lie in [0, 1]")
    log_a, log_b = preference_log_probs(returns_a, returns_b, noise=noise)
    return -(mu * log_a + (1.0 - mu) * log_b)


def preference_accuracy(returns_a: Tensor, returns_b: Tensor, mu_a: Tensor) -> tuple[Tensor, int]:
    """Accuracy on decisive pairs (mu_a != 0.5), with half credit for an exact predicted tie.

    Returns:
        (accuracy, n_decisive): accuracy has the broadcast shape without the pair axis
        (e.g. (K,) for (K, N) returns, a scalar for (N,)); NaN when there are no decisive pairs.
    """
    mu = torch.as_tensor(mu_a, device=returns_a.device)
    decisive = mu != 0.5
    n = int(decisive.sum())
    d = (returns_a - returns_b)[..., decisive]
    target = (mu[decisive] > 0.5).to(d.dtype) * 2 - 1
    if n == 0:
        return torch.full(d.shape[:-1], float("nan")), 0
    score = (torch.sign(d) * target + 1) / 2  # 1 right, 0 wrong, 0.5 tie
    return score.mean(dim=-1), n


def preference_loss(
    returns_a: Tensor,
    returns_b: Tensor,
    mu_a: Tensor,
    *,
    noise: float = 0.1,
    weights: Tensor | None = None,
    prefix: str = "train",
) -> tuple[Tensor, dict[str, float]]:
    """Mean cross-entropy of the noisy Bradley-Terry model against labels mu_a.

    Args:
        returns_a, returns_b: predicted segment returns, (N,) or (K, N).
        mu_a: (N,) label probability that A is preferred: 1, 0, or 0.5 for equal.
        noise: random-answer probability of the preference model (0.1 in the paper).
        weights: optional per-pair weights broadcastable to the returns (e.g. (K, N)
            bootstrap counts); the loss is the weighted mean over pairs, summed over members
            when returns are (K, N) so each member gets its own mean-loss gradient.
        prefix: metric namespace, e.g. "train" or "val".

    Returns:
        (loss, metrics) with metrics f"{prefix}/loss", f"{prefix}/accuracy" (decisive pairs,
        NaN if none) and f"{prefix}/decisive_pairs".
    """
    nll = preference_nll(returns_a, returns_b, mu_a, noise=noise)
    if weights is None:
        per_member = nll.mean(dim=-1)
    else:
        w = torch.as_tensor(weights, dtype=nll.dtype, device=nll.device).expand_as(nll)
        per_member = (nll * w).sum(dim=-1) / w.sum(dim=-1).clamp_min(1e-12)
    loss = per_member.sum() if per_member.dim() > 0 else per_member
    acc, n_decisive = preference_accuracy(returns_a.detach(), returns_b.detach(), torch.as_tensor(mu_a))
    metrics = {
        f"{prefix}/loss": float(per_member.detach().mean()),
        f"{prefix}/accuracy": float(acc.float().mean()) if n_decisive else float("nan"),
        f"{prefix}/decisive_pairs": float(n_decisive),
    }
    return loss, metrics
