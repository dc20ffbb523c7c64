"""Where a project requires watching, the label page takes an answer only once both clips have played through."""

import os
from pathlib import Path

import pytest

from annotation.access.roles import ANNOTATOR
from annotation.models import Judgement

from e2e_helpers import login, project_with_rendered_pairs
from factories import make_qualified, make_user, wait_until

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.browser, pytest.mark.worker, pytest.mark.slow]

ARTIFACTS = Path(os.environ.get("TEST_ARTIFACTS", Path(__file__).resolve().parents[2] / "test-artifacts"))

#: Records, in the page itself, the first moment the pair player took each state: the clips start
#: playing as it turns "watching", and it turns "ready" once both played through. Installed before the
#: page loads, so a slow test process cannot start the timer late.
TIMING_JS = """
window.__watch = {};
new MutationObserver((records) => {
  for (const r of records) {
    const state = r.target.dataset.state;
    if (r.target.matches('[data-pair-player]') && !(state in window.__watch)) window.__watch[state] = performance.now();
  }
}).observe(document, {subtree: true, attributes: true, attributeFilter: ['data-state']});
"""


def test_the_answer_keys_work_only_after_both_clips_have_played_through_once(celery_worker, live_server, page):
    project = project_with_rendered_pairs("Watching project", 2, require_watching=True, votes_per_pair=1)
    user = make_user("watcher", role=ANNOTATOR)
    make_qualified(user, project)
    login(page, live_server, "watcher", "test-pass-123")

    page.add_init_script(TIMING_JS)
    page.goto(f"{live_server.url}/projects/{project.pk}/label/")
    page.wait_for_selector("[data-pair-player][data-state=watching]", timeout=30_000)
    assert page.inner_text("[data-stage-status]") == "Watch both clips to answer"
    assert page.locator("[data-answer]:not([disabled])").count() == 0
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "label_watching.png"))
    page.keyboard.press("ArrowLeft")  # too early: the page ignores it
    assert page.inner_text("[data-answer-count]") == "0"

    page.wait_for_selector("[data-pair-player][data-state=ready]", timeout=15_000)
    assert page.get_attribute("[data-pair-player]", "data-watched") == "true"
    duration_s = page.evaluate("() => document.querySelector('[data-pair-player]').pairPlayer.left.duration")
    waited = page.evaluate("() => window.__watch.ready - window.__watch.watching")
    # The clips played through once from the moment they were on screen (a frame's slack for the clocks).
    assert waited >= duration_s * 1000 - 100, (waited, duration_s)
    page.screenshot(path=str(ARTIFACTS / "label_watched.png"))
    page.keyboard.press("ArrowLeft")
    wait_until(lambda: Judgement.objects.filter(annotator=user).count() == 1, timeout=15, what="the answer stored")
    assert page.inner_text("[data-answer-count]") == "1"
    assert not page.locator(".toast-error").count(), "the server refused the answer"
