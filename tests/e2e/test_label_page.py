"""The label page tells the annotator the task, how far they are, and goes on by itself when new work arrives."""

import numpy as np
import pytest

from annotation.access.roles import ANNOTATOR
from annotation.labeling.pairs import pairs_sample
from annotation.models import Membership

from e2e_helpers import login, project_with_rendered_pairs
from factories import make_qualified, make_user

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.browser, pytest.mark.worker, pytest.mark.slow]

INSTRUCTIONS = "You will see two clips.\n\n**Pick the clip where the cheetah runs forward faster.**\n\nMore rules."


def test_the_criterion_and_the_counts_are_shown_survive_a_reload_and_new_work_resumes_by_itself(
    celery_worker, live_server, page
):
    project = project_with_rendered_pairs(
        "Label page project", 1, votes_per_pair=1, max_votes_per_pair=1, overlap_fraction=0, instructions=INSTRUCTIONS
    )
    user = make_user("labeler", role=ANNOTATOR)
    make_qualified(user, project)
    login(page, live_server, "labeler", "test-pass-123")

    page.goto(f"{live_server.url}/projects/{project.pk}/label/")
    page.wait_for_selector("[data-pair-player][data-state=ready]", timeout=30_000)
    # The task is on screen without opening the instructions.
    assert page.inner_text("[data-criterion]") == "Task: Pick the clip where the cheetah runs forward faster."
    assert page.inner_text("[data-open-count]") == "1"
    page.keyboard.press("ArrowLeft")
    page.wait_for_selector("[data-pair-player][data-state=empty]", timeout=15_000)
    assert "All caught up" in page.inner_text("[data-notice]")
    assert "checks for new pairs by itself" in page.inner_text("[data-notice]")

    # A reload keeps the count: it is the server's, not the page's.
    page.wait_for_function("() => document.querySelector('[data-answer-count]').textContent === '1'")
    page.reload()
    page.wait_for_selector("[data-pair-player][data-state=empty]", timeout=15_000)
    assert page.inner_text("[data-answer-count]") == "1"
    assert page.inner_text("[data-open-count]") == "0"

    # New work arrives while "All caught up" is on screen: the page picks it up with no click.
    pairs_sample(project=project, n=1, rng=np.random.default_rng(5))
    page.wait_for_selector("[data-pair-player][data-state=ready]", timeout=20_000)
    assert page.locator("[data-notice]").is_hidden()


def test_a_removed_annotator_is_told_what_happened_and_what_to_do(live_server, page):
    from factories import make_project

    project = make_project(name="Removed project")
    user = make_user("gone", role=ANNOTATOR)
    membership = make_qualified(user, project)
    membership.status = Membership.Status.REMOVED
    membership.status_reason = "too many wrong honeypots"
    membership.save()
    login(page, live_server, "gone", "test-pass-123")

    response = page.goto(f"{live_server.url}/projects/{project.pk}/label/")
    assert response.status == 403
    text = page.inner_text("[data-notice]")
    assert "You were removed from Removed project" in text
    assert "too many wrong honeypots" in text
    assert "ask the project manager" in text
