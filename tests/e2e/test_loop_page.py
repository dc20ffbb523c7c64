"""A PM opens the Loop page after a short real loop: labels, a trained version, rollouts scored, and the exploit warning."""

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest
from django.db import transaction

from annotation.access.roles import PROJECT_MANAGER
from annotation.labeling.pairs import pairs_sample
from annotation.media.trajectories import trajectory_create_from_upload, trajectory_rollout
from annotation.models import Clip
from annotation.sim.envs import env_spec
from annotation.sim.policies import make_policy
from annotation.sim.rollout import rollout, to_npz_bytes
from reward_models.models import RewardModelRun, RolloutScore
from reward_models.services.runs import run_start
from reward_models.services.synthetic import synthetic_annotator_create, synthetic_label

from e2e_helpers import login
from factories import make_oracle_preferences, make_project, make_user, mark_clips_ready, wait_until

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.browser, pytest.mark.worker, pytest.mark.slow]

ARTIFACTS = Path(os.environ.get("TEST_ARTIFACTS", Path(__file__).resolve().parents[2] / "test-artifacts"))

#: (training step, policy, the environment's reward per step the upload reports).
#: The agent learns to run (random, then the gait), but from step 3000 on the task's own reward
#: falls (say, it penalises a flip the labels never saw): the reward is being exploited.
UPLOADS = [(1000, "random", -0.3), (2000, "random", -0.2), (3000, "gait", 0.0), (4000, "gait", -0.1),
           (5000, "gait", -0.3), (6000, "gait", -0.5)]  # fmt: skip


def _upload(project, step: int, policy: str, reward: float, seed: int):
    arrays = rollout(project.environment, make_policy(policy, env_spec(project.environment)), steps=60,
                     rng=np.random.default_rng(100 + seed))  # fmt: skip
    arrays = dataclasses.replace(arrays, rewards=np.full(60, reward))
    return trajectory_create_from_upload(
        project=project, fileobj=__import__("io").BytesIO(to_npz_bytes(arrays)), training_step=step,
        policy_name="ppo",
    )  # fmt: skip


def test_the_loop_page_shows_a_short_real_loop_and_warns_that_the_reward_may_be_exploited(
    celery_worker, live_server, page
):
    project = make_project(name="HalfCheetah: closed loop", overlap_fraction=0.0, honeypot_rate=0.0)
    with transaction.atomic():  # the first policies' rollouts, labelled before the agent trains
        trajs = [trajectory_rollout(project=project, policy=p, steps=150, seed=s) for p in ("random", "gait")
                 for s in range(2)]  # fmt: skip
        mark_clips_ready(trajs)
    make_oracle_preferences(project, 100)
    pairs_sample(project=project, n=20, rng=np.random.default_rng(0))
    oracle = synthetic_annotator_create(project=project, teacher="oracle")
    assert synthetic_label(synthetic=oracle, project=project, n=20) > 0  # through the judgement path
    uploads = [_upload(project, step, policy, reward, i) for i, (step, policy, reward) in enumerate(UPLOADS)]

    run = run_start(project=project, ensemble_size=2, hyperparameters={"max_epochs": 30, "patience": 8, "seed": 1})
    wait_until(lambda: RolloutScore.objects.filter(run=run).count() == len(uploads), timeout=300,
               what="the run to score the uploaded rollouts")  # fmt: skip
    wait_until(lambda: Clip.objects.filter(segment__trajectory__in=uploads, status="ready").count() == 12,
               timeout=300, what="the uploads' clips to render")  # fmt: skip
    run.refresh_from_db()
    assert run.status == RewardModelRun.Status.SUCCEEDED

    make_user("pm", role=PROJECT_MANAGER, is_staff=True)
    login(page, live_server, "pm", "test-pass-123")
    page.goto(f"{live_server.url}/projects/{project.pk}/")
    page.get_by_role("link", name="Loop").first.click()
    page.wait_for_url(f"**/projects/{project.pk}/loop/")
    assert page.locator("h1").inner_text().startswith("Loop")
    assert page.locator("[data-count=rollouts]").inner_text() == "6"
    for chart in ("labels", "versions", "learned_by_step", "true_by_step", "true_by_labels"):
        assert page.locator(f"[data-chart={chart}] svg path.series").count() >= 1, chart
    assert page.locator("[data-chart=true_by_step] svg circle").count() >= 6  # one point per training step
    assert f"run {run.pk}" in page.locator("[data-versions]").inner_text()
    warning = page.locator("[data-exploit-warning]")
    assert warning.is_visible()
    assert "may be exploiting the reward" in warning.inner_text()
    assert "true return fell" in warning.inner_text()
    # The newest rollouts play: six clips, training step 6000 first, their videos load.
    clips = page.locator("[data-newest-clips] video")
    assert clips.count() == 6
    assert "training step 6000" in page.locator("[data-newest-clips] figcaption").first.inner_text()
    page.wait_for_function(
        "() => [...document.querySelectorAll('[data-newest-clips] video')].every(v => v.readyState >= 1)",
        timeout=30_000,
    )
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "loop_page.png"), full_page=True)
