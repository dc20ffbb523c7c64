"""A PM opens a seeded project's dashboard in real Chromium: the figures are there and the charts drew."""

import os
from pathlib import Path

import krippendorff
import numpy as np
import pytest
from quality_fixtures import build_quality_project

from annotation.models import Judgement, Membership, Pair
from annotation.quality.snapshot import quality_snapshot_refresh

from e2e_helpers import login
from factories import quality_computed

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.browser, pytest.mark.slow]

ARTIFACTS = Path(os.environ.get("TEST_ARTIFACTS", Path(__file__).resolve().parents[2] / "test-artifacts"))

SPECS = [
    {"username": "ada", "accuracy": 0.95},
    {"username": "bo", "accuracy": 0.9},
    {"username": "cy", "accuracy": 0.92},
    {"username": "dee", "accuracy": 0.85},
    {"username": "eli", "accuracy": 0.9, "left_bias": 0.5},
    {"username": "fay", "accuracy": None, "decision_ms": lambda rng: int(rng.integers(300, 1200))},
]


def test_dashboard_shows_the_figures_and_draws_the_charts(live_server, page):
    qp = build_quality_project(
        seed=3, n_pairs=90, specs=SPECS, n_segments=40, spread_days=6, pm_username="pm",
        project_fields={"name": "HalfCheetah: run forward", "alpha_target": 0.7, "overlap_votes": 5, "overlap_fraction": 0.2},
    )  # fmt: skip
    qp.pm.is_staff = True
    qp.pm.save()
    n_judgements = Judgement.objects.filter(pair__project=qp.project).count()

    login(page, live_server, "pm", "test-pass-123")
    page.goto(f"{live_server.url}/projects/{qp.project.pk}/dashboard/")
    assert page.locator("h1").inner_text().startswith("Dashboard")
    # The page never computes the figures: it says they are coming, and reloads itself once the
    # quality worker has stored them (done here as the worker does it).
    assert page.locator("[data-snapshot-status=pending]").is_visible()
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "dashboard_pending.png"))
    assert f"{n_judgements:,} judgements so far" in page.locator(".dash-asof").inner_text()
    with page.expect_navigation(timeout=15_000):
        quality_computed(qp.project)
    assert page.locator("[data-snapshot-status=pending]").count() == 0
    assert page.locator("[data-stat=judgements] .value").inner_text().replace(",", "") == str(n_judgements)
    # Alpha as shown equals the package's value on the coders x overlap-pairs matrix built here.
    overlap = Judgement.objects.filter(pair__project=qp.project, pair__kind="overlap").exclude(choice="cant_tell")
    coders = sorted({j.annotator_id for j in overlap})
    units = sorted({j.pair_id for j in overlap})
    matrix = np.full((len(coders), len(units)), np.nan)
    for j in overlap:
        matrix[coders.index(j.annotator_id), units.index(j.pair_id)] = {"a": 1, "b": 2, "equal": 3}[j.choice]
    alpha = krippendorff.alpha(reliability_data=matrix, level_of_measurement="nominal")
    assert page.locator("[data-stat=alpha] .value").inner_text() == f"{alpha:.3f}"
    complete = Pair.objects.filter(project=qp.project, state="complete").exclude(kind="gold").count()
    assert page.locator("[data-stat=pairs] .value").inner_text().startswith(str(complete))
    # Every chart drew marks: lines or points for alpha, bars for throughput and answers, dots for annotators.
    for name, selector, at_least in (
        ("alpha_block", "path.series, circle", 2),
        ("alpha_day", "path.series, circle", 2),
        ("throughput", "rect.bar", 3),
        ("choices", "rect.bar", 4),
        ("annotators", "circle.dot", len(SPECS)),
    ):
        svg = page.locator(f"[data-chart={name}] svg")
        assert svg.count() >= 1, name
        assert svg.first.locator(selector).count() >= at_least, name
        box = svg.first.bounding_box()
        assert box["width"] > 200 and box["height"] > 80, name
    assert page.locator("[data-chart=alpha_block] path.target").count() == 1
    # The random annotator is flagged, and the table has a row per annotator.
    assert page.locator("tr[data-annotator]").count() == len(SPECS)
    fay = page.locator("tr[data-annotator=fay]")
    assert fay.locator(".flag").count() >= 2
    assert "low agreement" in fay.locator("[data-col=flags]").inner_text()
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "dashboard_full.png"), full_page=True)
    page.screenshot(path=str(ARTIFACTS / "dashboard_top.png"))
    # A newer snapshot while the PM reads: the page says so and offers a reload, rather than jumping.
    assert page.locator(".dash-newer").is_hidden()
    quality_snapshot_refresh(project=qp.project, force=True)
    page.locator(".dash-newer").wait_for(state="visible", timeout=20_000)
    assert "Newer figures are ready" in page.locator(".dash-newer").inner_text()

    # Pause the random annotator from the dashboard: a real POST with the page's CSRF token.
    fay.locator("[data-actions] summary").click()  # the row's compact actions menu
    fay.locator("button[value=pause]").click()
    page.wait_for_load_state()
    assert Membership.objects.get(project=qp.project, user__username="fay").status == Membership.Status.PAUSED
    assert "fay paused" in page.locator(".messages").inner_text()
    page.locator("#annotators").scroll_into_view_if_needed()
    page.screenshot(path=str(ARTIFACTS / "dashboard_annotators.png"))
