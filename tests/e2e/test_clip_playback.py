"""A PM opens a project in real Chromium and its rendered clips play."""

import os
from pathlib import Path

import pytest

from annotation.access.roles import PROJECT_MANAGER
from annotation.media.trajectories import trajectory_rollout
from annotation.models import Clip

from e2e_helpers import login
from factories import make_project, make_user, wait_until

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.browser, pytest.mark.worker, pytest.mark.slow]

ARTIFACTS = Path(os.environ.get("TEST_ARTIFACTS", Path(__file__).resolve().parents[2] / "test-artifacts"))


def test_project_page_plays_a_rendered_clip(celery_worker, live_server, page):
    project = make_project(name="Playback project")
    trajectory_rollout(project=project, policy="gait", steps=90, seed=0)
    wait_until(
        lambda: Clip.objects.filter(segment__project=project, status=Clip.Status.READY).count() == 3,
        timeout=120,
        what="3 clips rendered",
    )
    make_user("pm1", role=PROJECT_MANAGER, is_staff=True)
    login(page, live_server, "pm1", "test-pass-123")
    page.goto(f"{live_server.url}/projects/{project.pk}/")
    assert page.locator("[data-count=ready]").inner_text() == "3"
    video = page.locator("video").first
    video.evaluate("v => { v.preload = 'auto'; v.load(); v.play(); }")
    page.wait_for_function("() => document.querySelector('video').readyState === 4", timeout=20_000)
    width = video.evaluate("v => v.videoWidth")
    assert width == project.render_width == 384  # rendered at the project's size (default 384)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "project_detail.png"), full_page=True)
