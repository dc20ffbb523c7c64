"""In a real browser the label page plays its clips, and the same clip URLs play for nobody else."""

import os
from pathlib import Path

import pytest

from annotation.access.roles import ANNOTATOR

from e2e_helpers import login, project_with_rendered_pairs
from factories import make_qualified, make_user

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.browser, pytest.mark.worker, pytest.mark.slow]

ARTIFACTS = Path(os.environ.get("TEST_ARTIFACTS", Path(__file__).resolve().parents[2] / "test-artifacts"))

#: Plays a URL in a fresh <video> and says whether it could: "played" or the media error.
PLAY_JS = """async (src) => {
  const v = document.createElement('video');
  v.muted = true; v.src = src; document.body.append(v);
  return await new Promise((res) => {
    v.addEventListener('error', () => res('error ' + (v.error && v.error.code)));
    v.addEventListener('timeupdate', () => { if (v.currentTime > 0.2) res('played'); });
    v.play().catch(() => {});
    setTimeout(() => res('timeout'), 10000);
  });
}"""


def test_the_label_page_plays_its_clips_and_their_urls_play_for_no_one_else(celery_worker, live_server, browser, page):
    project = project_with_rendered_pairs("Access project", 2)
    for name in ("holder", "other"):
        make_qualified(make_user(name, role=ANNOTATOR), project)

    login(page, live_server, "holder", "test-pass-123")
    page.goto(f"{live_server.url}/projects/{project.pk}/label/")
    page.wait_for_selector("[data-pair-player][data-state=ready]", timeout=30_000)
    srcs = page.locator("[data-pair-player] video").evaluate_all("vs => vs.map(v => v.currentSrc)")
    assert len(srcs) == 2 and all("/m/" in s for s in srcs), srcs
    page.wait_for_function(
        "() => [...document.querySelectorAll('[data-pair-player] video')].every(v => v.currentTime > 0.3)",
        timeout=10_000,
    )
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "media_access_label.png"))
    assert page.evaluate(PLAY_JS, srcs[0]) == "played"

    # Another annotator, signed in in another browser, cannot play them; nor can a visitor.
    for who in ("other", None):
        context = browser.new_context()
        other = context.new_page()
        if who:
            login(other, live_server, who, "test-pass-123")
        else:
            other.goto(f"{live_server.url}/accounts/login/")
        for src in srcs:
            assert other.request.get(src).status == 404
            assert other.evaluate(PLAY_JS, src).startswith("error"), f"{who or 'a visitor'} played {src}"
        context.close()
