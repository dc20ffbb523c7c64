"""Closed loop: PPO learns a MuJoCo task from a reward model trained on comparisons made through Clipwise.

    MUJOCO_GL=egl .venv/bin/python examples/closed_loop.py --iterations 3 --steps 2048 --pairs 80

The loop of Christiano et al. 2017, with each side doing what it does in production:

- **ML engineer** (REST API only, through ``clipwise_client``): PPO (Stable-Baselines3) trains in
  ``LearnedRewardWrapper(env, bundle)``; ``ClipwiseUploadCallback`` uploads its rollouts; the client
  waits for their clips, starts reward-model training, follows its progress, downloads the bundle
  and swaps it into the wrapper for the next round.
- **Service**: a Clipwise server this script starts for itself (gunicorn, as in production, and a
  Celery worker on every queue; SQLite and a file-system broker under a temporary CLIPWISE_VAR_DIR, as ``make demo``
  does; DATABASE_URL / CELERY_BROKER_URL are honoured when set). Pairs of the uploaded segments are
  sampled (``annotation.labeling.pairs.pairs_sample``, what a PM triggers) and **synthetic annotators**
  label them through the real judgement service: each is a qualified annotator account that leases
  pairs and answers them through the judgement service with a B-Pref teacher reading the segments'
  true per-step rewards (``reward_models.services.synthetic``). After each successful run the
  service re-scores pairs by ensemble disagreement (active selection), which the script shows
  through ``client.next_queries``.

After each round it reports the policy's **true** return (the environment's own reward, which the
agent never sees after the first round) over a few deterministic episodes, next to the reward
model's held-out accuracy. The budget flags keep a run to minutes on a laptop CPU; learning a good
HalfCheetah gait takes far more steps and labels than the defaults.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Service:
    """The Clipwise side: gunicorn and a worker in subprocesses, and Django in this process for the PM's steps."""

    def __init__(self, var_dir: Path) -> None:
        os.environ.setdefault("DJANGO_SETTINGS_MODULE", "config.settings.dev")
        os.environ["CLIPWISE_VAR_DIR"] = str(var_dir)
        os.environ.setdefault("MUJOCO_GL", "egl")
        import django

        django.setup()
        from django.core.management import call_command

        call_command("migrate", verbosity=0)
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        log = open(var_dir / "service.log", "wb")  # noqa: SIM115 (kept open for the subprocesses' lifetime)
        env = {**os.environ}
        self.procs = [
            # gunicorn with deploy/'s configuration and this script's settings; a longer timeout than
            # deploy's 60 s for an upload on a 2-core box that also renders, trains and runs the agent.
            subprocess.Popen([sys.executable, "-m", "gunicorn", "config.wsgi", "-c", "deploy/gunicorn.conf.py",
                              "--bind", f"127.0.0.1:{self.port}", "--timeout", "180", "--access-logfile", os.devnull],
                             cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True),
            subprocess.Popen([sys.executable, "-m", "celery", "-A", "config", "worker", "-Q", "default,quality,render,train",
                              "-c", "2", "--loglevel", "WARNING"],
                             cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True),
        ]  # fmt: skip
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                socket.create_connection(("127.0.0.1", self.port), timeout=1).close()
                break
            except OSError:
                time.sleep(0.5)
        else:
            raise RuntimeError(f"the server did not start; see {var_dir / 'service.log'}")

    @staticmethod
    def setup(env_id: str, n_annotators: int, teacher: str, teacher_params: dict) -> tuple[int, str, list]:
        """A project, an ML engineer's write token, and synthetic annotators (B-Pref teachers with accounts)."""
        from django.contrib.auth import get_user_model
        from django.contrib.auth.models import Group

        from annotation.access.roles import ML_ENGINEER
        from annotation.access.tenancy import project_role_grant
        from annotation.access.tokens import token_create
        from annotation.models import Membership, Project
        from reward_models.services.synthetic import synthetic_annotator_create

        project = Project.objects.create(
            name=f"Closed loop {env_id} {int(time.time())}", environment=env_id, votes_per_pair=3, overlap_fraction=0.0
        )
        ml = get_user_model().objects.create_user(f"ml-{project.pk}", password=None)
        ml.groups.add(Group.objects.get(name=ML_ENGINEER))
        # The ML engineer of this project (projects are tenants: docs/adr/0031-project-tenancy.md).
        project_role_grant(project=project, user=ml, role=Membership.Role.ML_ENGINEER)
        _, secret = token_create(user=ml, name="closed loop", can_read=True, can_write=True)
        synthetic = [
            synthetic_annotator_create(project=project, teacher=teacher, params=teacher_params, seed=i)
            for i in range(n_annotators)
        ]
        return project.pk, secret, synthetic

    def sample_and_label(self, project_id: int, synthetic: list, n_pairs: int, rng) -> int:
        """Sample pairs of ready segments (a PM's step), then let each synthetic annotator label until none is left.

        reward_models.services.synthetic.synthetic_label leases pairs and answers them with
        judgement_submit, as a person's page does (run here in-process; the PM's "label with
        synthetic annotators" queues the same function on a worker).
        """
        from annotation.labeling.pairs import pairs_sample
        from annotation.models import Project
        from reward_models.services.synthetic import synthetic_label

        project = Project.objects.get(pk=project_id)
        pairs_sample(project=project, n=n_pairs, rng=rng)
        return sum(synthetic_label(synthetic=s, project=project, n=n_pairs) for s in synthetic)

    def stop(self) -> None:
        for proc in self.procs:
            try:
                os.killpg(proc.pid, signal.SIGTERM)
                proc.wait(timeout=30)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                os.killpg(proc.pid, signal.SIGKILL)


class _ZeroReward:
    """The first round has no reward model yet: the agent explores with reward 0."""

    def reward(self, obs, action):
        import numpy as np

        return np.zeros(np.shape(obs)[:-1], dtype=np.float32)


def true_return(model, env_id: str, episodes: int, max_steps: int) -> float:
    """Mean undiscounted return of the deterministic policy under the environment's own reward."""
    import gymnasium
    import numpy as np

    env = gymnasium.make(env_id, max_episode_steps=max_steps)
    totals = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=10_000 + ep)
        done, total = False, 0.0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
        totals.append(total)
    return float(np.mean(totals))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="HalfCheetah-v5")
    parser.add_argument("--iterations", type=int, default=3)
    parser.add_argument("--steps", type=int, default=2048, help="PPO steps per round")
    parser.add_argument("--episode-steps", type=int, default=256, help="episode length (time limit)")
    parser.add_argument("--pairs", type=int, default=80, help="pairs sampled per round")
    parser.add_argument("--annotators", type=int, default=4, help="synthetic annotators")
    parser.add_argument(
        "--teacher", default="mistake", help="B-Pref teacher: oracle, mistake, noisy, equal, skip, myopic"
    )
    parser.add_argument("--teacher-params", default='{"eps": 0.1}', help="its parameters as JSON")
    parser.add_argument("--ensemble-size", type=int, default=3)
    parser.add_argument("--epochs", type=int, default=30)
    parser.add_argument("--eval-episodes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    import gymnasium
    import numpy as np
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    from clipwise_client import Client
    from clipwise_client.gym import LearnedRewardWrapper
    from clipwise_client.sb3 import ClipwiseUploadCallback

    rng = np.random.default_rng(args.seed)
    var_dir = Path(tempfile.mkdtemp(prefix="clipwise-closed-loop-"))
    service = Service(var_dir)
    try:
        project_id, token, annotators = service.setup(
            args.env, args.annotators, args.teacher, json.loads(args.teacher_params)
        )
        client = Client(service.url, token)
        print(f"service at {service.url} (var {var_dir}), project {project_id}", flush=True)

        wrappers: list[LearnedRewardWrapper] = []

        def make_env():
            env = LearnedRewardWrapper(gymnasium.make(args.env, max_episode_steps=args.episode_steps), _ZeroReward())
            wrappers.append(env)
            return env

        venv = make_vec_env(make_env, n_envs=2, seed=args.seed)
        model = PPO("MlpPolicy", venv, n_steps=512, batch_size=64, seed=args.seed, device="cpu", verbose=0)
        baseline = true_return(model, args.env, args.eval_episodes, args.episode_steps)
        print(f"round 0 (untrained policy): true return {baseline:8.1f}", flush=True)
        rows = []
        for it in range(1, args.iterations + 1):
            callback = ClipwiseUploadCallback(
                client, project_id, upload_every=args.steps // 2, policy_name=f"ppo-round-{it}"
            )
            model.learn(args.steps, callback=callback, reset_num_timesteps=False)
            for t in callback.uploaded:
                client.wait_trajectory(t["id"], timeout=900)
            labels = service.sample_and_label(project_id, annotators, args.pairs, rng)
            run = client.run_start(
                project_id, ensemble_size=args.ensemble_size, hyperparameters={"max_epochs": args.epochs, "seed": it}
            )
            run = client.wait_run(
                run["id"],
                progress=lambda r: print(f"  run {r['id']}: {r['status']} epoch {r['epoch']}", end="\r", flush=True),
            )
            print()
            if run["status"] != "succeeded":
                print(f"  run {run['id']} {run['status']}: {run['error']}")
                break
            queries = client.next_queries(project_id, n=3)
            if queries:
                print(f"  next queries (active selection): {[(q['id'], round(q['priority'], 3)) for q in queries]}")
            bundle = client.download_bundle(run["id"], var_dir / f"bundle-{it}")
            for env in wrappers:
                env.set_bundle(bundle)
            ret = true_return(model, args.env, args.eval_episodes, args.episode_steps)
            metrics = run["metrics"]
            rows.append(
                (
                    it,
                    len(callback.uploaded),
                    labels,
                    run["n_preferences"],
                    metrics.get("eval/accuracy"),
                    metrics.get("eval/spearman"),
                    ret,
                )
            )
            print(f"round {it}: uploaded {len(callback.uploaded)} trajectories, {labels} labels, "
                  f"{run['n_preferences']} preferences, held-out accuracy {metrics.get('eval/accuracy')}, "
                  f"true return {ret:8.1f}", flush=True)  # fmt: skip
        print("\nround  trajectories  labels  preferences  val-accuracy  true-return")
        print(f"    0             -       -            -             -  {baseline:11.1f}")
        for it, n_traj, labels, prefs, acc, _rho, ret in rows:
            acc_s = f"{acc:.3f}" if isinstance(acc, (int, float)) else "-"
            print(f"{it:5d}  {n_traj:12d}  {labels:6d}  {prefs:11d}  {acc_s:>12s}  {ret:11.1f}")
    finally:
        service.stop()


if __name__ == "__main__":
    main()
