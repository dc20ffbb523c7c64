"""Closed loop through the real service: does a policy learn the task from Clipwise's reward? (issue 17)

    nice -n 15 env MUJOCO_GL=egl DATABASE_URL=postgres://... CELERY_BROKER_URL=redis://... \\
        .venv/bin/python bench/closed_loop.py --env HalfCheetah-v5 --steps 20000 --seeds 0 --arms true,online

Arms can run in parallel, one process each (own --out, DATABASE_URL and broker), then be merged:
``bench/closed_loop.py --out DIR --combine DIR_TRUE DIR_ONLINE ...`` prints and writes one table
and picture from them. ``--tenths FILE --out DIR`` draws the picture alone from per-tenth returns
recorded earlier (docs/figures/closed_loop_hopper_300k_lag100.json), where the runs' files are gone.

Arms (the same SB3 PPO and hyperparameters in every arm of an environment: rl-zoo's settings,
HalfCheetah's by default and Hopper's own for Hopper; ``_ppo_settings``):

- ``true``: PPO on the environment's reward (no service).
- ``online``: PPO on the learned reward; the oracle teacher answers ``--labels`` queries through the
  judgement path, spread over training (the label budget follows the steps), among the newest
  segments (active selection), retraining every ``--retrain-every`` new labels. Warm start
  (``--warm-labels``, 100 by default; 0 turns it off): the first upload's segments get that many
  labels and a first run before PPO goes on, so the policy never trains on the zero reward.
- ``mistake``: the same with the mistake teacher (10% flipped).
- ``offline``: all ``--labels`` labels on the first policy's rollouts, one run, then PPO on it.

The service (examples/closed_loop.Service: gunicorn, a Celery worker on every queue with
rendering on; PostgreSQL and Redis from DATABASE_URL / CELERY_BROKER_URL) cuts and renders every
upload. The agent side uses only clipwise_client: ``ClipwiseUploadCallback`` uploads every
``--upload-every`` steps and ``BundleFollowerCallback`` swaps in the newest usable bundle
(normalized as the bundle does, as the paper normalizes). The learned reward's arm never sees
the true reward; its true return is read from ``info["true_reward"]``.

Prints and writes under bench/out/closed_loop-<time>/: true-return curves against steps
(curves.csv, curves.png when matplotlib is installed, else curves.svg from frontend.charts), the
final true return of each arm as a ratio to the true-reward arm, labels used, reward-model
accuracy on on-policy segments over time (runs.csv), wall time and the CPU split (rendering from
the clips' render seconds, reward training from the runs' durations, RL from PPO's own time).
Each arm-seed writes <arm>-seed<N>.json as it ends; while it runs, <arm>-seed<N>.partial.json
holds its curve, labels and finished runs so far (rewritten every 10,000 steps), so a run stopped
early still has its figures.
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import json
import os
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

#: rl-zoo (hyperparams/ppo.yml, HalfCheetah-v4/v5): n_envs 1, policy kwargs; batch and n_steps as
#: there (rl-zoo also normalizes observations with VecNormalize; this bench does not). The same
#: for every arm, and for any environment without its own entry in PPO_SETTINGS.
PPO_KWARGS = dict(
    n_steps=512, batch_size=64, gamma=0.98, learning_rate=2.0633e-05, ent_coef=0.000401762, clip_range=0.1,
    n_epochs=20, gae_lambda=0.92, max_grad_norm=0.8, vf_coef=0.58096,
)  # fmt: skip
POLICY_KWARGS = dict(log_std_init=-2, ortho_init=False, net_arch=dict(pi=[256, 256], vf=[256, 256]))
#: rl-zoo's own settings for Hopper (hyperparams/ppo.yml, Hopper-v3; ReLU activations): HalfCheetah's
#: learning rate of 2e-5 left both Hopper arms barely trained at 40,000 steps. The same for every arm.
HOPPER_PPO_KWARGS = dict(
    n_steps=512, batch_size=32, gamma=0.999, learning_rate=9.80828e-05, ent_coef=0.00229519, clip_range=0.2,
    n_epochs=5, gae_lambda=0.99, max_grad_norm=0.7, vf_coef=0.835671,
)  # fmt: skip


def _ppo_settings(env_id: str) -> tuple[dict, dict]:
    """(PPO keyword arguments, policy keyword arguments) for the environment, the same in every arm."""
    if env_id.startswith("Hopper-"):
        import torch

        return HOPPER_PPO_KWARGS, {**POLICY_KWARGS, "activation_fn": torch.nn.ReLU}
    return PPO_KWARGS, POLICY_KWARGS


TEACHERS = {"online": ("oracle", {}), "mistake": ("mistake", {"eps": 0.1}), "offline": ("oracle", {})}


def _service_class():
    spec = importlib.util.spec_from_file_location("closed_loop_example", ROOT / "examples" / "closed_loop.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.Service, module._ZeroReward


class TrueReturns:
    """Records each finished episode's true return against the step it finished at (an SB3 callback's helper)."""

    def __init__(self, n_envs: int) -> None:
        self.running = np.zeros(n_envs)
        self.points: list[tuple[int, float]] = []

    def step(self, step: int, infos, rewards, dones) -> None:
        true = np.array([info.get("true_reward", r) for info, r in zip(infos, rewards, strict=True)], dtype=float)
        self.running += true
        for i in np.flatnonzero(dones):
            self.points.append((step, float(self.running[i])))
            self.running[i] = 0.0


def _wait_for_reward(teacher, max_lag: int):
    """An SB3 callback that holds PPO while the newest finished run is more than max_lag labels behind.

    The loop's three processes run at their own pace, as in the paper; on a shared 2-core box
    a reward-model run took 2 min on a quiet machine and 8 beside other work, and PPO stepped
    on with the old reward meanwhile (Hopper's first seed trained its last 70,000 steps on a
    model of the first 295 labels). Holding PPO while the models lag makes the result
    depend on the labels, not on the machine's load. ``waited_s`` is the time held.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    class _Wait(BaseCallback):
        waited_s = 0.0

        def _on_step(self) -> bool:
            if max_lag and self.n_calls % 500 == 0:
                t0 = time.monotonic()
                while teacher.labels - teacher.trained > max_lag and not teacher.stop.is_set():
                    if teacher.error:
                        raise teacher.error
                    time.sleep(1.0)
                self.waited_s += time.monotonic() - t0
            return True

    return _Wait()


def _callback(recorder: TrueReturns, partial: Path | None = None, extra=dict, every: int = 10_000):
    """Records true returns; with ``partial``, also writes the curve so far there every ``every`` steps.

    A run stopped before its arm ends (SIGTERM, a lost machine) keeps that file: its curve, its step
    and whatever ``extra()`` adds (labels, finished runs). The arm's own file replaces it at the end.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    class _Record(BaseCallback):
        next_write = every

        def _on_step(self) -> bool:
            recorder.step(self.num_timesteps, self.locals["infos"], self.locals["rewards"], self.locals["dones"])
            if partial is not None and self.num_timesteps >= self.next_write:
                self.next_write = self.num_timesteps + every
                tmp = partial.with_suffix(".tmp")
                tmp.write_text(json.dumps({"step": self.num_timesteps, "curve": recorder.points, **extra()}))
                tmp.replace(partial)  # whole or not at all
            return True

    return _Record()


def _partial_path(args, arm: str, seed: int) -> Path:
    return Path(args.out) / f"{_arm_name(args, arm)}-seed{seed}.partial.json"


def _arm_name(args, arm: str) -> str:
    return f"{arm}-continual" if args.continual and arm in ("online", "mistake") else arm


#: Environments that end an episode when the robot falls: every arm runs them without that end, as
#: Christiano et al. did (termination tells the agent about the task; and an episode shorter than one
#: segment, as a falling Hopper's first ones all are, is never uploaded). The true return still
#: counts the healthy reward only while healthy.
NO_EARLY_TERMINATION = {"Hopper-v5", "Walker2d-v5", "Ant-v5", "Humanoid-v5"}


def _make_venv(env_id: str, seed: int, episode_steps: int, early_termination: bool = False):
    import gymnasium
    from stable_baselines3.common.env_util import make_vec_env

    kwargs = {"terminate_when_unhealthy": False} if env_id in NO_EARLY_TERMINATION and not early_termination else {}
    return make_vec_env(lambda: gymnasium.make(env_id, max_episode_steps=episode_steps, **kwargs), n_envs=1, seed=seed)


def _ppo(venv, seed: int, env_id: str):
    from stable_baselines3 import PPO

    ppo_kwargs, policy_kwargs = _ppo_settings(env_id)
    return PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, policy_kwargs=policy_kwargs, **ppo_kwargs)


def arm_true(args, seed: int) -> dict:
    """PPO on the environment's own reward."""
    venv = _make_venv(args.env, seed, args.episode_steps, args.early_termination)
    recorder = TrueReturns(1)
    t0 = time.monotonic()
    _ppo(venv, seed, args.env).learn(args.steps, callback=_callback(recorder, _partial_path(args, "true", seed)))
    return {"curve": recorder.points, "labels": 0, "rl_s": time.monotonic() - t0, "runs": []}


class Teacher(threading.Thread):
    """The PM's and the annotators' side, in this process: pairs to ask, synthetic answers, retraining.

    Online: keeps the labels given at ``labels * steps_done / steps`` (the policy's progress read
    from the agent), sampling random pairs while the project is in its random phase and answering
    the actively selected ones after each run; starts a run every ``retrain_every`` new labels.
    Offline: labels everything once the first uploads are rendered, trains once, stops.
    """

    def __init__(self, service, project_id: int, synthetic, *, args, offline: bool, progress) -> None:
        super().__init__(daemon=True)
        self.service, self.project_id, self.synthetic = service, project_id, synthetic
        self.args, self.offline, self.progress = args, offline, progress
        self.stop = threading.Event()
        #: Set by the arm while PPO waits for the warm start's first usable bundle.
        self.warming = threading.Event()
        self.labels = 0
        #: Labels the newest finished (succeeded or failed) run was given.
        self.trained = 0
        #: Labels the warm start asks for; raised by warm_labels while its runs are not usable.
        self.warm_target = args.warm_labels
        #: Set while warming when no run is usable and the uploads so far allow no new pair: the arm
        #: then lets PPO collect one more upload (Hopper's first 5,000 steps gave 25 segments; their
        #: ~280 pairs were all labelled and no run on them was usable, so the loop waited forever).
        self.stalled = threading.Event()
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:  # reported by the arm
            self.error = exc

    def _loop(self) -> None:
        from django.db import close_old_connections

        from annotation.labeling.pairs import pairs_sample
        from annotation.models import Clip, Pair, Preference, Project
        from reward_models.models import RewardModelRun
        from reward_models.services.runs import run_start
        from reward_models.services.synthetic import synthetic_label

        rng = np.random.default_rng(0)
        last_run_at = 0
        stalled_at = 0  # ready clips when the warm start last asked for more rollouts
        while not self.stop.is_set():
            close_old_connections()
            project = Project.objects.get(pk=self.project_id)
            ready = Clip.objects.filter(segment__project=project, status=Clip.Status.READY).count()
            if self.offline and self.labels >= self.args.labels:
                return
            target = (
                self.args.labels
                if self.offline
                else max(self.warm_target, int(self.args.labels * min(1.0, self.progress() / self.args.steps)))
            )
            if self.offline and ready < 20:
                target = 0
            want = target - self.labels
            answered = 0
            if want > 0 and ready >= 2:
                open_pairs = Pair.objects.filter(project=project, state=Pair.State.OPEN, kind="production").count()
                if open_pairs < want:
                    pairs_sample(project=project, n=want - open_pairs, rng=rng)
                answered = synthetic_label(synthetic=self.synthetic, project=project, n=want)
                self.labels += answered
            prefs = Preference.objects.filter(pair__project=project).count()
            busy = RewardModelRun.objects.filter(project=project, status__in=RewardModelRun.ACTIVE_STATUSES).exists()
            warming = not self.offline and self.warming.is_set()
            latest = RewardModelRun.objects.filter(project=project).order_by("-pk").first()
            finished = (
                RewardModelRun.objects.filter(project=project, status__in=["succeeded", "failed"])
                .order_by("-pk").values_list("n_preferences", flat=True).first()
            )  # fmt: skip
            self.trained = finished or 0
            unusable = latest is not None and not busy and not (latest.metrics or {}).get("eval/usable")
            if warming and unusable and (latest.n_preferences or 0) >= self.warm_target:
                # The warm start's run on all its labels is not usable (the mistake teacher's 100 labels scored
                # 0.65 on their 20 held out, under the 0.75 the follower asks for): more labels and another run.
                self.warm_target = min(self.args.labels, self.warm_target + self.args.warm_labels)
            # Warming and nothing more to label: every pair the rendered segments allow has its label.
            pending = Clip.objects.filter(
                segment__project=project, status__in=[Clip.Status.PENDING, Clip.Status.RENDERING]
            ).count()
            exhausted = warming and want > 0 and answered == 0 and pending == 0
            if exhausted and unusable and (latest.n_preferences or 0) >= prefs and ready > stalled_at:
                self.stalled.set()  # and a run on all of them was not usable: the arm uploads more rollouts
                stalled_at = ready
            if self.offline and want > 0 and ready >= 20 and answered == 0 and pending == 0 and ready > stalled_at:
                # Offline, the first upload's segments allow fewer pairs than the budget (Hopper's 25 allow
                # 300 of 700): the arm collects one more upload of the first policy's rollouts.
                self.stalled.set()
                stalled_at = ready
            if self.offline:
                every = self.args.labels
            else:  # the first run as soon as the warm-start labels are in, then every retrain_every
                every = self.args.warm_labels if last_run_at == 0 and self.args.warm_labels else self.args.retrain_every
            # Warming with every label the warm start asked for, and the last run started before the
            # last of them came in: a run on all of them. (The mistake arm's sixth run started at 295
            # of 300 labels and was not usable; the warm target only grows after a run on all of them
            # and the next retrain was 100 labels away, so PPO waited 30 minutes, then went on on the
            # zero reward.)
            complete = warming and self.labels >= self.warm_target
            due = prefs - last_run_at >= every or ((exhausted or complete) and prefs > last_run_at)
            if prefs >= 20 and due and not busy:
                start = None
                if self.args.continual and not self.offline:
                    start = RewardModelRun.objects.filter(project=project, status="succeeded").order_by("-pk").first()
                if start is None:  # a fresh ensemble: up to 60 epochs and a refit
                    params = {"max_epochs": 60, "patience": 10, "seed": 0}
                else:  # every layer trains on from the newest model, as the paper's reward model trains on
                    params = {"head_only": False, "max_epochs": 20, "patience": 5, "seed": 0}
                run_start(project=project, ensemble_size=3, hyperparameters=params, init_from=start)
                last_run_at = prefs
            time.sleep(2.0)


def arm_clipwise(args, seed: int, arm: str, service, zero_reward) -> dict:
    """PPO on the learned reward, the service labelling and retraining as it goes."""
    from stable_baselines3.common.callbacks import CallbackList

    from annotation.models import Project
    from clipwise_client import Client
    from clipwise_client.follow import BundleFollower
    from clipwise_client.sb3 import BundleFollowerCallback, ClipwiseUploadCallback, LearnedRewardVecEnv
    from reward_models.models import RewardModelRun

    teacher, params = TEACHERS[arm]
    project_id, token, synthetic = service.setup(args.env, 1, teacher, params)
    Project.objects.filter(pk=project_id).update(
        votes_per_pair=1, max_votes_per_pair=1, honeypot_rate=0.0, overlap_fraction=0.0,
        selection_strategy="active", random_phase_pairs=min(50, args.labels // 4),
    )  # fmt: skip
    if args.segment_seconds:
        Project.objects.filter(pk=project_id).update(segment_seconds=args.segment_seconds)
    client = Client(service.url, token)
    venv = LearnedRewardVecEnv(_make_venv(args.env, seed, args.episode_steps, args.early_termination), zero_reward())
    model = _ppo(venv, seed, args.env)
    recorder = TrueReturns(1)
    follower = BundleFollower(client, project_id, Path(args.out) / f"bundles-{arm}-{seed}", every_s=5.0)
    teacher_thread = Teacher(
        service, project_id, synthetic[0], args=args, offline=arm == "offline", progress=lambda: model.num_timesteps
    )
    wait = _wait_for_reward(teacher_thread, 0 if arm == "offline" else args.max_label_lag)

    def so_far() -> dict:
        done = RewardModelRun.objects.filter(project_id=project_id, status="succeeded").order_by("pk")
        return {"labels": teacher_thread.labels, "held_s": wait.waited_s,
                "runs": [{"run": r.pk, "labels": r.n_preferences, "accuracy": r.metrics.get("eval/accuracy")}
                         for r in done]}  # fmt: skip

    callbacks = CallbackList([
        _callback(recorder, _partial_path(args, arm, seed), so_far),
        wait,
        ClipwiseUploadCallback(client, project_id, upload_every=args.upload_every, policy_name=f"ppo-{arm}-{seed}"),
        BundleFollowerCallback(follower, venv, check_every=1000),
    ])  # fmt: skip
    teacher_thread.start()
    t0 = time.monotonic()
    warm_uploads = 1
    try:
        if arm == "offline" or args.warm_labels:
            # The first policy's rollouts (one upload), labelled, and a first bundle before the policy
            # learns on: offline, all the labels and the only run; online, the warm start's labels
            # and the first of its runs. PPO waits (wall time, not steps) instead of training on the
            # zero reward, which cost the first online run about 8,000 steps.
            model.learn(args.upload_every, callback=callbacks)
            teacher_thread.warming.set()
            deadline = time.monotonic() + 1800
            while time.monotonic() < deadline and not follower.update(venv, force=True):
                if teacher_thread.error:
                    raise teacher_thread.error
                if teacher_thread.stalled.is_set() and model.num_timesteps + args.upload_every < args.steps:
                    # No usable run and no pair left to label: one more upload's rollouts (on the zero
                    # reward; these steps count), then the teacher goes on with the new segments.
                    teacher_thread.stalled.clear()
                    model.learn(args.upload_every, callback=callbacks, reset_num_timesteps=False)
                    warm_uploads += 1
                    deadline = time.monotonic() + 1800
                    continue
                time.sleep(5)
            teacher_thread.warming.clear()
            model.learn(args.steps - model.num_timesteps, callback=callbacks, reset_num_timesteps=False)
        else:
            model.learn(args.steps, callback=callbacks)
    finally:
        teacher_thread.stop.set()
        teacher_thread.join(timeout=60)
    rl_s = time.monotonic() - t0
    runs = [
        {"run": r.pk, "labels": r.n_preferences, "accuracy": r.metrics.get("eval/accuracy"),
         "seconds": (r.finished_at - r.started_at).total_seconds() if r.started_at and r.finished_at else 0.0,
         "on_policy_accuracy": _on_policy_accuracy(r), "init_from": r.init_from_id}
        for r in RewardModelRun.objects.filter(project_id=project_id, status="succeeded").order_by("pk")
    ]  # fmt: skip
    return {"curve": recorder.points, "labels": teacher_thread.labels, "rl_s": rl_s, "runs": runs,
            "project": project_id, "warm_uploads": warm_uploads, "held_s": wait.waited_s}  # fmt: skip


def _on_policy_accuracy(run, n_pairs: int = 300) -> float | None:
    """The run's accuracy (true-return order) on random pairs of the segments uploaded after it finished."""
    from annotation.models import Segment
    from reward_models.selectors import segment_arrays
    from reward_models.services.bundles import bundle_load

    segments = list(
        Segment.objects.filter(project_id=run.project_id, trajectory__created_at__gte=run.finished_at,
                               true_return__isnull=False).select_related("trajectory")[:400]
    )  # fmt: skip
    if len(segments) < 10:
        return None
    arrays = segment_arrays(segments=segments)
    bundle = bundle_load(run)
    pred = np.array([bundle.reward(arrays[s.pk].observations, arrays[s.pk].actions).sum() for s in segments])
    true = np.array([s.true_return for s in segments])
    rng = np.random.default_rng(0)
    a, b = rng.integers(0, len(segments), n_pairs), rng.integers(0, len(segments), n_pairs)
    keep = true[a] != true[b]
    return float(np.mean(np.sign(pred[a] - pred[b])[keep] == np.sign(true[a] - true[b])[keep]))


def _final(curve: list[tuple[int, float]], steps: int) -> float | None:
    """Mean true return of the episodes that finished in the last 10% of the steps."""
    tail = [r for s, r in curve if s >= 0.9 * steps] or [r for _, r in curve[-3:]]
    return float(np.mean(tail)) if tail else None


def _binned(curve: list[tuple[int, float]], steps: int, bins: int = 10) -> list[float | None]:
    edges = np.linspace(0, steps, bins + 1)
    out = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        vals = [r for s, r in curve if lo < s <= hi]
        out.append(float(np.mean(vals)) if vals else None)
    return out


def _by_arm(results: dict, steps: int) -> dict[str, list[float | None]]:
    """Each arm's binned true-return curve, the mean over its seeds ("online (3 seeds)")."""
    arms: dict[str, list[list[float | None]]] = {}
    for name, r in results.items():
        arms.setdefault(name.split("/")[0], []).append(_binned(r["curve"], steps))
    mean = {}
    for arm, curves in arms.items():
        label = f"{arm} ({len(curves)} seeds)" if len(curves) > 1 else f"{arm} (1 seed)"
        cols = zip(*curves, strict=True)
        mean[label] = [float(np.mean(known)) if (known := [v for v in col if v is not None]) else None for col in cols]
    return mean


def _steps_label(steps: float) -> str:
    """30000 -> '30k', 1500000 -> '1.5M': short enough that every tenth's label fits under the chart."""
    if steps >= 1_000_000:
        return f"{steps / 1e6:g}M"
    return f"{steps / 1e3:g}k" if steps >= 1000 else f"{steps:g}"


def _plot(out: Path, results: dict, steps: int) -> str:
    """One line per arm: its seeds' mean true return per tenth of the steps."""
    return _plot_curves(out, _by_arm(results, steps), steps)


def _tenths(path: Path, out: Path) -> None:
    """The picture from recorded per-tenth returns: {"steps": N, "arms": {"name": [[10 values] per seed]}}.

    For arms whose runs' files are gone (other sittings, a restarted machine) and whose tenths
    bench/RESULTS.md keeps. A tenth that any seed lacks (null) is left out of that arm's line.
    """
    spec = json.loads(path.read_text())
    steps, curves = int(spec["steps"]), {}
    for name, seeds in spec["arms"].items():
        if not seeds or any(len(s) != 10 for s in seeds):
            raise SystemExit(f"{path}: arm {name!r} needs a list of 10 tenths per seed")
        label = f"{name} ({len(seeds)} seed{'s' if len(seeds) > 1 else ''})"
        curves[label] = [None if None in col else float(np.mean(col)) for col in zip(*seeds, strict=True)]
    out.mkdir(parents=True, exist_ok=True)
    print(out / _plot_curves(out, curves, steps))


def _plot_curves(out: Path, curves: dict[str, list[float | None]], steps: int) -> str:
    xs = np.linspace(0, steps, 11)[1:]
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        os.environ.setdefault("DJANGO_SETTINGS_MODULE", "config.settings.dev")
        from frontend import charts

        palette = [charts.INK, charts.ACCENT, charts.OK, charts.WARN, charts.ERR]
        series = [charts.Series(name, ys, color=palette[i % 5], points=True)
                  for i, (name, ys) in enumerate(curves.items())]  # fmt: skip
        lo, hi, step = charts.nice_range([v for s in series for v in s.values], count=5)
        svg = charts.line_chart(series=series, x_labels=[_steps_label(x) for x in xs], label="True return",
                                y_min=lo, y_max=hi, y_step=step, y_format="{:.0f}", x_title="steps")  # fmt: skip
        (out / "curves.svg").write_text(str(svg))
        return "curves.svg"
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, ys in curves.items():
        ax.plot([x for x, y in zip(xs, ys, strict=True) if y is not None], [y for y in ys if y is not None],
                marker="o", label=name)  # fmt: skip
    ax.set_xlabel("environment steps")
    ax.set_ylabel("true return per episode")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=120)
    return "curves.png"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="HalfCheetah-v5")
    parser.add_argument("--steps", type=int, default=500_000)
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--arms", default="true,online,mistake,offline")
    parser.add_argument("--labels", type=int, default=700)
    parser.add_argument("--retrain-every", type=int, default=100)
    parser.add_argument("--upload-every", type=int, default=5000)
    parser.add_argument("--warm-labels", type=int, default=100,
                        help="online arms: labels on the first upload and a first run before PPO goes on (0: none)")  # fmt: skip
    parser.add_argument("--max-label-lag", type=int, default=200,
                        help="online arms: hold PPO while the newest finished run has more than this many labels"
                             " fewer than were given (0: never hold; the processes then race the machine's load)")  # fmt: skip
    parser.add_argument("--continual", action="store_true",
                        help="online arms: each run after the first trains every layer on from the newest finished"
                             " model (init_from, head_only false, at most 20 epochs) instead of a fresh ensemble")  # fmt: skip
    parser.add_argument("--episode-steps", type=int, default=1000)
    parser.add_argument("--segment-seconds", type=float, default=None,
                        help="learned-reward arms: the project's segment length (default: the project's, 1.5 s)")  # fmt: skip
    parser.add_argument(
        "--early-termination",
        action="store_true",
        help="keep the environment's end of episode when the robot falls (NO_EARLY_TERMINATION)",
    )
    parser.add_argument("--out", default=str(ROOT / "bench" / "out" / f"closed_loop-{int(time.time())}"))
    parser.add_argument("--combine", nargs="+", type=Path, metavar="DIR",
                        help="only report: merge the --out directories of arms run in parallel into --out")  # fmt: skip
    parser.add_argument("--tenths", type=Path, metavar="FILE",
                        help="only draw: the picture into --out from recorded per-tenth returns (see _tenths)")  # fmt: skip
    args = parser.parse_args()
    if args.tenths:
        _tenths(args.tenths, Path(args.out))
        return
    if args.combine:
        combine(args.combine, Path(args.out))
        return
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    arms = [a.strip() for a in args.arms.split(",") if a.strip()]
    seeds = [int(s) for s in args.seeds.split(",")]
    wall0 = time.monotonic()
    # A kill (SIGTERM) stops the service too: its server and worker run in sessions of their own.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    service = zero = None
    if any(a != "true" for a in arms):
        service_cls, zero = _service_class()
        service = service_cls(Path(tempfile.mkdtemp(prefix="clipwise-bench-loop-")))
    results: dict[str, dict] = {}
    try:
        for arm in arms:
            for seed in seeds:
                t0 = time.monotonic()
                r = arm_true(args, seed) if arm == "true" else arm_clipwise(args, seed, arm, service, zero)
                r["wall_s"] = time.monotonic() - t0
                name = _arm_name(args, arm)
                results[f"{name}/seed{seed}"] = r
                # Each arm-seed as it ends (a run stopped later keeps it): curve, runs, labels, times.
                (out / f"{name}-seed{seed}.json").write_text(json.dumps(r, default=float))
                _partial_path(args, arm, seed).unlink(missing_ok=True)
                print(f"{name} seed {seed}: final true return {_final(r['curve'], args.steps)}, "
                      f"labels {r['labels']}, warm-start uploads {r.get('warm_uploads', 0)}, "
                      f"PPO held {r.get('held_s', 0):.0f} s for the reward model, {r['wall_s']:.0f} s",
                      flush=True)  # fmt: skip
        render_s = 0.0
        if service is not None:
            from annotation.models import Clip

            render_s = sum(c or 0.0 for c in Clip.objects.values_list("render_seconds", flat=True))
    finally:
        if service is not None:
            service.stop()
    _report(Path(args.out), results, args, wall=time.monotonic() - wall0, render_s=render_s)


def _report(out: Path, results: dict[str, dict], args, *, wall: float, render_s: float) -> None:
    """Write curves.csv, runs.csv, the picture and summary.json under out, and print the table."""
    out.mkdir(parents=True, exist_ok=True)
    finals = {name: _final(r["curve"], args.steps) for name, r in results.items()}
    true_mean = np.mean([v for k, v in finals.items() if k.startswith("true/") and v is not None] or [np.nan])
    with open(out / "curves.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["arm", "step", "true_return"])
        for name, r in results.items():
            w.writerows([name, s, f"{v:.2f}"] for s, v in r["curve"])
    with open(out / "runs.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["arm", "run", "labels", "held_out_accuracy", "on_policy_accuracy", "train_seconds"])
        for name, r in results.items():
            for x in r["runs"]:
                w.writerow([name, x["run"], x["labels"], x["accuracy"], x["on_policy_accuracy"], f"{x['seconds']:.1f}"])
    picture = _plot(out, results, args.steps)
    train_s = sum(x["seconds"] for r in results.values() for x in r["runs"])
    rl_s = sum(r["rl_s"] for r in results.values())
    print(f"\n{args.env}, {args.steps:,} steps; curves: {out / picture}")
    print(f"{'arm':18s} {'final true return':>18s} {'ratio to true':>14s} {'labels':>7s} {'runs':>5s} "
          f"{'on-policy acc (last)':>21s} {'wall s':>7s} {'RL steps/s':>10s}")  # fmt: skip
    for name, r in results.items():
        f = finals[name]
        ratio = f / true_mean if f is not None and np.isfinite(true_mean) and true_mean != 0 else None
        acc = next(
            (x["on_policy_accuracy"] for x in reversed(r["runs"]) if x["on_policy_accuracy"] not in (None, "")), None
        )
        print(f"{name:18s} {f if f is not None else float('nan'):18.1f} "
              f"{ratio if ratio is not None else float('nan'):14.2f} {r['labels']:7d} {len(r['runs']):5d} "
              f"{float(acc) if acc is not None else float('nan'):21.3f} {r['wall_s']:7.0f} {args.steps / r['rl_s']:10.0f}")  # fmt: skip
    per_arm: dict[str, list[float]] = {}
    for name, f in finals.items():
        if f is not None:
            per_arm.setdefault(name.split("/")[0], []).append(f)
    print("\nby arm: mean final true return over its seeds, and its ratio to the true-reward arm's mean")
    for arm, values in per_arm.items():
        ratio = np.mean(values) / true_mean if np.isfinite(true_mean) and true_mean != 0 else float("nan")
        print(f"  {arm:10s} {np.mean(values):9.1f}  ratio {ratio:5.2f}  ({len(values)} seeds)")
    print(f"\nwall {wall:.0f} s; CPU split: rendering {render_s:.0f} s (clips' render seconds), reward training "
          f"{train_s:.0f} s (runs' durations), RL {rl_s:.0f} s (PPO learn, waits on the service included)")  # fmt: skip
    (out / "summary.json").write_text(json.dumps({
        "args": vars(args), "finals": finals, "wall_s": wall, "render_s": render_s, "train_s": train_s, "rl_s": rl_s,
        "labels": {k: r["labels"] for k, r in results.items()},
        "arms": {k: {"wall_s": r["wall_s"], "rl_s": r["rl_s"]} for k, r in results.items()},
    }, indent=2))  # fmt: skip


def _load(directory: Path) -> tuple[dict[str, dict], dict]:
    """The results one run of this script wrote under directory (its curves, runs and summary)."""
    summary = json.loads((directory / "summary.json").read_text())
    results: dict[str, dict] = {}
    for name in summary["finals"]:
        timing = summary.get("arms", {}).get(name, {"wall_s": summary["wall_s"], "rl_s": summary["rl_s"]})
        results[name] = {"curve": [], "runs": [], "labels": summary["labels"][name], **timing}
    with open(directory / "curves.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            results[row["arm"]]["curve"].append((int(row["step"]), float(row["true_return"])))
    with open(directory / "runs.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            results[row["arm"]]["runs"].append({
                "run": row["run"], "labels": int(row["labels"]), "accuracy": row["held_out_accuracy"],
                "on_policy_accuracy": row["on_policy_accuracy"] or None, "seconds": float(row["train_seconds"]),
            })  # fmt: skip
    return results, summary


def combine(directories: list[Path], out: Path) -> None:
    """One table and picture from arms run in parallel (one process per arm, same --env and --steps)."""
    results: dict[str, dict] = {}
    summaries = []
    for directory in directories:
        part, summary = _load(directory)
        results.update(part)
        summaries.append(summary)
    steps = {s["args"]["steps"] for s in summaries}
    envs = {s["args"]["env"] for s in summaries}
    if len(steps) != 1 or len(envs) != 1:
        raise SystemExit(f"cannot combine runs of different --env or --steps: {sorted(envs)} {sorted(steps)}")
    args = argparse.Namespace(**{**summaries[0]["args"], "arms": ",".join(results), "out": str(out)})
    _report(out, results, args, wall=max(s["wall_s"] for s in summaries),
            render_s=sum(s["render_s"] for s in summaries))  # fmt: skip


if __name__ == "__main__":
    main()
