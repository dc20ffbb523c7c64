"""Pixel-path reward-learning benchmark: ResNet-18 on rendered HalfCheetah-v5 frames beside the state MLP.

The data, the pairs, the mistake teacher and the held-out pairs are bench/reward_learning.py's
(``build_data``, same seed): HalfCheetah-v5 segments of 50 steps, training labels from the B-Pref
mistake teacher (10% flipped), 2,000 oracle-judged held-out pairs over separate trajectories,
random pairs as nested prefixes of one shuffled pool. The pixel arms see each segment as F
frames rendered by the product's renderer (annotation.rendering.ClipRenderer: the clip camera
that tracks the torso, lights that follow the robot) at --size pixels, every --stride-th step.

Arms, at each label count (default 300, 700, 1400), same pairs and teacher:
- frozen: ResNet-18 encoder (random init unless --pretrained names a local torchvision
  resnet18 state_dict), frame embeddings precomputed once with
  reward_models.ml.models.precompute_embeddings; the product's trainer fits 3-member ensembles
  of the vision head (VisionHead 512-256-1) on them;
- last block: the frozen arm's selected model (the one trained on the 80% split) with ResNet-18's
  layer4 unfrozen as well (its BatchNorm statistics fixed), trained by the same trainer on
  cached layer3 feature maps, so each step runs only layer4 and the head; at --finetune-labels
  (default: the first label count) for --finetune-epochs (default 1) epochs and without the refit,
  since its forward is ~250x the head's FLOPs a frame (an epoch of 300 labels: ~80 CPU s);
- state: the state MLP of bench/reward_learning.py (random pairs) on the same pairs.

Reported: held-out pair accuracy, Pearson of predicted vs true segment return, train time (wall
and CPU), render and embedding time per frame, FLOPs per frame (torch's FlopCounterMode) and the
time a GPU would take under stated assumptions (GPU_* constants below; none was measured here).

Run:  nice -n 10 python bench/pixel_reward.py                 (full, ~35 min; bench/RESULTS.md "pixel_reward")
      python bench/pixel_reward.py --quick                     (small data, 32 px, 100/200 labels, < 2 min)
Flags: --labels 300,700,1400  --size 64  --stride 5  --threads 1  --seed 0  --skip-state  --max-epochs N
       --finetune-labels 300  --finetune-epochs 1  --pretrained resnet18.pth  --json out.json  --out DIR
Rendered frames and embeddings are cached under --out (default bench/out/pixel, git-ignored).
Needs MUJOCO_GL=egl (set here by default) and no network.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import copy  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402
from torch import nn  # noqa: E402
from torch.utils.flop_counter import FlopCounterMode  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from config.native_libs import preload  # noqa: E402

# Triton (loaded by torchvision here) must come before Mesa's LLVM: importing torchvision after
# the renderer had started segfaulted this bench (config/native_libs.py).
preload()

from reward_learning import ENV_ID, BenchData, Segments, build_data, label_curve, machine, train  # noqa: E402

from reward_models.ml.models import (  # noqa: E402
    EMBED_DIM,
    Ensemble,
    ModelConfig,
    ResNetEncoder,
    VisionHead,
    load_pretrained_encoder,
    precompute_embeddings,
)
from reward_models.ml.train import TrainConfig, TrainResult  # noqa: E402

DEFAULT_OUT = Path(__file__).resolve().parent / "out" / "pixel"
# What a GPU would take is estimated, not measured (no GPU on python-svc): FLOPs / an effective
# rate, plus a fixed cost per optimizer step (kernel launches and Python for 3 members' forward,
# backward and Adam), whichever of the two bounds. Assumptions, for an H100:
GPU_EFFECTIVE_TFLOPS = 100.0  # ResNet convs on 64-112 px frames, batches of >= 1,000 frames, BF16/TF32
GPU_STEP_S = 0.003  # per training step of a 3-member ensemble of small nets


def render_frames(seg: Segments, *, size: int, stride: int) -> tuple[np.ndarray, float]:
    """Frames (S, F, size, size, 3) uint8 of every stride-th step, and the seconds per frame."""
    from annotation.rendering.renderer import ClipRenderer, RenderConfig

    renderer = ClipRenderer(ENV_ID, RenderConfig(width=size, height=size, frames_size=size))
    qpos = seg.qpos[:, ::stride]
    out = np.empty((*qpos.shape[:2], size, size, 3), np.uint8)
    t0 = time.perf_counter()
    try:
        for s in range(qpos.shape[0]):
            for f in range(qpos.shape[1]):
                out[s, f] = renderer.render_state(qpos[s, f])
    finally:
        renderer.close()
    return out, (time.perf_counter() - t0) / max(1, out.shape[0] * out.shape[1])


def cached_frames(bd: BenchData, *, size: int, stride: int, out_dir: Path, log) -> dict[str, Any]:
    """Training and held-out frames, rendered once per data and size (keyed by a hash of the states)."""
    digest = hashlib.sha1()
    for seg in (bd.train_seg, bd.held_seg):
        digest.update(np.ascontiguousarray(seg.qpos[:, ::stride]).tobytes())
    path = out_dir / f"frames-{size}px-stride{stride}-{digest.hexdigest()[:12]}.npz"
    if path.exists():
        with np.load(path) as z:
            cached = {k: z[k] for k in z.files}
        log(f"frames: loaded {path.name} (rendered at {1000 * float(cached['render_s_per_frame']):.1f} ms/frame)")
        return {**cached, "path": path, "render_s_per_frame": float(cached["render_s_per_frame"])}
    t0 = time.perf_counter()
    train_f, s1 = render_frames(bd.train_seg, size=size, stride=stride)
    held_f, s2 = render_frames(bd.held_seg, size=size, stride=stride)
    n1, n2 = train_f.shape[0] * train_f.shape[1], held_f.shape[0] * held_f.shape[1]
    per_frame = (s1 * n1 + s2 * n2) / (n1 + n2)
    out_dir.mkdir(parents=True, exist_ok=True)
    np.savez(path, train=train_f, held=held_f, render_s_per_frame=per_frame)
    log(
        f"frames: rendered {n1 + n2} frames of {size} px in {time.perf_counter() - t0:.0f} s "
        f"({1000 * per_frame:.1f} ms/frame, one core, EGL llvmpipe); cached in {path.name}"
    )
    return {"train": train_f, "held": held_f, "path": path, "render_s_per_frame": per_frame}


def make_encoder(seed: int, pretrained: str | None) -> tuple[ResNetEncoder, str]:
    """The frozen ResNet-18 in eval mode, seeded random init or the local weights file, and a tag for caches."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        encoder = ResNetEncoder()
    tag = f"random{seed}"
    if pretrained:
        load_pretrained_encoder(encoder, pretrained)
        tag = "pre" + hashlib.sha1(Path(pretrained).read_bytes()).hexdigest()[:12]
    return encoder.eval(), tag


def cached_embeddings(
    encoder: ResNetEncoder, tag: str, frames: dict[str, Any], *, log
) -> tuple[torch.Tensor, torch.Tensor, float, float]:
    """(training, held-out) embeddings (S, F, 512) through precompute_embeddings, cached, and the
    wall and CPU seconds per frame (CPU NaN for a cache written before it was recorded)."""
    path = frames["path"].with_name(frames["path"].stem + f"-emb-{tag}.pt")
    if path.exists():
        z = torch.load(path, weights_only=True)
        log(f"embeddings: loaded {path.name} ({1000 * float(z['s_per_frame']):.1f} ms/frame when computed)")
        return z["train"], z["held"], float(z["s_per_frame"]), float(z.get("cpu_s_per_frame", math.nan))
    t0, c0 = time.perf_counter(), time.process_time()
    train_e = precompute_embeddings(encoder, frames["train"], batch_size=64)
    held_e = precompute_embeddings(encoder, frames["held"], batch_size=64)
    n = math.prod(frames["train"].shape[:2]) + math.prod(frames["held"].shape[:2])
    per_frame, cpu_per_frame = (time.perf_counter() - t0) / n, (time.process_time() - c0) / n
    saved = {"s_per_frame": torch.tensor(per_frame), "cpu_s_per_frame": torch.tensor(cpu_per_frame)}
    torch.save({"train": train_e, "held": held_e, **saved}, path)
    log(
        f"embeddings: {n} frames in {per_frame * n:.0f} s ({1000 * per_frame:.1f} ms/frame wall, "
        f"{1000 * cpu_per_frame:.1f} ms CPU); cached in {path.name}"
    )
    return train_e, held_e, per_frame, cpu_per_frame


@torch.no_grad()
def layer3_maps(encoder: ResNetEncoder, frames: np.ndarray, *, batch_size: int = 64) -> torch.Tensor:
    """ResNet-18's layer3 output of each frame, (..., C, h, w) float32: the last block's input."""
    lead = frames.shape[:-3]
    flat = torch.as_tensor(frames).reshape(-1, *frames.shape[-3:])
    b = encoder.backbone
    out = []
    for i in range(0, flat.shape[0], batch_size):
        x = flat[i : i + batch_size].permute(0, 3, 1, 2).float() / 255.0
        x = (x - encoder.mean) / encoder.std
        x = b.maxpool(b.relu(b.bn1(b.conv1(x))))
        out.append(b.layer3(b.layer2(b.layer1(x))))
    return torch.cat(out).reshape(*lead, *out[0].shape[1:])


class LastBlockHead(VisionHead):
    """ResNet-18's layer4 + global average pool + the vision head, on cached layer3 maps.

    Shapes: maps (..., C * h * w) -> reward (...). A VisionHead to the trainer (it reads
    "embeddings" and trains every parameter), so layer4 and the head train together while the
    layers before it stay frozen in the cache. layer4's BatchNorm keeps its statistics (eval
    mode) so that the model starts exactly where the frozen arm's model ended.
    """

    def __init__(self, layer4: nn.Module, head: VisionHead, map_shape: tuple[int, int, int]) -> None:
        super().__init__(head.embed_dim, head.hidden)
        self.head.load_state_dict(head.head.state_dict())
        self.layer4 = copy.deepcopy(layer4)
        self.map_shape = tuple(map_shape)

    def train(self, mode: bool = True) -> LastBlockHead:
        """Like nn.Module.train, but layer4's BatchNorm layers stay in eval mode."""
        super().train(mode)
        for m in self.layer4.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.eval()
        return self

    def features(self, maps: torch.Tensor) -> torch.Tensor:
        """Pooled layer4 output, shape maps.shape[:-1] + (512,)."""
        lead = maps.shape[:-1]
        x = self.layer4(maps.reshape(-1, *self.map_shape).float())
        return x.mean(dim=(2, 3)).reshape(*lead, EMBED_DIM)


def flops_per_frame(module: nn.Module, x: torch.Tensor, *, backward: bool = False) -> float:
    """FLOPs of module on x (one frame's input, batch 1), forward or forward + backward."""
    with FlopCounterMode(display=False) as counter:
        y = module(x)
        if backward:
            y.sum().backward()
    return float(counter.get_total_flops())


def gpu_estimate_s(flops: float, steps: int) -> float:
    """Estimated GPU seconds: the larger of the FLOP bound and the per-step bound (module constants)."""
    return max(flops / (GPU_EFFECTIVE_TFLOPS * 1e12), steps * GPU_STEP_S)


def run_stats(result: TrainResult, flops_fwd: float, k: int, batch_size: int) -> dict[str, Any]:
    """Training FLOPs (forward x3 for a training step, x1 for evaluation) and steps of one run."""
    c = result.counters
    flops = (c["train_segment_steps"] * 3 + c["eval_segment_steps"]) * k * flops_fwd
    n_train, n_all = len(result.train_idx), len(result.train_idx) + len(result.val_idx)
    steps = len(result.history) * math.ceil(n_train / batch_size) + len(result.refit_history) * math.ceil(
        n_all / batch_size
    )
    return {"train_flops": flops, "train_steps": steps, "gpu_estimate_s": gpu_estimate_s(flops, steps)}


def row_of(arm: str, labels: int, result: TrainResult, score: dict[str, float], stats: dict[str, Any]) -> dict:
    """One table row."""
    return {
        "arm": arm,
        "labels": labels,
        "heldout_accuracy": score["accuracy"],
        "pearson": score["pearson"],
        "epochs": len(result.history),
        "refit_epochs": len(result.refit_history),
        "stopped": result.stopped_reason,
        "train_s": result.elapsed_s,
        "train_cpu_s": result.counters["cpu_s"],
        **stats,
    }


def markdown(results: dict[str, Any]) -> str:
    """The RESULTS.md table."""
    lines = [
        "| arm | labels | held-out acc | Pearson | epochs (+refit) | train wall / CPU s | GPU estimate s |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in results["rows"]:
        gpu = f"{r['gpu_estimate_s']:.1f}" if "gpu_estimate_s" in r else ""
        lines.append(
            f"| {r['arm']} | {r['labels']} | {r['heldout_accuracy']:.3f} | {r['pearson']:.3f} | "
            f"{r['epochs']} (+{r['refit_epochs']}) | {r['train_s']:.0f} / {r['train_cpu_s']:.0f} | {gpu} |"
        )
    p = results["per_frame"]
    lines += [
        "",
        f"Per frame ({results['size']} px): render {1000 * p['render_s']:.1f} ms wall, ResNet-18 embedding "
        f"{1000 * p['embed_s']:.1f} ms wall / {1000 * p['embed_cpu_s']:.1f} ms CPU ({p['encoder_gflop']:.3f} GFLOP, "
        f"{p['embed_gflops_per_cpu_s']:.1f} GFLOP per CPU second on {results['threads']} thread(s)); GPU estimate "
        f"for all {p['frames']} frames' embeddings {p['embed_gpu_estimate_s']:.2f} s. Last block fine-tune: "
        + (
            f"layer4 + head forward {p['last_block_fwd_gflop']:.3f} GFLOP/frame, {results['finetune_epoch_s']:.0f} s "
            f"wall per epoch at {results['finetune_labels']} labels."
            if results.get("finetune_epoch_s")
            else "not run."
        ),
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--quick",
        action="store_true",
        help="smoke run (< 2 min): reward_learning's small data, 32 px every 25th step, 100/200 labels, "
        "at most 20 epochs, 1 fine-tune epoch",
    )
    ap.add_argument("--labels", default=None, help="comma-separated label counts (default 300,700,1400)")
    ap.add_argument("--size", type=int, default=None, help="frame side in pixels, even, >= 16 (default 64)")
    ap.add_argument("--stride", type=int, default=None, help="render every stride-th step of a segment (default 5)")
    ap.add_argument("--max-epochs", type=int, default=None, help="epoch cap of the frozen and state arms")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (1: one core of the shared box)")
    ap.add_argument("--seed", type=int, default=0, help="seeds the data, pairs and training, as reward_learning")
    ap.add_argument("--noise", type=float, default=0.2, help="TrainConfig.noise (0.2 matches the 10%% flips)")
    ap.add_argument("--skip-state", action="store_true", help="leave out the state MLP arm")
    ap.add_argument("--finetune-labels", type=int, default=None, help="label count of the last-block arm (0: skip)")
    ap.add_argument("--finetune-epochs", type=int, default=None, help="epoch cap of the last-block arm")
    ap.add_argument("--pretrained", default=None, help="local torchvision resnet18 state_dict (.pth) for the encoder")
    ap.add_argument("--out", default=str(DEFAULT_OUT), help="cache folder for frames and embeddings")
    ap.add_argument("--json", default=None, help="write all figures to this file")
    args = ap.parse_args(argv)

    torch.set_num_threads(args.threads)
    labels = [int(x) for x in (args.labels or ("100,200" if args.quick else "300,700,1400")).split(",")]
    args.size = args.size or (32 if args.quick else 64)
    args.stride = args.stride or (25 if args.quick else 5)
    epochs = {"max_epochs": args.max_epochs or 20} if args.quick or args.max_epochs else {}
    ft_labels = args.finetune_labels if args.finetune_labels is not None else labels[0]
    ft_epochs = args.finetune_epochs if args.finetune_epochs is not None else 1
    out_dir = Path(args.out)

    def log(msg: str) -> None:
        print(msg, flush=True)

    t0 = time.perf_counter()
    bd = build_data(quick=args.quick, seed=args.seed, labels=labels, log=log)
    frames = cached_frames(bd, size=args.size, stride=args.stride, out_dir=out_dir, log=log)
    encoder, tag = make_encoder(args.seed, args.pretrained)
    log(f"encoder: ResNet-18, {'weights from ' + args.pretrained if args.pretrained else 'random init (no ImageNet)'}")
    train_emb, held_emb, embed_s, embed_cpu_s = cached_embeddings(encoder, tag, frames, log=log)
    n_frames = math.prod(frames["train"].shape[:2]) + math.prod(frames["held"].shape[:2])
    one = torch.as_tensor(frames["train"][:1, 0])
    enc_flops = flops_per_frame(encoder, one)
    head_flops = flops_per_frame(VisionHead(), train_emb[:1, 0])
    vision_cfg = TrainConfig(seed=args.seed, noise=args.noise, model=ModelConfig(architecture="resnet18"), **epochs)
    results: dict[str, Any] = {
        "machine": machine(),
        "threads": args.threads,
        "loadavg_start": os.getloadavg(),
        "size": args.size,
        "stride": args.stride,
        "frames_per_segment": int(frames["train"].shape[1]),
        "encoder": args.pretrained or "random init",
        "labels": labels,
        "noise": args.noise,
        "max_epochs": vision_cfg.max_epochs,
        "source": bd.source,
        "difficulty": bd.difficulty,
        "gpu_assumptions": {"effective_tflops": GPU_EFFECTIVE_TFLOPS, "step_s": GPU_STEP_S},
        "per_frame": {
            "frames": n_frames,
            "render_s": frames["render_s_per_frame"],
            "embed_s": embed_s,
            "embed_cpu_s": embed_cpu_s,
            "encoder_gflop": enc_flops / 1e9,
            "head_fwd_gflop": head_flops / 1e9,
            "embed_gflops_achieved": enc_flops / embed_s / 1e9,
            "embed_gflops_per_cpu_s": enc_flops / embed_cpu_s / 1e9,
            "embed_gpu_estimate_s": gpu_estimate_s(enc_flops * n_frames, 0),
        },
        "rows": [],
    }
    rows: list[dict[str, Any]] = results["rows"]
    json_path = Path(args.json) if args.json else out_dir / f"pixel_reward{'-quick' if args.quick else ''}.json"

    def save() -> None:  # after every arm, so a long run's figures survive an interruption
        results["total_s"] = time.perf_counter() - t0
        results["loadavg_end"] = os.getloadavg()
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(results, indent=2, default=float))

    frozen_results: dict[int, TrainResult] = {}

    def keep(n: int, result: TrainResult) -> None:
        frozen_results[n] = result

    log(f"frozen ResNet-18 + head ({frames['train'].shape[1]} frames of {args.size} px per segment):")
    frozen_rows, _ = label_curve(
        bd.train_seg,
        bd.held,
        bd.cand_pairs,
        bd.cand_choices,
        labels,
        active=False,
        cfg=vision_cfg,
        log=log,
        embeddings=(train_emb, held_emb),
        on_result=keep,
    )
    for r in frozen_rows:
        res = frozen_results[r["labels"]]
        rows.append(row_of("frozen encoder + head", r["labels"], res, _score(r), run_stats(res, head_flops, 3, 64)))

    save()
    if ft_labels:
        rows.append(
            finetune_arm(bd, encoder, frames, frozen_results, held_emb, ft_labels, ft_epochs, args, results, log)
        )
        save()

    if not args.skip_state:
        log("state MLP (reward_learning's random arm, same pairs):")
        state_cfg = TrainConfig(seed=args.seed, noise=args.noise, **epochs)
        state_rows, _ = label_curve(
            bd.train_seg, bd.held, bd.cand_pairs, bd.cand_choices, labels, active=False, cfg=state_cfg, log=log
        )
        for r in state_rows:
            rows.append({"arm": "state MLP", **{k: r[k] for k in ("labels", "heldout_accuracy", "pearson")}} | {
                "epochs": r["epochs"], "refit_epochs": r["refit_epochs"], "stopped": r["stopped"],
                "train_s": r["train_s"], "train_cpu_s": r["train_cpu_s"],
            })  # fmt: skip

    save()
    log(
        f"total {results['total_s']:.0f} s; {args.threads} torch thread(s); load average at start "
        f"{results['loadavg_start'][0]:.2f}, at end {results['loadavg_end'][0]:.2f}; {results['machine']}"
    )
    log(f"figures: {json_path}")
    log("")
    log(markdown(results))
    return 0


def _score(row: dict[str, Any]) -> dict[str, float]:
    return {"accuracy": row["heldout_accuracy"], "pearson": row["pearson"]}


def finetune_arm(
    bd: BenchData,
    encoder: ResNetEncoder,
    frames: dict[str, Any],
    frozen_results: dict[int, TrainResult],
    held_emb: torch.Tensor,
    n_labels: int,
    max_epochs: int,
    args: argparse.Namespace,
    results: dict[str, Any],
    log,
) -> dict[str, Any]:
    """Head + layer4 from the frozen arm's selected model at n_labels, trained on cached layer3 maps.

    held_emb: the held-out segments' embeddings, to score the model it starts from."""
    from reward_learning import make_data

    t0 = time.perf_counter()
    train_maps = layer3_maps(encoder, frames["train"])
    held_maps = layer3_maps(encoder, frames["held"])
    c, h, w = (int(x) for x in train_maps.shape[-3:])
    train_maps, held_maps = train_maps.flatten(-3), held_maps.flatten(-3)  # (S, F, C * h * w)
    maps_s = (time.perf_counter() - t0) / (math.prod(train_maps.shape[:2]) + math.prod(held_maps.shape[:2]))
    log(f"last block: layer3 maps {c}x{h}x{w} per frame, {1000 * maps_s:.1f} ms/frame")
    start = frozen_results.get(n_labels)
    if start is None:
        raise SystemExit(f"--finetune-labels {n_labels} must be one of --labels")
    selected = start.selected or start.model
    members = [LastBlockHead(encoder.backbone.layer4, m, (c, h, w)) for m in selected.members]  # type: ignore[arg-type]
    same = selected.members[0](precompute_embeddings(encoder, frames["train"][:2, :2]))
    assert torch.allclose(members[0](train_maps[:2, :2]), same, atol=1e-3), "must start where the frozen arm ended"
    # No refit: on one core an epoch costs minutes, so the arm trains on the selection split only
    # and is compared with the model it started from (the frozen arm's, on the same split).
    cfg = TrainConfig(
        seed=args.seed, noise=args.noise, max_epochs=max_epochs, patience=max(1, max_epochs // 2), refit=False
    )
    data = make_data(bd.train_seg, bd.cand_pairs[:n_labels], bd.cand_choices[:n_labels], embeddings=train_maps)
    res = train(data, cfg, init_from=Ensemble(members))
    score = bd.held.score(res.model, (held_maps,))
    start_score = bd.held.score(selected, (held_emb,))
    results["finetune_start"] = start_score
    fwd = flops_per_frame(members[0], train_maps[:1, 0])
    results["per_frame"]["last_block_fwd_gflop"] = fwd / 1e9
    results["per_frame"]["layer3_maps_s"] = maps_s
    epoch_s = [hh["time/epoch_s"] for hh in res.history]
    results["finetune_epoch_s"] = float(np.mean(epoch_s))
    results["finetune_labels"] = n_labels
    results["finetune_epoch_s_all"] = epoch_s
    log(
        f"  last block {n_labels} labels: held-out acc {score['accuracy']:.3f}  pearson {score['pearson']:.3f}  "
        f"({len(res.history)} epochs + refit {len(res.refit_history)}, {np.mean(epoch_s):.0f} s/epoch, "
        f"{res.elapsed_s:.0f} s wall, {res.counters['cpu_s']:.0f} s CPU)"
    )
    return row_of("head + layer4 fine-tuned", n_labels, res, score, run_stats(res, fwd, len(members), 64))


if __name__ == "__main__":
    raise SystemExit(main())
