"""A project manager sets the project's quotas in real Chromium, and an upload over one is refused beside the file."""

import os
from pathlib import Path

import pytest

from annotation.access.roles import PROJECT_MANAGER
from annotation.models import Trajectory

from e2e_helpers import login
from factories import make_project, make_user, npz_bytes, trajectory_arrays

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.browser, pytest.mark.slow]

SCREENSHOTS = Path(os.environ.get("SCREENSHOTS", Path(__file__).resolve().parents[2] / "test-artifacts"))


def shot(page, name: str, selector: str | None = None) -> None:
    """A 1366x768 screenshot of the page (scrolled to selector) as the PM sees it."""
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    page.set_viewport_size({"width": 1366, "height": 768})
    if selector:
        page.locator(selector).scroll_into_view_if_needed()
    page.screenshot(path=str(SCREENSHOTS / f"{name}.png"))


def test_a_pm_lowers_a_quota_and_an_upload_over_it_is_refused_with_the_limit(live_server, page, tmp_path):
    project = make_project(name="Cheetah quotas")
    make_user("pm", role=PROJECT_MANAGER)
    login(page, live_server, "pm", "test-pass-123")

    page.goto(f"{live_server.url}/projects/{project.pk}/settings/")
    quotas = page.locator("fieldset:has(legend:has-text('Quotas'))")
    assert quotas.locator("[name=max_segments_per_upload]").input_value() == "200"
    page.fill("[name=max_segments_per_upload]", "0")
    with page.expect_navigation():
        page.click("button:has-text('Save settings')")
    assert (
        "greater than or equal to 1" in page.locator("[data-field=max_segments_per_upload] .field-error").inner_text()
    )
    page.fill("[name=max_segments_per_upload]", "2")
    with page.expect_navigation():
        page.click("button:has-text('Save settings')")
    assert "Settings saved" in page.locator(".messages").inner_text()
    shot(page, "pm_project_quotas", "fieldset:has(legend:has-text('Quotas'))")
    project.refresh_from_db()
    assert project.max_segments_per_upload == 2

    page.goto(f"{live_server.url}/projects/{project.pk}/upload/")
    limits = page.locator("[data-upload-limits]").inner_text()
    assert "2 segments (3 s) per upload" in limits and "holds 0 of 20,000 segments" in limits
    too_long = tmp_path / "three-segments.npz"
    too_long.write_bytes(npz_bytes(**trajectory_arrays("HalfCheetah-v5", 90, seed=1)))
    page.set_input_files("[name=file]", str(too_long))
    page.click("button:has-text('Upload')")
    error = page.locator("[data-error-for=file]")
    error.wait_for(state="visible")
    assert "3 segments" in error.inner_text() and "at most 2 per upload" in error.inner_text()
    assert "max_segments_per_upload" in error.inner_text()
    assert page.locator("[data-upload-label]").inner_text() == "refused"
    shot(page, "pm_upload_quota_refused")
    assert not Trajectory.objects.filter(project=project).exists()
