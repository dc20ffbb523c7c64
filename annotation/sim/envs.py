"""The Gymnasium MuJoCo environments Clipwise supports, and the array sizes each one implies."""

from __future__ import annotations

import contextlib
import functools
import logging
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import gymnasium as gym

# Gymnasium and MuJoCo (about 70 MB of a process) are imported by the functions that need them,
# so that a web process that only serves annotators never loads them (tests/architecture).

logger = logging.getLogger(__name__)

#: Environment ids a project may use. Every one is created with Gymnasium's default
#: keyword arguments, so the sizes below are fixed for a given id.
SUPPORTED_ENVS: tuple[str, ...] = (
    "HalfCheetah-v5",
    "Hopper-v5",
    "Walker2d-v5",
    "Swimmer-v5",
    "Ant-v5",
    "Reacher-v5",
)


class UnknownEnvironment(ValueError):
    """An environment id that Clipwise does not support."""

    def __init__(self, env_id: object) -> None:
        self.env_id = env_id
        super().__init__(f"unknown environment {env_id!r}; supported environments are {', '.join(SUPPORTED_ENVS)}")


@dataclass(frozen=True)
class EnvSpec:
    """Sizes and timing of one environment, as created with its default keyword arguments."""

    env_id: str
    """Gymnasium id, for example "HalfCheetah-v5"."""
    nq: int
    """Length of MjData.qpos (generalised positions, root position included)."""
    nv: int
    """Length of MjData.qvel (generalised velocities)."""
    obs_dim: int
    """Length of the observation vector the environment returns."""
    act_dim: int
    """Length of the action vector."""
    dt: float
    """Seconds of simulated time per environment step (timestep * frame_skip)."""
    action_low: tuple[float, ...]
    """Lower action bound per actuator."""
    action_high: tuple[float, ...]
    """Upper action bound per actuator."""

    @property
    def low(self) -> np.ndarray:
        """Lower action bounds as a float32 array of shape (act_dim,)."""
        return np.asarray(self.action_low, dtype=np.float32)

    @property
    def high(self) -> np.ndarray:
        """Upper action bounds as a float32 array of shape (act_dim,)."""
        return np.asarray(self.action_high, dtype=np.float32)


def check_env_id(env_id: object) -> str:
    """Return env_id if Clipwise supports it, else raise UnknownEnvironment."""
    if not isinstance(env_id, str) or env_id not in SUPPORTED_ENVS:
        raise UnknownEnvironment(env_id)
    return env_id


def _log_mujoco_warning(message: str) -> None:
    # Gymnasium's half_cheetah.xml uses settotalmass, deprecated in MuJoCo 4: harmless.
    level = logging.DEBUG if "settotalmass" in message else logging.WARNING
    logger.log(level, "MuJoCo: %s", message)


@contextlib.contextmanager
def mujoco_warnings_to_logging() -> Iterator[None]:
    """Route MuJoCo warnings (e.g. from the XML compiler) to logging while the block runs.

    Without this MuJoCo prints them and appends them to MUJOCO_LOG.TXT in the current
    directory. The previous handler is restored afterwards.
    """
    import mujoco

    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(_log_mujoco_warning)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(previous)


def make_env(env_id: str, **kwargs: Any) -> gym.Env:
    """Create a supported Gymnasium environment (Gymnasium's passive env checker off by default).

    Keyword arguments go to gymnasium.make. Arguments that change the observation
    layout (Ant-v5's include_cfrc_ext_in_observation, any env's
    exclude_current_positions_from_observation) make the environment disagree with
    env_spec(env_id); Clipwise itself always uses the defaults.
    """
    import gymnasium as gym

    check_env_id(env_id)
    kwargs.setdefault("disable_env_checker", True)
    with mujoco_warnings_to_logging():
        return gym.make(env_id, **kwargs)


@functools.cache
def env_spec(env_id: str) -> EnvSpec:
    """Sizes and timing of a supported environment (cached per id).

    Note that observations exclude the root x (and for Ant, y) position that qpos
    includes, so obs_dim is not derived from nq; Ant-v5's default observation also
    carries contact forces (105 values).

    Raises:
        UnknownEnvironment: env_id is not in SUPPORTED_ENVS.
    """
    from gymnasium.spaces import Box

    check_env_id(env_id)
    env = make_env(env_id)
    try:
        model = env.unwrapped.model  # type: ignore[attr-defined]
        obs_shape = env.observation_space.shape
        act_space = env.action_space
        assert obs_shape is not None and len(obs_shape) == 1, obs_shape
        assert isinstance(act_space, Box) and len(act_space.shape) == 1
        return EnvSpec(
            env_id=env_id,
            nq=int(model.nq),
            nv=int(model.nv),
            obs_dim=int(obs_shape[0]),
            act_dim=int(act_space.shape[0]),
            dt=float(env.unwrapped.dt),  # type: ignore[attr-defined]
            action_low=tuple(float(x) for x in act_space.low),
            action_high=tuple(float(x) for x in act_space.high),
        )
    finally:
        env.close()
