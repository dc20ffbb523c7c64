"""Giving leases back when an annotator leaves the page: the slot is free at once, nothing answered is undone."""

import threading
import uuid

import pytest
from django.db import connection
from django.test import Client

from annotation.access.roles import ANNOTATOR
from annotation.core.errors import ClipwiseError
from annotation.labeling.judging import judgement_submit
from annotation.labeling.leasing import leases_release, pair_next_for
from annotation.labeling.pairs import pair_create
from annotation.models import Assignment, Judgement, Pair, Slot

from factories import make_project, make_qualified, make_ready_segments, make_user


def _annotator(name, project):
    user = make_user(name, role=ANNOTATOR)
    make_qualified(user, project)
    client = Client()
    client.force_login(user)
    return user, client


def _release(client, tokens):
    return client.post("/api/v1/leases/release", {"assignments": tokens}, content_type="application/json")


def _submit(client, token):
    body = {"assignment": token, "choice": "left", "client_id": str(uuid.uuid4()), "decision_ms": 600}
    return client.post("/api/v1/judgements", body, content_type="application/json")


@pytest.mark.django_db
def test_a_released_slot_goes_to_the_next_annotator_at_once():
    project = make_project(votes_per_pair=1, max_votes_per_pair=1)  # one slot: a held lease blocks everyone else
    segs = make_ready_segments(project, 2)
    pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    alice, alice_client = _annotator("alice", project)
    bob, bob_client = _annotator("bob", project)
    next_url = f"/api/v1/projects/{project.pk}/next-pair"

    token = alice_client.post(next_url).json()["assignment"]
    assert bob_client.post(next_url).status_code == 204  # alice holds the only slot
    # Someone else's lease, or one that does not exist, is not touched.
    assert _release(bob_client, [token, str(uuid.uuid4())]).json() == {"released": 0}
    assert Assignment.objects.get(token=token).state == "live"

    r = _release(alice_client, [token])
    assert r.status_code == 200 and r.json() == {"released": 1}
    assert _release(alice_client, [token]).json() == {"released": 0}  # twice is a no-op
    assert Assignment.objects.get(token=token).state == "expired"
    assert bob_client.post(next_url).status_code == 200  # free now, not in 5 minutes
    assert alice_client.post(next_url).status_code == 204  # a pair alice was shown is never offered again
    # Alice answers after all: the pair is full (bob holds it), so her answer is refused, not counted twice.
    late = _submit(alice_client, token)
    assert late.status_code == 409 and "expired" in late.json()["detail"]
    assert not Judgement.objects.exists()


@pytest.mark.django_db
def test_an_answer_sent_after_the_release_is_kept_while_a_slot_is_free():
    project = make_project(votes_per_pair=1, max_votes_per_pair=1)
    segs = make_ready_segments(project, 2)
    pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    _, client = _annotator("alice", project)
    token = client.post(f"/api/v1/projects/{project.pk}/next-pair").json()["assignment"]
    assert _release(client, [token]).json() == {"released": 1}
    assert _submit(client, token).status_code == 201
    assert Judgement.objects.count() == 1 and Slot.objects.get().filled
    assert _release(client, [token]).json() == {"released": 0}  # an answered lease stays answered
    assert Judgement.objects.count() == 1 and Slot.objects.get().filled


@pytest.mark.django_db
@pytest.mark.parametrize(
    ("body", "message"),
    [
        ({}, "Send a JSON object with assignments"),
        ({"assignments": "abc"}, "must be a list of at most 20 lease ids"),
        ({"assignments": [str(uuid.uuid4())] * 21}, "must be a list of at most 20 lease ids"),
        ({"assignments": ["not-a-uuid"]}, "assignments must be a UUID"),
    ],
)
def test_bad_release_requests_say_what_is_wrong(body, message):
    project = make_project()
    _, client = _annotator("alice", project)
    r = client.post("/api/v1/leases/release", body, content_type="application/json")
    assert r.status_code == 400 and message in r.json()["detail"]
    assert (
        Client().post("/api/v1/leases/release", {"assignments": []}, content_type="application/json").status_code == 403
    )


def _race(user, token) -> dict:
    """Answer and release one lease from two threads that start together; what each call returned."""
    barrier = threading.Barrier(2)
    result = {}

    def answer():
        barrier.wait()
        try:
            result["answer"] = judgement_submit(
                annotator=user, assignment_token=token, choice="left", client_id=uuid.uuid4(), decision_ms=1
            ).created
        except ClipwiseError as exc:
            result["answer"] = exc.code
        finally:
            connection.close()

    def release():
        barrier.wait()
        try:
            result["release"] = leases_release(annotator=user, tokens=[str(token)])
        finally:
            connection.close()

    threads = [threading.Thread(target=answer), threading.Thread(target=release)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return result


@pytest.mark.django_db(transaction=True)
@pytest.mark.slow
def test_a_release_racing_the_answer_to_the_same_lease_breaks_nothing():
    """40 times: the answer and the release of one lease start together; whichever wins, the books balance."""
    assert connection.vendor == "postgresql"
    project = make_project(votes_per_pair=1, max_votes_per_pair=1)
    segs = make_ready_segments(project, 10)
    user = make_user("racer", role=ANNOTATOR)
    make_qualified(user, project)
    pairs = [
        pair_create(project=project, segment_a=segs[a], segment_b=segs[b]) for a in range(10) for b in range(a + 1, 10)
    ]
    for _ in range(40):
        lease = pair_next_for(annotator=user, project=project)
        result = _race(user, lease.token)
        # The answer is always kept: either before the release (which then finds nothing to give back) or after
        # it, into the slot the release freed. A release never undoes an answer.
        assert result["answer"] is True, result
        pair = Pair.objects.get(pk=lease.pair_id)
        assert Judgement.objects.filter(pair=pair).count() == pair.votes == 1
        assert Slot.objects.get(pair=pair).filled
    assert len(pairs) >= 40
    # No slot is held by a lease that is not live.
    assert not Slot.objects.filter(holder__isnull=False).exclude(holder__state="live").exists()
    assert Assignment.objects.filter(annotator=user, state="live").count() == 0
