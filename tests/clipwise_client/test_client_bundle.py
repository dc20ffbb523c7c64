"""The client's own bundle loader and wrappers: the server loader's rewards, without the server package."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from bundle_factory import ACT_DIM, OBS_DIM, probe_inputs, train_bundle

from clipwise_client.bundle import BundleError, load_bundle
from clipwise_client.gym import LearnedRewardVectorWrapper, LearnedRewardWrapper
from reward_models.ml import bundle as server_bundle


@pytest.fixture(scope="module")
def two_bundles(tmp_path_factory):
    """Two real bundles of different runs (different data and seeds)."""
    root = tmp_path_factory.mktemp("bundles")
    first, _ = train_bundle(root / "run-1", run=1, seed=0)
    second, _ = train_bundle(root / "run-2", run=2, seed=1)
    return first, second


@pytest.mark.parametrize("backend", ["onnx", "numpy"])
def test_client_loader_gives_the_server_loaders_rewards(two_bundles, backend):
    obs, act = probe_inputs()
    for directory in two_bundles:
        expected = server_bundle.load_bundle(directory).reward(obs, act)
        bundle = load_bundle(directory, backend=backend)
        assert bundle.backend == backend
        np.testing.assert_allclose(bundle.reward(obs, act), expected, rtol=0, atol=1e-5)
        single = bundle.reward(obs[0], act[0])
        assert single.shape == () and single == pytest.approx(float(expected[0]), abs=1e-5)
        assert bundle.reward(obs.reshape(4, 16, OBS_DIM), act.reshape(4, 16, ACT_DIM)).shape == (4, 16)
    assert load_bundle(two_bundles[0]).backend == "onnx"  # auto prefers ONNX when it is installed
    assert [load_bundle(d).version for d in two_bundles] == ["run-1", "run-2"]


def test_numpy_backend_reads_composite_and_observation_only_bundles(tmp_path):
    _, base = train_bundle(tmp_path / "base", run=None, seed=3, use_action=False, ensemble_size=1)
    directory, _ = train_bundle(tmp_path / "composite", run=None, seed=4, use_action=False, base=base)
    obs, act = probe_inputs()
    expected = server_bundle.load_bundle(directory).reward(obs)
    client = load_bundle(directory, backend="numpy")
    assert client.config["composite_base"] is True and client.uses_action is False
    np.testing.assert_allclose(client.reward(obs), expected, atol=1e-5)
    np.testing.assert_allclose(load_bundle(directory, backend="onnx").reward(obs, act), expected, atol=1e-5)
    assert client.version.startswith("data-")  # no run id in its config: the data hash names it


def test_wrong_inputs_and_bundles_it_cannot_score_are_refused_with_what_to_do(two_bundles, tmp_path):
    bundle = load_bundle(two_bundles[0], backend="numpy")
    obs, act = probe_inputs(3)
    with pytest.raises(ValueError, match="obs last dim 16 != obs_dim 17"):
        bundle.reward(obs[:, :16], act)
    with pytest.raises(ValueError, match="reads actions: pass action"):
        bundle.reward(obs)
    with pytest.raises(FileNotFoundError, match="not a reward-model bundle"):
        load_bundle(tmp_path)

    import torch

    from reward_models.ml.models import Ensemble, VisionHead
    from reward_models.ml.normalize import compute_normalization

    heads = Ensemble([VisionHead(hidden=8)])
    server_bundle.save_bundle(
        tmp_path / "vision", model=heads, normalization=compute_normalization(heads, (torch.randn(2, 3, 512),))
    )
    with pytest.raises(BundleError, match="vision model.*reward_models.ml.bundle.load_bundle"):
        load_bundle(tmp_path / "vision")

    no_onnx = tmp_path / "no-onnx"
    no_onnx.mkdir()
    for name in ("config.json", "model.safetensors"):
        (no_onnx / name).write_bytes((two_bundles[0] / name).read_bytes())
    with pytest.raises(BundleError, match="no reward.onnx; use backend='numpy'"):
        load_bundle(no_onnx, backend="onnx")
    assert load_bundle(no_onnx).backend == "numpy"  # auto falls back to the weights


def test_a_bundle_swapped_mid_episode_rewards_the_next_step_and_info_says_which(two_bundles):
    first, second = (load_bundle(d) for d in two_bundles)
    env = LearnedRewardWrapper(gymnasium.make("HalfCheetah-v5"), two_bundles[0])
    obs, _ = env.reset(seed=0)
    env.action_space.seed(0)
    seen = []
    for t in range(6):
        if t == 3:
            env.set_bundle(two_bundles[1])
        action = env.action_space.sample()
        expected = (first if t < 3 else second).reward(obs, action)
        obs, reward, _, _, info = env.step(action)
        assert reward == pytest.approx(float(expected), abs=1e-5)
        assert info["learned_reward"] == reward and np.isfinite(info["true_reward"])
        seen.append(info["reward_bundle"])
    assert seen == ["run-1"] * 3 + ["run-2"] * 3


class _Counting:
    """Counts model calls of a real bundle."""

    def __init__(self, bundle):
        self.bundle, self.calls, self.version = bundle, 0, bundle.version

    def reward(self, obs, action):
        self.calls += 1
        return self.bundle.reward(obs, action)


def test_vector_wrapper_calls_the_model_once_per_step_for_every_environment(two_bundles):
    counting = _Counting(load_bundle(two_bundles[0]))
    envs = LearnedRewardVectorWrapper(
        gymnasium.make_vec("HalfCheetah-v5", num_envs=3, vectorization_mode="sync", max_episode_steps=4), counting
    )
    obs, _ = envs.reset(seed=0)
    envs.action_space.seed(0)
    for t in range(6):
        actions = envs.action_space.sample()
        expected = counting.bundle.reward(obs, actions)
        obs, rewards, terminated, truncated, info = envs.step(actions)
        if t == 4:  # the step after the 4-step episodes ended only resets them: no transition, no reward
            np.testing.assert_array_equal(rewards, np.zeros(3, np.float32))
        else:
            np.testing.assert_allclose(rewards, expected, atol=1e-5)
        assert list(info["reward_bundle"]) == ["run-1"] * 3 and info["true_reward"].shape == (3,)
        if t == 3:
            assert truncated.all()
    assert counting.calls == 6
    envs.set_bundle(two_bundles[1])
    _, _, _, _, info = envs.step(envs.action_space.sample())
    assert list(info["reward_bundle"]) == ["run-2"] * 3


def test_sb3_vec_env_wrapper_rewards_all_environments_in_one_call(two_bundles):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import DummyVecEnv

    from clipwise_client.sb3 import LearnedRewardVecEnv

    counting = _Counting(load_bundle(two_bundles[0], backend="numpy"))
    venv = LearnedRewardVecEnv(
        DummyVecEnv([lambda: gymnasium.make("HalfCheetah-v5", max_episode_steps=3) for _ in range(2)]), counting
    )
    obs = venv.reset()
    for _ in range(5):  # across an auto-reset: SB3 resets inside the step, every step is a transition
        actions = np.random.default_rng(0).uniform(-1, 1, size=(2, ACT_DIM)).astype(np.float32)
        expected = counting.bundle.reward(obs, actions)
        obs, rewards, dones, infos = venv.step(actions)
        np.testing.assert_allclose(rewards, expected, atol=1e-5)
        assert [i["reward_bundle"] for i in infos] == ["run-1", "run-1"]
    assert counting.calls == 5
