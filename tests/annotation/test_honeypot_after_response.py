"""A honeypot's answer takes a production vote's path until its response is sent; a worker scores it after.

Scored inside the request, a honeypot's answer took about three times a production vote's time
(bench/lease_timing.py), so an annotator could tell afterwards which pairs had been honeypots. These
run the API's answer through Django's handler as a WSGI server does: the response is returned, then
closed (after its bytes are sent), and each step's database work is recorded. A real Celery worker
scores the answers (settings.CLIPWISE_HONEYPOT_SCORE_DELAY_S shortened to keep the waits short).
"""

import json
import re
import uuid

import pytest
from django.core.handlers.wsgi import WSGIHandler
from django.core.signals import request_finished
from django.db import close_old_connections, connection
from django.test import Client, RequestFactory
from django.test.utils import CaptureQueriesContext

from annotation.access.roles import ANNOTATOR
from annotation.labeling.leasing import pair_next_for
from annotation.labeling.pairs import pair_create
from annotation.models import Judgement, Membership, Pair
from qualification.models import Honeypot, HoneypotAnswer
from qualification.services import gold_pair_create

from factories import make_project, make_qualified, make_ready_segments, make_user, wait_until

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.worker]


@pytest.fixture(autouse=True)
def short_delay(settings, celery_worker):
    settings.CLIPWISE_HONEYPOT_SCORE_DELAY_S = 0.2


@pytest.fixture
def project_with_honeypots():
    project = make_project(honeypot_rate=0.2, honeypot_min_count=2, honeypot_min_accuracy=0.75, overlap_fraction=0.0)
    segs = make_ready_segments(project, 12)
    golds = [
        gold_pair_create(
            project=project,
            segment_a=segs[2 * i],
            segment_b=segs[2 * i + 1],
            correct="ab"[i % 2],
            explanation="clear",
            use="honeypot",
        )  # fmt: skip
        for i in range(2)
    ]
    return project, segs, golds


def _screen(segment_choice: str, left_is_a: bool) -> str:
    return "left" if (segment_choice == "a") == left_is_a else "right"


def _shape(sql: str) -> str:
    """A statement without its values (ids, tokens, times differ between two answers)."""
    return re.sub(r"'[^']*'|\b\d+\b|\"s\d+_x\d+\"", "?", sql)


class Answer:
    """POST /api/v1/judgements through the WSGI handler; the response is closed only when asked."""

    def __init__(self, user) -> None:
        client = Client()
        client.force_login(user)
        self.cookie = f"sessionid={client.cookies['sessionid'].value}"
        self.handler = WSGIHandler()

    def send(self, lease, choice: str):
        body = {"assignment": str(lease.token), "choice": choice, "client_id": str(uuid.uuid4()), "decision_ms": 2000}
        request = RequestFactory().post(
            "/api/v1/judgements", json.dumps(body), content_type="application/json", HTTP_COOKIE=self.cookie
        )
        request._dont_enforce_csrf_checks = True  # as the test client does; the API's CSRF has its own tests
        with CaptureQueriesContext(connection) as sent:
            response = self.handler.get_response(request)  # what the server writes to the socket
        assert response.status_code == 201, response.content
        return response, [_shape(q["sql"]) for q in sent.captured_queries]


def _close(response) -> None:
    """What the server does once the response's bytes are out (keeping the test's connection, as Client does)."""
    request_finished.disconnect(close_old_connections)
    try:
        response.close()
    finally:
        request_finished.connect(close_old_connections)


def _honeypot_lease(project, gold, user):
    pair = pair_create(project=project, segment_a=gold.pair.segment_a, segment_b=gold.pair.segment_b, kind="honeypot")
    Honeypot.objects.create(pair=pair, gold=gold)
    lease = pair_next_for(annotator=user, project=project)
    assert lease.pair_id == pair.pk
    return lease


def _work_lease(project, segs, user, k: int):
    pair = pair_create(project=project, segment_a=segs[4 + k], segment_b=segs[5 + k])
    lease = pair_next_for(annotator=user, project=project)
    assert lease.pair_id == pair.pk
    return lease


def test_a_honeypot_answer_does_a_first_votes_database_work_before_its_response(project_with_honeypots):
    project, segs, golds = project_with_honeypots
    user = make_user("watcher", role=ANNOTATOR)
    make_qualified(user, project)
    answer = Answer(user)

    _close(answer.send(_work_lease(project, segs, user, 0), "left")[0])  # the session and user now cached
    work_response, work_sql = answer.send(_work_lease(project, segs, user, 1), "left")
    _close(work_response)
    lease = _honeypot_lease(project, golds[0], user)
    response, honeypot_sql = answer.send(lease, _screen(golds[0].correct, lease.left_is_a))

    # The same statements, one for one, as a production pair's first vote: the same path, so the same time.
    assert honeypot_sql == work_sql
    assert Judgement.objects.filter(pair_id=lease.pair_id).count() == 1  # the vote itself is stored
    assert not HoneypotAnswer.objects.exists()  # not scored yet
    _close(response)  # the server has sent the response; a worker scores the answer
    assert wait_until(HoneypotAnswer.objects.exists, timeout=30)
    scored = HoneypotAnswer.objects.get()
    assert scored.correct and scored.annotator_id == user.pk


def test_wrong_honeypots_still_pause_the_annotator_once_the_response_is_sent(project_with_honeypots):
    project, segs, golds = project_with_honeypots
    user = make_user("guesser", role=ANNOTATOR)
    make_qualified(user, project)
    answer = Answer(user)
    for k, gold in enumerate(golds):  # both wrong: 0 of 2, under 75% once the minimum of 2 is answered
        lease = _honeypot_lease(project, gold, user)
        wrong = "b" if gold.correct == "a" else "a"
        response, _ = answer.send(lease, _screen(wrong, lease.left_is_a))
        assert Membership.objects.get(project=project, user=user).status == Membership.Status.ACTIVE
        _close(response)
        assert wait_until(lambda k=k: HoneypotAnswer.objects.count() == k + 1, timeout=30)
        if k == 0:
            _close(answer.send(_work_lease(project, segs, user, 2), "left")[0])
    assert wait_until(
        lambda: Membership.objects.get(project=project, user=user).status == Membership.Status.PAUSED, timeout=30
    )
    assert [a.correct for a in HoneypotAnswer.objects.order_by("id")] == [False, False]
    # The production answer between them is flagged for review, as when honeypots were scored in the request.
    work = Judgement.objects.get(annotator=user, pair__kind=Pair.Kind.PRODUCTION)
    assert work.flagged


def test_with_the_broker_unreachable_the_answer_is_scored_in_the_web_process(project_with_honeypots, monkeypatch):
    project, _, golds = project_with_honeypots
    user = make_user("offline-broker", role=ANNOTATOR)
    make_qualified(user, project)
    lease = _honeypot_lease(project, golds[0], user)
    response, _ = Answer(user).send(lease, _screen(golds[0].correct, lease.left_is_a))

    def unreachable(name, **kwargs):
        raise ConnectionError("the broker is unreachable")

    from annotation.core import jobs
    from config.celery import app as celery_app

    monkeypatch.setattr(celery_app, "send_task", unreachable)
    monkeypatch.setattr(jobs, "_broker_down_until", 0.0)  # restored after: later tests publish at once
    _close(response)  # the annotator has their 201 already; the web process scores it instead
    monkeypatch.undo()
    assert HoneypotAnswer.objects.get().correct
