"""Thirty annotators racing over real HTTP-level requests on PostgreSQL: no invariant breaks."""

import threading
import uuid
from collections import Counter

import pytest
from django.db import connection
from django.db.models import Count
from django.test import Client
from django.utils import timezone

from annotation.access.roles import ANNOTATOR
from annotation.labeling.pairs import pair_create
from annotation.models import Assignment, Judgement, Pair, Slot

from factories import make_project, make_qualified, make_ready_segments, make_user

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.slow]

N_ANNOTATORS = 30


def test_thirty_annotators_at_once_keep_every_invariant():
    assert connection.vendor == "postgresql"
    project = make_project(votes_per_pair=3)
    segs = make_ready_segments(project, 16)
    pairs = [
        pair_create(project=project, segment_a=segs[i], segment_b=segs[j]) for i in range(16) for j in range(i + 1, 16)
    ][:80]
    users = []
    for i in range(N_ANNOTATORS):
        user = make_user(f"racer{i}", role=ANNOTATOR)
        make_qualified(user, project)
        users.append(user)
    accepted: list[tuple[int, str]] = []
    errors: list[str] = []
    lock = threading.Lock()
    barrier = threading.Barrier(N_ANNOTATORS)

    def annotate(user):
        client = Client(enforce_csrf_checks=False)
        client.force_login(user)
        barrier.wait()
        try:
            for _ in range(200):
                r = client.post(f"/api/v1/projects/{project.pk}/next-pair", HTTP_ACCEPT="application/json")
                if r.status_code == 204:
                    break
                if r.status_code != 200:
                    errors.append(f"next-pair {r.status_code} {r.content[:200]!r}")
                    break
                cid = str(uuid.uuid4())
                body = {"assignment": r.json()["assignment"], "choice": "left", "client_id": cid, "decision_ms": 500}
                s = client.post("/api/v1/judgements", body, content_type="application/json")
                if s.status_code == 201:
                    with lock:
                        accepted.append((user.pk, cid))
                elif s.status_code != 409:
                    errors.append(f"submit {s.status_code} {s.content[:200]!r}")
        finally:
            connection.close()

    threads = [threading.Thread(target=annotate, args=(u,)) for u in users]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    assert not errors, errors[:5]
    assert all(not t.is_alive() for t in threads)

    # The pool is done: every pair has all its votes.
    assert not Pair.objects.filter(pk__in=[p.pk for p in pairs], state=Pair.State.OPEN).exists()
    # No pair is over its required votes.
    for pair in Pair.objects.filter(pk__in=[p.pk for p in pairs]).annotate(n=Count("judgements")):
        assert pair.n == pair.votes <= pair.required_votes
    # No annotator is on a pair twice.
    assert not Judgement.objects.values("pair", "annotator").annotate(n=Count("id")).filter(n__gt=1).exists()
    assert not Assignment.objects.values("pair", "annotator").annotate(n=Count("id")).filter(n__gt=1).exists()
    # Every accepted submission is stored, exactly once.
    stored = set(Judgement.objects.values_list("annotator_id", "client_id"))
    assert {(u, uuid.UUID(c)) for u, c in accepted} == stored
    assert len(accepted) == Judgement.objects.count()
    # No expired lease is still holding a slot.
    assert not Slot.objects.filter(holder__isnull=False, lease_expires_at__lt=timezone.now()).exists()
    assert not Slot.objects.filter(holder__isnull=False, filled=True).exists()
    # Every pair became one Preference, whose counts are its judgements (votes raced on every pair).
    for pair in Pair.objects.filter(pk__in=[p.pk for p in pairs]).select_related("preference"):
        choices = Counter(Judgement.objects.filter(pair=pair).values_list("choice", flat=True))
        pref = pair.preference
        counted = (pref.votes_a, pref.votes_b, pref.votes_equal, pref.votes_cant_tell)
        assert counted == (choices["a"], choices["b"], choices["equal"], choices["cant_tell"])
        assert pref.outcome == choices.most_common(1)[0][0] and pref.agreement == max(choices.values()) / pair.votes
