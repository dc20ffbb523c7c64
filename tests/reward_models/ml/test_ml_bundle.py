"""Bundles: save, load, same rewards as in memory, ONNX parity via onnxruntime."""

from __future__ import annotations

import json

import numpy as np
import onnxruntime as ort
import pytest
import torch

from reward_models.ml.bundle import load_bundle, save_bundle
from reward_models.ml.data import data_hash, label_counts
from reward_models.ml.models import Ensemble, MlpReward, ResNetEncoder, VisionHead
from reward_models.ml.normalize import compute_normalization
from reward_models.ml.train import TrainConfig, train_reward_model


def _onnx_reward(path, obs: np.ndarray, act: np.ndarray) -> np.ndarray:
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == ["obs", "action"]
    return session.run(None, {"obs": obs, "action": act})[0]


def test_round_trip_matches_in_memory_model_and_onnx(tmp_path, make_linear_data) -> None:
    data = make_linear_data(n_pairs=120, n_segments=60)
    obs_dim, seg_len = data.obs_dim, data.segment_length
    cfg = TrainConfig(max_epochs=2, lr=1e-3)
    result = train_reward_model(cfg, data)
    norm = compute_normalization(result.model, data.segment_inputs())
    save_bundle(
        tmp_path / "b",
        model=result.model,
        normalization=norm,
        config=cfg.to_dict(),
        metrics=result.best_metrics,
        label_counts=label_counts(data),
        data_hash=data_hash(data),
        agreement={"krippendorff_alpha": 0.81},
        segment_length=seg_len,
        noise=cfg.noise,
        history=result.history,
    )
    assert {p.name for p in (tmp_path / "b").iterdir()} == {
        "model.safetensors",
        "config.json",
        "reward.onnx",
        "README.md",
    }
    bundle = load_bundle(tmp_path / "b")

    obs = data.segments_obs[:5].reshape(-1, obs_dim).numpy()
    act = data.segments_act[:5].reshape(-1, 2).numpy()
    with torch.no_grad():
        expected = norm.apply(result.model.mean_reward(torch.as_tensor(obs), torch.as_tensor(act))).numpy()
    got = bundle.reward(obs, act)
    assert got.shape == (obs.shape[0],) and got.dtype == np.float32
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-6)
    np.testing.assert_allclose(_onnx_reward(bundle.onnx_path, obs, act), got, rtol=0, atol=1e-5)
    single = bundle.reward(obs[0], act[0])
    assert single.shape == () and single == pytest.approx(got[0], abs=1e-6)

    # normalized on the reference set: mean 0, std 1
    all_r = bundle.reward(data.segments_obs.numpy(), data.segments_act.numpy())
    assert all_r.mean() == pytest.approx(0.0, abs=1e-4) and all_r.std() == pytest.approx(1.0, abs=1e-3)

    config = json.loads((tmp_path / "b" / "config.json").read_text())
    assert config["inputs"] == {"obs_dim": obs_dim, "act_dim": 2, "uses_action": True}
    assert config["segment_length"] == seg_len and config["noise"] == 0.1
    assert config["normalization"]["std"] == pytest.approx(norm.std)
    assert config["label_counts"] == label_counts(data) and config["data_hash"] == data_hash(data)
    assert bundle.metrics["val/accuracy"] == pytest.approx(result.best_metrics["val/accuracy"])
    card = (tmp_path / "b" / "README.md").read_text()
    assert "val/accuracy" in card and "krippendorff_alpha" in card and "Usable" in card


def test_composite_obs_only_bundle_keeps_action_input(tmp_path) -> None:
    torch.manual_seed(0)
    base = Ensemble([MlpReward(3, 2, hidden_sizes=(8,), use_action=False)])
    model = Ensemble([MlpReward(3, 2, hidden_sizes=(8,), use_action=False) for _ in range(2)], base=base)
    norm = compute_normalization(model, (torch.randn(10, 5, 3),))
    save_bundle(tmp_path, model=model, normalization=norm)
    bundle = load_bundle(tmp_path)
    assert bundle.config["composite_base"] is True
    obs = np.random.default_rng(0).normal(size=(7, 3)).astype(np.float32)
    act = np.zeros((7, 2), np.float32)
    with torch.no_grad():
        expected = norm.apply(model.mean_reward(torch.as_tensor(obs))).numpy()
    np.testing.assert_allclose(bundle.reward(obs), expected, atol=1e-6)
    np.testing.assert_allclose(_onnx_reward(bundle.onnx_path, obs, act), expected, atol=1e-5)


def test_vision_bundle_has_weights_and_config_without_onnx(tmp_path) -> None:
    torch.manual_seed(0)
    encoder = ResNetEncoder().eval()
    heads = Ensemble([VisionHead(hidden=16) for _ in range(2)])
    emb = torch.randn(3, 4, 512)
    norm = compute_normalization(heads, (emb,))
    save_bundle(tmp_path, model=heads, normalization=norm, encoder=encoder)
    bundle = load_bundle(tmp_path)
    assert bundle.onnx_path is None and not (tmp_path / "reward.onnx").exists()
    with torch.no_grad():
        np.testing.assert_allclose(
            bundle.reward_embeddings(emb.numpy()), norm.apply(heads.mean_reward(emb)).numpy(), atol=1e-6
        )
    frames = np.random.default_rng(0).integers(0, 256, (2, 64, 64, 3), dtype=np.uint8)
    with torch.no_grad():
        expected = norm.apply(heads.mean_reward(encoder(torch.as_tensor(frames)))).numpy()
    np.testing.assert_allclose(bundle.reward_frames(frames), expected, atol=1e-5)
    with pytest.raises(TypeError):
        bundle.reward(np.zeros(3))


def test_load_bundle_errors(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match="not a reward-model bundle"):
        load_bundle(tmp_path)
