"""The ML engineer's home page in Chromium: their project, the Loop link, the way into the API, nothing cut off."""

import os
from pathlib import Path

import pytest

from annotation.access.roles import ML_ENGINEER
from annotation.models import Membership

from e2e_helpers import login
from factories import make_project, make_user

pytestmark = pytest.mark.django_db(transaction=True)
ARTIFACTS = Path(os.environ.get("TEST_ARTIFACTS", Path(__file__).resolve().parents[2] / "test-artifacts"))


def test_the_ml_engineers_home_page_shows_their_project_and_how_to_start(live_server, page):
    project = make_project(name="Cheetah rewards")
    engineer = make_user("ml-page", role=ML_ENGINEER, open_tenancy=False)
    Membership.objects.create(project=project, user=engineer, role=Membership.Role.ML_ENGINEER)
    login(page, live_server, "ml-page", "test-pass-123")
    page.goto(f"{live_server.url}/")
    table = page.locator("[data-ml-projects]")
    assert table.get_by_text("Cheetah rewards").is_visible()
    page.get_by_role("link", name="Loop").click()
    page.wait_for_url(f"**/projects/{project.pk}/loop/")
    page.go_back()
    code = page.locator("pre code")
    assert "client.export_dataset" in code.inner_text()
    # The snippet fits the page: no sideways scrolling at a laptop's width.
    assert page.evaluate("document.documentElement.scrollWidth <= document.documentElement.clientWidth")
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "ml_home.png"), full_page=True)
