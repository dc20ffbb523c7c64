"""Per-step reward normalization: zero mean and unit std over a reference set of segments.

The Bradley-Terry model only pins down reward differences, so a learned reward has an
arbitrary offset and scale. Christiano et al. normalize it before RL; the constants are
computed once here and shipped in the bundle (config.json), which applies them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from reward_models.ml.models import per_step_reward


@dataclass(frozen=True)
class RewardNormalization:
    """r_normalized = (r - mean) / std, applied to the ensemble-mean per-step reward."""

    mean: float = 0.0
    """Mean per-step reward over the reference steps."""
    std: float = 1.0
    """Standard deviation of the per-step reward over the reference steps (> 0)."""
    reference_steps: int = 0
    """How many steps (segments x length) the constants were computed from."""

    def apply(self, reward: Any) -> Any:
        """Normalize a numpy array or tensor of per-step rewards."""
        return (reward - self.mean) / self.std

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {"mean": self.mean, "std": self.std, "reference_steps": self.reference_steps}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RewardNormalization:
        """Inverse of to_dict."""
        return cls(float(d["mean"]), float(d["std"]), int(d.get("reference_steps", 0)))


@torch.no_grad()
def compute_normalization(
    model: nn.Module,
    segment_inputs: tuple[Tensor, ...],
    *,
    batch_size: int = 256,
    min_std: float = 1e-6,
) -> RewardNormalization:
    """Mean and std of the model's per-step reward over every step of the reference segments.

    Args:
        model: Ensemble (its mean reward, base included) or a single reward model.
        segment_inputs: PreferenceData.segment_inputs(), tensors (S, L, ...).
        batch_size: segments per forward pass.
        min_std: a std below this (a constant reward) is replaced by 1.0, so that
            normalization only shifts instead of blowing the reward up.
    """
    was_training = model.training
    model.eval()
    device = next(model.parameters()).device
    s = segment_inputs[0].shape[0]
    total = 0.0
    total_sq = 0.0
    count = 0
    try:
        for i in range(0, s, batch_size):
            r = per_step_reward(model, *(t[i : i + batch_size].to(device) for t in segment_inputs)).double()
            total += float(r.sum())
            total_sq += float((r * r).sum())
            count += r.numel()
    finally:
        model.train(was_training)
    if count == 0:
        raise ValueError("no reference steps to normalize over")
    mean = total / count
    var = max(total_sq / count - mean * mean, 0.0)
    std = float(np.sqrt(var))
    return RewardNormalization(mean=mean, std=std if std >= min_std else 1.0, reference_steps=count)
