"""Honeypots: mixed into work at the project's rate, scored as annotators go, auto-pause, review flags, no preferences."""

import uuid

import numpy as np
import pytest

from annotation.access.memberships import membership_set_status
from annotation.access.roles import ANNOTATOR
from annotation.core.errors import NotAllowed
from annotation.labeling import judging
from annotation.labeling.judging import judgement_submit
from annotation.labeling.leasing import pair_next_for
from annotation.labeling.pairs import pair_create
from annotation.models import Judgement, Membership, Pair, Preference
from qualification.honeypots import (
    HONEYPOT_WINDOW,
    honeypot_answers_backfill,
    honeypots_for_batch,
    pairs_sample_with_honeypots,
)
from qualification.models import Honeypot, HoneypotAnswer
from qualification.services import gold_pair_create

from factories import make_project, make_qualified, make_ready_segments, make_user

pytestmark = pytest.mark.django_db


def _screen(segment_choice: str, left_is_a: bool) -> str:
    if segment_choice in ("equal", "cant_tell"):
        return segment_choice
    return "left" if (segment_choice == "a") == left_is_a else "right"


@pytest.fixture
def gold_project():
    """A project with 4 gold pairs (answer A on the even ones, B on the odd ones) and 20 ready segments."""
    project = make_project(honeypot_rate=0.2, honeypot_min_count=4, honeypot_min_accuracy=0.75, overlap_fraction=0.0)
    segs = make_ready_segments(project, 20)
    gold = [
        gold_pair_create(
            project=project,
            segment_a=segs[2 * i],
            segment_b=segs[2 * i + 1],
            correct="ab"[i % 2],
            explanation="clear",
            use="honeypot",
        )
        for i in range(4)
    ]
    return project, segs, gold


def test_honeypots_are_mixed_in_at_the_rate_and_spread_through_the_batch(gold_project):
    project, _, gold = gold_project
    assert honeypots_for_batch(project=project, n=40) == 10  # 10 of 50 pairs = 20%
    pairs = pairs_sample_with_honeypots(project=project, n=40, rng=np.random.default_rng(0))
    kinds = [p.kind for p in pairs]
    positions = [i for i, k in enumerate(kinds) if k == Pair.Kind.HONEYPOT]
    assert len(pairs) == 50 and len(positions) == 10
    assert [b - a for a, b in zip(positions, positions[1:], strict=False)] == [5] * 9  # evenly spread
    assert [p.pk for p in pairs] == sorted(p.pk for p in pairs)  # served in this order among equals
    honeypots = Honeypot.objects.filter(pair__in=[pairs[i] for i in positions]).select_related("gold__pair", "pair")
    assert honeypots.count() == 10
    for hp in honeypots:  # a honeypot is its gold pair's segments in the same order, with the same votes as production
        assert (hp.pair.segment_a_id, hp.pair.segment_b_id) == (hp.gold.pair.segment_a_id, hp.gold.pair.segment_b_id)
        assert hp.pair.required_votes == project.votes_per_pair
    used = sorted(Honeypot.objects.filter(gold=g).count() for g in gold)
    assert used == [2, 2, 3, 3]  # least used first, in turn


def test_a_honeypot_is_served_like_any_pair_and_never_becomes_a_preference(gold_project):
    project, segs, gold = gold_project
    pairs_sample_with_honeypots(project=project, n=4, rng=np.random.default_rng(1))  # 1 honeypot among 5
    (hp,) = Honeypot.objects.filter(pair__project=project).select_related("gold")
    for i in range(3):
        user = make_user(f"hp{i}", role=ANNOTATOR)
        make_qualified(user, project)
        while (lease := pair_next_for(annotator=user, project=project)) is not None:
            judgement_submit(
                annotator=user, assignment_token=lease.token, choice=_screen(hp.gold.correct, lease.left_is_a),
                client_id=uuid.uuid4(), decision_ms=700,
            )  # fmt: skip
    hp.pair.refresh_from_db()
    assert (hp.pair.votes, hp.pair.state) == (3, Pair.State.COMPLETE)
    assert not Preference.objects.filter(pair=hp.pair).exists()
    assert Preference.objects.filter(pair__project=project).count() == 4
    answers = HoneypotAnswer.objects.filter(honeypot=hp)
    assert answers.count() == 3 and all(a.correct for a in answers)


def _fresh_work_pair(project, segs):
    taken = set(Pair.objects.filter(project=project, kind=Pair.Kind.PRODUCTION).values_list("segment_a", "segment_b"))
    a, b = next((a, b) for a in segs for b in segs if a.pk < b.pk and (a.pk, b.pk) not in taken)
    return pair_create(project=project, segment_a=a, segment_b=b)


def _answer_honeypots(project, user, plan, *, slow=False, monkeypatch=None):
    """Give ``user`` one honeypot per entry of plan (True: right, False: wrong) and a production pair after each."""
    segs = list(project.segments.order_by("start"))
    gold = list(project.pairs.filter(kind=Pair.Kind.GOLD).select_related("gold"))
    for i, right in enumerate(plan):
        g = gold[i % len(gold)].gold
        honeypot_pair = pair_create(
            project=project, segment_a=g.pair.segment_a, segment_b=g.pair.segment_b, kind=Pair.Kind.HONEYPOT
        )
        Honeypot.objects.create(pair=honeypot_pair, gold=g)
        lease = pair_next_for(annotator=user, project=project)
        assert lease.pair_id == honeypot_pair.pk
        wrong = "b" if g.correct == "a" else "a"
        if slow:
            monkeypatch.setattr(judging, "_submit_fast", lambda **kw: None)
        judgement_submit(
            annotator=user, assignment_token=lease.token, choice=_screen(g.correct if right else wrong, lease.left_is_a),
            client_id=uuid.uuid4(), decision_ms=700,
        )  # fmt: skip
        if slow:
            monkeypatch.undo()
        if Membership.objects.get(project=project, user=user).may_work:
            work = _fresh_work_pair(project, segs[10:])
            lease = pair_next_for(annotator=user, project=project)
            assert lease.pair_id == work.pk
            judgement_submit(
                annotator=user, assignment_token=lease.token, choice="left", client_id=uuid.uuid4(), decision_ms=700
            )


@pytest.mark.parametrize("slow", [False, True], ids=["fast-sql-path", "orm-path"])
def test_low_honeypot_accuracy_pauses_the_annotator_and_flags_their_recent_work(gold_project, slow, monkeypatch):
    project, _, _ = gold_project
    user = make_user("careless", role=ANNOTATOR)
    make_qualified(user, project)
    # right, right, then wrong twice: 2 of 4 = 50% < 75% once the 4th (the minimum) is answered
    _answer_honeypots(project, user, [True, True, False, False], slow=slow, monkeypatch=monkeypatch)
    membership = Membership.objects.get(project=project, user=user)
    assert membership.status == Membership.Status.PAUSED
    assert "Honeypot accuracy 2 of 4 (50%)" in membership.status_reason and "75%" in membership.status_reason
    answers = list(HoneypotAnswer.objects.filter(annotator=user).order_by("created_at", "id"))
    assert [a.correct for a in answers] == [True, True, False, False]
    # Judgements after the last correct honeypot (the 2nd) are flagged: the production pair after it, and the
    # one after the 3rd; the honeypot answers themselves are scored, not flagged. Nothing was deleted.
    mine = list(Judgement.objects.filter(annotator=user).select_related("pair").order_by("id"))
    assert len(mine) == 7  # 4 honeypots + 3 production pairs (none after the pause)
    flagged = [(j.pair.kind, j.flagged) for j in mine]
    assert flagged == [
        ("honeypot", False), ("production", False), ("honeypot", False), ("production", True),
        ("honeypot", False), ("production", True), ("honeypot", False),
    ]  # fmt: skip
    with pytest.raises(NotAllowed) as refused:
        pair_next_for(annotator=user, project=project)
    # The annotator is told their work is paused for review, never their score (the PM sees it above).
    assert refused.value.code == "paused" and "paused for review" in refused.value.message
    assert "Honeypot" not in refused.value.message and "2 of 4" not in refused.value.message


def test_no_pause_before_the_minimum_number_of_honeypots(gold_project):
    project, _, _ = gold_project
    user = make_user("unlucky", role=ANNOTATOR)
    make_qualified(user, project)
    _answer_honeypots(project, user, [False, False, False])
    assert Membership.objects.get(project=project, user=user).status == Membership.Status.ACTIVE
    assert not Judgement.objects.filter(annotator=user, flagged=True).exists()


def test_after_the_pm_lifts_the_pause_the_count_starts_over(gold_project):
    project, _, _ = gold_project
    user = make_user("second-chance", role=ANNOTATOR)
    make_qualified(user, project)
    _answer_honeypots(project, user, [False, False, False, False])
    membership = Membership.objects.get(project=project, user=user)
    assert membership.status == Membership.Status.PAUSED
    assert Judgement.objects.filter(annotator=user, flagged=True).count() == 3  # never right: all their work
    membership_set_status(membership=membership, status=Membership.Status.ACTIVE)
    # One more wrong answer would pause them again if the old answers still counted (1 of 5 right).
    _answer_honeypots(project, user, [False, True, True])
    assert Membership.objects.get(project=project, user=user).status == Membership.Status.ACTIVE
    _answer_honeypots(project, user, [False])  # now 2 of 4 since the resume: paused again
    membership.refresh_from_db()
    assert membership.status == Membership.Status.PAUSED


def test_accuracy_is_judged_on_the_most_recent_window(gold_project):
    project, _, _ = gold_project
    project.honeypot_min_count = 4
    project.save()
    user = make_user("drifts", role=ANNOTATOR)
    make_qualified(user, project)
    _answer_honeypots(project, user, [True] * HONEYPOT_WINDOW)
    assert Membership.objects.get(project=project, user=user).status == Membership.Status.ACTIVE
    # 6 wrong in a row: 14 of the last 20 right = 70% < 75%, although 20 of 26 overall is 77%.
    _answer_honeypots(project, user, [False] * 6)
    assert Membership.objects.get(project=project, user=user).status == Membership.Status.PAUSED


def test_a_paused_or_removed_annotator_is_not_paused_again(gold_project):
    project, _, _ = gold_project
    user = make_user("already", role=ANNOTATOR)
    membership = make_qualified(user, project)
    _answer_honeypots(project, user, [False, False, False])
    membership_set_status(membership=membership, status=Membership.Status.PAUSED, reason="Paused by pm: holiday")
    # a late submit cannot happen while paused, so check the service directly
    from qualification.honeypots import honeypot_standing_check

    result = honeypot_standing_check(
        project=project, annotator_id=user.pk, answer=HoneypotAnswer.objects.filter(annotator=user).last()
    )
    assert not result.paused
    membership.refresh_from_db()
    assert membership.status_reason == "Paused by pm: holiday"


def test_the_fast_path_stays_one_statement_for_work_that_is_not_a_honeypot(gold_project, django_assert_max_num_queries):
    project, segs, _ = gold_project
    pair = _fresh_work_pair(project, segs[10:])
    user = make_user("quick", role=ANNOTATOR)
    make_qualified(user, project)
    lease = pair_next_for(annotator=user, project=project)
    assert lease.pair_id == pair.pk
    with django_assert_max_num_queries(3):  # savepoint, the submit statement, release (outside a test: 1)
        judgement_submit(
            annotator=user, assignment_token=lease.token, choice="left", client_id=uuid.uuid4(), decision_ms=700
        )
    assert not HoneypotAnswer.objects.exists()


def test_a_honeypot_answer_left_unscored_by_a_crash_is_scored_by_the_backfill(gold_project, monkeypatch):
    project, _, _ = gold_project
    g = project.pairs.filter(kind=Pair.Kind.GOLD).select_related("gold").first().gold
    honeypot_pair = pair_create(
        project=project, segment_a=g.pair.segment_a, segment_b=g.pair.segment_b, kind=Pair.Kind.HONEYPOT
    )
    Honeypot.objects.create(pair=honeypot_pair, gold=g)
    user = make_user("crashy", role=ANNOTATOR)
    make_qualified(user, project)
    lease = pair_next_for(annotator=user, project=project)
    assert lease.pair_id == honeypot_pair.pk

    def crash(**kwargs):
        raise RuntimeError("the web process died right after the vote was stored")

    monkeypatch.setattr(judging, "pair_vote_follow_up", crash)
    with pytest.raises(RuntimeError):
        judgement_submit(
            annotator=user, assignment_token=lease.token, choice=_screen(g.correct, lease.left_is_a),
            client_id=uuid.uuid4(), decision_ms=700,
        )  # fmt: skip
    monkeypatch.undo()
    assert Judgement.objects.filter(pair=honeypot_pair).count() == 1 and not HoneypotAnswer.objects.exists()

    assert honeypot_answers_backfill() == 1
    answer = HoneypotAnswer.objects.get()
    assert answer.correct and answer.annotator_id == user.pk
    assert honeypot_answers_backfill() == 0  # scored once
