"""Policies that drive rollouts: uniform random, scripted gaits, and TorchScript checkpoints."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from annotation.sim.envs import EnvSpec, env_spec

POLICY_KINDS: tuple[str, ...] = ("random", "gait", "torchscript")


@runtime_checkable
class Policy(Protocol):
    """What rollout() needs from a policy."""

    def reset(self, rng: np.random.Generator) -> None:
        """Start a new episode; all randomness of the episode comes from rng."""
        ...

    def act(self, obs: np.ndarray, t: int) -> np.ndarray:
        """Action (act_dim,) for observation obs (obs_dim,) at step t of the episode."""
        ...


def _as_spec(spec: EnvSpec | str) -> EnvSpec:
    return spec if isinstance(spec, EnvSpec) else env_spec(spec)


class _NoisyPolicy:
    """Shared reset/noise handling: Gaussian action noise of std noise_std, clipped to bounds."""

    def __init__(self, spec: EnvSpec | str, noise_std: float = 0.0) -> None:
        if not (noise_std >= 0.0 and math.isfinite(noise_std)):
            raise ValueError(f"noise_std must be a finite number >= 0, got {noise_std!r}")
        self.spec = _as_spec(spec)
        self.noise_std = float(noise_std)
        self._low = self.spec.low
        self._high = self.spec.high
        self._rng = np.random.default_rng(0)

    def reset(self, rng: np.random.Generator) -> None:
        """Start a new episode; noise and any per-episode variation are drawn from rng."""
        self._rng = rng

    def _finish(self, action: np.ndarray) -> np.ndarray:
        if self.noise_std > 0.0:
            action = action + self._rng.normal(0.0, self.noise_std, size=action.shape)
        return np.clip(action, self._low, self._high).astype(np.float32)


class RandomPolicy(_NoisyPolicy):
    """Actions drawn uniformly within the action bounds at every step."""

    def __init__(self, spec: EnvSpec | str) -> None:
        super().__init__(spec, 0.0)

    def act(self, obs: np.ndarray, t: int) -> np.ndarray:
        """A fresh uniform action; obs and t are ignored."""
        return self._rng.uniform(self._low, self._high).astype(np.float32)


@dataclass(frozen=True)
class GaitParams:
    """A periodic gait: joint targets (or raw actions) that follow one sinusoid per actuator."""

    freq_hz: float
    """Gait frequency in cycles per second of simulated time."""
    amplitude: tuple[float, ...]
    """Sinusoid amplitude per actuator."""
    phase: tuple[float, ...]
    """Phase offset per actuator, radians."""
    bias: tuple[float, ...]
    """Constant offset per actuator."""
    kp: float = 0.0
    """0: the sinusoid is the action (open loop). > 0: it is a joint-angle target tracked by PD."""
    kd: float = 0.0
    """Joint-velocity damping gain of the PD tracker."""
    pitch_gain: float = 0.0
    """Torso-pitch feedback added to the hip actuators (planar walkers only)."""
    pitch_rate_gain: float = 0.0
    """Torso-pitch-rate feedback added to the hip actuators."""
    pitch_ref: float = 0.0
    """Torso pitch the feedback steers toward, radians."""
    hips: tuple[int, ...] = field(default=())
    """Actuator indices that receive the torso feedback."""


# Tuned with a cross-entropy search over rollouts with random start phases, maximising
# true return (HalfCheetah: 200 steps, penalised for flipping over; Swimmer and Ant: 200
# steps; Walker2d: 800; Hopper: 1500). Measured over 3000-step rollouts: HalfCheetah runs
# at about 2.2 m/s, Walker2d walks at about 0.8 m/s and stays up; Hopper mostly stands and
# sways (about 0.07 m/s) and a slow crouch topples it after about 1500-1600 steps (12 s). Planar walkers
# (Hopper, Walker2d, HalfCheetah) observe qpos[1:] then qvel, so joint angles are
# obs[2:2+act_dim], torso pitch obs[1], joint velocities obs[nq-1+3:...], pitch rate obs[nq+1].
GAITS: dict[str, GaitParams] = {
    "HalfCheetah-v5": GaitParams(
        freq_hz=2.122,
        amplitude=(0.738, 0.647, 0.783, 0.823, 0.431, 0.219),
        phase=(1.418, 2.840, -1.035, -1.893, -1.587, -3.741),
        bias=(-0.242, -0.294, -0.217, -0.175, -0.344, -0.268),
    ),
    "Hopper-v5": GaitParams(
        freq_hz=0.835,
        amplitude=(0.218, 0.191, 0.374),
        phase=(-2.426, -2.103, 6.872),
        bias=(0.131, 0.399, 0.133),
        kp=0.387,
        kd=0.964,
        pitch_gain=-3.042,
        pitch_rate_gain=-0.355,
        pitch_ref=-0.103,
        hips=(0,),
    ),
    "Walker2d-v5": GaitParams(
        freq_hz=1.881,
        amplitude=(0.414, 0.036, 0.948, 0.184, 0.142, 0.618),
        phase=(0.763, 3.832, 4.656, -1.728, 10.966, -1.914),
        bias=(0.037, 0.377, 0.716, -0.941, 0.587, 0.380),
        kp=5.347,
        kd=0.258,
        pitch_gain=-0.354,
        pitch_rate_gain=-0.016,
        pitch_ref=0.124,
        hips=(0, 3),
    ),
    "Swimmer-v5": GaitParams(
        freq_hz=2.624,
        amplitude=(0.472, 0.411),
        phase=(1.813, -1.796),
        bias=(-0.531, -0.265),
    ),
    "Ant-v5": GaitParams(
        freq_hz=1.382,
        amplitude=(0.044, 0.090, 0.108, 0.677, 0.276, 0.663, 0.412, 0.205),
        phase=(2.725, 1.132, 1.259, 1.560, 3.053, -0.776, 1.283, -2.453),
        bias=(-0.101, 0.131, 0.140, 0.052, -0.025, 0.171, 0.112, -0.135),
    ),
}

#: Environments whose observation is qpos[1:] followed by qvel (the PD gait relies on it).
_PLANAR_WALKERS = frozenset({"HalfCheetah-v5", "Hopper-v5", "Walker2d-v5"})

# Reacher-v5: link lengths from reacher.xml (fingertip 0.11 beyond the second joint).
_REACHER_L1, _REACHER_L2 = 0.1, 0.11
_REACHER_KP, _REACHER_KD = 40.0, 0.1


class GaitPolicy(_NoisyPolicy):
    """Scripted policy: a periodic gait for the locomotion envs, a PD reach for Reacher.

    Locomotion: one sinusoid per actuator with per-actuator phase (GAITS); Hopper and
    Walker2d track the sinusoid as joint targets with PD plus torso-pitch feedback so
    they stay up. Each reset draws a random start phase from the rng, so episodes differ.
    Reacher-v5: Jacobian-transpose PD control of the fingertip toward the target.
    """

    def __init__(self, spec: EnvSpec | str, *, noise_std: float = 0.0, params: GaitParams | None = None) -> None:
        super().__init__(spec, noise_std)
        self._reacher = self.spec.env_id == "Reacher-v5" and params is None
        self._phase0 = 0.0
        if self._reacher:
            self.params = None
            return
        if params is None:
            if self.spec.env_id not in GAITS:
                raise ValueError(f"no scripted gait for {self.spec.env_id}")
            params = GAITS[self.spec.env_id]
        a = self.spec.act_dim
        if not (len(params.amplitude) == len(params.phase) == len(params.bias) == a):
            raise ValueError(f"gait parameters must have {a} entries per actuator for {self.spec.env_id}")
        if params.kp > 0 and self.spec.env_id not in _PLANAR_WALKERS:
            raise ValueError(f"PD gaits need planar-walker observations; {self.spec.env_id} has none")
        self.params = params
        self._amp = np.asarray(params.amplitude)
        self._phase = np.asarray(params.phase)
        self._bias = np.asarray(params.bias)
        self._hips = list(params.hips)
        nq = self.spec.nq
        self._joints = slice(2, 2 + a)
        self._joint_vel = slice(nq - 1 + 3, nq - 1 + 3 + a)
        self._pitch_rate = nq - 1 + 2

    def reset(self, rng: np.random.Generator) -> None:
        """Start a new episode at a random point of the gait cycle (drawn from rng)."""
        super().reset(rng)
        self._phase0 = float(rng.uniform(0.0, 2.0 * math.pi))

    def act(self, obs: np.ndarray, t: int) -> np.ndarray:
        """The scripted action for step t (obs is used by the PD and reach controllers)."""
        obs = np.asarray(obs, dtype=np.float64)
        if self._reacher:
            return self._finish(self._reach(obs))
        p = self.params
        assert p is not None
        target = self._bias + self._amp * np.sin(
            2.0 * math.pi * p.freq_hz * t * self.spec.dt + self._phase + self._phase0
        )
        if p.kp <= 0.0:
            return self._finish(target)
        action = p.kp * (target - obs[self._joints]) - p.kd * obs[self._joint_vel]
        action[self._hips] += p.pitch_gain * (obs[1] - p.pitch_ref) + p.pitch_rate_gain * obs[self._pitch_rate]
        return self._finish(action)

    @staticmethod
    def _reach(obs: np.ndarray) -> np.ndarray:
        # Reacher-v5 obs: cos q (2), sin q (2), target xy (2), qdot (2), fingertip - target xy (2).
        q1 = math.atan2(obs[2], obs[0])
        q12 = q1 + math.atan2(obs[3], obs[1])
        s1, c1, s12, c12 = math.sin(q1), math.cos(q1), math.sin(q12), math.cos(q12)
        l1, l2 = _REACHER_L1, _REACHER_L2
        jac = np.array([[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]])
        return -_REACHER_KP * jac.T @ obs[8:10] - _REACHER_KD * obs[6:8]


#: Gaits that run backwards, fast: as much motion as the forward gait and a return far below zero. Hard
#: negatives for gold pairs (more motion, longer travel and a larger file than a slow forward run, and worse).
#: HalfCheetah: a cross-entropy search (12 rounds of 40, two 200-step rollouts each) minimising forward
#: travel with the torso pitch kept under 1.2 rad; it runs backwards at about 2.3 m/s after about 1 s.
BACKWARD_GAITS: dict[str, GaitParams] = {
    "HalfCheetah-v5": GaitParams(
        freq_hz=2.772,
        amplitude=(0.593, 0.558, 0.746, 1.0, 0.710, 0.447),
        phase=(0.787, 0.623, -3.444, -0.940, 1.790, 2.218),
        bias=(-0.076, 0.030, 0.055, 0.127, -0.533, 0.160),
    ),
}


class BackwardGaitPolicy(GaitPolicy):
    """Scripted gait that runs backwards fast (BACKWARD_GAITS): lots of motion, a low return."""

    def __init__(self, spec: EnvSpec | str, *, noise_std: float = 0.0) -> None:
        env_id = _as_spec(spec).env_id
        if env_id not in BACKWARD_GAITS:
            raise ValueError(f"no backward gait for {env_id}")
        super().__init__(spec, noise_std=noise_std, params=BACKWARD_GAITS[env_id])


class TorchScriptPolicy(_NoisyPolicy):
    """A TorchScript module loaded from a local file: float32 observation in, action out.

    The module is called with a tensor of shape (1, obs_dim) and must return act_dim
    numbers (shape (1, act_dim) or (act_dim,)); the action is clipped to the bounds.
    torch is imported only when this class is used.
    """

    def __init__(self, path: str | Path, spec: EnvSpec | str, *, noise_std: float = 0.0) -> None:
        super().__init__(spec, noise_std)
        text = str(path)
        if "://" in text:
            raise ValueError(f"policy checkpoints load from a local file only, not {text!r}")
        file = Path(text)
        if not file.is_file():
            raise FileNotFoundError(f"no policy checkpoint at {text}")
        import torch

        self._torch = torch
        try:
            with warnings.catch_warnings():
                # torch 2.14 marks TorchScript deprecated (FutureWarning); it still loads fine.
                warnings.filterwarnings("ignore", category=FutureWarning, module=r"torch\.jit")
                self.module: Any = torch.jit.load(str(file), map_location="cpu")
        except Exception as exc:  # torch raises RuntimeError and friends for bad files
            raise RuntimeError(f"could not load TorchScript policy {file.name}: {exc}") from exc
        self.module.eval()
        self.path = file

    def act(self, obs: np.ndarray, t: int) -> np.ndarray:
        """Run the module on obs; t is ignored."""
        torch = self._torch
        x = torch.from_numpy(np.asarray(obs, dtype=np.float32).reshape(1, -1))
        with torch.inference_mode():
            y = self.module(x)
        if not isinstance(y, torch.Tensor):
            raise RuntimeError(f"policy {self.path.name} returned {type(y).__name__}, not a tensor")
        action = y.detach().to(torch.float64).reshape(-1).numpy()
        if action.shape != (self.spec.act_dim,):
            raise RuntimeError(
                f"policy {self.path.name} returned {tuple(y.shape)}; "
                f"{self.spec.env_id} needs {self.spec.act_dim} action values"
            )
        if not np.all(np.isfinite(action)):
            raise RuntimeError(f"policy {self.path.name} returned a non-finite action at step {t}")
        return self._finish(action)


def make_policy(kind: str, spec: EnvSpec | str, *, path: str | Path | None = None, noise_std: float = 0.0) -> Policy:
    """Build a policy by name: "random", "gait" (scripted) or "torchscript" (needs path).

    Args:
        kind: one of POLICY_KINDS.
        spec: the environment (EnvSpec or id).
        path: local TorchScript file, for kind "torchscript" only.
        noise_std: Gaussian action noise for "gait" and "torchscript" (diversity between
            episodes); drawn from the rng given to reset().
    """
    if path not in (None, "") and kind != "torchscript":
        raise ValueError(f"a {kind} policy takes no checkpoint path")
    if kind == "random":
        return RandomPolicy(spec)
    if kind == "gait":
        return GaitPolicy(spec, noise_std=noise_std)
    if kind == "torchscript":
        if path is None or path == "":
            raise ValueError("a torchscript policy needs the path of its checkpoint")
        return TorchScriptPolicy(path, spec, noise_std=noise_std)
    raise ValueError(f"unknown policy kind {kind!r}; choose one of {', '.join(POLICY_KINDS)}")
