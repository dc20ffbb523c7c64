"""Redis unreachable (cache and throttle): requests that need only PostgreSQL keep working."""

import logging
import uuid

import pytest
from django.test import Client

from annotation.access.roles import ANNOTATOR, ML_ENGINEER, PROJECT_MANAGER
from annotation.access.tokens import token_create
from annotation.labeling.pairs import pair_create
from annotation.models import Judgement

from factories import make_project, make_qualified, make_ready_segments, make_user

pytestmark = pytest.mark.django_db

#: Nothing listens on port 1: every cache call fails with "connection refused".
DEAD_REDIS = {
    "default": {
        "BACKEND": "django.core.cache.backends.redis.RedisCache",
        "LOCATION": "redis://127.0.0.1:1/0",
        "OPTIONS": {"socket_connect_timeout": 0.5, "socket_timeout": 0.5},
    }
}


@pytest.fixture
def world():
    project = make_project()
    segs = make_ready_segments(project, 6)
    for a, b in ((0, 1), (2, 3), (4, 5)):
        pair_create(project=project, segment_a=segs[a], segment_b=segs[b])
    annotator = make_user("dora", role=ANNOTATOR)
    make_qualified(annotator, project)
    return project, annotator


def test_with_redis_down_an_annotator_keeps_labeling(world, settings):
    project, annotator = world
    client = Client()
    client.force_login(annotator)  # signed in before the outage
    settings.CACHES = DEAD_REDIS
    for _ in range(3):
        lease = client.post(f"/api/v1/projects/{project.pk}/next-pair")
        assert lease.status_code == 200, lease.content
        vote = client.post(
            "/api/v1/judgements",
            {"assignment": lease.json()["assignment"], "choice": "left", "client_id": str(uuid.uuid4())},
            content_type="application/json",
        )
        assert vote.status_code == 201, vote.content
    assert Judgement.objects.filter(annotator=annotator).count() == 3
    assert client.get(f"/projects/{project.pk}/label/").status_code == 200


def test_with_redis_down_a_pm_page_and_a_token_call_answer_and_the_throttle_logs_once(world, settings, caplog):
    project, _ = world
    settings.CACHES = DEAD_REDIS
    pm = Client()
    pm.force_login(make_user("pam", role=PROJECT_MANAGER))  # signing in writes the session: database only
    assert pm.get(f"/projects/{project.pk}/dashboard/").status_code == 200
    _, secret = token_create(user=make_user("mle", role=ML_ENGINEER), name="ci", can_read=True)
    api = Client(headers={"Authorization": f"Token {secret}"})
    with caplog.at_level(logging.WARNING, logger="annotation.access.fail_open"):
        for _ in range(3):
            r = api.get(f"/api/v1/projects/{project.pk}")
            assert r.status_code == 200, r.content
    outage_lines = [r for r in caplog.records if "cache is unreachable" in r.getMessage()]
    assert len(outage_lines) == 1 and "not throttled" in outage_lines[0].getMessage()
