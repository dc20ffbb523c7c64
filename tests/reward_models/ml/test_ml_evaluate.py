"""Evaluation figures and normalization constants."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from reward_models.ml.data import PreferenceData
from reward_models.ml.evaluate import (
    evaluate_model,
    expected_calibration_error,
    is_usable,
    is_usable_after_start,
    pair_metrics,
    pick_trace_segments,
    return_correlations,
    success_correlation,
)
from reward_models.ml.models import Ensemble
from reward_models.ml.normalize import RewardNormalization, compute_normalization


class _Sum(nn.Module):
    def __init__(self, scale: float = 1.0) -> None:
        super().__init__()
        self.scale = nn.Parameter(torch.tensor(scale))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.scale * obs[..., 0]


def test_ece_hand_computed() -> None:
    # bin [0.8, 0.9): predictions 0.8, 0.8, outcomes 1, 0 -> |0.8 - 0.5| * 2/4
    # bin [0.2, 0.3): predictions 0.2, 0.2, outcomes 0, 0 -> |0.2 - 0| * 2/4
    ece = expected_calibration_error(np.array([0.8, 0.8, 0.2, 0.2]), np.array([1, 0, 0, 0]))
    assert ece == pytest.approx(0.3 * 0.5 + 0.2 * 0.5)
    assert expected_calibration_error(np.array([1.0, 0.0]), np.array([1, 0])) == pytest.approx(0.0)


def test_pair_metrics_accuracy_and_log_loss() -> None:
    returns = np.array([[0.0, 1.0, 2.0]])
    m = pair_metrics(returns, np.array([2, 0, 0]), np.array([1, 1, 2]), np.array([1.0, 1.0, 0.5]), noise=0.0)
    assert m["eval/accuracy"] == pytest.approx(0.5)  # (2 > 1) right, (0 > 1) wrong; the tie is not decisive
    s = 1 / (1 + np.exp(-1.0))
    expected_ll = (
        -np.log(s) - np.log(1 - s) - 0.5 * np.log(1 / (1 + np.exp(2))) - 0.5 * np.log(1 / (1 + np.exp(-2)))
    ) / 3
    assert m["eval/log_loss"] == pytest.approx(expected_ll, rel=1e-5)
    assert m["eval/decisive_pairs"] == 2


def test_correlations() -> None:
    true = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    c = return_correlations(true**3, true)
    assert c["eval/return_spearman"] == pytest.approx(1.0)
    assert 0.9 < c["eval/return_pearson"] < 1.0
    s = success_correlation(np.array([0.1, 0.2, 0.9, 0.8]), np.array([0, 0, 1, 1]))
    assert s["eval/success_auroc"] == pytest.approx(1.0) and s["eval/success_pearson"] > 0.9


def test_pick_trace_segments_span_bad_to_good() -> None:
    pred = np.random.default_rng(0).normal(size=200)
    idx = pick_trace_segments(pred, n=20)
    assert len(idx) == 20 and len(set(idx.tolist())) == 20
    assert idx[0] == pred.argmin() and idx[-1] == pred.argmax()
    assert (np.diff(pred[idx]) > 0).all()
    assert sorted(pick_trace_segments(pred[:5], n=20).tolist()) == list(range(5))


def test_evaluate_model_and_usable_threshold() -> None:
    obs = torch.arange(6, dtype=torch.float32).reshape(6, 1, 1).expand(6, 3, 1).contiguous()
    data = PreferenceData(
        idx_a=[5, 4, 0, 1],
        idx_b=[0, 1, 5, 2],
        mu_a=[1.0, 1.0, 1.0, 0.0],
        segments_obs=obs,
        true_returns=torch.arange(6, dtype=torch.float32),
        successes=torch.tensor([0, 0, 0, 1, 1, 1]),
    )
    m = evaluate_model(Ensemble([_Sum(), _Sum(2.0)]), data)
    assert m["eval/accuracy"] == pytest.approx(0.75) and m["eval/usable"] is False  # 0.75 is not > 0.75
    assert m["eval/return_pearson"] == pytest.approx(1.0) and m["eval/success_auroc"] == pytest.approx(1.0)
    assert is_usable(0.76) and not is_usable(float("nan"))


def test_a_model_from_a_usable_start_is_usable_when_no_worse_than_it_on_new_pairs_and_above_chance() -> None:
    assert is_usable_after_start(0.68, 0.61, start_usable=True)  # hard new pairs: better than its start
    assert not is_usable_after_start(0.68, 0.70, start_usable=True)  # worse than the model it goes on from
    assert not is_usable_after_start(0.68, 0.61, start_usable=False)  # its start was not usable either
    assert not is_usable_after_start(0.45, 0.10, start_usable=True)  # worse than chance, whatever the start
    assert is_usable_after_start(0.80, 0.90, start_usable=False)  # above 0.75 is usable on its own
    assert not is_usable_after_start(float("nan"), 0.2, start_usable=True)


def test_normalization_constants() -> None:
    obs = torch.randn(20, 10, 1) * 3 + 2
    norm = compute_normalization(_Sum(), (obs,))
    assert norm.mean == pytest.approx(float(obs.mean()), rel=1e-5)
    assert norm.std == pytest.approx(float(obs.std(unbiased=False)), rel=1e-4)
    assert norm.reference_steps == 200
    normalized = norm.apply(obs[..., 0])
    assert float(normalized.mean()) == pytest.approx(0.0, abs=1e-5)
    constant = compute_normalization(_Sum(0.0), (obs,))
    assert constant.std == 1.0
    assert RewardNormalization.from_dict(norm.to_dict()) == norm
