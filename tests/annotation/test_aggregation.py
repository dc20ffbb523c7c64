"""Majority vote: mu and agreement, more votes on a 1-1-1 split, can't-tell majorities kept aside."""

import uuid

import pytest

from annotation import tasks
from annotation.models import Pair, Preference, Slot
from annotation.roles import ANNOTATOR
from annotation.services import assignment
from annotation.services.assignment import judgement_submit, pair_next_for
from annotation.services.pairs import pair_create

from factories import make_project, make_qualified, make_ready_segments, make_user

pytestmark = pytest.mark.django_db


def _vote(project, pair, segment_choices):
    """Each entry is one new annotator answering in segment terms (a, b, equal, cant_tell)."""
    for choice in segment_choices:
        user = make_user(f"u{uuid.uuid4().hex[:8]}", role=ANNOTATOR)
        make_qualified(user, project)
        lease = pair_next_for(annotator=user, project=project)
        assert lease.pair_id == pair.pk
        screen = {"a": "left" if lease.left_is_a else "right", "b": "right" if lease.left_is_a else "left"}
        judgement_submit(
            annotator=user, assignment_token=lease.token, choice=screen.get(choice, choice),
            client_id=uuid.uuid4(), decision_ms=1000,
        )  # fmt: skip
    pair.refresh_from_db()
    return pair


@pytest.fixture
def setup():
    project = make_project(votes_per_pair=3, max_votes_per_pair=5)
    segs = make_ready_segments(project, 2)
    return project, pair_create(project=project, segment_a=segs[0], segment_b=segs[1])


@pytest.mark.parametrize(
    "votes, outcome, mu_a, agreement",
    [
        (["a", "a", "a"], "a", 1.0, 1.0),
        (["b", "a", "b"], "b", 0.0, 2 / 3),
        (["equal", "equal", "a"], "equal", 0.5, 2 / 3),
        (["cant_tell", "cant_tell", "a"], "incomparable", None, 2 / 3),
    ],
)
def test_majority_of_three(setup, votes, outcome, mu_a, agreement):
    project, pair = setup
    pair = _vote(project, pair, votes)
    assert pair.state == Pair.State.COMPLETE
    pref = Preference.objects.get(pair=pair)
    assert (pref.outcome, pref.mu_a) == (outcome, mu_a)
    assert pref.agreement == pytest.approx(agreement)
    assert pref.unanimous == (agreement == 1.0)
    assert pref.n_votes == 3


def test_three_way_split_asks_for_more_votes_until_a_majority(setup):
    project, pair = setup
    pair = _vote(project, pair, ["a", "b", "equal"])
    assert pair.state == Pair.State.OPEN and pair.required_votes == 4
    assert Slot.objects.filter(pair=pair).count() == 4
    assert not Preference.objects.filter(pair=pair).exists()
    pair = _vote(project, pair, ["b"])
    pref = Preference.objects.get(pair=pair)
    assert pref.outcome == "b" and pref.mu_a == 0.0 and pref.votes_b == 2 and pref.n_votes == 4


def test_split_at_the_vote_limit_is_closed_without_a_majority(setup):
    project, pair = setup
    pair = _vote(project, pair, ["a", "b", "equal", "cant_tell", "a"])
    assert pair.state == Pair.State.COMPLETE and pair.votes == 5
    assert Preference.objects.get(pair=pair).outcome == "a"

    project2 = make_project(votes_per_pair=3, max_votes_per_pair=4)
    segs = make_ready_segments(project2, 2, seed=9)
    pair2 = pair_create(project=project2, segment_a=segs[0], segment_b=segs[1])
    pair2 = _vote(project2, pair2, ["a", "b", "equal", "cant_tell"])
    pref = Preference.objects.get(pair=pair2)
    assert pair2.state == Pair.State.COMPLETE and pref.outcome == "split" and pref.mu_a is None


def _crash(**kwargs):
    raise RuntimeError("the web process died right after the vote was stored")


def test_a_vote_whose_follow_up_died_is_aggregated_by_the_beat_sweep(setup, monkeypatch):
    project, pair = setup
    _vote(project, pair, ["a", "a"])
    monkeypatch.setattr(assignment, "pair_vote_follow_up", _crash)
    with pytest.raises(RuntimeError):
        _vote(project, pair, ["b"])
    monkeypatch.undo()
    pair.refresh_from_db()
    assert (pair.votes, pair.state) == (3, Pair.State.OPEN)  # the vote is stored, the pair not yet closed
    assert not Preference.objects.filter(pair=pair).exists()

    tasks.leases_expire()  # the beat task that also runs the sweep
    pair.refresh_from_db()
    preference = Preference.objects.get(pair=pair)
    assert pair.state == Pair.State.COMPLETE
    assert (preference.outcome, preference.votes_a, preference.votes_b) == ("a", 2, 1)
    assert assignment.pairs_follow_up_due() == 0  # nothing left, nothing done twice
    assert Preference.objects.filter(pair=pair).count() == 1
