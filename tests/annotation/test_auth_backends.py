"""Signed-in users are kept in process memory for a few seconds; saves drop them, the hot path checks the row."""

import uuid

import pytest
from django.contrib.auth import get_user_model
from django.test import Client

from annotation.access.auth_backends import CachedModelBackend
from annotation.access.roles import ANNOTATOR
from annotation.labeling.pairs import pair_create
from annotation.models import Judgement

from factories import make_project, make_qualified, make_ready_segments, make_user

pytestmark = pytest.mark.django_db


@pytest.fixture
def annotator_client():
    project = make_project()
    segs = make_ready_segments(project, 4)
    pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    pair_create(project=project, segment_a=segs[2], segment_b=segs[3])
    user = make_user("carol", role=ANNOTATOR)
    make_qualified(user, project)
    client = Client()
    client.force_login(user)
    return project, user, client


def test_a_deactivated_user_is_signed_out_on_their_next_request(annotator_client):
    project, user, client = annotator_client
    assert client.post(f"/api/v1/projects/{project.pk}/next-pair").status_code == 200
    user.is_active = False
    user.save()  # the admin's way: the save drops the cached row at once
    r = client.post(f"/api/v1/projects/{project.pk}/next-pair")
    assert r.status_code == 403 and "credentials" in r.json()["detail"]


def test_work_stops_at_once_even_when_the_row_changes_without_a_save(annotator_client):
    project, user, client = annotator_client
    lease = client.post(f"/api/v1/projects/{project.pk}/next-pair").json()["assignment"]
    get_user_model().objects.filter(pk=user.pk).update(is_active=False)  # no signal: the cached row is stale
    r = client.post(f"/api/v1/projects/{project.pk}/next-pair")
    assert r.status_code == 403 and r.json()["code"] == "account_inactive"
    s = client.post(
        "/api/v1/judgements", {"assignment": lease, "choice": "left", "client_id": str(uuid.uuid4())},
        content_type="application/json",
    )  # fmt: skip
    assert s.status_code == 403 and s.json()["code"] == "account_inactive"
    assert not Judgement.objects.exists()


def test_each_request_gets_its_own_copy_of_the_user(annotator_client):
    _, user, _ = annotator_client
    backend = CachedModelBackend()
    first, second = backend.get_user(user.pk), backend.get_user(user.pk)
    assert first == second == user and first is not second
    first.first_name = "changed in one request"
    assert backend.get_user(user.pk).first_name == user.first_name


def test_a_password_change_ends_other_sessions(annotator_client):
    project, user, client = annotator_client
    assert client.post(f"/api/v1/projects/{project.pk}/next-pair").status_code == 200
    user.set_password("a new long passphrase")
    user.save()
    assert client.post(f"/api/v1/projects/{project.pk}/next-pair").status_code == 403
