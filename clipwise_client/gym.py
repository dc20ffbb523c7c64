"""Gymnasium wrappers that replace the environment's reward with a learned reward model's.

    from clipwise_client.gym import LearnedRewardVectorWrapper, LearnedRewardWrapper
    env = LearnedRewardWrapper(gymnasium.make("HalfCheetah-v5"), "bundles/run-12")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    info["true_reward"]     # the environment's own reward, kept for evaluation
    info["reward_bundle"]   # "run-12": which bundle rewarded this transition

    envs = LearnedRewardVectorWrapper(gymnasium.make_vec("HalfCheetah-v5", num_envs=8), "bundles/run-12")
    # one model call per step for all 8 environments; info arrays hold the same keys

The reward of a step is the bundle's r(o_t, a_t): the observation the action was taken in,
and the action. Bundles load with ``clipwise_client.bundle.load_bundle`` (ONNX Runtime or
numpy, no server package); any object with ``reward(obs, action) -> array`` works too.
``set_bundle`` swaps in a newer model mid-training, and ``clipwise_client.follow.BundleFollower``
finds one on the server. ``clipwise_client.sb3.LearnedRewardVecEnv`` does the same for SB3.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

from clipwise_client.bundle import load_bundle


def load_reward_bundle(directory: str | Path) -> Any:
    """Load a downloaded bundle with the client's own loader (see clipwise_client.bundle)."""
    return load_bundle(directory)


class RewardSource:
    """The current reward model of a wrapper: load, swap, score a batch, name its version."""

    def __init__(self, bundle: Any, scale: float) -> None:
        self.scale = float(scale)
        self.set_bundle(bundle)

    def set_bundle(self, bundle: Any) -> None:
        """Swap in a newer reward model (a bundle directory or a loaded bundle); the next step uses it."""
        self.bundle = load_reward_bundle(bundle) if isinstance(bundle, (str, Path)) else bundle
        self.version = getattr(self.bundle, "version", None)

    def batch_reward(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Unscaled learned rewards of a batch (n, obs_dim), (n, act_dim) -> (n,), one model call."""
        return np.asarray(self.bundle.reward(obs, actions), dtype=np.float32).reshape(obs.shape[0])


class LearnedRewardWrapper(gymnasium.Wrapper):
    """Gives the agent the bundle's reward instead of the environment's; the true one goes to info["true_reward"].

    Args:
        env: the environment (its observations must be what the bundle was trained on).
        bundle: a bundle directory, or an object with ``reward(obs, action) -> array``.
        scale: multiplies the learned reward (bundles are normalised to zero mean, unit std).
    """

    def __init__(self, env: gymnasium.Env, bundle: Any, *, scale: float = 1.0) -> None:
        super().__init__(env)
        self._source = RewardSource(bundle, scale)
        self._obs: np.ndarray | None = None

    @property
    def bundle(self) -> Any:
        """The reward model in use."""
        return self._source.bundle

    @property
    def scale(self) -> float:
        """Factor applied to the learned reward."""
        return self._source.scale

    def set_bundle(self, bundle: Any) -> None:
        """Swap in a newer reward model (a directory or a loaded bundle) between episodes or mid-episode."""
        self._source.set_bundle(bundle)

    def reset(self, **kwargs):
        """Reset the environment and remember the first observation."""
        obs, info = self.env.reset(**kwargs)
        self._obs = np.asarray(obs, dtype=np.float32)
        return obs, info

    def step(self, action):
        """Step the environment; the reward is the bundle's r(o_t, a_t)."""
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        obs, true_reward, terminated, truncated, info = self.env.step(action)
        act = np.asarray(action, dtype=np.float32).reshape(1, -1)
        learned = float(self._source.batch_reward(self._obs.reshape(1, -1), act)[0])
        info = dict(info)
        info["true_reward"] = float(true_reward)
        info["learned_reward"] = learned
        info["reward_bundle"] = self._source.version
        self._obs = np.asarray(obs, dtype=np.float32)
        return obs, self.scale * learned, terminated, truncated, info


class LearnedRewardVectorWrapper(gymnasium.vector.VectorWrapper):
    """The learned reward for a ``gymnasium.vector.VectorEnv``: one model call per step for all environments.

    ``info`` gains the arrays ``true_reward``, ``learned_reward`` and ``reward_bundle`` (the
    version that rewarded each environment's transition). With the default next-step
    autoreset, the step that resets a finished environment is no transition: its learned
    reward is 0, as the environment's own is.

    Args:
        env: a vector environment of the bundle's task (e.g. ``gymnasium.make_vec``).
        bundle: a bundle directory, or an object with ``reward(obs, action) -> array``.
        scale: multiplies the learned reward.
    """

    def __init__(self, env: gymnasium.vector.VectorEnv, bundle: Any, *, scale: float = 1.0) -> None:
        super().__init__(env)
        self._source = RewardSource(bundle, scale)
        self._obs: np.ndarray | None = None
        self._resetting = np.zeros(self.num_envs, dtype=bool)
        mode = self.env.metadata.get("autoreset_mode")
        self._next_step_reset = getattr(mode, "value", mode) in (None, "NextStep")

    @property
    def bundle(self) -> Any:
        """The reward model in use."""
        return self._source.bundle

    def set_bundle(self, bundle: Any) -> None:
        """Swap in a newer reward model; the next step uses it for every environment."""
        self._source.set_bundle(bundle)

    def reset(self, **kwargs):
        """Reset (all or the masked environments) and remember the observations."""
        obs, info = self.env.reset(**kwargs)
        self._obs = np.asarray(obs, dtype=np.float32).reshape(self.num_envs, -1)
        self._resetting[:] = False
        return obs, info

    def step(self, actions):
        """Step every environment; rewards are the bundle's r(o_t, a_t), computed in one call."""
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        obs, true_reward, terminated, truncated, info = self.env.step(actions)
        act = np.asarray(actions, dtype=np.float32).reshape(self.num_envs, -1)
        learned = self._source.batch_reward(self._obs, act)
        if self._next_step_reset:
            learned = np.where(self._resetting, np.float32(0.0), learned)
            self._resetting = np.logical_or(terminated, truncated)
        info = dict(info)
        info["true_reward"] = np.asarray(true_reward, dtype=np.float64)
        info["learned_reward"] = learned
        info["reward_bundle"] = np.full(self.num_envs, self._source.version, dtype=object)
        self._obs = np.asarray(obs, dtype=np.float32).reshape(self.num_envs, -1)
        return obs, self._source.scale * learned, terminated, truncated, info
