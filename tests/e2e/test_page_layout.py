"""The label page, the dashboard and the runs page at 1366x768 and 1920x1080: nothing needs a sideways scroll.

With CLIPWISE_SCREENSHOTS=docs/screenshots the test also (re)writes the PNGs the README shows;
otherwise they go to test-artifacts/.
"""

import os
from pathlib import Path

import numpy as np
import pytest
from quality_fixtures import build_quality_project

from annotation.access.roles import ANNOTATOR
from annotation.labeling.pairs import pairs_sample
from frontend.demo import DEMO_INSTRUCTIONS
from reward_models.models import RewardModelRun, SyntheticAnnotator

from e2e_helpers import login, project_with_rendered_pairs
from factories import make_qualified, make_user

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.browser, pytest.mark.worker, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
SHOTS = Path(os.environ.get("CLIPWISE_SCREENSHOTS") or ROOT / "test-artifacts" / "screenshots")
SIZES = [(1366, 768), (1920, 1080)]

NO_SIDEWAYS_SCROLL = """() => {
  const doc = document.documentElement;
  const wide = [...document.querySelectorAll('.table-wrap')].filter((w) => w.scrollWidth > w.clientWidth + 1);
  return { page: doc.scrollWidth - doc.clientWidth, tables: wide.length };
}"""


def _shot(page, name: str, width: int, height: int) -> None:
    SHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str((SHOTS if SHOTS.is_absolute() else ROOT / SHOTS) / f"{name}-{width}x{height}.png"))


def test_the_main_pages_fit_1366_and_1920_pixels_without_a_sideways_scroll(browser, celery_worker, live_server):
    labeled = project_with_rendered_pairs(
        "HalfCheetah: run forward", 4, instructions=DEMO_INSTRUCTIONS, votes_per_pair=1, max_votes_per_pair=1
    )
    annotator = make_user("sam", role=ANNOTATOR)
    make_qualified(annotator, labeled)
    pairs_sample(project=labeled, n=2, rng=np.random.default_rng(9))

    specs = [
        {"username": "ada.lovelace", "accuracy": 0.95},
        {"username": "bo", "accuracy": 0.9},
        {"username": "cy", "accuracy": 0.92},
        {"username": "dee", "accuracy": 0.85},
        {"username": "eli", "accuracy": 0.9, "left_bias": 0.5},
        {"username": "fay", "accuracy": None, "decision_ms": lambda rng: int(rng.integers(300, 1200))},
    ]
    qp = build_quality_project(
        seed=3, n_pairs=90, specs=specs, n_segments=40, spread_days=6, pm_username="pm",
        project_fields={"name": "Quality project", "alpha_target": 0.7, "overlap_votes": 5, "overlap_fraction": 0.2,
                        "price_per_comparison": "0.05"},
    )  # fmt: skip
    bot = qp.annotators[1].user
    SyntheticAnnotator.objects.create(
        user=bot, teacher=SyntheticAnnotator.Teacher.MISTAKE, params={"eps": 0.1}, labels_given=0,
        labels_requested=0, note="Gave 0 of 100 labels. The labeling task crashed: RuntimeError: EGL context lost",
    )  # fmt: skip
    RewardModelRun.objects.create(
        project=qp.project, status="succeeded", epoch=20, max_epochs=20, metrics={"eval/accuracy": 0.874},
        history=[{"epoch": e, "train/loss": 0.7 - e / 40} for e in range(1, 21)],
    )  # fmt: skip

    for width, height in SIZES:
        context = browser.new_context(viewport={"width": width, "height": height})
        page = context.new_page()
        login(page, live_server, "sam", "test-pass-123")
        page.goto(f"{live_server.url}/projects/{labeled.pk}/label/")
        page.wait_for_selector("[data-pair-player][data-state=ready]", timeout=30_000)
        page.wait_for_timeout(600)  # a few frames in
        assert page.evaluate(NO_SIDEWAYS_SCROLL) == {"page": 0, "tables": 0}
        assert "forward" in page.inner_text("[data-criterion]")
        _shot(page, "label", width, height)
        context.close()

        context = browser.new_context(viewport={"width": width, "height": height})
        page = context.new_page()
        login(page, live_server, "pm", "test-pass-123")
        page.goto(f"{live_server.url}/projects/{qp.project.pk}/dashboard/")
        assert page.evaluate(NO_SIDEWAYS_SCROLL) == {"page": 0, "tables": 0}, f"dashboard at {width}"
        # Every annotator row's actions are on screen, not cut off to the right.
        for box in page.locator("[data-actions] summary").evaluate_all(
            "els => els.map(e => e.getBoundingClientRect().right)"
        ):
            assert box <= width
        _shot(page, "dashboard", width, height)
        page.locator("#annotators").scroll_into_view_if_needed()
        _shot(page, "dashboard-annotators", width, height)
        page.goto(f"{live_server.url}/projects/{qp.project.pk}/runs/")
        assert page.evaluate(NO_SIDEWAYS_SCROLL) == {"page": 0, "tables": 0}, f"runs at {width}"
        crashed = page.locator(f"[data-synthetic='{bot.synthetic.pk}']")
        assert "crashed" in crashed.locator("[data-synthetic-note]").inner_text()
        assert crashed.locator("[data-synthetic-bar]").get_attribute("style") == "width: 0%"
        assert crashed.locator("button[data-retry]").inner_text() == "Retry"
        _shot(page, "runs", width, height)
        page.locator("#synthetic").scroll_into_view_if_needed()
        _shot(page, "runs-synthetic", width, height)
        context.close()
