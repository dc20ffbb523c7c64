"""Majority vote: mu and agreement, more votes on a 1-1-1 split, can't-tell majorities kept aside."""

import time
import uuid

import pytest

from annotation import tasks
from annotation.access.roles import ANNOTATOR
from annotation.labeling import judging
from annotation.labeling.judging import judgement_submit
from annotation.labeling.leasing import pair_next_for
from annotation.labeling.pairs import pair_create
from annotation.models import Pair, Preference, Slot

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


def test_the_vote_that_completes_a_pair_aggregates_it_in_the_same_statement(setup, monkeypatch):
    project, pair = setup
    monkeypatch.setattr(judging, "pair_vote_follow_up", _crash)  # not needed for a clear majority
    pair = _vote(project, pair, ["a", "b", "a"])
    preference = Preference.objects.get(pair=pair)
    assert pair.state == Pair.State.COMPLETE and pair.completed_at is not None
    assert (preference.outcome, preference.votes_a, preference.votes_b, preference.method) == ("a", 2, 1, "majority")


@pytest.mark.parametrize(
    "votes", [["a", "a", "a"], ["b", "a", "b"], ["equal", "equal", "a"], ["cant_tell", "cant_tell", "a"],
              ["cant_tell", "equal", "equal"]],
)  # fmt: skip
def test_the_statement_and_the_orm_follow_up_store_the_same_preference(setup, votes):
    """The submit statement's majority (SQL) and pair_aggregate (Python) agree field by field."""
    project, pair = setup
    pair = _vote(project, pair, votes)
    fields = ("outcome", "mu_a", "votes_a", "votes_b", "votes_equal", "votes_cant_tell", "agreement", "method")
    by_statement = Preference.objects.filter(pair=pair).values(*fields).get()
    Preference.objects.filter(pair=pair).delete()
    Pair.objects.filter(pk=pair.pk).update(state=Pair.State.OPEN, completed_at=None)
    judging.pair_vote_follow_up(pair_id=pair.pk)
    assert Preference.objects.filter(pair=pair).values(*fields).get() == by_statement
    pair.refresh_from_db()
    assert pair.state == Pair.State.COMPLETE


def test_a_vote_whose_follow_up_died_is_aggregated_by_the_beat_sweep(setup, monkeypatch):
    project, pair = setup
    _vote(project, pair, ["a", "b"])
    monkeypatch.setattr(judging, "pair_vote_follow_up", _crash)
    with pytest.raises(RuntimeError):
        _vote(project, pair, ["equal"])  # a 1-1-1 split is the follow-up's to handle
    monkeypatch.undo()
    pair.refresh_from_db()
    assert (pair.votes, pair.required_votes, pair.state) == (3, 3, Pair.State.OPEN)  # stored, not yet handled

    tasks.leases_expire()  # the beat task that also runs the sweep
    pair.refresh_from_db()
    assert (pair.required_votes, pair.state) == (4, Pair.State.OPEN)  # one more vote asked for
    assert Slot.objects.filter(pair=pair).count() == 4
    assert judging.pairs_follow_up_due() == 0  # nothing left, nothing done twice
    pair = _vote(project, pair, ["b"])
    preference = Preference.objects.get(pair=pair)
    assert (pair.state, preference.outcome, preference.votes_b, preference.n_votes) == (Pair.State.COMPLETE, "b", 2, 4)
    assert Preference.objects.filter(pair=pair).count() == 1


@pytest.mark.django_db(transaction=True)
def test_a_completing_vote_that_waited_for_another_vote_counts_it(setup, monkeypatch):
    """Two votes race on a pair: the last one waits for the pair's row lock while the second commits.

    The last vote's statement took its snapshot before the second vote committed, so it must
    not aggregate from that snapshot; a second statement with a fresh snapshot does (not the
    ORM follow-up), and the Preference counts all three votes."""
    import threading

    from django.db import connection, connections, transaction

    project, pair = setup
    voters = []
    for i in range(3):
        user = make_user(f"racer{i}", role=ANNOTATOR)
        make_qualified(user, project)
        voters.append((user, pair_next_for(annotator=user, project=project)))
    assert {lease.pair_id for _, lease in voters} == {pair.pk}

    def vote_a(user, lease):
        judgement_submit(
            annotator=user, assignment_token=lease.token, choice="left" if lease.left_is_a else "right",
            client_id=uuid.uuid4(), decision_ms=500,
        )  # fmt: skip

    vote_a(*voters[0])
    monkeypatch.setattr(judging, "pair_vote_follow_up", _crash)  # a clear majority never needs it
    second_in, release, errors = threading.Event(), threading.Event(), []

    def second():
        try:
            with transaction.atomic():  # holds the pair's row lock until released
                vote_a(*voters[1])
                second_in.set()
                release.wait(30)
        except Exception as exc:  # noqa: BLE001 - reported below
            errors.append(exc)
        finally:
            second_in.set()
            connections.close_all()

    def third():
        try:
            vote_a(*voters[2])
        except Exception as exc:  # noqa: BLE001 - reported below
            errors.append(exc)
        finally:
            connections.close_all()

    t2 = threading.Thread(target=second)
    t2.start()
    assert second_in.wait(30)
    t3 = threading.Thread(target=third)
    t3.start()
    deadline = time.monotonic() + 30
    with connection.cursor() as cur:  # wait until the third vote waits on the lock (its snapshot is taken)
        while time.monotonic() < deadline:
            cur.execute("SELECT count(*) FROM pg_stat_activity WHERE wait_event_type = 'Lock'")
            if cur.fetchone()[0]:
                break
            time.sleep(0.02)
        else:
            pytest.fail("the third vote never waited for the pair's lock")
    release.set()
    t2.join(30)
    t3.join(30)
    assert not errors, errors
    pair.refresh_from_db()
    preference = Preference.objects.get(pair=pair)
    assert (pair.votes, pair.state) == (3, Pair.State.COMPLETE)
    assert (preference.outcome, preference.votes_a, preference.n_votes, preference.agreement) == ("a", 3, 3, 1.0)
