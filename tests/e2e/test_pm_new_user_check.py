"""The new-user check: a PM creates a project, uploads trajectories, invites an annotator, who qualifies and labels; the PM reviews and exports.

Everything a person does happens in real Chromium. The gold pairs and the pairs to label are made here
through their services: their PM page (the gold pool) is another issue's part.
"""

import io
import itertools
import json
import os
import zipfile
from pathlib import Path

import numpy as np
import pytest

from annotation.access.roles import PROJECT_MANAGER
from annotation.labeling.pairs import pairs_sample
from annotation.models import Clip, Judgement, Membership, Pair, Preference, Project, Segment, Trajectory
from qualification.models import QualificationItem
from qualification.services import gold_pair_create, gold_pool_settings_set

from e2e_helpers import login
from factories import make_project, make_user, npz_bytes, trajectory_arrays, wait_until

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.browser, pytest.mark.worker, pytest.mark.slow]

SCREENSHOTS = Path(os.environ.get("SCREENSHOTS", Path(__file__).resolve().parents[2] / "test-artifacts"))
KEY = {"left": "ArrowLeft", "right": "ArrowRight", "equal": "ArrowDown"}


def shot(page, name: str) -> None:
    """A 1366x768 screenshot of the page as it is now."""
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    page.set_viewport_size({"width": 1366, "height": 768})
    page.screenshot(path=str(SCREENSHOTS / f"{name}.png"))


def _gold_and_pairs(project: Project) -> None:
    """Gold pairs between the uploaded segments (the test's answers are known) and 4 pairs to label."""
    segments = list(Segment.objects.filter(project=project).order_by("pk"))
    gold_pool_settings_set(project=project, gold_clip_reuse=len(segments))  # few uploaded clips: a test, not a pool
    for k, (a, b) in enumerate(itertools.combinations(segments, 2)):
        gold_pair_create(
            project=project, segment_a=a, segment_b=b, correct="a" if k % 2 else "b", explanation=f"Gold {k}."
        )
    pairs_sample(project=project, n=4, rng=np.random.default_rng(3))


def _take_test(page, project: Project) -> None:
    """Start the qualification test from the work page and answer every item right, by keyboard."""
    with page.expect_navigation():
        page.click("button:has-text('Start the test')")
    page.wait_for_selector("[data-step=start]:not([hidden])")
    page.keyboard.press("Enter")
    while True:
        page.wait_for_selector("[data-pair-player][data-state=ready], [data-step=done]:not([hidden])", timeout=30_000)
        if page.locator("[data-step=done]:not([hidden])").count():
            break
        token = page.get_attribute("[data-pair-player]", "data-item")
        item = QualificationItem.objects.select_related("gold").get(token=token)
        correct = item.gold.correct
        screen = "left" if (correct == "a") == item.left_is_a else "right"
        page.keyboard.press(KEY[screen])
        page.wait_for_function(
            "([t]) => document.querySelector('[data-pair-player]').dataset.item !== t"
            " || !document.querySelector('[data-step=done]').hidden",
            arg=[token],
        )
    page.wait_for_selector("[data-submit]:not([disabled])", timeout=10_000)
    with page.expect_navigation():
        page.click("[data-submit]")
    assert page.get_attribute("[data-result]", "data-result") == "passed"


def test_a_pm_sets_up_a_second_project_an_invited_annotator_labels_it_and_the_pm_exports_the_labels(
    celery_worker, live_server, page, browser, tmp_path
):
    make_project(name="HalfCheetah: run forward smoothly")  # the demo's project is there already
    make_user("pm", role=PROJECT_MANAGER)
    login(page, live_server, "pm", "test-pass-123")
    assert "HalfCheetah: run forward smoothly" in page.inner_text("main")

    # 1. A second project, from the projects page.
    with page.expect_navigation():
        page.click("a:has-text('New project')")
    page.fill("[name=name]", "Second project")
    page.fill("[name=criterion]", "runs forward faster")
    page.fill("[name=instructions]", "Pick the clip where the cheetah runs **forward**.")
    page.fill("[name=votes_per_pair]", "1")
    page.fill("[name=overlap_fraction]", "0")
    page.fill("[name=honeypot_rate]", "0")
    page.fill("[name=qualification_size]", "4")
    page.fill("[name=qualification_cooldown_minutes]", "0")
    page.fill("[name=price_per_comparison]", "0.05")
    with page.expect_navigation():
        page.click("button:has-text('Create the project')")
    project = Project.objects.get(name="Second project")

    # 2. Two trajectories through the upload page: upload progress, then the new clips render.
    with page.expect_navigation():
        page.click(".pm-nav a:has-text('Upload')")
    for seed in (0, 1):
        path = tmp_path / f"run{seed}.npz"
        path.write_bytes(npz_bytes(**trajectory_arrays("HalfCheetah-v5", 60, seed=seed)))
        page.set_input_files("[name=file]", str(path))
        page.fill("[name=policy_name]", f"ppo-{seed}")
        page.click("button:has-text('Upload')")
        page.wait_for_selector("[data-upload-label]:has-text('done')", timeout=30_000)
        assert page.locator("[data-upload-bar]").get_attribute("style") == "width: 100%;"
        assert "2 segments" in page.inner_text("[data-upload-message]")
        page.wait_for_selector("[data-render-label]:has-text('2 of 2 clips ready')", timeout=240_000)
        # The list below shows the new trajectory with its clips ready, without a reload.
        newest = Trajectory.objects.filter(project=project).latest("pk")
        page.wait_for_selector(
            f"[data-recent-trajectories] tr[data-trajectory='{newest.pk}'] [data-col=clips]:has-text('2 of 2')",
            timeout=10_000,
        )
        assert page.locator("[data-recent-trajectories] tr[data-trajectory]").count() == seed + 1
    shot(page, "pm_upload")
    # A file that is not a trajectory is refused beside the file input.
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not an npz")
    page.set_input_files("[name=file]", str(bad))
    page.click("button:has-text('Upload')")
    page.wait_for_selector("[data-error-for=file]:not([hidden])")
    assert Clip.objects.filter(segment__project=project, status=Clip.Status.READY).count() == 4
    _gold_and_pairs(project)

    # 3. A sign-up link, copied from the invitations page.
    with page.expect_navigation():
        page.click(".pm-nav a:has-text('Invitations')")
    page.fill("[name=max_uses]", "5")
    with page.expect_navigation():
        page.click("button:has-text('Make the link')")
    link = page.locator("[data-link]").first.input_value()
    assert link.startswith(live_server.url + "/join/")

    # 4. The annotator joins, qualifies and labels every pair, in their own browser.
    context = browser.new_context(viewport={"width": 1280, "height": 900})
    annotator = context.new_page()
    annotator.goto(link)
    annotator.fill("input[name=username]", "newbie")
    annotator.fill("input[name=password]", "a-long-pass-phrase")
    annotator.fill("input[name=password2]", "a-long-pass-phrase")
    with annotator.expect_navigation():
        annotator.click("button[type=submit]")
    _take_test(annotator, project)
    annotator.goto(f"{live_server.url}/projects/{project.pk}/label/")
    for _ in range(4):
        annotator.wait_for_selector("[data-pair-player][data-state=ready]", timeout=30_000)
        token = annotator.get_attribute("[data-pair-player]", "data-assignment")
        annotator.keyboard.press("ArrowLeft")
        annotator.wait_for_function(
            "([t]) => { const p = document.querySelector('[data-pair-player]');"
            " return p.dataset.assignment !== t || p.dataset.state === 'empty'; }",
            arg=[token],
        )
    annotator.wait_for_selector("[data-pair-player][data-state=empty]", timeout=15_000)
    context.close()
    wait_until(
        lambda: Preference.objects.filter(pair__project=project).exclude(pair__kind=Pair.Kind.GOLD).count() == 4,
        timeout=30,
        what="4 preferences",
    )

    # 5. The PM opens the annotator's page from the dashboard: their work, with the clips to replay.
    page.goto(f"{live_server.url}/projects/{project.pk}/dashboard/")
    # The first figures come from the quality worker; the page reloads itself when they are stored.
    page.wait_for_selector("tr[data-annotator=newbie] a[data-annotator-page]", timeout=60_000)
    with page.expect_navigation():
        page.click("tr[data-annotator=newbie] a[data-annotator-page]")
    assert page.locator("[data-stat=judgements] .value").inner_text() == "4"
    assert page.locator("[data-stat=agreement] .value").inner_text() == "100%", "one vote per pair: it is the outcome"
    assert page.locator("[data-judgements] tr[data-judgement]").count() == 4
    assert page.locator("[data-chart=timeline] svg rect.bar").count() >= 1
    assert page.locator("[data-chart=decisions] svg rect.bar").count() >= 1
    page.locator("[data-judgement] button[data-replay]").first.click()
    page.wait_for_function(
        "() => { const vs = document.querySelectorAll('[data-replay-player] video');"
        " return vs.length === 2 && [...vs].every(v => v.readyState >= 3 && !v.paused); }",
        timeout=30_000,
    )
    shot(page, "pm_annotator")
    page.fill("#reason", "checking their answers")
    with page.expect_navigation():
        page.click("#standing button[value=pause]")
    assert page.locator("[data-member-status]").inner_text() == "Paused"
    assert "checking their answers" in page.inner_text("[data-status-reason]")
    assert Membership.objects.get(project=project, user__username="newbie").status == Membership.Status.PAUSED

    # 6. The PM exports the labels and downloads the file.
    with page.expect_navigation():
        page.click(".pm-nav a:has-text('Exports')")
    page.fill("[name=min_annotator_quality]", "2")
    with page.expect_navigation():
        page.click("button:has-text('Start the export')")
    assert "from 0 to 1" in page.inner_text("[role=alert]")
    page.fill("[name=min_annotator_quality]", "")
    with page.expect_navigation():
        page.click("button:has-text('Start the export')")
    page.wait_for_selector("[data-export] a[data-download]", timeout=120_000)  # the page reloads when it is built
    shot(page, "pm_exports")
    with page.expect_download() as info:
        page.click("[data-export] a[data-download]")
    download = info.value
    assert download.suggested_filename == f"clipwise-project-{project.pk}-v1.zip"
    with zipfile.ZipFile(io.BytesIO(Path(download.path()).read_bytes())) as zf:
        rows = [json.loads(line) for line in zf.read("preferences.jsonl").splitlines()]
    assert len(rows) == 4
    assert (
        Judgement.objects.filter(pair__project=project, annotator__username="newbie")
        .exclude(pair__kind=Pair.Kind.GOLD)
        .count()
        == 4
    )


#: Where the 1920x1080 screenshots of the PM pages go (copied into docs/screenshots/ by hand after a look).
SCREENSHOTS_WIDE = SCREENSHOTS / "pm-1920x1080"


def wide_shot(page, name: str, *, full_page: bool = False) -> None:
    """A 1920x1080 screenshot of the page as it is now."""
    SCREENSHOTS_WIDE.mkdir(parents=True, exist_ok=True)
    page.set_viewport_size({"width": 1920, "height": 1080})
    page.screenshot(path=str(SCREENSHOTS_WIDE / f"{name}-1920x1080.png"), full_page=full_page)


def _pool_rows(page, use: str) -> int:
    return page.locator(f"[data-gold-list={use}] tr[data-gold]").count()


def test_from_the_demo_database_a_pm_checks_the_gold_pools_adds_a_gold_pair_and_retires_one(
    celery_worker, live_server, page
):
    """`make demo`'s database (frontend.demo, as manage.py demo builds it, clips at 256 px): the PM's gold page."""
    from frontend.demo import DEMO_GOLD_PLAN, demo_project_build, demo_work_build
    from qualification.models import GoldPair
    from qualification.selectors import gold_clip_choices

    project = demo_project_build(log=lambda _: None, render_width=256, render_height=256)
    clips = Clip.objects.filter(segment__project=project)
    wait_until(
        lambda: not clips.exclude(status__in=[Clip.Status.READY, Clip.Status.FAILED]).exists(),
        timeout=900, interval=1.0, what="the demo's clips rendered",
    )  # fmt: skip
    demo_work_build(project=project, log=lambda _: None)
    qualification = sum(n for _, _, n, _ in DEMO_GOLD_PLAN[GoldPair.Use.QUALIFICATION])
    honeypots = sum(n for _, _, n, _ in DEMO_GOLD_PLAN[GoldPair.Use.HONEYPOT])
    make_user("pm", role=PROJECT_MANAGER)

    # From the projects page to the gold page, by the project's nav.
    login(page, live_server, "pm", "test-pass-123")
    with page.expect_navigation():
        page.locator(f"main a:has-text('{project.name}')").first.click()
    with page.expect_navigation():
        page.click(".pm-nav a:has-text('Gold pool')")
    assert page.locator(".pm-nav a[aria-current=page]").inner_text() == "Gold pool"
    # The demo's pools pass their own check, and each pair is listed in its pool.
    for use in ("qualification", "honeypot"):
        assert page.get_attribute(f"[data-pool-table] tr[data-pool={use}]", "data-pool-ok") == "yes", use
    assert (_pool_rows(page, "qualification"), _pool_rows(page, "honeypot")) == (qualification, honeypots)
    assert "No gold pair has been retired." in page.inner_text("[data-gold-list=retired]")

    # A new honeypot: a fast forward clip against a flailing one, watched side by side first.
    free = [clip for clip, _ in gold_clip_choices(project=project)[0] if clip.segment.true_return is not None]
    fast = max(free, key=lambda c: c.segment.true_return)  # the PM picks a clear winner and a clear loser
    flail = min(free, key=lambda c: c.segment.true_return)
    page.select_option("select[name=left]", str(flail.pk))
    page.select_option("select[name=right]", str(fast.pk))
    page.wait_for_function(
        "() => { const vs = document.querySelectorAll('[data-gold-player] video');"
        " return vs.length === 2 && [...vs].every(v => v.readyState >= 3 && !v.paused && v.currentTime > 0); }",
        timeout=30_000,
    )
    assert page.locator("[data-gold-player] video[data-side=left]").get_attribute("src").endswith(f"/{flail.pk}/video")
    page.check("input[name=better][value=right]")
    page.check("input[name=use][value=honeypot]")
    page.evaluate("() => document.querySelector('#new').scrollIntoView()")
    wide_shot(page, "pm-gold-new")
    # Without an explanation nothing is made, and the page says so beside the field, keeping the choices.
    with page.expect_navigation():
        page.click("button:has-text('Add the gold pair')")
    assert "one-line explanation" in page.locator("[data-field=explanation] .field-error").inner_text()
    assert page.input_value("select[name=left]") == str(flail.pk)
    assert page.is_checked("input[name=use][value=honeypot]")
    page.fill("input[name=explanation]", "The right clip runs forward with a steady gait; the left one does not.")
    with page.expect_navigation():
        page.click("button:has-text('Add the gold pair')")
    assert "is in the honeypot during work pool" in page.inner_text(".messages")
    made = GoldPair.objects.get(pair__segment_a=flail.segment, pair__segment_b=fast.segment)
    assert (made.use, made.correct) == ("honeypot", "b")
    row = page.locator(f"[data-gold-list=honeypot] tr[data-gold='{made.pk}']")
    assert row.locator("[data-col=answer]").inner_text() == "right"
    assert _pool_rows(page, "honeypot") == honeypots + 1
    assert page.locator(f"select[name=left] option[value='{flail.pk}']").count() == 0, "its clips are used up"
    wide_shot(page, "pm-gold-made")

    # The PM replays a test item, then retires it: the test pool is now one short of 20 x 2 and says so.
    first = page.locator("[data-gold-list=qualification] tr[data-gold]").first
    retired_id = int(first.get_attribute("data-gold"))
    first.locator("button[data-replay]").click()
    page.wait_for_function(
        "() => { const vs = document.querySelectorAll('[data-replay-player] video');"
        " return vs.length === 2 && [...vs].every(v => v.readyState >= 3 && !v.paused); }",
        timeout=30_000,
    )
    page.once("dialog", lambda dialog: dialog.accept())
    with page.expect_navigation():
        first.locator("button:has-text('Retire')").click()
    assert "is retired: it is never served again" in page.inner_text(".messages")
    assert page.get_attribute(f"[data-gold-list=retired] tr[data-gold='{retired_id}']", "data-gold-state") == "retired"
    assert _pool_rows(page, "qualification") == qualification - 1
    assert page.get_attribute("[data-pool-table] tr[data-pool=qualification]", "data-pool-ok") == "no"
    assert f"{qualification - 1} pairs; {qualification} are needed" in page.inner_text(
        "[data-pool-warnings=qualification]"
    )
    assert not GoldPair.objects.get(pk=retired_id).active
    wide_shot(page, "pm-gold")
    wide_shot(page, "pm-gold-full", full_page=True)

    # The other PM pages of the demo project, for docs/screenshots.
    for name, path in (("pm-settings", "settings/"), ("pm-invitations", "invitations/"), ("pm-upload", "upload/"),
                       ("pm-exports", "exports/")):  # fmt: skip
        page.goto(f"{live_server.url}/projects/{project.pk}/{path}")
        if name == "pm-exports":  # one export in the list, built by the worker
            with page.expect_navigation():
                page.click("button:has-text('Start the export')")
            page.wait_for_selector("[data-export] a[data-download]", timeout=120_000)
        wide_shot(page, name)
