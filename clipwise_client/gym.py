"""A Gymnasium wrapper that replaces the environment's reward with a learned reward model's.

    from clipwise_client.gym import LearnedRewardWrapper
    env = LearnedRewardWrapper(gymnasium.make("HalfCheetah-v5"), "bundles/run-12")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    info["true_reward"]  # the environment's own reward, kept for evaluation

The reward of a step is the bundle's r(o_t, a_t): the observation the action was taken
in, and the action. Bundles load with ``reward_models.ml.bundle.load_bundle`` (imported
only when a path is given, so a RewardBundle-like object with ``.reward(obs, action)``
works without it).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium
import numpy as np


def load_reward_bundle(directory: str | Path):
    """Load a downloaded bundle (needs the reward_models package, i.e. torch and safetensors)."""
    from reward_models.ml.bundle import load_bundle

    return load_bundle(directory)


class LearnedRewardWrapper(gymnasium.Wrapper):
    """Gives the agent the bundle's reward instead of the environment's; the true one goes to info["true_reward"].

    Args:
        env: the environment (its observations must be what the bundle was trained on).
        bundle: a bundle directory, or an object with ``reward(obs, action) -> array``.
        scale: multiplies the learned reward (bundles are normalized to zero mean, unit std).
    """

    def __init__(self, env: gymnasium.Env, bundle: Any, *, scale: float = 1.0) -> None:
        super().__init__(env)
        self.bundle = load_reward_bundle(bundle) if isinstance(bundle, (str, Path)) else bundle
        self.scale = float(scale)
        self._obs: np.ndarray | None = None

    def set_bundle(self, bundle: Any) -> None:
        """Swap in a newer reward model (a directory or a loaded bundle) between episodes or mid-episode."""
        self.bundle = load_reward_bundle(bundle) if isinstance(bundle, (str, Path)) else bundle

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._obs = np.asarray(obs, dtype=np.float32)
        return obs, info

    def step(self, action):
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        obs, true_reward, terminated, truncated, info = self.env.step(action)
        learned = float(np.asarray(self.bundle.reward(self._obs, np.asarray(action, dtype=np.float32))).reshape(()))
        info = dict(info)
        info["true_reward"] = float(true_reward)
        info["learned_reward"] = learned
        self._obs = np.asarray(obs, dtype=np.float32)
        return obs, self.scale * learned, terminated, truncated, info
