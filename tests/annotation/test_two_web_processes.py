"""Two web processes behind one address serve one annotator alternately, as if they were one.

The web tier keeps nothing of its own but a 3-second copy of sessions and user rows
(docs/adr/0005-three-second-session-and-user-cache.md): leases, votes and membership checks live
in PostgreSQL, so a lease taken on one process is answered on the other, and a pause takes effect on
the very next request wherever it lands. A logout made on one process is honoured by the other within
that window.
"""

import os
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
import requests
from django.conf import settings
from own_services import signed_in_http

from annotation.access.memberships import membership_set_status
from annotation.access.roles import ANNOTATOR
from annotation.access.session_store import SESSION_CACHE_SECONDS
from annotation.labeling.pairs import pair_create
from annotation.models import Judgement, Membership

from factories import make_project, make_qualified, make_ready_segments, make_user

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.slow]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def two_web_processes():
    """Two gunicorn processes (one sync worker each) on the test database, on two ports."""
    db = settings.DATABASES["default"]
    env = {
        **os.environ,
        "DJANGO_SETTINGS_MODULE": "config.settings.test",
        "DATABASE_URL": f"postgres://{db['USER']}@{db['HOST'] or '127.0.0.1'}:{db['PORT'] or 5432}/{db['NAME']}",
        "CELERY_BROKER_URL": settings.CELERY_BROKER_URL,
        "CLIPWISE_TEST_CACHE_PREFIX": settings.CACHES["default"]["KEY_PREFIX"],
    }
    ports = [_free_port(), _free_port()]
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "gunicorn",
                "config.wsgi",
                "-w",
                "1",
                "-b",
                f"127.0.0.1:{port}",
                "--log-level",
                "warning",
            ],
            cwd=ROOT,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )  # fmt: skip
        for port in ports
    ]
    try:
        for port in ports:
            deadline = time.monotonic() + 60
            while True:
                try:
                    requests.get(f"http://127.0.0.1:{port}/accounts/login/", timeout=5)
                    break
                except (requests.ConnectionError, requests.Timeout):  # not up yet, or busy starting
                    assert time.monotonic() < deadline, "a web process did not start"
                    time.sleep(0.3)
        yield [f"http://127.0.0.1:{port}" for port in ports]
    finally:
        for proc in procs:
            proc.terminate()
            proc.wait(timeout=30)


def _signed_in_session(user) -> requests.Session:
    http = signed_in_http(user)
    http.headers["Content-Type"] = "application/json"
    return http


def test_one_annotator_served_by_two_processes_alternately_sees_one_service(two_web_processes):
    a, b = two_web_processes
    project = make_project(votes_per_pair=1)
    segs = make_ready_segments(project, 8)
    for i in range(0, 8, 2):
        pair_create(project=project, segment_a=segs[i], segment_b=segs[i + 1])
    user = make_user("ada", role=ANNOTATOR)
    make_qualified(user, project)
    http = _signed_in_session(user)
    for lease_on, answer_on in ((a, b), (b, a), (a, b)):
        lease = http.post(f"{lease_on}/api/v1/projects/{project.pk}/next-pair", timeout=30)
        assert lease.status_code == 200, lease.text
        body = {"assignment": lease.json()["assignment"], "choice": "left", "client_id": str(uuid.uuid4())}
        vote = http.post(f"{answer_on}/api/v1/judgements", json=body, timeout=30)
        assert vote.status_code in (200, 201), vote.text  # a lease taken on one process, answered on the other
    assert Judgement.objects.filter(annotator=user).count() == 3

    # A pause by the project manager counts on the next request, whichever process takes it.
    membership_set_status(
        membership=Membership.objects.get(user=user, project=project), status="paused", reason="review"
    )
    for server in (a, b):
        refused = http.post(f"{server}/api/v1/projects/{project.pk}/next-pair", timeout=30)
        assert refused.status_code == 403 and refused.json()["code"] == "paused"


def test_a_logout_on_one_process_signs_out_on_the_other_within_the_cache_window(two_web_processes):
    a, b = two_web_processes
    project = make_project()
    segs = make_ready_segments(project, 2)
    pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    user = make_user("bea", role=ANNOTATOR)
    make_qualified(user, project)
    http = _signed_in_session(user)
    kept = dict(http.cookies)  # the same cookie, kept by someone else after the logout
    assert http.post(f"{b}/api/v1/projects/{project.pk}/next-pair", timeout=30).status_code == 200  # b caches it
    assert http.post(f"{a}/accounts/logout/", timeout=30, allow_redirects=False).status_code in (200, 302)
    time.sleep(SESSION_CACHE_SECONDS + 0.5)
    after = requests.post(f"{b}/api/v1/projects/{project.pk}/next-pair", cookies=kept, headers=http.headers, timeout=30)
    assert after.status_code == 403 and after.json()["code"] == "not_authenticated"
