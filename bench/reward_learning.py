"""Reward-learning benchmark: label efficiency (random vs active) and training speed on HalfCheetah-v5.

Setup (Christiano et al. 2017 style, synthetic labels):
- Trajectories of HalfCheetah-v5 from a mix of uniform-random and scripted sinusoidal gait
  policies (gait with several action-noise levels, so returns span falling, flipping and
  running), cut into non-overlapping 50-step segments. True per-step reward = the
  environment's reward (forward velocity - 0.1 * control cost).
- Training labels come from the B-Pref mistake teacher (10% flipped answers); every
  candidate pair is judged once up front, so random and active selection see the same
  answer for the same pair. The label curves train with the preference model's noise set to
  match those labels: 10% wrong answers are 20% random ones (half of a random answer is
  right), so noise 0.2, which is what the runs page suggests for labels estimated 10% wrong
  (annotation.quality.figures.label_error). --noise 0.1 gives the curves at the product's default.
- Held out: 2,000 pairs over segments of separate trajectories, judged by the oracle.
  Reported: accuracy on those pairs and Pearson of predicted vs true segment return.
- Label curve at 100, 300, 700, 1400, 3000 labels: random pairs (nested sets), and active
  selection (100 random, then each next checkpoint's labels acquired in one round by
  ensemble disagreement, variance of P(A > B), with the near-duplicate filter).
- Speed on 3,000 mistake pairs, 3-member MLP 256-256: equal work (100 epochs, batch 64,
  no early stopping) with achieved GFLOP/s beside a measured float32 matmul peak; and the
  product default (early stopping) with its time to reach held-out accuracy thresholds.

Run:  python bench/reward_learning.py            (full: curves and speed; run times in bench/RESULTS.md)
      python bench/reward_learning.py --quick    (100/300 labels, short speed check)
Flags: --labels 100,300  --skip-active  --skip-speed  --threads 2  --seed 0  --json out.json  --noise 0.1
       --train-seeds 1,2 (both curves again with other training seeds: mean and range)  --no-refit
       --max-epochs N (the label curves' epoch cap; the product's is 100)
No Django; uses annotation.sim when importable, else Gymnasium directly.
Results: bench/RESULTS.md, sections "reward_learning" and "imitation_baseline".
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from reward_models.ml.active import disagreement_scores, segment_features, select_queries  # noqa: E402
from reward_models.ml.data import PreferenceData  # noqa: E402
from reward_models.ml.evaluate import segment_returns  # noqa: E402
from reward_models.ml.teachers import choice_to_mu, mistake, oracle  # noqa: E402
from reward_models.ml.train import TrainConfig, TrainResult, train_reward_model  # noqa: E402

ENV_ID = "HalfCheetah-v5"
MISTAKE_EPS = 0.1  # the training labels' teacher flips this share of its answers
SEG_LEN = 50
# (policy kind, gait action-noise std): random flails, clean gait runs, noisy gaits stumble / flip
POLICY_MIX: tuple[tuple[str, float], ...] = (
    ("random", 0.0),
    ("gait", 0.0),
    ("gait", 0.1),
    ("gait", 0.3),
    ("gait", 0.6),
    ("random", 0.0),
    ("gait", 1.0),
    ("gait", 0.2),
)
# Figures recorded before this repository, on another box with their own data and held-out set;
# printed beside the bench's own, never re-run (bench/RESULTS.md, "imitation_baseline").
IMITATION_RECORDED_S = 899.0  # imitation 1.0.1, 2 threads
IMITATION_RECORDED_ACC = 0.955
PLAIN_LOOP_RECORDED_S = 242.0  # a plain vectorized PyTorch loop, 2 threads
PLAIN_LOOP_RECORDED_ACC = 0.943


@dataclass
class Segments:
    """S segments of SEG_LEN steps."""

    obs: np.ndarray  # (S, L, 17) float32
    act: np.ndarray  # (S, L, 6) float32
    rewards: np.ndarray  # (S, L) float64 true per-step reward
    qpos: np.ndarray  # (S, L, 9) float64 MjData.qpos of each step's observation (for rendering frames)

    @property
    def returns(self) -> np.ndarray:
        return self.rewards.sum(axis=1)


def _rollout_fn():
    """annotation.sim's rollout when it imports, else a Gymnasium fallback with the same outputs."""
    try:
        from annotation.sim.policies import make_policy
        from annotation.sim.rollout import rollout

        def run(kind: str, noise: float, steps: int, rng: np.random.Generator):
            policy = make_policy(kind, ENV_ID, noise_std=noise) if kind == "gait" else make_policy(kind, ENV_ID)
            tr = rollout(ENV_ID, policy, steps=steps, rng=rng)
            return tr.observations, tr.actions, tr.rewards, tr.qpos

        return run, "annotation.sim"
    except Exception:  # noqa: BLE001 - the other engineer's module may not be there yet
        import gymnasium as gym

        def run(kind: str, noise: float, steps: int, rng: np.random.Generator):
            env = gym.make(ENV_ID, max_episode_steps=steps)
            obs, _ = env.reset(seed=int(rng.integers(2**31)))
            phase0 = rng.uniform(0, 2 * math.pi)
            dt = env.unwrapped.dt  # type: ignore[attr-defined]
            o, a, r, q = [], [], [], []
            for t in range(steps):
                if kind == "random":
                    action = rng.uniform(-1, 1, 6)
                else:  # sinusoidal gait, one phase per actuator
                    phase = np.array([1.4, 2.8, -1.0, -1.9, -1.6, -3.7])
                    action = -0.25 + 0.7 * np.sin(2 * math.pi * 2.1 * t * dt + phase + phase0)
                    action = action + rng.normal(0, noise, 6)
                action = np.clip(action, -1, 1).astype(np.float32)
                o.append(obs)
                q.append(env.unwrapped.data.qpos.copy())  # type: ignore[attr-defined]
                a.append(action)
                obs, rew, *_ = env.step(action)
                r.append(rew)
            env.close()
            return np.asarray(o, np.float32), np.asarray(a, np.float32), np.asarray(r), np.asarray(q)

        return run, "gymnasium (fallback)"


def collect(n_traj: int, steps: int, rng: np.random.Generator) -> Segments:
    """n_traj trajectories cycling through POLICY_MIX, cut into 50-step segments."""
    run, _ = _rollout_fn()
    obs, act, rew, qpos = [], [], [], []
    for i in range(n_traj):
        kind, noise = POLICY_MIX[i % len(POLICY_MIX)]
        o, a, r, q = run(kind, noise, steps, rng)
        n = (len(r) // SEG_LEN) * SEG_LEN
        obs.append(o[:n].reshape(-1, SEG_LEN, o.shape[-1]))
        act.append(a[:n].reshape(-1, SEG_LEN, a.shape[-1]))
        rew.append(np.asarray(r[:n], np.float64).reshape(-1, SEG_LEN))
        qpos.append(np.asarray(q[:n], np.float64).reshape(-1, SEG_LEN, q.shape[-1]))
    return Segments(np.concatenate(obs), np.concatenate(act), np.concatenate(rew), np.concatenate(qpos))


def random_pairs(n: int, n_segments: int, rng: np.random.Generator) -> np.ndarray:
    """n distinct unordered pairs of distinct segments, as (n, 2)."""
    seen: set[tuple[int, int]] = set()
    out = []
    while len(out) < n:
        a, b = (int(x) for x in rng.integers(0, n_segments, 2))
        key = (min(a, b), max(a, b))
        if a != b and key not in seen:
            seen.add(key)
            out.append((a, b))
    return np.asarray(out, np.int64)


def make_data(
    seg: Segments, pairs: np.ndarray, choices: np.ndarray, *, embeddings: torch.Tensor | None = None
) -> PreferenceData:
    """PreferenceData over all segments for the given labeled pairs (can't-tell dropped): the
    segments' states, or with embeddings (S, F, E) their frames' embeddings instead."""
    mu = [choice_to_mu(c) for c in choices]
    keep = np.array([m is not None for m in mu])
    inputs = (
        {"segments_obs": torch.as_tensor(seg.obs), "segments_act": torch.as_tensor(seg.act)}
        if embeddings is None
        else {"segments_emb": embeddings}
    )
    return PreferenceData(
        idx_a=torch.as_tensor(pairs[keep, 0]),
        idx_b=torch.as_tensor(pairs[keep, 1]),
        mu_a=torch.as_tensor(np.array([m for m in mu if m is not None], np.float32)),
        true_returns=torch.as_tensor(seg.returns, dtype=torch.float32),
        n_dropped=int((~keep).sum()),
        **inputs,
    )


class HeldOut:
    """Oracle-labeled pairs over held-out segments; scores a model on them."""

    def __init__(self, seg: Segments, n_pairs: int, rng: np.random.Generator) -> None:
        self.seg = seg
        self.pairs = random_pairs(n_pairs, len(seg.returns), rng)
        ret = seg.returns
        d = ret[self.pairs[:, 0]] - ret[self.pairs[:, 1]]
        self.decisive = d != 0
        self.a_better = d > 0
        self.inputs = (torch.as_tensor(seg.obs), torch.as_tensor(seg.act))
        assert (
            oracle().judge_pairs(seg.rewards, self.pairs, rng)[self.decisive]
            == np.where(self.a_better, "a", "b")[self.decisive]
        ).all()

    def noisy_truth_accuracy(self, pearson: float, rng: np.random.Generator) -> float:
        """Accuracy of true returns plus Gaussian noise scaled to the given Pearson: how hard
        the held-out pairs are (many near-ties between similar segments)."""
        ret = self.seg.returns
        sd = ret.std() * math.sqrt(1 / pearson**2 - 1)
        pred = ret + rng.normal(0, sd, ret.shape)
        pd = pred[self.pairs[:, 0]] - pred[self.pairs[:, 1]]
        return float(((pd > 0) == self.a_better)[self.decisive].mean())

    def score(self, model: torch.nn.Module, inputs: tuple[torch.Tensor, ...] | None = None) -> dict[str, float]:
        """Held-out pair accuracy and Pearson with the true return; inputs: the held-out
        segments as the model reads them (default: their observations and actions)."""
        pred = segment_returns(model, inputs or self.inputs, batch_size=512).mean(axis=0)
        pd = pred[self.pairs[:, 0]] - pred[self.pairs[:, 1]]
        acc = float(((pd > 0) == self.a_better)[self.decisive].mean())
        return {"accuracy": acc, "pearson": float(np.corrcoef(pred, self.seg.returns)[0, 1])}


def train(data: PreferenceData, cfg: TrainConfig, **kw: Any) -> TrainResult:
    """train_reward_model, recording this process's CPU seconds as result.counters["cpu_s"]."""
    c0 = time.process_time()
    result = train_reward_model(cfg, data, **kw)
    result.counters["cpu_s"] = time.process_time() - c0  # type: ignore[assignment]
    return result


def label_curve(
    train_seg: Segments,
    held: HeldOut,
    cand_pairs: np.ndarray,
    cand_choices: np.ndarray,
    labels: list[int],
    *,
    active: bool,
    cfg: TrainConfig,
    log,
    first: TrainResult | None = None,
    embeddings: tuple[torch.Tensor, torch.Tensor] | None = None,
    on_result=None,
) -> tuple[list[dict[str, Any]], TrainResult]:
    """Train at each label count; random = nested prefixes of the shuffled candidates,
    active = the same first labels(0) pairs, then each checkpoint's new labels chosen in one
    round by the previous model's disagreement. Returns the rows and the first model.

    embeddings: (training, held-out) frame embeddings (S, F, E) to train and score on instead
    of the states (random pairs only). on_result(labels, result) sees each trained model."""
    if active and embeddings is not None:
        raise ValueError("active selection reads state features: random pairs only with embeddings")
    train_emb, held_inputs = (None, None) if embeddings is None else (embeddings[0], (embeddings[1],))
    rows = []
    feats = segment_features(train_seg.obs, train_seg.act)
    inputs = (torch.as_tensor(train_seg.obs), torch.as_tensor(train_seg.act))
    chosen = np.arange(labels[0])
    result: TrainResult | None = None
    first_result: TrainResult | None = None
    for i, n in enumerate(labels):
        select_s = 0.0
        if i > 0 and active:
            assert result is not None
            t0 = time.perf_counter()
            scores = disagreement_scores(result.model, inputs, cand_pairs)
            scores[chosen] = -np.inf
            exclude = [(int(a), int(b)) for a, b in cand_pairs[chosen]]
            new = select_queries(scores, cand_pairs, n - len(chosen), features=feats, min_distance=0.5, exclude=exclude)
            chosen = np.concatenate([chosen, new])
            select_s = time.perf_counter() - t0
        elif i > 0:
            chosen = np.arange(n)
        if i == 0 and first is not None:
            result = first
        else:
            result = train(make_data(train_seg, cand_pairs[chosen], cand_choices[chosen], embeddings=train_emb), cfg)
        if i == 0:
            first_result = result
        if on_result is not None:
            on_result(int(len(chosen)), result)
        s = held.score(result.model, held_inputs)
        row = {
            "strategy": "active" if active else "random",
            "labels": int(len(chosen)),
            "heldout_accuracy": s["accuracy"],
            "pearson": s["pearson"],
            "epochs": len(result.history),
            "refit_epochs": len(result.refit_history),
            "seed": cfg.seed,
            "stopped": result.stopped_reason,
            "train_s": result.elapsed_s,
            "train_cpu_s": result.counters["cpu_s"],
            "select_s": select_s,
            "val_accuracy": result.best_metrics.get("val/accuracy"),
        }
        rows.append(row)
        log(
            f"  {row['strategy']:6s} {row['labels']:5d} labels: held-out acc {row['heldout_accuracy']:.3f}  "
            f"pearson {row['pearson']:.3f}  ({row['epochs']} epochs, {row['stopped']}"
            + (f", refit {row['refit_epochs']} epochs on all pairs" if row["refit_epochs"] else "")
            + f", {row['train_s']:.1f} s; training seed {cfg.seed})"
        )
    assert first_result is not None
    return rows, first_result


def matmul_peak(n: int = 2048, reps: int = 10) -> tuple[float, float]:
    """Measured float32 GFLOP/s of an n x n matmul: (per wall second, per CPU second), best of 3."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    for _ in range(3):
        a @ b
    best_wall = best_cpu = math.inf
    for _ in range(3):
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(reps):
            a @ b
        best_wall = min(best_wall, time.perf_counter() - t0)
        best_cpu = min(best_cpu, time.process_time() - c0)
    flop = 2 * n**3 * reps
    return flop / best_wall / 1e9, flop / best_cpu / 1e9


def mlp_flops_per_step(obs_dim: int, act_dim: int, hidden: tuple[int, ...]) -> int:
    """Forward FLOPs of one step (one row) through the MLP (2 per multiply-add)."""
    widths = [obs_dim + act_dim, *hidden, 1]
    return sum(2 * i * o for i, o in zip(widths[:-1], widths[1:], strict=True))


def speed(
    train_seg: Segments,
    held: HeldOut,
    data: PreferenceData,
    cfg: TrainConfig,
    *,
    epochs: int,
    log,
    imitation: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Equal-work timing and time-to-accuracy with early stopping on 3,000 mistake pairs."""
    out: dict[str, Any] = {}
    threads = torch.get_num_threads()
    out["matmul_peak_gflops"], out["matmul_peak_gflops_per_cpu_s"] = matmul_peak()
    log(
        f"  matmul peak (2048^2 float32, {threads} threads): {out['matmul_peak_gflops']:.0f} GFLOP/s wall, "
        f"{out['matmul_peak_gflops_per_cpu_s']:.0f} per CPU second"
    )

    fwd = mlp_flops_per_step(data.obs_dim, data.act_dim, cfg.model.hidden_sizes)
    eq_cfg = TrainConfig(**{**cfg.__dict__, "max_epochs": epochs, "patience": 10**9})
    res = train(data, eq_cfg)
    k = eq_cfg.ensemble_size
    flops = (res.counters["train_segment_steps"] * 3 + res.counters["eval_segment_steps"]) * k * fwd
    s = held.score(res.model)
    out["equal_work"] = {
        "epochs": len(res.history),
        "wall_s": res.elapsed_s,
        "cpu_s": res.counters["cpu_s"],
        "gflops_per_cpu_s": flops / res.counters["cpu_s"] / 1e9,
        "gflop": flops / 1e9,
        "gflops_per_s": flops / res.elapsed_s / 1e9,
        "heldout_accuracy": s["accuracy"],
        "pearson": s["pearson"],
        "train_segment_steps": res.counters["train_segment_steps"],
    }
    log(
        f"  equal work ({epochs} epochs): {res.elapsed_s:.1f} s wall, {res.counters['cpu_s']:.1f} CPU s, "
        f"{flops / 1e9:.0f} GFLOP, {out['equal_work']['gflops_per_s']:.0f} GFLOP/s wall, "
        f"{out['equal_work']['gflops_per_cpu_s']:.0f} per CPU s, held-out acc {s['accuracy']:.3f}"
    )

    # product default: early stopping; held-out accuracy per epoch (its time is excluded)
    eval_cpu = [0.0]

    def heldout_eval(model: torch.nn.Module) -> dict[str, float]:
        c0 = time.process_time()
        acc = held.score(model)["accuracy"]
        eval_cpu[0] += time.process_time() - c0
        return {"heldout/accuracy": acc, "heldout/cpu_s": eval_cpu[0]}

    res2 = train(data, cfg, epoch_eval=heldout_eval)
    curve = [(h["time/elapsed_s"], h["heldout/accuracy"]) for h in res2.history]
    wall = res2.elapsed_s
    cpu = res2.counters["cpu_s"] - eval_cpu[0]
    s2 = held.score(res2.model)
    out["early_stopping"] = {
        "epochs": len(res2.history),
        "stopped": res2.stopped_reason,
        "wall_s": wall,
        "cpu_s": cpu,
        "heldout_accuracy": s2["accuracy"],
        "pearson": s2["pearson"],
        "curve": curve,
    }
    target = out["equal_work"]["heldout_accuracy"] - 0.005
    out["early_stopping"]["time_to_equal_work_minus_0.5pt"] = next((t for t, a in curve if a >= target), None)
    for thr in (0.90, 0.93, PLAIN_LOOP_RECORDED_ACC, IMITATION_RECORDED_ACC):
        out["early_stopping"][f"time_to_{thr:.3f}"] = next((t for t, a in curve if a >= thr), None)
    if imitation is not None:
        # The brief's time-to-accuracy: until held-out accuracy is within 0.5 points of the
        # imitation trainer's 100-epoch result on the same data.
        goal = imitation["heldout_accuracy"] - 0.005
        reached = next((t for t, a in curve if a >= goal), None)
        out["imitation"] = {
            **imitation,
            "goal_accuracy": goal,
            "time_to_goal_s": reached,
            "speedup": imitation["wall_s"] / reached if reached else None,
            "equal_work_speedup": imitation["wall_s"] / out["equal_work"]["wall_s"],
        }
        log(
            f"  imitation {imitation['imitation_version']} on the same data: {imitation['wall_s']:.1f} s wall, "
            f"held-out acc {imitation['heldout_accuracy']:.3f}; Clipwise default within 0.5 pt "
            f"({goal:.3f}) after {_s(reached)}" + (f": {imitation['wall_s'] / reached:.1f}x faster" if reached else "")
        )
    log(
        f"  early stopping: {wall:.1f} s wall, {cpu:.1f} CPU s, {len(res2.history)} epochs ({res2.stopped_reason}), "
        f"held-out acc {s2['accuracy']:.3f}, pearson {s2['pearson']:.3f}"
    )
    return out


def _s(v: float | None) -> str:
    return "not reached" if v is None else f"{v:.1f} s"


def markdown_tables(results: dict[str, Any]) -> str:
    """The figures as the markdown tables recorded in bench/RESULTS.md."""
    seeds = results.get("seeds", [results.get("seed", 0)])
    lines = [
        f"Label curves with preference noise {results.get('noise', 0.1):g}; speed with the product's default training.",
        "",
        "| labels | random: held-out acc | random: Pearson | active: held-out acc | active: Pearson |"
        + (
            f" random, mean (min-max) over training seeds {','.join(map(str, seeds))} | active, mean (min-max) |"
            if len(seeds) > 1
            else ""
        ),
        "|---:|---:|---:|---:|---:|" + ("---:|---:|" if len(seeds) > 1 else ""),
    ]
    main_seed = seeds[0]
    by = {(r["strategy"], r["labels"]): r for r in results["curve"] if r.get("seed", main_seed) == main_seed}
    for n in results["labels"]:
        cells = []
        for strategy in ("random", "active"):
            r = by.get((strategy, n))
            cells += [f"{r['heldout_accuracy']:.3f}", f"{r['pearson']:.3f}"] if r else ["-", "-"]
        for strategy in ("random", "active") if len(seeds) > 1 else ():
            accs = [r["heldout_accuracy"] for r in results["curve"] if r["strategy"] == strategy and r["labels"] == n]
            cells.append(f"{np.mean(accs):.3f} ({min(accs):.3f}-{max(accs):.3f})" if accs else "-")
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    if "speed" in results:
        sp = results["speed"]
        eq, es = sp["equal_work"], sp["early_stopping"]
        lines += [
            "",
            f"| training {sp['pairs']} mistake pairs, 3-member MLP 256-256 | wall time | CPU time | held-out acc | notes |",
            "|---|---:|---:|---:|---|",
            f"| Clipwise, equal work ({eq['epochs']} epochs, batch 64) | {eq['wall_s']:.1f} s | {eq['cpu_s']:.1f} s | "
            f"{eq['heldout_accuracy']:.3f} | {eq['gflop']:.0f} GFLOP: {eq['gflops_per_s']:.0f} GFLOP/s wall, "
            f"{eq['gflops_per_cpu_s']:.0f} per CPU s; matmul peak {sp['matmul_peak_gflops']:.0f} wall, "
            f"{sp['matmul_peak_gflops_per_cpu_s']:.0f} per CPU s |",
            f"| Clipwise, product default (early stopping, {es['epochs']} epochs) | {es['wall_s']:.1f} s | "
            f"{es['cpu_s']:.1f} s | {es['heldout_accuracy']:.3f} | within 0.5 pt of equal work after "
            f"{_s(es['time_to_equal_work_minus_0.5pt'])}; 90% after {_s(es['time_to_0.900'])}, "
            f"93% after {_s(es['time_to_0.930'])} (wall) |",
            *(
                [
                    f"| imitation {sp['imitation']['imitation_version']} on the same data "
                    f"(bench/imitation_baseline.py, {sp['imitation']['threads']} threads, 100 epochs) | "
                    f"{sp['imitation']['wall_s']:.1f} s | {sp['imitation']['cpu_s']:.1f} s | "
                    f"{sp['imitation']['heldout_accuracy']:.3f} | Clipwise default within 0.5 pt of it "
                    f"({sp['imitation']['goal_accuracy']:.3f}) after {_s(sp['imitation']['time_to_goal_s'])}"
                    + (f": {sp['imitation']['speedup']:.1f}x faster" if sp["imitation"]["speedup"] else "")
                    + f"; equal work {sp['imitation']['equal_work_speedup']:.1f}x faster |"
                ]
                if "imitation" in sp
                else []
            ),
            f"| imitation 1.0.1 (recorded figure, another box, 2 threads) | {IMITATION_RECORDED_S:.0f} s | | "
            f"{IMITATION_RECORDED_ACC:.3f} | its own held-out set |",
            f"| plain vectorized PyTorch loop (recorded figure, 2 threads) | {PLAIN_LOOP_RECORDED_S:.0f} s | | "
            f"{PLAIN_LOOP_RECORDED_ACC:.3f} | not re-run here |",
        ]
    return "\n".join(lines)


def machine() -> str:
    try:
        model = next(
            line.split(":", 1)[1].strip()
            for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines()
            if line.startswith("Model name")
        )
    except Exception:  # noqa: BLE001
        model = platform.processor() or "unknown CPU"
    return f"{os.cpu_count()} cores, {model}, torch {torch.__version__}, Python {platform.python_version()}"


@dataclass
class BenchData:
    """The bench's segments, labeled candidate pairs and held-out pairs (one seed)."""

    train_seg: Segments
    held_seg: Segments
    held: HeldOut
    cand_pairs: np.ndarray  # (n_cand, 2) random pairs over the training segments; prefixes are the label sets
    cand_choices: np.ndarray  # (n_cand,) the mistake teacher's answers
    source: str  # where the rollouts came from
    difficulty: dict[float, float]  # Pearson -> accuracy of noisy true returns on the held-out pairs


def build_data(*, quick: bool, seed: int, labels: list[int], log) -> BenchData:
    """Roll out, cut, pair and judge: the same data (and pairs) for a seed and label list, whichever bench asks."""
    n_train_traj, n_held_traj, steps = (16, 8, 1000) if quick else (48, 16, 1000)
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    _, source = _rollout_fn()
    train_seg = collect(n_train_traj, steps, rng)
    held_seg = collect(n_held_traj, steps, rng)
    log(
        f"data ({source}): {len(train_seg.returns)} train segments, {len(held_seg.returns)} held-out segments "
        f"of {SEG_LEN} steps; true segment return range {train_seg.returns.min():.0f} .. {train_seg.returns.max():.0f}; "
        f"{time.perf_counter() - t0:.1f} s"
    )
    held = HeldOut(held_seg, 2000, rng)
    ref = {p: held.noisy_truth_accuracy(p, np.random.default_rng(1)) for p in (0.97, 0.99, 0.995)}
    log(
        "held-out difficulty: true return + noise at Pearson "
        + ", ".join(f"{p} -> acc {a:.3f}" for p, a in ref.items())
    )
    n_cand = max(20000, 4 * max(labels))
    cand_pairs = random_pairs(n_cand, len(train_seg.returns), rng)
    cand_choices = mistake(MISTAKE_EPS).judge_pairs(train_seg.rewards, cand_pairs, rng)
    return BenchData(train_seg, held_seg, held, cand_pairs, cand_choices, source, ref)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="100/300 labels, fewer trajectories, 5-epoch speed check")
    ap.add_argument("--labels", default=None, help="comma-separated label counts (default 100,300,700,1400,3000)")
    ap.add_argument("--skip-active", action="store_true")
    ap.add_argument("--skip-speed", action="store_true")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0, help="seeds the data, the pairs and the training")
    ap.add_argument(
        "--train-seeds",
        default="",
        help="comma-separated extra training seeds for both curves (same data and pairs): the table "
        "then adds the mean and range over --seed and these, since one run's split and initial weights "
        "move the accuracy by a few points at 300-700 labels",
    )
    ap.add_argument(
        "--noise",
        type=float,
        default=2 * MISTAKE_EPS,
        help="the label curves' TrainConfig.noise (default 0.2: matches the teacher's 10%% flips; the product's "
        "default is 0.1). The speed runs keep the product's default training.",
    )
    ap.add_argument("--no-refit", action="store_true", help="train without the refit on all pairs (TrainConfig.refit)")
    ap.add_argument(
        "--max-epochs",
        type=int,
        default=None,
        help="TrainConfig.max_epochs for the label curves (default: the product's)",
    )
    ap.add_argument("--json", default=None, help="write all figures to this file")
    ap.add_argument(
        "--dump-data",
        default=None,
        help="write the segments, the 3,000 speed pairs and the held-out pairs to this .npz and stop "
        "(input of bench/imitation_baseline.py)",
    )
    ap.add_argument(
        "--imitation-json",
        default=None,
        help="figures of bench/imitation_baseline.py on the --dump-data file of the same seed: the speed "
        "comparison then uses its time and accuracy instead of the recorded ones",
    )
    args = ap.parse_args(argv)

    torch.set_num_threads(args.threads)
    labels = [int(x) for x in (args.labels or ("100,300" if args.quick else "100,300,700,1400,3000")).split(",")]

    def log(msg: str) -> None:
        print(msg, flush=True)

    t0 = time.perf_counter()
    bd = build_data(quick=args.quick, seed=args.seed, labels=labels, log=log)
    train_seg, held_seg, held, cand_pairs, cand_choices = (
        bd.train_seg, bd.held_seg, bd.held, bd.cand_pairs, bd.cand_choices
    )  # fmt: skip
    source, ref = bd.source, bd.difficulty
    if args.dump_data:
        n_speed = 300 if args.quick else 3000
        np.savez_compressed(
            args.dump_data,
            train_obs=train_seg.obs, train_act=train_seg.act, train_rewards=train_seg.rewards,
            held_obs=held_seg.obs, held_act=held_seg.act, held_rewards=held_seg.rewards,
            pairs=cand_pairs[:n_speed], choices=cand_choices[:n_speed].astype("U16"), held_pairs=held.pairs,
        )  # fmt: skip
        log(f"wrote {args.dump_data}: {n_speed} mistake-teacher pairs, {len(held.pairs)} held-out pairs")
        return 0
    # product defaults: lr 1e-4, batch 64, <=100 epochs, patience 20, K=3, then a refit on all pairs
    epochs = {} if args.max_epochs is None else {"max_epochs": args.max_epochs}
    cfg = TrainConfig(seed=args.seed, refit=not args.no_refit, noise=args.noise, **epochs)
    extra_seeds = [int(x) for x in args.train_seeds.split(",") if x.strip()]

    results: dict[str, Any] = {
        "machine": machine(),
        "threads": args.threads,
        "loadavg_start": os.getloadavg(),
        "labels": labels,
        "seeds": [args.seed, *extra_seeds],
        "refit": cfg.refit,
        "max_epochs": cfg.max_epochs,
        "noise": cfg.noise,
        "source": source,
        "difficulty": ref,
    }
    log(
        f"label curve (noise {cfg.noise:g}, "
        f"{'product defaults otherwise' if args.max_epochs is None else f'max_epochs {args.max_epochs}'}):"
    )
    rows: list[dict[str, Any]] = []
    for seed in [args.seed, *extra_seeds]:
        seed_cfg = TrainConfig(seed=seed, refit=cfg.refit, max_epochs=cfg.max_epochs, noise=cfg.noise)
        random_rows, first = label_curve(
            train_seg, held, cand_pairs, cand_choices, labels, active=False, cfg=seed_cfg, log=log
        )
        rows += random_rows
        if not args.skip_active:  # the same first labels(0) random pairs, so the same first model
            rows += label_curve(
                train_seg, held, cand_pairs, cand_choices, labels, active=True, cfg=seed_cfg, log=log, first=first
            )[0]
    results["curve"] = rows

    if not args.skip_speed:
        n_speed = 300 if args.quick else 3000
        log(f"speed ({n_speed} mistake pairs, 3-member MLP 256-256, batch 64):")
        data = make_data(train_seg, cand_pairs[:n_speed], cand_choices[:n_speed])
        imitation = json.loads(Path(args.imitation_json).read_text()) if args.imitation_json else None
        speed_cfg = TrainConfig(seed=args.seed, refit=not args.no_refit)  # the product's default training
        results["speed"] = speed(
            train_seg, held, data, speed_cfg, epochs=5 if args.quick else 100, log=log, imitation=imitation
        )
        results["speed"]["pairs"] = n_speed

    results["total_s"] = time.perf_counter() - t0
    results["loadavg_end"] = os.getloadavg()
    log(
        f"total {results['total_s']:.0f} s; {args.threads} torch threads; load average at start "
        f"{results['loadavg_start'][0]:.2f}, at end {results['loadavg_end'][0]:.2f}; {results['machine']}"
    )
    if args.json:  # first, so a long run's figures survive anything below
        Path(args.json).write_text(json.dumps(results, indent=2, default=float))
    log("")
    log(markdown_tables(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
