"""The label page plays its two rendered clips in lockstep: together, looping, pausing and slowing down as one."""

import os
from pathlib import Path

import pytest

from annotation.access.roles import ANNOTATOR

from e2e_helpers import login, project_with_rendered_pairs
from factories import make_qualified, make_user

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.browser, pytest.mark.worker, pytest.mark.slow]

ARTIFACTS = Path(os.environ.get("TEST_ARTIFACTS", Path(__file__).resolve().parents[2] / "test-artifacts"))


#: Samples both videos' clock every `ms` milliseconds inside the page, `n` times.
SAMPLE_JS = """async ([ms, n]) => {
  const L = document.querySelector('[data-pair-player] video[data-side=left]');
  const R = document.querySelector('[data-pair-player] video[data-side=right]');
  const out = [];
  for (let i = 0; i < n; i++) {
    out.push({t: performance.now() / 1000, l: L.currentTime, r: R.currentTime,
              busy: L.seeking || R.seeking || L.paused || R.paused || L.ended || R.ended,
              rates: [L.playbackRate, R.playbackRate]});
    await new Promise(res => setTimeout(res, ms));
  }
  return {samples: out, duration: Math.min(L.duration, R.duration)};
}"""


def _analyse(result, fps: int) -> dict:
    """Loops of each video, the largest drift within one loop, and each video's speed against the wall clock."""
    samples, duration = result["samples"], result["duration"]
    loops = {"l": 0, "r": 0}
    for prev, cur in zip(samples, samples[1:], strict=False):
        for side in loops:
            if cur[side] < prev[side] - duration / 2:
                loops[side] += 1
    # Outside the loop boundary instants: both videos inside the same pass through the clip.
    near_edge = 2 / fps
    inside = [
        s for s in samples if not (min(s["l"], s["r"]) < near_edge and max(s["l"], s["r"]) > duration - near_edge)
    ]
    drift = max(abs(s["l"] - s["r"]) for s in inside)
    speeds = {}
    for side in ("l", "r"):
        media = wall = 0.0
        for prev, cur in zip(samples, samples[1:], strict=False):
            if prev["busy"] or cur["busy"] or cur[side] < prev[side]:
                continue  # across a loop restart or while stopped: not a measure of speed
            media += cur[side] - prev[side]
            wall += cur["t"] - prev["t"]
        speeds[side] = media / wall if wall else 0.0
    return {"loops": loops, "drift": drift, "inside": len(inside), "n": len(samples), "speeds": speeds}


def test_pair_plays_in_lockstep_loops_pauses_and_slows_together(celery_worker, live_server, page):
    project = project_with_rendered_pairs("Lockstep project", 2)
    user = make_user("stepper", role=ANNOTATOR)
    make_qualified(user, project)
    fps = project.fps

    login(page, live_server, "stepper", "test-pass-123")
    page.goto(f"{live_server.url}/projects/{project.pk}/label/")
    page.wait_for_selector("[data-pair-player][data-state=ready]", timeout=30_000)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "lockstep_playing.png"))
    videos = page.locator("[data-pair-player] video")
    assert videos.count() == 2
    assert videos.evaluate_all("vs => vs.map(v => v.loop)") == [False, False], "the native loop attribute drifts"
    assert videos.evaluate_all("vs => vs.map(v => v.muted)") == [True, True]

    # Normal speed: 6.5 s of a 1.5 s clip is four passes, so at least three loops of each.
    normal = _analyse(page.evaluate(SAMPLE_JS, [50, 130]), fps)
    print("normal speed:", normal)
    assert normal["loops"]["l"] >= 3 and normal["loops"]["r"] >= 3, normal
    assert normal["inside"] >= 0.8 * normal["n"], normal
    assert normal["drift"] <= 1 / fps + 0.005, f"the clips drifted {normal['drift'] * 1000:.0f} ms apart"
    for side, speed in normal["speeds"].items():
        assert 0.85 <= speed <= 1.1, f"{side} video played at {speed:.2f}x"

    # Knock the right clip 0.2 s off, twice: the player pulls it back within a few frames each time.
    for knock in (1, 2):
        page.evaluate(
            """() => { const [L, R] = ['left', 'right'].map(s => document.querySelector(`[data-pair-player] video[data-side=${s}]`));
                       R.currentTime = (L.currentTime + 0.2) % Math.min(L.duration, R.duration); }"""
        )
        # Within a few frames on a quiet machine; a loaded one (the CI box beside benchmarks) took longer
        # than 300 ms once (46 ms off after it), so the pull-back gets up to 1.2 s, looked at every 300 ms.
        for _ in range(4):
            page.wait_for_timeout(300)
            recovered = _analyse(page.evaluate(SAMPLE_JS, [50, 20]), fps)
            if recovered["drift"] <= 1 / fps + 0.005:
                break
        print(f"after knock {knock}:", recovered)
        assert recovered["drift"] <= 1 / fps + 0.005, (
            f"after knock {knock} the clip stayed {recovered['drift'] * 1000:.0f} ms off"
        )

    # Space pauses both, on the same frame, and they stay put.
    page.keyboard.press(" ")
    page.wait_for_function(
        "() => [...document.querySelectorAll('[data-pair-player] video')].every(v => v.paused && !v.seeking)"
    )
    before = videos.evaluate_all("vs => vs.map(v => v.currentTime)")
    page.wait_for_timeout(400)
    after = videos.evaluate_all("vs => vs.map(v => v.currentTime)")
    assert before == after, "a paused clip kept moving"
    assert abs(after[0] - after[1]) <= 0.5 / fps + 0.001, f"paused on different frames: {after}"
    assert page.locator("[data-action=play] [data-label]").inner_text() == "Play"
    page.screenshot(path=str(ARTIFACTS / "lockstep_paused.png"))

    # "s" slows both to half speed; Space plays them again, still together.
    page.keyboard.press("s")
    page.keyboard.press(" ")
    slow = _analyse(page.evaluate(SAMPLE_JS, [50, 80]), fps)
    print("slow motion:", slow)
    assert all(s["rates"] == [0.5, 0.5] for s in page.evaluate(SAMPLE_JS, [10, 2])["samples"])
    for side, speed in slow["speeds"].items():
        assert 0.4 <= speed <= 0.6, f"{side} video played at {speed:.2f}x in slow motion"
    assert slow["drift"] <= 1 / fps + 0.005, f"in slow motion the clips drifted {slow['drift'] * 1000:.0f} ms apart"
    assert page.get_attribute("[data-pair-player]", "data-slow") == "true"

    # "s" again: back to normal speed.
    page.keyboard.press("s")
    rates = videos.evaluate_all("vs => vs.map(v => v.playbackRate)")
    assert rates == [1, 1]
