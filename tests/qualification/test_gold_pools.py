"""Gold pools with no shortcut: a clip is in one gold pair only, honeypots never repeat a test item."""

import numpy as np
import pytest

from annotation.core.errors import ClipwiseError
from annotation.models import Membership, Pair
from qualification.honeypots import pairs_sample_with_honeypots
from qualification.models import GoldPair, Honeypot
from qualification.services import attempt_start, gold_pair_create, gold_pool_settings_set

from factories import make_project, make_ready_segments, make_user

pytestmark = pytest.mark.django_db


def _gold(project, a, b, *, use="qualification", correct="a"):
    return gold_pair_create(project=project, segment_a=a, segment_b=b, correct=correct, explanation="clear", use=use)


def test_a_clip_already_in_a_gold_pair_is_refused_with_a_message_that_says_why():
    project = make_project()
    segs = make_ready_segments(project, 4)
    _gold(project, segs[0], segs[1])
    with pytest.raises(ClipwiseError, match="already in 1 gold pair.*gives the answer away") as refused:
        _gold(project, segs[2], segs[1])  # segs[1] lost once already
    assert refused.value.code == "gold_clip_used_up" and refused.value.field == "segment_b"
    with pytest.raises(ClipwiseError, match="already in 1 gold pair"):
        _gold(project, segs[0], segs[3], use="honeypot")  # the limit spans both pools
    assert GoldPair.objects.filter(pair__project=project).count() == 1
    assert Pair.objects.filter(project=project, kind=Pair.Kind.GOLD).count() == 1  # nothing half-made


def test_a_project_may_allow_a_clip_in_a_few_gold_pairs():
    project = make_project()
    segs = make_ready_segments(project, 4)
    gold_pool_settings_set(project=project, gold_clip_reuse=2)
    _gold(project, segs[0], segs[1])
    _gold(project, segs[2], segs[1])
    with pytest.raises(ClipwiseError, match="already in 2 gold pairs"):
        _gold(project, segs[3], segs[1])
    with pytest.raises(ClipwiseError, match="whole number from 1"):
        gold_pool_settings_set(project=project, gold_clip_reuse=0)


def test_an_unknown_pool_is_refused():
    project = make_project()
    segs = make_ready_segments(project, 2)
    with pytest.raises(ClipwiseError, match="use must be one of") as refused:
        _gold(project, segs[0], segs[1], use="both")
    assert refused.value.field == "use"


@pytest.fixture
def pooled_project():
    """20 qualification gold pairs and 5 honeypot gold pairs on distinct clips, and 20 more segments for work."""
    project = make_project(qualification_size=20, honeypot_rate=0.2, overlap_fraction=0.0)
    segs = make_ready_segments(project, 70)
    test_pool = [_gold(project, segs[2 * i], segs[2 * i + 1], correct="ab"[i % 2]) for i in range(20)]
    honeypot_pool = [_gold(project, segs[40 + 2 * i], segs[41 + 2 * i], use="honeypot") for i in range(5)]
    return project, test_pool, honeypot_pool


def test_honeypots_come_only_from_the_honeypot_pool(pooled_project):
    project, test_pool, honeypot_pool = pooled_project
    pairs = pairs_sample_with_honeypots(project=project, n=40, rng=np.random.default_rng(0))
    honeypots = Honeypot.objects.filter(pair__in=pairs)
    assert honeypots.count() == 10
    assert set(honeypots.values_list("gold_id", flat=True)) == {g.pk for g in honeypot_pool}
    test_clips = {s for g in test_pool for s in (g.pair.segment_a_id, g.pair.segment_b_id)}
    for hp in honeypots.select_related("pair"):
        assert {hp.pair.segment_a_id, hp.pair.segment_b_id}.isdisjoint(test_clips)


def test_the_test_draws_only_qualification_pool_pairs(pooled_project):
    project, test_pool, _ = pooled_project
    user = make_user("ann")
    Membership.objects.create(project=project, user=user)
    attempt = attempt_start(annotator=user, project=project, rng=np.random.default_rng(3))
    assert set(attempt.items.values_list("gold_id", flat=True)) == {g.pk for g in test_pool}


def test_a_project_without_a_honeypot_pool_gets_no_honeypots_from_its_test_items():
    project = make_project(honeypot_rate=0.2, overlap_fraction=0.0)
    segs = make_ready_segments(project, 20)
    for i in range(4):
        _gold(project, segs[2 * i], segs[2 * i + 1])
    pairs = pairs_sample_with_honeypots(project=project, n=10, rng=np.random.default_rng(0))
    assert len(pairs) == 10 and not any(p.kind == Pair.Kind.HONEYPOT for p in pairs)
