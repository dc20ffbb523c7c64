"""The imitation library's reward-model trainer on the reward-learning bench's own data.

bench/reward_learning.py compares Clipwise's trainer with imitation 1.0.1. imitation pins
gymnasium 0.29, which clashes with the v5 MuJoCo environments, so it runs here, in its own
virtual environment, on data the main bench wrote:

    python3.11 -m venv /tmp/imitation-venv
    /tmp/imitation-venv/bin/pip install "torch==2.14.1" "imitation==1.0.1"
    .venv/bin/python bench/reward_learning.py --dump-data /tmp/rl_data.npz        # same seed as the run
    /tmp/imitation-venv/bin/python bench/imitation_baseline.py /tmp/rl_data.npz --json /tmp/imitation.json
    .venv/bin/python bench/reward_learning.py --imitation-json /tmp/imitation.json

What it trains (the setting of the recorded imitation figure in bench/reward_learning.py): a
3-member RewardEnsemble of BasicRewardNet MLPs 256-256 on (observation, action) with a
RunningNorm input layer (the counterpart of Clipwise's input standardization), PreferenceModel
with noise_prob 0.1 (the same 10% random-answer assumption), CrossEntropyRewardLoss,
EnsembleTrainer (each member on its own bootstrap resample), batch 64, lr 1e-4 (AdamW,
imitation's optimizer), 100 epochs, no early stopping (imitation has none), in one
EnsembleTrainer.train() call, as its PreferenceComparisons makes per training round. Labels:
the same 3,000 mistake-teacher answers; "equal" is a 0.5 target, "can't tell" is dropped, as in
Clipwise. Held out: the same 2,000 oracle pairs over held-out trajectories, scored by the
ensemble's mean segment return. Prints the wall and CPU time of training (data preparation and
scoring excluded) and the held-out figures.

Imports no Clipwise code: only numpy, torch, gymnasium and imitation.
Results: bench/RESULTS.md, section "imitation_baseline".
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

CHOICE_MU = {"a": 1.0, "b": 0.0, "equal": 0.5}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("data", help=".npz written by bench/reward_learning.py --dump-data")
    ap.add_argument("--epochs", type=int, default=100)
    ap.add_argument(
        "--pairs", type=int, default=None, help="train on the first N pairs only (the label curve's random N)"
    )
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None, help="write the figures to this file")
    args = ap.parse_args(argv)

    import gymnasium as gym
    import imitation
    from imitation.algorithms import preference_comparisons as pc
    from imitation.data.types import TrajectoryWithRew
    from imitation.rewards.reward_nets import BasicRewardNet, RewardEnsemble
    from imitation.util.networks import RunningNorm

    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    d = np.load(args.data)
    obs, act, rew = d["train_obs"], d["train_act"], d["train_rewards"]
    obs_dim, act_dim = obs.shape[-1], act.shape[-1]
    obs_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
    act_space = gym.spaces.Box(-1.0, 1.0, (act_dim,), np.float32)

    def fragment(i: int) -> TrajectoryWithRew:
        # imitation's fragments carry one observation more than actions (the next state, unused here).
        o = np.concatenate([obs[i], obs[i][-1:]], axis=0)
        return TrajectoryWithRew(obs=o, acts=act[i], infos=None, terminal=False, rews=rew[i].astype(np.float32))

    n = args.pairs or len(d["pairs"])
    mu = [CHOICE_MU.get(str(c)) for c in d["choices"][:n]]
    keep = [k for k, m in enumerate(mu) if m is not None]
    pairs = d["pairs"][:n][keep]
    frag = {int(i): fragment(int(i)) for i in np.unique(pairs)}
    dataset = pc.PreferenceDataset()
    dataset.push([(frag[int(a)], frag[int(b)]) for a, b in pairs], np.array([mu[k] for k in keep], np.float32))

    members = [
        BasicRewardNet(obs_space, act_space, hid_sizes=(256, 256), normalize_input_layer=RunningNorm) for _ in range(3)
    ]
    net = RewardEnsemble(obs_space, act_space, members)
    model = pc.PreferenceModel(net, noise_prob=0.1)
    rng = np.random.default_rng(args.seed)
    trainer = pc.EnsembleTrainer(
        model, pc.CrossEntropyRewardLoss(), rng=rng, batch_size=64, epochs=args.epochs, lr=1e-4
    )

    held_obs = torch.as_tensor(d["held_obs"])
    held_act = torch.as_tensor(d["held_act"])
    held_ret = d["held_rewards"].sum(axis=1)
    hp = d["held_pairs"]
    true_d = held_ret[hp[:, 0]] - held_ret[hp[:, 1]]
    decisive = true_d != 0

    def heldout() -> dict[str, float]:
        s, length = held_obs.shape[:2]
        flat_o = held_obs.reshape(s * length, obs_dim)
        flat_a = held_act.reshape(s * length, act_dim)
        done = torch.zeros(s * length)
        with torch.no_grad():
            per_member = []
            for m in members:
                m.eval()
                per_member.append(m(flat_o, flat_a, flat_o, done).reshape(s, length).sum(dim=1))
                m.train()
            pred = torch.stack(per_member).mean(dim=0).numpy()
        pd = pred[hp[:, 0]] - pred[hp[:, 1]]
        return {
            "accuracy": float(((pd > 0) == (true_d > 0))[decisive].mean()),
            "pearson": float(np.corrcoef(pred, held_ret)[0, 1]),
        }

    print(
        f"imitation {imitation.__version__}, torch {torch.__version__}, {args.threads} threads: "
        f"{len(keep)} pairs ({len(mu) - len(keep)} can't tell dropped), {len(frag)} segments, "
        f"{len(hp)} held-out pairs",
        flush=True,
    )
    t0, c0 = time.perf_counter(), time.process_time()
    trainer.train(dataset)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    s = heldout()
    print(f"  {args.epochs} epochs: {wall:.1f} s wall, {cpu:.1f} CPU s, held-out acc {s['accuracy']:.3f}, "
          f"pearson {s['pearson']:.3f}", flush=True)  # fmt: skip
    out = {
        "imitation_version": imitation.__version__,
        "torch": torch.__version__,
        "threads": args.threads,
        "epochs": args.epochs,
        "pairs": len(keep),
        "wall_s": wall,
        "cpu_s": cpu,
        "heldout_accuracy": s["accuracy"],
        "pearson": s["pearson"],
    }
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
