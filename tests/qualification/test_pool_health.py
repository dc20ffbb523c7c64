"""The pool health check: the PM sees when a gold pool can be passed without watching."""

import io

import numpy as np
import pytest
from django.core.files.base import ContentFile
from django.core.files.storage import default_storage
from django.test import Client

from annotation.access.roles import PROJECT_MANAGER
from annotation.models import Clip
from qualification.models import GoldPair
from qualification.selectors import gold_pool_health, pass_chance_at_accuracy
from qualification.services import gold_pair_create, gold_pool_settings_set

from factories import make_project, make_ready_segments, make_user, quality_computed

pytestmark = pytest.mark.django_db


def _give_clip(segment, *, size: int, motion: int, tag: str) -> None:
    """Store a video of `size` bytes and a frame array whose frames alternate by `motion` grey levels."""
    video = default_storage.save(f"test-pool/{tag}.mp4", ContentFile(b"\0" * size))
    frames = np.zeros((8, 4, 4, 3), np.uint8)
    frames[1::2] = motion
    buf = io.BytesIO()
    np.save(buf, frames)
    npy = default_storage.save(f"test-pool/{tag}.npy", ContentFile(buf.getvalue()))
    Clip.objects.filter(segment=segment).update(video=video, frames=npy, status=Clip.Status.READY)


def _pool(project, pairs):
    """pairs: (winner, loser, use); the winner is put on side A or B alternately."""
    for i, (win, lose, use) in enumerate(pairs):
        a, b, correct = (win, lose, "a") if i % 2 else (lose, win, "b")
        gold_pair_create(project=project, segment_a=a, segment_b=b, correct=correct, explanation="x", use=use)


def test_a_pool_with_reused_losers_and_telling_cues_is_flagged():
    """Like the old demo: three losing clips reused over and over, and the winner always the bigger, busier file."""
    project = make_project(qualification_size=20, qualification_max_attempts=3)
    gold_pool_settings_set(project=project, gold_clip_reuse=10)
    segs = make_ready_segments(project, 30)
    winners, losers = segs[:24], segs[24:27]
    for k, s in enumerate(winners):
        _give_clip(s, size=50_000 + 10 * k, motion=60, tag=f"win{k}")
    for k, s in enumerate(losers):
        _give_clip(s, size=20_000 + k, motion=5, tag=f"lose{k}")
    _pool(project, [(w, losers[i % 3], "qualification") for i, w in enumerate(winners)])

    test_pool, honeypot_pool = gold_pool_health(project=project)
    assert test_pool.use == GoldPair.Use.QUALIFICATION and not test_pool.ok
    assert (test_pool.size, test_pool.needed, test_pool.max_clip_reuse) == (24, 60, 8)
    cues = {c.name: c for c in test_pool.cues}
    assert cues["larger file"].accuracy == 1.0 and cues["larger file"].informative
    assert cues["more motion"].accuracy == 1.0 and cues["more motion"].pass_chance > 0.99
    assert cues["the clip that does not repeat"].right == 24
    text = " ".join(test_pool.warnings)
    assert "24 pairs; 60 are needed" in text
    assert "A clip is in 8 gold pairs" not in text  # within this project's limit of 10 ...
    assert "3 clips are in more than one gold pair" in text  # ... but still reported
    assert '"larger file" picks the right side in 24 of 24 pairs (100%)' in text
    assert honeypot_pool.size == 0 and "0 pairs; 10 are needed" in honeypot_pool.warnings[0]


def test_a_pool_of_distinct_clips_whose_cues_point_both_ways_is_healthy():
    project = make_project(qualification_size=20, qualification_max_attempts=1)
    segs = make_ready_segments(project, 90)
    pairs = []
    for k in range(20):  # half the winners are the bigger, busier file, half the smaller, calmer one
        win, lose = segs[2 * k], segs[2 * k + 1]
        big = k % 2 == 0
        _give_clip(win, size=40_000 + k if big else 10_000 + k, motion=50 if big else 8, tag=f"w{k}")
        _give_clip(lose, size=10_000 + k if big else 40_000 + k, motion=8 if big else 50, tag=f"l{k}")
        pairs.append((win, lose, "qualification"))
    for k in range(20, 40):
        win, lose = segs[2 * k], segs[2 * k + 1]
        big = k % 2 == 0
        _give_clip(win, size=40_000 + k if big else 10_000 + k, motion=50 if big else 8, tag=f"w{k}")
        _give_clip(lose, size=10_000 + k if big else 40_000 + k, motion=8 if big else 50, tag=f"l{k}")
        pairs.append((win, lose, "honeypot"))
    _pool(project, pairs)
    for health in gold_pool_health(project=project):
        assert health.ok, health.warnings
        assert health.size == 20 and health.max_clip_reuse == 1
        for cue in health.cues[:2]:
            assert cue.decided == 20 and cue.accuracy == 0.5 and cue.pass_chance < 1e-4


def test_the_pass_chance_of_a_cue_follows_the_binomial():
    # 19 or 20 of 20 right at 50%: 21 / 2**20; three attempts nearly triple it.
    assert pass_chance_at_accuracy(accuracy=0.5, size=20, pass_mark=0.9, attempts=1) == pytest.approx(21 / 2**20)
    assert pass_chance_at_accuracy(accuracy=0.5, size=20, pass_mark=0.9, attempts=3) == pytest.approx(
        1 - (1 - 21 / 2**20) ** 3
    )
    assert pass_chance_at_accuracy(accuracy=1.0, size=20, pass_mark=0.9, attempts=1) == pytest.approx(1.0)


def test_the_pm_dashboard_shows_the_pool_check_with_its_warnings():
    project = make_project(qualification_size=20)
    segs = make_ready_segments(project, 4)
    _pool(project, [(segs[0], segs[1], "qualification")])
    pm = make_user("pm", role=PROJECT_MANAGER)
    client = Client()
    client.force_login(pm)
    quality_computed(project)
    html = client.get(f"/projects/{project.pk}/dashboard/").content.decode()
    assert 'data-panel="gold_pools"' in html
    assert 'data-pool="qualification" data-pool-ok="no"' in html
    assert "1 pair; 60 are needed (20 items x 3 attempts)" in html
