"""Preference probability and cross-entropy on hand-computed cases."""

from __future__ import annotations

import math

import pytest
import torch

from reward_models.ml.loss import preference_loss, preference_nll, preference_probability


def test_equal_returns_give_one_half() -> None:
    assert preference_probability(3.0, 3.0).item() == pytest.approx(0.5)


def test_large_difference_saturates_at_noise_floor() -> None:
    assert preference_probability(100.0, 0.0, noise=0.1).item() == pytest.approx(0.95)
    assert preference_probability(0.0, 100.0, noise=0.1).item() == pytest.approx(0.05)


def test_probability_hand_computed() -> None:
    # sigmoid(ln 3) = 0.75 -> 0.05 + 0.9 * 0.75 = 0.725
    assert preference_probability(math.log(3.0), 0.0, noise=0.1).item() == pytest.approx(0.725)
    assert preference_probability(math.log(3.0), 0.0, noise=0.0).item() == pytest.approx(0.75)


def test_loss_hand_computed() -> None:
    ra = torch.tensor([0.0, math.log(3.0), math.log(3.0), 0.0])
    rb = torch.tensor([0.0, 0.0, 0.0, 0.0])
    mu = torch.tensor([1.0, 1.0, 0.0, 0.5])
    nll = preference_nll(ra, rb, mu, noise=0.1)
    expected = [-math.log(0.5), -math.log(0.725), -math.log(0.275), -math.log(0.5)]
    assert nll.tolist() == pytest.approx(expected, rel=1e-5)
    loss, metrics = preference_loss(ra, rb, mu, noise=0.1, prefix="val")
    assert loss.item() == pytest.approx(sum(expected) / 4, rel=1e-5)
    assert metrics["val/loss"] == pytest.approx(sum(expected) / 4, rel=1e-5)
    # decisive pairs: 0 (tie predicted: half credit), 1 (right), 2 (wrong) -> 0.5
    assert metrics["val/accuracy"] == pytest.approx(0.5)
    assert metrics["val/decisive_pairs"] == 3


def test_equal_label_is_a_half_target() -> None:
    # with mu = 0.5 the loss is minimised at R_A == R_B
    ra = torch.tensor([0.0], requires_grad=True)
    loss, _ = preference_loss(ra, torch.tensor([0.0]), torch.tensor([0.5]))
    loss.backward()
    assert ra.grad.abs().item() < 1e-7
    worse, _ = preference_loss(torch.tensor([1.0]), torch.tensor([0.0]), torch.tensor([0.5]))
    assert worse.item() > loss.item()


def test_loss_is_finite_for_huge_differences() -> None:
    ra, rb = torch.tensor([1e6, -1e6]), torch.tensor([-1e6, 1e6])
    nll = preference_nll(ra, rb, torch.tensor([0.0, 1.0]), noise=0.1)
    assert torch.isfinite(nll).all()
    assert nll.tolist() == pytest.approx([-math.log(0.05)] * 2, rel=1e-5)
    nll0 = preference_nll(ra, rb, torch.tensor([1.0, 0.0]), noise=0.0)
    assert torch.isfinite(nll0).all() and nll0.max().item() < 1e-6


def test_ensemble_shape_with_weights_sums_member_means() -> None:
    ra = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    rb = torch.zeros(2, 2)
    mu = torch.tensor([1.0, 1.0])
    w = torch.tensor([[2.0, 0.0], [1.0, 1.0]])
    loss, _ = preference_loss(ra, rb, mu, weights=w)
    nll = preference_nll(ra, rb, mu)
    expected = nll[0, 0] + nll[1].mean()
    assert loss.item() == pytest.approx(expected.item(), rel=1e-6)


def test_nan_labels_are_rejected() -> None:
    with pytest.raises(ValueError, match="can't-tell"):
        preference_nll(torch.zeros(1), torch.zeros(1), torch.tensor([float("nan")]))
