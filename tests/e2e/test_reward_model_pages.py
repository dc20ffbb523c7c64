"""A PM trains a reward model from the runs page in real Chromium and watches it to the end; screenshots for review."""

import os
import re
from pathlib import Path

import pytest
from django.db import transaction

from annotation.access.roles import PROJECT_MANAGER
from annotation.labeling.pairs import pairs_sample
from annotation.media.trajectories import trajectory_rollout
from reward_models.models import RewardModelRun
from reward_models.services.synthetic import synthetic_annotator_create, synthetic_label

from e2e_helpers import login
from factories import make_oracle_preferences, make_project, make_user, mark_clips_ready, wait_until

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.browser, pytest.mark.worker, pytest.mark.slow]

ARTIFACTS = Path(os.environ.get("TEST_ARTIFACTS", Path(__file__).resolve().parents[2] / "test-artifacts"))


def test_pm_starts_a_run_watches_it_train_and_sees_the_result(celery_worker, live_server, page):
    import numpy as np

    project = make_project(name="HalfCheetah: run forward smoothly")
    with transaction.atomic():
        trajs = [
            trajectory_rollout(project=project, policy=policy, steps=150, seed=seed)
            for policy in ("random", "gait")
            for seed in range(3)
        ]
        mark_clips_ready(trajs)
    make_oracle_preferences(project, 110)
    pairs_sample(project=project, n=40, rng=np.random.default_rng(0))
    for teacher, params in (("oracle", None), ("mistake", {"eps": 0.3})):
        synthetic = synthetic_annotator_create(project=project, teacher=teacher, params=params)
        synthetic_label(synthetic=synthetic, project=project, n=25)
    make_user("pm", role=PROJECT_MANAGER, is_staff=True)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)

    login(page, live_server, "pm", "test-pass-123")
    page.goto(f"{live_server.url}/projects/{project.pk}/")
    page.get_by_role("link", name="Reward models").first.click()
    page.wait_for_url(f"**/projects/{project.pk}/runs/")
    assert page.locator("h1").inner_text().startswith("Reward models")
    assert page.locator("tr[data-synthetic]").count() == 2
    page.screenshot(path=str(ARTIFACTS / "runs_empty.png"), full_page=True)

    def start(max_epochs: str, patience: str) -> RewardModelRun:
        form = page.locator("#start form")
        form.locator("input[name=ensemble_size]").fill("3")
        form.locator("input[name=max_epochs]").fill(max_epochs)
        form.locator("input[name=patience]").fill(patience)
        with page.expect_navigation():
            form.get_by_role("button", name="Start training").click()
        run = RewardModelRun.objects.filter(project=project).order_by("-pk").first()
        assert page.url.endswith(f"/runs/{run.pk}/")
        assert "queued on the train workers" in page.locator(".messages").inner_text()
        return run

    # A long run to watch: the page refreshes itself until it shows a few epochs and both charts.
    long = start("5000", "5000")
    page.wait_for_function(
        "() => /Epoch ([3-9]|\\d\\d+) of at most 5000/.test(document.body.innerText)"
        " && document.querySelectorAll('[data-chart] svg path.series').length >= 4",
        timeout=120_000,
        polling=500,
    )
    page.screenshot(path=str(ARTIFACTS / "run_training.png"), full_page=True)
    bar = page.locator(".run-status .progress .bar").first
    assert re.search(r"width: \d+%", bar.get_attribute("style"))
    with page.expect_navigation():
        page.get_by_role("button", name="Cancel run").click()
    assert "will stop at the end of its current epoch" in page.locator(".messages").inner_text()
    page.wait_for_function("() => document.body.innerText.includes('Cancelled after')", timeout=60_000, polling=500)
    long.refresh_from_db()
    assert long.status == "cancelled"
    page.screenshot(path=str(ARTIFACTS / "run_cancelled.png"))

    # A run to the end.
    page.goto(f"{live_server.url}/projects/{project.pk}/runs/")
    run = start("60", "10")

    def finished():
        run.refresh_from_db()
        return run.finished

    wait_until(finished, timeout=300, what="the run to finish")
    assert run.status == "succeeded", run.error
    page.wait_for_selector("[data-chart=traces] svg", timeout=30_000)  # the next refresh shows the result
    assert page.locator("[data-stat=accuracy] .value").inner_text() == f"{run.metrics['eval/accuracy']:.3f}"
    for chart in ("loss", "accuracy", "traces"):
        box = page.locator(f"[data-chart={chart}] svg").bounding_box()
        assert box["width"] > 300 and box["height"] > 120, chart
        assert page.locator(f"[data-chart={chart}] svg path.series").count() >= 2, chart
    assert page.locator("meta[http-equiv=refresh]").count() == 0
    refit = run.metrics["train/refit_epochs"]  # a small project: refit on every pair after early stopping
    assert f"refit {refit} on all pairs" in page.locator(".run-stats").inner_text()
    page.screenshot(path=str(ARTIFACTS / "run_done.png"), full_page=True)
    with page.expect_download() as download:
        page.locator("[data-bundle]").click()
    assert download.value.suggested_filename == f"clipwise-run-{run.pk}.zip"

    page.goto(f"{live_server.url}/projects/{project.pk}/runs/")
    row = page.locator(f"tr[data-run='{run.pk}']")
    assert "Succeeded" in row.inner_text() and "usable" in row.inner_text()
    page.screenshot(path=str(ARTIFACTS / "runs_list.png"), full_page=True)
