"""BundleFollower against a live server: it finds the newest usable run's bundle and the agent switches to it."""

from __future__ import annotations

from pathlib import Path

import gymnasium
import pytest
from bundle_factory import train_bundle
from django.utils import timezone

from annotation.access.roles import ML_ENGINEER
from annotation.access.tokens import token_create
from clipwise_client import Client
from clipwise_client.bundle import load_bundle
from clipwise_client.follow import BundleFollower
from clipwise_client.gym import LearnedRewardWrapper
from reward_models.models import RewardModelRun
from reward_models.services.bundles import bundle_store

from factories import make_project, make_user

live = pytest.mark.django_db(transaction=True)


def _finished_run(project, tmp_path: Path, *, seed: int, usable: bool = True) -> RewardModelRun:
    """A succeeded run whose bundle (a real, tiny training run) is served by the API."""
    run = RewardModelRun.objects.create(project=project, status=RewardModelRun.Status.SUCCEEDED, usable=usable)
    directory, _ = train_bundle(tmp_path / f"src-{run.pk}", run=run.pk, seed=seed)
    for field, value in bundle_store(run=run, directory=directory).items():
        setattr(run, field, value)
    run.finished_at = timezone.now()
    run.save()
    return run


@live
def test_an_agent_switches_to_the_newest_usable_bundle_without_restarting(live_server, tmp_path):
    project = make_project()
    user = make_user("follower-mle", role=ML_ENGINEER)
    _, secret = token_create(user=user, name="follower", can_read=True, can_write=False)
    now = [0.0]
    follower = BundleFollower(
        Client(live_server.url, secret, timeout=30), project.pk, tmp_path / "cache", every_s=60, clock=lambda: now[0]
    )
    assert follower.check() is None  # no run yet
    first = _finished_run(project, tmp_path, seed=0)
    assert follower.check() is None  # asked less than every_s ago: no request
    now[0] += 61
    env = LearnedRewardWrapper(gymnasium.make("HalfCheetah-v5"), follower.wait(poll=0.1))
    assert follower.current == tmp_path / "cache" / f"run-{first.pk}"
    obs, _ = env.reset(seed=0)

    def step() -> tuple[float, str, dict[str, float]]:
        """One step; its reward, the version info names, and what each cached bundle gives for it."""
        nonlocal obs
        action = env.action_space.sample()
        by_version = {
            p.name: float(load_bundle(p).reward(obs, action)) for p in follower.cache_dir.iterdir() if "." not in p.name
        }
        obs, reward, _, _, info = env.step(action)
        return reward, info["reward_bundle"], by_version

    reward, version, by_version = step()
    assert version == f"run-{first.pk}" and reward == pytest.approx(by_version[version], abs=1e-5)

    _finished_run(project, tmp_path, seed=5, usable=False)  # newer but not usable: ignored
    second = _finished_run(project, tmp_path, seed=1)
    RewardModelRun.objects.create(project=project, status=RewardModelRun.Status.RUNNING)  # not finished: ignored
    now[0] += 61
    assert follower.update(env) is True
    reward, version, by_version = step()
    assert version == f"run-{second.pk}" and reward == pytest.approx(by_version[version], abs=1e-5)
    assert abs(reward - by_version[f"run-{first.pk}"]) > 1e-4  # the reward changed with the model
    now[0] += 61
    assert follower.update(env) is False  # nothing newer: the cached bundle stays
    assert sorted(by_version) == sorted([f"run-{first.pk}", f"run-{second.pk}"])
