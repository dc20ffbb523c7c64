"""The annotation endpoints over HTTP: status codes and messages a client can show."""

import uuid

import pytest
from django.test import Client

from annotation.access.roles import ANNOTATOR
from annotation.labeling.pairs import pair_create
from annotation.models import Judgement

from factories import make_project, make_qualified, make_ready_segments, make_user

pytestmark = pytest.mark.django_db


@pytest.fixture
def setup():
    project = make_project()
    segs = make_ready_segments(project, 4)
    pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    user = make_user("alice", role=ANNOTATOR)
    make_qualified(user, project)
    client = Client()
    client.force_login(user)
    return project, client


def test_lease_and_submit_round_trip(setup):
    project, client = setup
    r = client.post(f"/api/v1/projects/{project.pk}/next-pair")
    assert r.status_code == 200
    body = r.json()
    assert set(body) == {"assignment", "expires_at", "left", "right", "fps", "duration_s", "n_frames"}
    assert body["left"]["video"].startswith("/m/") and client.get(body["left"]["video"]).status_code == 200
    s = client.post(
        "/api/v1/judgements",
        {"assignment": body["assignment"], "choice": "equal", "client_id": str(uuid.uuid4()), "decision_ms": 700},
        content_type="application/json",
    )
    assert s.status_code == 201 and s.json() == {"status": "stored"}
    assert Judgement.objects.get().choice == "equal"


def test_no_work_is_204(setup):
    project, client = setup
    client.post(f"/api/v1/projects/{project.pk}/next-pair")
    assert client.post(f"/api/v1/projects/{project.pk}/next-pair").status_code == 204


def test_replay_is_200_duplicate(setup):
    project, client = setup
    a = client.post(f"/api/v1/projects/{project.pk}/next-pair").json()["assignment"]
    body = {"assignment": a, "choice": "left", "client_id": str(uuid.uuid4()), "decision_ms": 5}
    assert client.post("/api/v1/judgements", body, content_type="application/json").status_code == 201
    again = client.post("/api/v1/judgements", body, content_type="application/json")
    assert again.status_code == 200 and again.json() == {"status": "duplicate"}
    assert Judgement.objects.count() == 1


def test_bad_choice_is_400_naming_the_field(setup):
    project, client = setup
    a = client.post(f"/api/v1/projects/{project.pk}/next-pair").json()["assignment"]
    r = client.post(
        "/api/v1/judgements",
        {"assignment": a, "choice": "up", "client_id": str(uuid.uuid4())},
        content_type="application/json",
    )
    assert r.status_code == 400 and r.json()["field"] == "choice" and "left, right" in r.json()["detail"]


def test_someone_elses_lease_is_403(setup):
    project, client = setup
    a = client.post(f"/api/v1/projects/{project.pk}/next-pair").json()["assignment"]
    bob = make_user("bob", role=ANNOTATOR)
    make_qualified(bob, project)
    other = Client()
    other.force_login(bob)
    r = other.post(
        "/api/v1/judgements",
        {"assignment": a, "choice": "left", "client_id": str(uuid.uuid4())},
        content_type="application/json",
    )
    assert r.status_code == 403 and r.json()["code"] == "not_leased"


def test_anonymous_is_refused(setup):
    project, _ = setup
    assert Client().post(f"/api/v1/projects/{project.pk}/next-pair").status_code == 403


@pytest.mark.parametrize(
    "body, field, code",
    [
        ({"choice": "left", "client_id": "c1c1c1c1-0000-4000-8000-000000000000"}, "assignment", "required"),
        ({"assignment": "LEASE", "client_id": "c1c1c1c1-0000-4000-8000-000000000000"}, "choice", "required"),
        ({"assignment": "LEASE", "choice": "left", "client_id": "not-a-uuid"}, "client_id", "bad_id"),
        (
            {"assignment": "LEASE", "choice": "left", "client_id": str(uuid.uuid4()), "decision_ms": "soon"},
            "decision_ms",
            "invalid",
        ),
        (
            {"assignment": "LEASE", "choice": "left", "client_id": str(uuid.uuid4()), "decision_ms": -5},
            "decision_ms",
            "invalid",
        ),
    ],
    ids=["no-assignment", "no-choice", "bad-client-id", "decision-ms-text", "decision-ms-negative"],
)
def test_bad_submissions_name_the_field_and_store_nothing(setup, body, field, code):
    project, client = setup
    lease = client.post(f"/api/v1/projects/{project.pk}/next-pair").json()["assignment"]
    body = {k: (lease if v == "LEASE" else v) for k, v in body.items()}
    r = client.post("/api/v1/judgements", body, content_type="application/json")
    assert r.status_code == 400
    error = r.json()
    assert (error["field"], error["code"]) == (field, code) and field in error["detail"]
    assert not Judgement.objects.exists()


def test_a_body_that_is_not_an_object_is_refused(setup):
    _, client = setup
    r = client.post("/api/v1/judgements", ["left"], content_type="application/json")
    assert r.status_code == 400 and r.json()["code"] == "bad_body" and "JSON object" in r.json()["detail"]


def test_an_unknown_project_is_404_with_a_message(setup):
    project, client = setup
    r = client.post("/api/v1/projects/987654321/next-pair")
    assert r.status_code == 404 and r.json() == {
        "detail": "There is no project 987654321 you are admitted to. Ask its project manager for an invitation.",
        "code": "not_admitted",
    }
    # A project that exists but the annotator is not on reads the same: ids reveal nothing.
    other = make_project()
    r = client.post(f"/api/v1/projects/{other.pk}/next-pair")
    assert r.status_code == 404 and r.json()["detail"] == f"There is no project {other.pk} you are admitted to. " + (
        "Ask its project manager for an invitation."
    )


def test_the_hot_endpoints_refuse_bad_requests_with_the_uniform_error_body(setup):
    """What a client that gets the request itself wrong is told (before any work is looked at)."""
    project, client = setup
    anonymous = Client().post("/api/v1/judgements", {}, content_type="application/json")
    assert anonymous.status_code == 403 and anonymous.json()["code"] == "not_authenticated"
    broken = client.post("/api/v1/judgements", b"{not json", content_type="application/json")
    assert broken.status_code == 400 and broken.json()["code"] == "parse_error" and "JSON" in broken.json()["detail"]
    form = client.post("/api/v1/judgements", {"choice": "left"})  # a form post, not JSON
    assert form.status_code == 415 and form.json()["code"] == "unsupported_media_type"
    wrong_method = client.get(f"/api/v1/projects/{project.pk}/next-pair")
    assert wrong_method.status_code == 405 and wrong_method.json()["code"] == "method_not_allowed"
    assert not Judgement.objects.exists()


def test_the_hot_endpoints_check_csrf_for_signed_in_browsers(setup):
    project, _ = setup
    carol = make_user("carol", role=ANNOTATOR)
    make_qualified(carol, project)
    client = Client(enforce_csrf_checks=True)
    client.force_login(carol)
    url = f"/api/v1/projects/{project.pk}/next-pair"
    refused = client.post(url, content_type="application/json")
    assert refused.status_code == 403 and "CSRF" in refused.json()["detail"]
    client.get("/accounts/login/")  # any page sets the csrftoken cookie
    token = client.cookies["csrftoken"].value
    assert client.post(url, content_type="application/json", HTTP_X_CSRFTOKEN=token).status_code == 200
