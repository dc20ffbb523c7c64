"""Real, tiny reward-model bundles for the client tests: trained with reward_models.ml on synthetic HalfCheetah-sized data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from reward_models.ml.bundle import save_bundle
from reward_models.ml.data import PreferenceData, data_hash, label_counts
from reward_models.ml.models import ModelConfig
from reward_models.ml.normalize import compute_normalization
from reward_models.ml.train import TrainConfig, train_reward_model

OBS_DIM, ACT_DIM, SEG_LEN = 17, 6, 8  # HalfCheetah-v5's sizes


def synthetic_data(seed: int, *, n_segments: int = 60, n_pairs: int = 120) -> PreferenceData:
    """Pairs labelled by a linear true reward (a different one per seed) over random segments."""
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n_segments, SEG_LEN, OBS_DIM)).astype(np.float32)
    act = rng.uniform(-1, 1, size=(n_segments, SEG_LEN, ACT_DIM)).astype(np.float32)
    w_obs, w_act = rng.normal(size=OBS_DIM), rng.normal(size=ACT_DIM)
    returns = (obs @ w_obs + act @ w_act).sum(axis=1)
    ia, ib = rng.integers(0, n_segments, n_pairs), rng.integers(0, n_segments, n_pairs)
    keep = ia != ib
    mu = (returns[ia] > returns[ib]).astype(np.float32)
    return PreferenceData(idx_a=ia[keep], idx_b=ib[keep], mu_a=mu[keep], segments_obs=obs, segments_act=act)


def train_bundle(
    directory: Path, *, run: int | None = 1, seed: int = 0, use_action: bool = True, base=None, ensemble_size: int = 2
) -> tuple[Path, object]:
    """Train a small MLP ensemble (a real run of reward_models.ml) and write its bundle; returns (directory, model)."""
    torch.set_num_threads(1)
    data = synthetic_data(seed)
    cfg = TrainConfig(
        seed=seed,
        lr=1e-3,
        max_epochs=3,
        patience=100,
        ensemble_size=ensemble_size,
        model=ModelConfig(hidden_sizes=(32, 32), use_action=use_action),
    )
    result = train_reward_model(cfg, data, base_model=base)
    norm = compute_normalization(result.model, data.segment_inputs())
    save_bundle(
        directory,
        model=result.model,
        normalization=norm,
        config={"train": cfg.to_dict(), "run": run},
        metrics=result.best_metrics,
        label_counts=label_counts(data),
        data_hash=data_hash(data),
        segment_length=SEG_LEN,
        noise=cfg.noise,
    )
    return directory, result.model


def probe_inputs(n: int = 64, seed: int = 123) -> tuple[np.ndarray, np.ndarray]:
    """Observations and actions to compare rewards on."""
    rng = np.random.default_rng(seed)
    return (
        rng.normal(size=(n, OBS_DIM)).astype(np.float32),
        rng.uniform(-1, 1, size=(n, ACT_DIM)).astype(np.float32),
    )
