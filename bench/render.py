"""Clip rendering throughput on one core: 60-frame 256x256 HalfCheetah clips, render + encode vs raw render.

Usage: MUJOCO_GL=egl python bench/render.py [--clips 20] [--slow-clips 3] [--cpu N] [--sizes 256,384]

With --sizes, only the default look is timed, once per square clip size (a project's
render_width x render_height), to weigh sharper clips against render time.

Pins itself to one CPU, never imports torch, and prints, per configuration:
  * clips/s for the whole render_segment call (set states, render, H.264 encode,
    poster, frames.npy) on two workloads:
      - "20 Hz source": 40 HalfCheetah steps (dt 0.05 s) -> 60 frames at 30 fps, the
        production case; a state shown on two frames is rendered once (40 renders);
      - "distinct": 60 steps at 30 steps/s, every frame a new state (60 renders);
  * the raw render rate (set state + render + read pixels, no encoding) for the same
    60 distinct states, in frames/s and as clips/s.
Each rate is given per wall-clock second and per CPU-second of this process (the
latter is robust to other work on a shared machine). Results: bench/RESULTS.md, section "render".
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from annotation.rendering.renderer import ClipRenderer, RenderConfig  # noqa: E402
from annotation.sim.envs import env_spec  # noqa: E402
from annotation.sim.policies import GaitPolicy  # noqa: E402
from annotation.sim.rollout import rollout  # noqa: E402

ENV = "HalfCheetah-v5"
FRAMES = 60


def cpu_model() -> str:
    """The CPU model name from lscpu (or platform as a fallback)."""
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                return line.split(":", 1)[1].strip()
    except (OSError, subprocess.CalledProcessError):
        pass
    return platform.processor() or "unknown"


def bench_config(name: str, config: RenderConfig, qpos: np.ndarray, qvel: np.ndarray, clips: int) -> None:
    """Time `clips` clips per workload, plus the raw render rate, for one config; print a row each."""
    dt = env_spec(ENV).dt
    steps_20hz = round(FRAMES / config.fps / dt)  # 40
    renderer = ClipRenderer(ENV, config)
    try:
        with tempfile.TemporaryDirectory(prefix="bench-render-") as tmp:
            out = Path(tmp)
            workloads = (
                ("20 Hz source", steps_20hz, dt),
                ("distinct", FRAMES, 1.0 / config.fps),
            )
            for label, steps, src_dt in workloads:
                renderer.render_segment(qpos[:steps], qvel[:steps], src_dt=src_dt, out_dir=out)  # warm-up
                render_s = encode_s = 0.0
                size = 0
                start = time.perf_counter()
                cpu = time.process_time()
                for k in range(clips):
                    w = slice(k * steps, (k + 1) * steps)
                    res = renderer.render_segment(qpos[w], qvel[w], src_dt=src_dt, out_dir=out)
                    assert res.n_frames == FRAMES, res.n_frames
                    render_s += res.render_seconds
                    encode_s += res.encode_seconds
                    size += res.video_path.stat().st_size
                wall = time.perf_counter() - start
                cpu = time.process_time() - cpu
                print(
                    f"{name:<34} {label:<13} {clips:>5} {clips / wall:>8.2f} {clips / cpu:>9.2f} "
                    f"{1000 * render_s / clips:>9.0f} {1000 * encode_s / clips:>9.0f} {size / clips / 1000:>7.1f}"
                )
            # Raw render: the same 60 distinct states, no encoding.
            n = clips * FRAMES
            renderer.render_state(qpos[0], qvel[0])
            start = time.perf_counter()
            cpu = time.process_time()
            for t in range(n):
                renderer.render_state(qpos[t], qvel[t])
            wall = time.perf_counter() - start
            cpu = time.process_time() - cpu
            print(
                f"{name:<34} {'raw render':<13} {clips:>5} {n / wall / FRAMES:>8.2f} {n / cpu / FRAMES:>9.2f}"
                f"   ({n / wall:.0f} frames/s wall, {n / cpu:.0f} per CPU-second)"
            )
    finally:
        renderer.close()


def main() -> None:
    """Parse arguments, pin to one core, run the configurations."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", type=int, default=20, help="clips per workload at the default config")
    parser.add_argument("--slow-clips", type=int, default=3, help="clips per workload at shadowsize 4096")
    parser.add_argument("--cpu", type=int, default=None, help="CPU to pin to (default: the first allowed)")
    parser.add_argument("--sizes", default="", help="comma-separated square clip sizes to compare, e.g. 256,384")
    args = parser.parse_args()

    cpu = args.cpu if args.cpu is not None else min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"machine: {cpu_model()}, {os.cpu_count()} CPUs, pinned to CPU {cpu}; load average {load}")
    print(f"python {platform.python_version()}, mujoco {mujoco.__version__}, MUJOCO_GL={os.environ['MUJOCO_GL']}")

    n = max(args.clips, args.slow_clips) * FRAMES + FRAMES
    traj = rollout(ENV, GaitPolicy(ENV), steps=n, rng=np.random.default_rng(0))
    assert len(traj) == n
    print(f"{ENV} gait trajectory of {n} steps; clips are consecutive windows of it\n")
    print(
        f"{'config':<34} {'workload':<13} {'clips':>5} {'clips/s':>8} {'per CPU-s':>9} {'render ms':>9} {'encode ms':>9} {'kB/clip':>7}"
    )

    if args.sizes:
        for size in (int(x) for x in args.sizes.split(",")):
            config = RenderConfig(width=size, height=size)
            bench_config(f"default look at {size}x{size}", config, traj.qpos, traj.qvel, args.clips)
        print(f"\ntorch imported: {'torch' in sys.modules}; load average at the end {os.getloadavg()[0]:.2f}")
        return
    default = RenderConfig()
    bench_config("default (shadow 1024, 0 samples)", default, traj.qpos, traj.qvel, args.clips)
    bench_config("shadowsize 4096", RenderConfig(shadowsize=4096), traj.qpos, traj.qvel, args.slow_clips)
    mujoco_defaults = RenderConfig(shadowsize=4096, offsamples=4, reflections=True)
    bench_config("MuJoCo look (4096, 4x MSAA, refl.)", mujoco_defaults, traj.qpos, traj.qvel, args.slow_clips)
    print(f"\ntorch imported: {'torch' in sys.modules}; load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
