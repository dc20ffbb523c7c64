"""Running a policy in an environment, and the arrays a trajectory is stored as (.npz)."""

from __future__ import annotations

import io
import os
from dataclasses import dataclass
from typing import IO, TYPE_CHECKING

import numpy as np

from annotation.sim.envs import env_spec, make_env
from annotation.sim.policies import Policy

if TYPE_CHECKING:
    import mujoco

#: Reacher-v5 counts as a success while the fingertip is this close (metres, in the
#: plane) to the target.
REACHER_SUCCESS_DISTANCE = 0.02

REQUIRED_KEYS: tuple[str, ...] = ("qpos", "qvel", "observations", "actions")
OPTIONAL_KEYS: tuple[str, ...] = ("rewards", "successes")

NpzSource = bytes | bytearray | memoryview | str | os.PathLike | IO[bytes]


@dataclass
class TrajectoryArrays:
    """One trajectory of T steps. Row t is the state and observation before action t.

    Dtypes as produced by rollout() and validate_npz(): qpos/qvel/rewards float64,
    observations/actions float32, successes bool.
    """

    qpos: np.ndarray
    """(T, nq) MjData.qpos at which observation t was taken (before action t)."""
    qvel: np.ndarray
    """(T, nv) MjData.qvel at the same moment."""
    observations: np.ndarray
    """(T, obs_dim) observation t."""
    actions: np.ndarray
    """(T, act_dim) action t, as applied (clipped to the bounds)."""
    rewards: np.ndarray | None = None
    """(T,) environment reward for taking action t in state t, or None if unknown."""
    successes: np.ndarray | None = None
    """(T,) bool, whether state t meets the task's success criterion, or None where the
    task has none (only Reacher-v5 has one: fingertip within 0.02 m of the target)."""

    def __post_init__(self) -> None:
        n = self.qpos.shape[0]
        for name in ("qvel", "observations", "actions", "rewards", "successes"):
            value = getattr(self, name)
            if value is not None and value.shape[0] != n:
                raise ValueError(f"{name} has {value.shape[0]} rows but qpos has {n}")

    def __len__(self) -> int:
        return int(self.qpos.shape[0])

    @property
    def length(self) -> int:
        """Number of steps T."""
        return len(self)

    def window(self, start: int, length: int) -> TrajectoryArrays:
        """Steps start .. start+length-1 as a new TrajectoryArrays (views, not copies)."""
        if start < 0 or length < 1 or start + length > len(self):
            raise ValueError(f"window [{start}, {start + length}) is outside a trajectory of {len(self)} steps")
        s = slice(start, start + length)
        return TrajectoryArrays(
            qpos=self.qpos[s],
            qvel=self.qvel[s],
            observations=self.observations[s],
            actions=self.actions[s],
            rewards=None if self.rewards is None else self.rewards[s],
            successes=None if self.successes is None else self.successes[s],
        )


def rollout(env_id: str, policy: Policy, *, steps: int, rng: np.random.Generator) -> TrajectoryArrays:
    """Run policy for up to `steps` steps from a fresh reset and record the trajectory.

    The environment is seeded from rng and the policy is reset with rng, so the same
    generator state gives the same trajectory. The time limit is `steps` (Gymnasium's
    own episode limit, e.g. 50 for Reacher, does not apply). When the environment
    terminates (Hopper, Walker2d and Ant fall over), the rollout stops there and the
    trajectory is shorter: its last row is the state before the terminating action;
    the terminal state itself is not stored. Nothing is reset mid-trajectory.

    Raises:
        ValueError: steps < 1, or the policy returned an action of the wrong shape or a
            non-finite action.
    """
    if not isinstance(steps, (int, np.integer)) or isinstance(steps, bool) or steps < 1:
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    steps = int(steps)
    spec = env_spec(env_id)
    env = make_env(env_id, max_episode_steps=steps)
    try:
        unwrapped = env.unwrapped
        model, data = unwrapped.model, unwrapped.data  # type: ignore[attr-defined]
        qpos = np.empty((steps, spec.nq), dtype=np.float64)
        qvel = np.empty((steps, spec.nv), dtype=np.float64)
        observations = np.empty((steps, spec.obs_dim), dtype=np.float32)
        actions = np.empty((steps, spec.act_dim), dtype=np.float32)
        rewards = np.empty(steps, dtype=np.float64)
        success_fn = _success_fn(env_id, model)
        successes = np.zeros(steps, dtype=bool) if success_fn is not None else None
        low, high = spec.low, spec.high

        obs, _ = env.reset(seed=int(rng.integers(0, 2**63 - 1)))
        policy.reset(rng)
        n = 0
        for t in range(steps):
            qpos[t] = data.qpos
            qvel[t] = data.qvel
            observations[t] = obs
            if successes is not None and success_fn is not None:
                successes[t] = success_fn(data.qpos)
            action = np.asarray(policy.act(np.asarray(obs), t), dtype=np.float32)
            if action.shape != (spec.act_dim,):
                raise ValueError(f"policy returned an action of shape {action.shape}; {env_id} needs ({spec.act_dim},)")
            if not np.all(np.isfinite(action)):
                raise ValueError(f"policy returned a non-finite action at step {t}")
            action = np.clip(action, low, high)
            actions[t] = action
            obs, reward, terminated, truncated, _ = env.step(action)
            rewards[t] = float(reward)
            n = t + 1
            if terminated or truncated:
                break
    finally:
        env.close()
    return TrajectoryArrays(
        qpos=qpos[:n],
        qvel=qvel[:n],
        observations=observations[:n],
        actions=actions[:n],
        rewards=rewards[:n],
        successes=None if successes is None else successes[:n],
    )


def _success_fn(env_id: str, model: mujoco.MjModel):
    """A qpos -> bool success test for envs that have one, else None."""
    if env_id != "Reacher-v5":
        return None
    import mujoco

    scratch = mujoco.MjData(model)
    tip = model.body("fingertip").id
    target = model.body("target").id

    def reached(q: np.ndarray) -> bool:
        scratch.qpos[:] = q
        mujoco.mj_kinematics(model, scratch)
        return bool(np.linalg.norm(scratch.xpos[tip, :2] - scratch.xpos[target, :2]) < REACHER_SUCCESS_DISTANCE)

    return reached


def to_npz_bytes(arrays: TrajectoryArrays) -> bytes:
    """Serialise a trajectory as a compressed .npz (rewards/successes left out when None)."""
    payload = {name: getattr(arrays, name) for name in REQUIRED_KEYS}
    for name in OPTIONAL_KEYS:
        value = getattr(arrays, name)
        if value is not None:
            payload[name] = value
    buf = io.BytesIO()
    np.savez_compressed(buf, **payload)
    return buf.getvalue()


def from_npz(fileobj: NpzSource) -> TrajectoryArrays:
    """Load a trajectory that Clipwise stored (bytes, a path, or a binary file object).

    This trusts the file's shapes (it was validated on the way in); use
    annotation.sim.validation.validate_npz for anything uploaded. Pickles are never loaded.
    """
    if isinstance(fileobj, (bytes, bytearray, memoryview)):
        source: object = io.BytesIO(bytes(fileobj))
    elif isinstance(fileobj, (str, os.PathLike)):
        source = fileobj
    else:
        source = io.BytesIO(fileobj.read())
    with np.load(source, allow_pickle=False) as npz:  # type: ignore[arg-type]
        missing = [k for k in REQUIRED_KEYS if k not in npz.files]
        if missing:
            raise ValueError(f"trajectory file lacks {', '.join(missing)}")
        loaded = {k: npz[k] for k in REQUIRED_KEYS}
        for k in OPTIONAL_KEYS:
            loaded[k] = npz[k] if k in npz.files else None
    return TrajectoryArrays(**loaded)
