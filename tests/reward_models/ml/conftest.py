"""Fixtures for reward_models.ml tests: tiny synthetic preference sets with a linear true reward."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
import torch

from reward_models.ml.data import PreferenceData
from reward_models.ml.teachers import ScriptedTeacher, choice_to_mu, oracle


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    """The machine has 2 shared cores: keep each test on one thread."""
    torch.set_num_threads(1)


OBS_DIM, ACT_DIM, SEG_LEN = 4, 2, 10
TRUE_W_OBS = np.array([1.0, -0.5, 0.25, 0.0])
TRUE_W_ACT = np.array([0.5, -1.0])


def true_step_rewards(obs: np.ndarray, act: np.ndarray) -> np.ndarray:
    """Linear true reward per step: (..., obs_dim), (..., act_dim) -> (...)."""
    return obs @ TRUE_W_OBS + act @ TRUE_W_ACT


def linear_preference_data(
    n_pairs: int = 300, n_segments: int = 150, seed: int = 0, teacher: ScriptedTeacher | None = None
) -> PreferenceData:
    """n_pairs teacher-labeled pairs (oracle by default) over n_segments random segments."""
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n_segments, SEG_LEN, OBS_DIM)).astype(np.float32)
    act = rng.uniform(-1, 1, size=(n_segments, SEG_LEN, ACT_DIM)).astype(np.float32)
    step_r = true_step_rewards(obs, act)
    pairs = np.stack([rng.integers(0, n_segments, n_pairs), rng.integers(0, n_segments, n_pairs)], axis=1)
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    choices = (teacher or oracle()).judge_pairs(step_r, pairs, rng)
    mu = np.array([choice_to_mu(c) for c in choices], dtype=object)
    keep = np.array([m is not None for m in mu])
    return PreferenceData(
        idx_a=torch.as_tensor(pairs[keep, 0]),
        idx_b=torch.as_tensor(pairs[keep, 1]),
        mu_a=torch.as_tensor(mu[keep].astype(np.float32)),
        segments_obs=torch.as_tensor(obs),
        segments_act=torch.as_tensor(act),
        true_returns=torch.as_tensor(step_r.sum(axis=1), dtype=torch.float32),
        n_dropped=int((~keep).sum()),
    )


@pytest.fixture
def make_linear_data() -> Callable[..., PreferenceData]:
    """Factory fixture for linear_preference_data."""
    return linear_preference_data
