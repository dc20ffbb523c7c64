"""Per-step overhead of clipwise_client's learned-reward wrappers on HalfCheetah-v5 (ONNX and numpy backends).

Usage: python bench/client_overhead.py [--steps 3000] [--vector-steps 600] [--envs 8]

Writes one bundle of the product's default architecture (3 members, MLP 256-256 on obs+action,
untrained weights: the cost does not depend on them) with reward_models.ml, then times, with
fixed random actions and one thread for torch-free inference:

  * a single environment: env.step alone, then under LearnedRewardWrapper (ONNX, numpy);
  * a SyncVectorEnv of --envs environments: envs.step alone, then under
    LearnedRewardVectorWrapper (one model call per vector step for all environments).

Prints microseconds per step (per vector step, and per environment-step) with and without the
wrapper, the difference being the wrapper's overhead, with CPU seconds alongside wall time
(robust to other work on a shared machine). Record the figures in bench/RESULTS.md.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import gymnasium  # noqa: E402
import numpy as np  # noqa: E402

from clipwise_client.bundle import load_bundle  # noqa: E402
from clipwise_client.gym import LearnedRewardVectorWrapper, LearnedRewardWrapper  # noqa: E402

ENV = "HalfCheetah-v5"


def write_bundle(directory: Path) -> Path:
    """The default reward-model architecture (K=3, 256-256), saved as a bundle."""
    import torch

    from reward_models.ml.bundle import save_bundle
    from reward_models.ml.models import Ensemble, ModelConfig, build_member
    from reward_models.ml.normalize import RewardNormalization

    torch.manual_seed(0)
    env = gymnasium.make(ENV)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    members = [build_member(ModelConfig(), obs_dim=obs_dim, act_dim=act_dim) for _ in range(3)]
    save_bundle(directory, model=Ensemble(members), normalization=RewardNormalization(0.1, 2.0), segment_length=30)
    return directory


def time_steps(step, actions: np.ndarray) -> tuple[float, float]:
    """(wall, CPU) microseconds per call of step over the actions."""
    w0, c0 = time.perf_counter(), time.process_time()
    for a in actions:
        step(a)
    n = len(actions)
    return (time.perf_counter() - w0) / n * 1e6, (time.process_time() - c0) / n * 1e6


def bench_single(bundle_dir: Path, steps: int) -> list[tuple[str, float, float]]:
    rng = np.random.default_rng(0)
    rows = []
    for label, wrap in (
        ("env.step alone", None),
        ("LearnedRewardWrapper, ONNX", "onnx"),
        ("LearnedRewardWrapper, numpy", "numpy"),
    ):
        env = gymnasium.make(ENV, max_episode_steps=10**9)
        if wrap is not None:
            env = LearnedRewardWrapper(env, load_bundle(bundle_dir, backend=wrap))
        env.reset(seed=0)
        actions = rng.uniform(-1, 1, size=(steps,) + env.action_space.shape).astype(np.float32)
        time_steps(env.step, actions[:200])  # warm up
        rows.append((label, *time_steps(env.step, actions)))
    return rows


def bench_vector(bundle_dir: Path, steps: int, n_envs: int) -> list[tuple[str, float, float]]:
    rng = np.random.default_rng(1)
    rows = []
    for label, wrap in (
        (f"SyncVectorEnv({n_envs}).step alone", None),
        ("LearnedRewardVectorWrapper, ONNX", "onnx"),
        ("LearnedRewardVectorWrapper, numpy", "numpy"),
    ):
        envs = gymnasium.make_vec(ENV, num_envs=n_envs, vectorization_mode="sync", max_episode_steps=10**9)
        if wrap is not None:
            envs = LearnedRewardVectorWrapper(envs, load_bundle(bundle_dir, backend=wrap))
        envs.reset(seed=0)
        actions = rng.uniform(-1, 1, size=(steps,) + envs.action_space.shape).astype(np.float32)
        time_steps(envs.step, actions[:50])
        rows.append((label, *time_steps(envs.step, actions)))
    return rows


def main() -> None:
    """Run both benchmarks and print their figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000, help="single-environment steps per configuration")
    ap.add_argument("--vector-steps", type=int, default=600, help="vector steps per configuration")
    ap.add_argument("--envs", type=int, default=8, help="environments in the vector")
    args = ap.parse_args()
    import onnxruntime

    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
          f"gymnasium {gymnasium.__version__}, onnxruntime {onnxruntime.__version__}, numpy {np.__version__}")  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        bundle_dir = write_bundle(Path(tmp) / "bundle")
        single = bench_single(bundle_dir, args.steps)
        vector = bench_vector(bundle_dir, args.vector_steps, args.envs)
    print(f"\n{ENV}, one environment, {args.steps} steps: microseconds per step (wall / CPU)")
    base_w, base_c = single[0][1], single[0][2]
    for label, w, c in single:
        extra = "" if label == single[0][0] else f"   overhead {w - base_w:7.1f} / {c - base_c:7.1f}"
        print(f"  {label:36s} {w:8.1f} / {c:8.1f}{extra}")
    print(f"\n{ENV}, {args.envs} environments, {args.vector_steps} vector steps: microseconds per vector step "
          f"(wall / CPU), and per environment-step")  # fmt: skip
    base_w, base_c = vector[0][1], vector[0][2]
    for label, w, c in vector:
        extra = "" if label == vector[0][0] else f"   overhead {w - base_w:7.1f} / {c - base_c:7.1f}"
        print(f"  {label:36s} {w:8.1f} / {c:8.1f}  ({w / args.envs:6.1f} per env-step){extra}")


if __name__ == "__main__":
    main()
