"""Leasing and judging: order of service, refusals, replays, expired leases."""

import uuid
from datetime import timedelta

import pytest
from django.utils import timezone

from annotation.access.roles import ANNOTATOR
from annotation.core.errors import ClipwiseError, Conflict, NotAllowed, NotFound
from annotation.labeling.judging import judgement_submit
from annotation.labeling.leasing import leases_expire, pair_next_for
from annotation.labeling.pairs import pair_create
from annotation.models import Assignment, Judgement, Membership, Pair, Slot

from factories import make_project, make_qualified, make_ready_segments, make_user

pytestmark = pytest.mark.django_db


@pytest.fixture
def project():
    return make_project(lease_minutes=5)


@pytest.fixture
def segs(project):
    return make_ready_segments(project, 8)


def _annotator(name, project):
    user = make_user(name, role=ANNOTATOR)
    make_qualified(user, project)
    return user


def _submit(user, lease, choice="left", client_id=None):
    return judgement_submit(
        annotator=user,
        assignment_token=lease.token,
        choice=choice,
        client_id=client_id or uuid.uuid4(),
        decision_ms=900,
    )


def test_highest_priority_then_closest_to_complete(project, segs):
    project.max_live_leases = 10  # the order of service, seen by leasing ahead of the cap
    project.save(update_fields=["max_live_leases"])
    low = pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    high = pair_create(project=project, segment_a=segs[2], segment_b=segs[3], priority=5.0)
    nearly = pair_create(project=project, segment_a=segs[4], segment_b=segs[5])
    for i in range(2):
        other = _annotator(f"warm{i}", project)
        lease = pair_next_for(annotator=other, project=project)
        while lease.pair_id != nearly.pk:  # steer two votes onto `nearly`
            lease = pair_next_for(annotator=other, project=project)
        _submit(other, lease)
    alice = _annotator("alice", project)
    order = [pair_next_for(annotator=alice, project=project).pair_id for _ in range(3)]
    assert order == [high.pk, nearly.pk, low.pk]
    assert pair_next_for(annotator=alice, project=project) is None, "a pair already shown was offered again"


def test_lease_never_offers_a_pair_shown_before_even_after_expiry(project, segs):
    pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    alice = _annotator("alice", project)
    lease = pair_next_for(annotator=alice, project=project)
    Assignment.objects.filter(pk=lease.assignment_id).update(expires_at=timezone.now() - timedelta(seconds=1))
    Slot.objects.filter(holder_id=lease.assignment_id).update(lease_expires_at=timezone.now() - timedelta(seconds=1))
    assert pair_next_for(annotator=alice, project=project) is None


def test_expired_lease_frees_its_slot_for_others(project, segs):
    pair = pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    Pair.objects.filter(pk=pair.pk).update(required_votes=1)
    Slot.objects.filter(pair=pair, number__gte=1).delete()
    alice, bob = _annotator("alice", project), _annotator("bob", project)
    lease = pair_next_for(annotator=alice, project=project)
    assert pair_next_for(annotator=bob, project=project) is None  # the only slot is held
    Slot.objects.filter(holder_id=lease.assignment_id).update(lease_expires_at=timezone.now() - timedelta(seconds=1))
    assert pair_next_for(annotator=bob, project=project).pair_id == pair.pk
    assert Assignment.objects.get(pk=lease.assignment_id).state == Assignment.State.EXPIRED


def test_leases_expire_task_frees_slots(project, segs):
    pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    alice = _annotator("alice", project)
    lease = pair_next_for(annotator=alice, project=project)
    Slot.objects.filter(holder_id=lease.assignment_id).update(lease_expires_at=timezone.now() - timedelta(seconds=1))
    assert leases_expire() == 1
    assert not Slot.objects.filter(holder__isnull=False).exists()
    assert Assignment.objects.get(pk=lease.assignment_id).state == Assignment.State.EXPIRED


def test_judgement_is_stored_in_segment_terms_with_screen_order(project, segs):
    pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    alice = _annotator("alice", project)
    lease = pair_next_for(annotator=alice, project=project)
    result = _submit(alice, lease, "left")
    j = result.judgement
    assert result.created
    assert j.choice == ("a" if lease.left_is_a else "b")
    assert j.left_is_a == lease.left_is_a and j.decision_ms == 900 and not j.late
    assert j.left_is_a == lease.left_is_a


def test_replayed_submission_is_a_no_op(project, segs):
    pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    alice = _annotator("alice", project)
    lease = pair_next_for(annotator=alice, project=project)
    cid = uuid.uuid4()
    first = _submit(alice, lease, "left", cid)
    again = _submit(alice, lease, "right", cid)
    assert not again.created and again.judgement.pk == first.judgement.pk
    assert Judgement.objects.count() == 1 and Judgement.objects.get().choice == first.judgement.choice
    assert Pair.objects.get().votes == 1


def test_second_answer_with_a_new_client_id_is_refused(project, segs):
    pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    alice = _annotator("alice", project)
    lease = pair_next_for(annotator=alice, project=project)
    _submit(alice, lease)
    with pytest.raises(Conflict, match="already answered"):
        _submit(alice, lease, "right")


@pytest.mark.parametrize(
    "setup, code",
    [
        (lambda m: m.delete(), "not_admitted"),
        (lambda m: Membership.objects.filter(pk=m.pk).update(qualified_at=None), "not_qualified"),
        (lambda m: Membership.objects.filter(pk=m.pk).update(status="paused", status_reason="honeypots"), "paused"),
        (lambda m: Membership.objects.filter(pk=m.pk).update(status="removed"), "removed"),
    ],
    ids=["not admitted", "unqualified", "suspended", "removed"],
)
def test_who_may_not_work_is_refused_on_lease_and_on_submit(project, segs, setup, code):
    pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    pair_create(project=project, segment_a=segs[2], segment_b=segs[3])
    alice = _annotator("alice", project)
    lease = pair_next_for(annotator=alice, project=project)
    setup(Membership.objects.get(user=alice))
    refused = NotFound if code == "not_admitted" else NotAllowed  # not on the project reads like no project (404)
    with pytest.raises(refused) as info:
        pair_next_for(annotator=alice, project=project)
    assert info.value.code == code and info.value.status_code == (404 if code == "not_admitted" else 403)
    with pytest.raises(refused) as info:
        _submit(alice, lease)
    assert info.value.code == code
    assert Judgement.objects.count() == 0


def test_pair_not_leased_to_you_is_refused(project, segs):
    pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    alice, bob = _annotator("alice", project), _annotator("bob", project)
    lease = pair_next_for(annotator=alice, project=project)
    with pytest.raises(NotAllowed, match="not leased to you"):
        _submit(bob, lease)
    with pytest.raises(ClipwiseError, match="UUID"):
        judgement_submit(annotator=bob, assignment_token="nope", choice="left", client_id=uuid.uuid4(), decision_ms=1)
    assert Judgement.objects.count() == 0


@pytest.mark.parametrize("bad", ["LEFT", "a", "", "both"])
def test_bad_choice_value_is_refused(project, segs, bad):
    pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    alice = _annotator("alice", project)
    lease = pair_next_for(annotator=alice, project=project)
    with pytest.raises(ClipwiseError) as info:
        _submit(alice, lease, bad)
    assert info.value.field == "choice" and "left, right, equal, cant_tell" in info.value.message
    assert Judgement.objects.count() == 0


def test_late_submission_is_kept_while_a_slot_is_free(project, segs):
    pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    alice = _annotator("alice", project)
    lease = pair_next_for(annotator=alice, project=project)
    past = timezone.now() - timedelta(minutes=1)
    Assignment.objects.filter(pk=lease.assignment_id).update(expires_at=past)
    Slot.objects.filter(holder_id=lease.assignment_id).update(lease_expires_at=past)
    result = _submit(alice, lease)
    assert result.created and result.judgement.late


def test_late_submission_is_refused_when_the_pair_filled_up(project, segs):
    pair = pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    alice = _annotator("alice", project)
    lease = pair_next_for(annotator=alice, project=project)
    past = timezone.now() - timedelta(minutes=1)
    Assignment.objects.filter(pk=lease.assignment_id).update(expires_at=past)
    Slot.objects.filter(holder_id=lease.assignment_id).update(lease_expires_at=past)
    for i in range(3):
        other = _annotator(f"o{i}", project)
        _submit(other, pair_next_for(annotator=other, project=project), "left")
    pair.refresh_from_db()
    assert pair.votes == 3 and pair.state == Pair.State.COMPLETE
    with pytest.raises(Conflict, match="expired"):
        _submit(alice, lease)
    assert Judgement.objects.filter(pair=pair).count() == 3


@pytest.mark.django_db(transaction=True)
def test_soft_commits_stay_inside_their_own_statement_or_transaction(project, segs):
    """The lease and the vote's follow-up commit without waiting for the WAL flush; the
    connection, and a caller's own transaction, keep synchronous commits."""
    from django.db import connection, transaction

    def setting() -> str:
        with connection.cursor() as cur:
            cur.execute("SHOW synchronous_commit")
            return cur.fetchone()[0]

    pair = pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    voters = [_annotator(f"v{i}", project) for i in range(3)]
    for user in voters:  # outside any transaction: each lease and follow-up is its own
        _submit(user, pair_next_for(annotator=user, project=project))
        assert setting() == "on"
    pair.refresh_from_db()
    assert pair.state == Pair.State.COMPLETE and pair.preference.outcome in ("a", "b")
    other = pair_create(project=project, segment_a=segs[2], segment_b=segs[3])
    with transaction.atomic():  # inside a caller's transaction nothing changes its commit mode
        for user in voters:
            lease = pair_next_for(annotator=user, project=project)
            assert lease.pair_id == other.pk
            _submit(user, lease)
            assert setting() == "on"
    other.refresh_from_db()
    assert other.state == Pair.State.COMPLETE
