"""B-Pref scripted teachers answer as their definitions say."""

from __future__ import annotations

import numpy as np
import pytest

from reward_models.ml.teachers import choice_to_mu, equal, mistake, myopic, noisy, oracle, skip


def _random_pairs(n: int = 5000, length: int = 10, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, length)), rng.normal(size=(n, length))


def test_oracle_is_always_right() -> None:
    ra, rb = _random_pairs()
    choices = oracle().judge(ra, rb, np.random.default_rng(0))
    expected = np.where(ra.sum(1) > rb.sum(1), "a", "b")
    assert (choices == expected).all()


def test_mistake_flips_about_eps_with_seeded_rng() -> None:
    ra, rb = _random_pairs(n=20000)
    truth = oracle().judge(ra, rb, np.random.default_rng(0))
    c1 = mistake(0.1).judge(ra, rb, np.random.default_rng(42))
    c2 = mistake(0.1).judge(ra, rb, np.random.default_rng(42))
    assert (c1 == c2).all()
    assert (c1 != truth).mean() == pytest.approx(0.1, abs=0.01)


def test_noisy_teacher_follows_boltzmann() -> None:
    ra, rb = np.full((20000, 1), 1.0), np.zeros((20000, 1))  # R_A - R_B = 1
    rng = np.random.default_rng(1)
    frac_a = (noisy(beta=1.0).judge(ra, rb, rng) == "a").mean()
    assert frac_a == pytest.approx(1 / (1 + np.exp(-1.0)), abs=0.015)
    assert (noisy(beta=0.0).judge(ra, rb, rng) == "a").mean() == pytest.approx(0.5, abs=0.02)
    assert (noisy(beta=100.0).judge(ra, rb, rng) == "a").all()


def test_equal_threshold() -> None:
    ra = np.array([[1.0, 1.0], [1.0, 1.0]])
    rb = np.array([[1.0, 0.9], [0.0, 0.0]])  # returns differ by 0.1 and by 2
    assert equal(0.5).judge(ra, rb, np.random.default_rng(0)).tolist() == ["equal", "a"]
    assert oracle().judge(ra, rb, np.random.default_rng(0)).tolist() == ["a", "a"]


def test_skip_when_both_returns_below_threshold() -> None:
    ra = np.array([[0.1, 0.1], [5.0, 0.0]])
    rb = np.array([[0.0, 0.2], [0.0, 0.0]])
    assert skip(1.0).judge(ra, rb, np.random.default_rng(0)).tolist() == ["cant_tell", "a"]


def test_myopic_weights_later_steps_more() -> None:
    # A is better early, B slightly better late; undiscounted A wins (3 vs 2.5)
    ra = np.array([[3.0, 0.0, 0.0, 0.0, 0.0]])
    rb = np.array([[0.0, 0.0, 0.0, 0.0, 2.5]])
    assert oracle().judge(ra, rb, np.random.default_rng(0)).tolist() == ["a"]
    assert myopic(0.9).judge(ra, rb, np.random.default_rng(0)).tolist() == ["b"]  # 3 * 0.9**4 = 1.97 < 2.5


def test_judge_pairs_and_choice_to_mu() -> None:
    step_r = np.array([[1.0, 1.0], [0.0, 0.0]])
    pairs = np.array([[0, 1], [1, 0]])
    assert oracle().judge_pairs(step_r, pairs, np.random.default_rng(0)).tolist() == ["a", "b"]
    assert [choice_to_mu(c) for c in ("a", "b", "equal", "cant_tell")] == [1.0, 0.0, 0.5, None]
    with pytest.raises(ValueError):
        choice_to_mu("left")
