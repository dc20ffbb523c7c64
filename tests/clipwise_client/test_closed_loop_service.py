"""The closed loop's service (examples/closed_loop.Service; bench/closed_loop.py runs it for every arm).

gunicorn with deploy/'s configuration and a worker on every queue, in subprocesses, on the test
database and a broker of their own (so the suite's worker takes none of their work): the agent
uploads through ClipwiseUploadCallback, the service's worker renders the clips and trains a run on
the teacher's labels, the agent downloads the bundle, and stopping the service leaves no process.
"""

import os

import numpy as np
import pytest
from django.conf import settings
from django.db import connection

from factories import closed_loop_service

pytestmark = [pytest.mark.slow, pytest.mark.django_db(transaction=True)]


def _group_alive(pid: int) -> bool:
    try:
        os.killpg(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_the_loops_service_renders_trains_and_serves_a_bundle_under_gunicorn(tmp_path, monkeypatch, own_redis):
    pytest.importorskip("stable_baselines3")
    if connection.vendor != "postgresql":
        pytest.skip("the service's processes need the test database over a connection")
    import gymnasium
    from stable_baselines3 import PPO

    from annotation.models import Clip
    from clipwise_client import Client
    from clipwise_client.bundle import load_bundle
    from clipwise_client.sb3 import ClipwiseUploadCallback

    db = connection.settings_dict
    monkeypatch.setenv(
        "DATABASE_URL", f"postgres://{db['USER']}@{db['HOST'] or '127.0.0.1'}:{db['PORT'] or 5432}/{db['NAME']}"
    )
    monkeypatch.setenv("CELERY_BROKER_URL", own_redis.url)
    monkeypatch.setenv("CLIPWISE_VAR_DIR", str(tmp_path))  # Service sets it; put back afterwards
    monkeypatch.setenv("CLIPWISE_TEST_MEDIA_ROOT", str(settings.MEDIA_ROOT))  # this process reads the uploads too
    service = closed_loop_service()(tmp_path)
    try:
        project_id, token, synthetic = service.setup("HalfCheetah-v5", 3, "oracle", {})  # 3 votes a pair
        client = Client(service.url, token)
        callback = ClipwiseUploadCallback(client, project_id, upload_every=300, policy_name="ppo-service-test")
        env = gymnasium.make("HalfCheetah-v5", max_episode_steps=300)
        PPO("MlpPolicy", env, n_steps=300, batch_size=100, n_epochs=1, seed=0, device="cpu").learn(
            300, callback=callback
        )
        assert len(callback.uploaded) == 1  # one 300-step episode: 10 segments of 1.5 s
        trajectory = client.wait_trajectory(callback.uploaded[0]["id"], timeout=300)
        assert trajectory["status"] == "ready", trajectory
        assert Clip.objects.filter(segment__project_id=project_id, status=Clip.Status.READY).count() == 10

        labels = service.sample_and_label(project_id, synthetic, 24, np.random.default_rng(0))
        assert labels == 3 * 24
        run = client.run_start(project_id, ensemble_size=1, hyperparameters={"max_epochs": 3, "seed": 0})
        done = client.wait_run(run["id"], timeout=300, poll=1.0)
        assert done["status"] == "succeeded", done["error"]
        assert done["n_preferences"] == 24
        bundle = load_bundle(client.download_bundle(run["id"], tmp_path / "bundle"))
        obs = np.stack([env.observation_space.sample() for _ in range(8)])
        actions = np.stack([env.action_space.sample() for _ in range(8)])
        rewards = bundle.reward(obs, actions)
        assert rewards.shape == (8,) and np.all(np.isfinite(rewards)) and np.ptp(rewards) > 0
    finally:
        service.stop()
    for proc in service.procs:  # gunicorn's master and workers, the worker's pool: all gone
        assert proc.poll() is not None
        assert not _group_alive(proc.pid), f"process group {proc.pid} ({proc.args[2]}) outlived Service.stop()"
