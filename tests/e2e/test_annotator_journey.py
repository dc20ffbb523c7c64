"""An annotator's first day: sign up by link, be refused work, fail then pass the test, label by keyboard alone."""

import itertools
import os
from pathlib import Path

import numpy as np
import pytest

from annotation.access.invitations import invitation_create
from annotation.labeling.pairs import pairs_sample
from annotation.media.trajectories import trajectory_rollout
from annotation.models import Assignment, Clip, Judgement, Pair, Segment, Trajectory
from qualification.models import QualificationAttempt, QualificationItem
from qualification.services import gold_pair_create, gold_pool_settings_set

from factories import make_project, wait_until

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.browser, pytest.mark.worker, pytest.mark.slow]

ARTIFACTS = Path(os.environ.get("TEST_ARTIFACTS", Path(__file__).resolve().parents[2] / "test-artifacts"))


INSTRUCTIONS = "Pick the clip where the cheetah runs **forward** faster.\n\n- Flailing in place is bad."

#: Screen key for each screen answer; "equal" has two keys, both used below.
KEY = {"left": "ArrowLeft", "right": "ArrowRight", "equal": "ArrowDown", "cant_tell": "x"}
#: The answer a key gives, in screen terms.
SCREEN = {"ArrowLeft": "left", "ArrowRight": "right", "ArrowDown": "equal", "=": "equal", "x": "cant_tell"}


#: Records, for each answer key, the milliseconds until the next pair is on screen and answerable.
TRANSITIONS_JS = """() => {
  const root = document.querySelector('[data-pair-player]');
  window.__nextPairMs = [];
  let pressed = null;
  window.addEventListener('keydown', (e) => {
    if (['ArrowLeft', 'ArrowRight', 'ArrowDown', '=', 'x'].includes(e.key)) pressed = {t: performance.now(), a: root.dataset.assignment};
  }, true);
  new MutationObserver(() => {
    if (pressed && root.dataset.state === 'ready' && root.dataset.assignment !== pressed.a) {
      window.__nextPairMs.push(performance.now() - pressed.t);
      pressed = null;
    }
  }).observe(root, {attributes: true});
}"""


def _to_segment(screen: str, left_is_a: bool) -> str:
    if screen == "left":
        return "a" if left_is_a else "b"
    if screen == "right":
        return "b" if left_is_a else "a"
    return screen


def _to_screen(segment: str, left_is_a: bool) -> str:
    if segment == "equal":
        return "equal"
    return "left" if (segment == "a") == left_is_a else "right"


def _shot(page, name: str) -> None:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / f"journey_{name}.png"))


def _build_project():
    """12 rendered segments (6 gait, 6 random), 24 gold pairs between them (no two of the same clips), 12 production pairs and a sign-up link.

    24, not 20: the two items whose answers the first result page shows are retired for the annotator,
    so the retry needs 20 others.
    """
    project = make_project(name="Journey project", instructions=INSTRUCTIONS, qualification_cooldown_minutes=0)
    for policy, seed in (("gait", 0), ("gait", 1), ("gait", 2), ("random", 0), ("random", 1), ("random", 2)):
        trajectory_rollout(project=project, policy=policy, steps=60, seed=seed)
    wait_until(
        lambda: Clip.objects.filter(segment__project=project, status=Clip.Status.READY).count() == 12,
        timeout=240,
        what="12 clips rendered",
    )
    segments = Segment.objects.filter(project=project)
    gait = list(segments.filter(trajectory__source=Trajectory.Source.SCRIPTED))
    rand = list(segments.filter(trajectory__source=Trajectory.Source.RANDOM))
    combos = list(itertools.product(gait, rand))  # 36 combinations; the same two clips make one gold pair at most
    gold_pool_settings_set(project=project, gold_clip_reuse=10)  # 12 clips in 24 gold pairs: a browser test, not a pool
    for k in range(24):
        g, r = combos[k]
        gait_first = k % 2 == 0
        a, b = (g, r) if gait_first else (r, g)
        gold_pair_create(
            project=project,
            segment_a=a,
            segment_b=b,
            correct="a" if gait_first else "b",
            explanation=f"Gold {k}: the steady gait runs forward; the other clip flails in place.",
        )
    pairs_sample(project=project, n=12, rng=np.random.default_rng(7))
    assert Pair.objects.filter(project=project).exclude(kind=Pair.Kind.GOLD).count() == 12
    return project, invitation_create(project=project, max_uses=None)


def _take_test(page, attempt: QualificationAttempt, wrong_positions: set[int]) -> None:
    """Answer every item of the attempt by keyboard: correctly, except at wrong_positions."""
    page.wait_for_selector("[data-step=start]:not([hidden])")
    _shot(page, f"test{attempt.number}_start")
    assert "forward" in page.inner_text("[data-step=start]"), "the instructions come first"
    html = page.content()
    assert "/m/" not in html and "/media/" not in html, "a clip URL is in the page before the test starts"
    assert not any(str(t) in html for t in attempt.items.values_list("token", flat=True)), "an item is in the page"
    page.keyboard.press("Enter")
    for k in range(1, attempt.total + 1):
        page.wait_for_selector("[data-pair-player][data-state=ready]", timeout=30_000)
        assert page.inner_text("[data-progress-label]") == f"Item {k} of {attempt.total}"
        token = page.get_attribute("[data-pair-player]", "data-item")
        item = QualificationItem.objects.select_related("gold").get(token=token, attempt=attempt)
        assert item.position == k
        screen = _to_screen(item.gold.correct, item.left_is_a)
        if k in wrong_positions:
            screen = {"left": "right", "right": "left", "equal": "left"}[screen]
        if k == 1:
            _shot(page, f"test{attempt.number}_item")
            body = page.inner_text("[data-step=items]")
            assert "correct" not in body.lower() and "wrong" not in body.lower(), "the page gave the answer away"
        page.keyboard.press(KEY[screen])
        page.wait_for_function(
            "([token]) => document.querySelector('[data-pair-player]').dataset.item !== token"
            " || !document.querySelector('[data-step=done]').hidden",
            arg=[token],
        )
    page.wait_for_selector("[data-submit]:not([disabled])", timeout=10_000)
    assert page.inner_text("[data-done-label]") == f"All {attempt.total} answered"
    assert page.evaluate("() => document.activeElement.matches('[data-submit]')"), "Submit is focused"
    _shot(page, f"test{attempt.number}_done")
    with page.expect_navigation():
        page.keyboard.press("Enter")


def test_new_annotator_signs_up_qualifies_and_labels_by_keyboard(celery_worker, live_server, page):
    project, invitation = _build_project()

    # Sign up through the link.
    page.goto(f"{live_server.url}/join/{invitation.token}/")
    page.fill("input[name=username]", "newbie")
    page.fill("input[name=password]", "a-long-pass-phrase")
    page.fill("input[name=password2]", "a-long-pass-phrase")
    with page.expect_navigation():
        page.click("button[type=submit]")

    # Production work is refused until the test is passed.
    page.goto(f"{live_server.url}/projects/{project.pk}/label/")
    page.wait_for_selector("[data-pair-player][data-state=error]", timeout=15_000)
    notice = page.locator("[data-notice]")
    assert notice.get_attribute("data-code") == "not_qualified"
    assert "qualification test" in notice.inner_text()
    _shot(page, "refused")
    assert not Assignment.objects.filter(annotator__username="newbie").exists()

    # First attempt: 18 of 20 right. Start it from the refusal, by keyboard (its button has the focus).
    assert page.evaluate("() => document.activeElement.textContent") == "Take the qualification test"
    with page.expect_navigation():
        page.keyboard.press("Enter")
    first = QualificationAttempt.objects.get(annotator__username="newbie", number=1)
    _take_test(page, first, wrong_positions={4, 11})
    assert page.inner_text("[data-score]") == "18 of 20"
    assert page.get_attribute("[data-result]", "data-result") == "failed"
    wrong = page.locator("[data-wrong-position]")
    assert sorted(int(p) for p in wrong.evaluate_all("els => els.map(e => e.dataset.wrongPosition)")) == [4, 11]
    for pos in (4, 11):
        gold = QualificationItem.objects.get(attempt=first, position=pos).gold
        assert gold.explanation in page.inner_text(f"[data-wrong-position='{pos}']")
    _shot(page, "result_failed")

    # Retry at once (no cooldown here) and get 19 of 20: a pass (strictly above 90%).
    with page.expect_navigation():
        page.click("button:has-text('Retry the test')")
    second = QualificationAttempt.objects.get(annotator__username="newbie", number=2)
    shown = set(QualificationItem.objects.filter(attempt=first, position__in=(4, 11)).values_list("gold_id", flat=True))
    assert not shown & set(second.items.values_list("gold_id", flat=True)), "an item whose answer was shown came back"
    _take_test(page, second, wrong_positions={7})
    assert page.inner_text("[data-score]") == "19 of 20"
    assert page.get_attribute("[data-result]", "data-result") == "passed"
    _shot(page, "result_passed")

    # Label 12 pairs with the keyboard alone: from here on, no clicks.
    if page.evaluate("() => document.activeElement.matches('a[href*=\"/label/\"]')"):
        with page.expect_navigation():
            page.keyboard.press("Enter")  # "Start labeling" has the focus
    else:
        page.goto(f"{live_server.url}/projects/{project.pk}/label/")
    page.wait_for_selector("[data-pair-player][data-state=ready]", timeout=30_000)
    page.evaluate(TRANSITIONS_JS)
    keys = [
        "ArrowLeft",
        "ArrowRight",
        "ArrowDown",
        "=",
        "x",
        "ArrowLeft",
        "ArrowRight",
        "ArrowLeft",
        "=",
        "ArrowRight",
        "x",
        "ArrowDown",
    ]
    pressed: dict[str, str] = {}
    for n, key in enumerate(keys, start=1):
        page.wait_for_selector("[data-pair-player][data-state=ready]", timeout=30_000)
        token = page.get_attribute("[data-pair-player]", "data-assignment")
        assert token not in pressed, "a pair was shown twice"
        if n == 1:
            _shot(page, "label_ready")
            page.keyboard.press("i")
            page.wait_for_selector("[data-instructions][open]")
            assert "forward" in page.inner_text("[data-instructions]")
            _shot(page, "label_instructions")
            page.keyboard.press("i")
            page.wait_for_selector("[data-instructions]:not([open])", state="attached")
        # As a person would take a second or two: by then the next lease is in and its clips are loaded.
        page.wait_for_selector(
            f"[data-pair-player][data-next={'empty' if n == len(keys) else 'ready'}]", timeout=30_000
        )
        pressed[token] = key
        page.keyboard.press(key)
        page.wait_for_function(
            "([token]) => { const p = document.querySelector('[data-pair-player]');"
            " return p.dataset.assignment !== token || p.dataset.state === 'empty'; }",
            arg=[token],
        )
        assert page.inner_text("[data-answer-count]") == str(n)
    page.wait_for_selector("[data-pair-player][data-state=empty]", timeout=15_000)
    waits = page.evaluate("() => window.__nextPairMs")
    print("key to next pair on screen (ms):", [round(w) for w in waits])
    assert len(waits) == len(keys) - 1
    assert sorted(waits)[len(waits) // 2] < 150, f"the next pair was slow to appear: {waits}"
    assert max(waits) < 1000, f"the next pair was slow to appear: {waits}"
    assert "All caught up" in page.inner_text("[data-notice]")
    _shot(page, "label_caught_up")

    # The database holds exactly what was answered, in segment terms.
    wait_until(
        lambda: Judgement.objects.filter(annotator__username="newbie").count() >= 12, timeout=20, what="12 judgements"
    )
    judgements = Judgement.objects.filter(annotator__username="newbie").select_related("assignment")
    assert judgements.count() == 12
    for j in judgements:
        key = pressed[str(j.assignment.token)]
        assert j.choice == _to_segment(SCREEN[key], j.assignment.left_is_a), (key, j.assignment.left_is_a, j.choice)
        assert j.left_is_a == j.assignment.left_is_a
        assert j.decision_ms is not None and j.decision_ms >= 0
    assert {str(j.assignment.token) for j in judgements} == set(pressed)
