"""The ML engineers' REST API: every endpoint for every role, allowed and refused, and its error bodies."""

import io
import itertools
import zipfile
from datetime import timedelta

import pytest
from django.test import Client, override_settings
from django.utils import timezone

from annotation.access.roles import ANNOTATOR, ML_ENGINEER, PROJECT_MANAGER
from annotation.access.tokens import token_create, token_hash, token_revoke
from annotation.core.errors import NotAllowed
from annotation.datasets.exports import export_build, export_create
from annotation.datasets.filters import DatasetFilters
from annotation.labeling.pairs import pair_create
from annotation.models import ApiToken, Choice, Judgement, Trajectory
from reward_models.models import RewardModelRun

from factories import (
    make_judged_pairs,
    make_project,
    make_qualified,
    make_ready_segments,
    make_user,
    npz_bytes,
    trajectory_arrays,
)

pytestmark = pytest.mark.django_db

_seeds = itertools.count(1000)


def _fake_bundle_archive(run) -> str:
    """A small zip stored where a run's bundle would be (the bundle endpoint sends whatever file is there)."""
    from django.core.files.base import ContentFile
    from django.core.files.storage import default_storage

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr(f"run-{run.pk}/config.json", "{}")
    return default_storage.save(f"bundles/run-{run.pk}.zip", ContentFile(buf.getvalue()))


@pytest.fixture
def world():
    """A project with ready segments, an open pair, 12 judged pairs, a ready export, a succeeded and a queued run."""
    project = make_project()
    segs = make_ready_segments(project, 8)
    annotators = [make_user(f"ann{i}", role=ANNOTATOR) for i in range(3)]
    make_judged_pairs(
        project, segs[2:], [[(annotators[0], Choice.A), (annotators[1], Choice.A), (annotators[2], Choice.B)]] * 12
    )
    open_pair = pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    export = export_create(project=project, user=None, filters=DatasetFilters())
    export_build(export_id=export.pk)
    export.refresh_from_db()
    run = RewardModelRun.objects.create(
        project=project, status="succeeded", epoch=3, max_epochs=3, history=[{"epoch": 1}]
    )
    RewardModelRun.objects.filter(pk=run.pk).update(
        bundle_archive=_fake_bundle_archive(run), bundle_path=f"bundles/run-{run.pk}"
    )
    queued = RewardModelRun.objects.create(project=make_project(), status="queued")
    return {
        "project": project,
        "segment": segs[0],
        "clip": segs[0].clip,
        "trajectory": segs[0].trajectory,
        "pair": open_pair,
        "export": export,
        "run": run,
        "queued_run": queued,
        "annotator": annotators[0],
    }


def _client_for(role: str, world) -> Client:
    """A test client acting as one of the callers of the matrix."""
    client = Client()
    if role == "anonymous":
        return client
    if role == "annotator_session":
        client.force_login(world["annotator"])
        return client
    if role == "annotator_token":  # a token row made behind the service's back: it must still be refused
        secret = "cw_forged-annotator-token"
        ApiToken.objects.create(user=world["annotator"], name="forged", prefix=secret[:10], key_hash=token_hash(secret))
        return Client(headers={"Authorization": f"Token {secret}"})
    if role == "pm_session":
        client.force_login(make_user("pm", role=PROJECT_MANAGER))
        return client
    if role == "pm_token":
        _, secret = token_create(user=make_user("pm", role=PROJECT_MANAGER), name=role, can_read=True, can_write=True)
        return Client(headers={"Authorization": f"Bearer {secret}"})
    ml = make_user("mle", role=ML_ENGINEER)
    scopes = {"ml_read_token": (True, False), "ml_write_token": (False, True), "ml_read_write_token": (True, True)}[
        role
    ]
    _, secret = token_create(user=ml, name=role, can_read=scopes[0], can_write=scopes[1])
    return Client(headers={"Authorization": f"Token {secret}"})


def _upload_body(project):
    arrays = trajectory_arrays(project.environment, 60, seed=next(_seeds))
    from django.core.files.uploadedfile import SimpleUploadedFile

    return {"file": SimpleUploadedFile("run.npz", npz_bytes(**arrays)), "source": "policy", "policy_name": "ppo"}


#: (name, method, path template, scope, status when allowed, body maker)
ENDPOINTS = [
    ("project list", "get", "/api/v1/projects", "read", 200, None),
    ("project detail", "get", "/api/v1/projects/{project}", "read", 200, None),
    ("project quotas", "get", "/api/v1/projects/{project}/quotas", "read", 200, None),
    ("trajectory upload", "post", "/api/v1/projects/{project}/trajectories", "write", 201, _upload_body),
    ("trajectory status", "get", "/api/v1/trajectories/{trajectory}", "read", 200, None),
    ("segment list", "get", "/api/v1/projects/{project}/segments", "read", 200, None),
    ("segment detail", "get", "/api/v1/segments/{segment}", "read", 200, None),
    ("clip detail", "get", "/api/v1/clips/{clip}", "read", 200, None),
    ("pair list", "get", "/api/v1/projects/{project}/pairs", "read", 200, None),
    ("next queries", "get", "/api/v1/projects/{project}/queries/next", "read", 200, None),
    ("judgement list", "get", "/api/v1/projects/{project}/judgements", "read", 200, None),
    ("preference list", "get", "/api/v1/projects/{project}/preferences", "read", 200, None),
    ("export list", "get", "/api/v1/projects/{project}/exports", "read", 200, None),
    (
        "export start",
        "post",
        "/api/v1/projects/{project}/exports/start",
        "read",
        202,
        lambda p: {"agreement": "unanimous"},
    ),
    ("export detail", "get", "/api/v1/exports/{export}", "read", 200, None),
    ("export download", "get", "/api/v1/exports/{export}/download", "read", 200, None),
    ("run list", "get", "/api/v1/projects/{project}/runs", "read", 200, None),
    ("run start", "post", "/api/v1/projects/{project}/runs/start", "write", 202, lambda p: {"ensemble_size": 1}),
    ("run detail", "get", "/api/v1/runs/{run}", "read", 200, None),
    ("run cancel", "post", "/api/v1/runs/{queued_run}/cancel", "write", 200, None),
    ("run bundle", "get", "/api/v1/runs/{run}/bundle", "read", 200, None),
]

ROLES = [
    "anonymous",
    "annotator_session",
    "annotator_token",
    "ml_read_token",
    "ml_write_token",
    "ml_read_write_token",
    "pm_session",
    "pm_token",
]


def _expected(role: str, scope: str, allowed_status: int) -> int:
    if role == "anonymous":
        return 401
    if role in ("annotator_session", "annotator_token"):
        return 403
    if role == "ml_read_token":
        return allowed_status if scope == "read" else 403
    if role == "ml_write_token":
        return allowed_status if scope == "write" else 403
    return allowed_status


def _call(client: Client, method: str, path: str, body):
    if method == "get":
        return client.get(path)
    if isinstance(body, dict) and "file" in body:
        return client.post(path, body)  # multipart
    return client.post(path, body or {}, content_type="application/json")


@pytest.mark.parametrize("role", ROLES)
@pytest.mark.parametrize(
    ("name", "method", "template", "scope", "allowed", "body"), ENDPOINTS, ids=[e[0] for e in ENDPOINTS]
)
def test_endpoint_for_role(world, role, name, method, template, scope, allowed, body):
    client = _client_for(role, world)
    path = template.format(**{k: getattr(v, "pk", None) for k, v in world.items()})
    response = _call(client, method, path, body(world["project"]) if body else None)
    expected = _expected(role, scope, allowed)
    assert response.status_code == expected, (role, name, getattr(response, "content", b"")[:300])
    if expected >= 400:
        error = response.json()
        assert set(error) <= {"detail", "code", "field"} and error["detail"] and error["code"]
        if expected == 401:
            assert response["WWW-Authenticate"].startswith("Token")


def test_annotator_cannot_get_a_token(world):
    with pytest.raises(NotAllowed):
        token_create(user=world["annotator"], name="mine")


def test_bearer_header_works_and_revoked_or_expired_tokens_are_401(world):
    ml = make_user("mle", role=ML_ENGINEER)
    token, secret = token_create(user=ml, name="t")
    assert Client(headers={"Authorization": f"Bearer {secret}"}).get("/api/v1/projects").status_code == 200
    token.refresh_from_db()
    assert token.last_used_at is not None
    token_revoke(token=token, by=ml)
    r = Client(headers={"Authorization": f"Token {secret}"}).get("/api/v1/projects")
    assert r.status_code == 401 and r.json()["code"] == "authentication_failed"
    expired, secret2 = token_create(user=ml, name="soon", expires_at=timezone.now() + timedelta(seconds=60))
    ApiToken.objects.filter(pk=expired.pk).update(expires_at=timezone.now() - timedelta(seconds=1))
    assert Client(headers={"Authorization": f"Token {secret2}"}).get("/api/v1/projects").status_code == 401
    assert Client(headers={"Authorization": "Token"}).get("/api/v1/projects").status_code == 401
    assert Client(headers={"Authorization": "Token not-a-token"}).get("/api/v1/projects").status_code == 401


def test_only_the_hash_and_a_prefix_are_stored(world):
    ml = make_user("mle", role=ML_ENGINEER)
    token, secret = token_create(user=ml, name="t")
    row = ApiToken.objects.get(pk=token.pk)
    assert (
        secret not in str(row.__dict__.values())
        and row.key_hash == token_hash(secret)
        and secret.startswith(row.prefix)
    )


def test_throttled_per_token_with_retry_after(world):
    ml = make_user("mle", role=ML_ENGINEER)
    _, one = token_create(user=ml, name="one")
    _, two = token_create(user=ml, name="two")
    c1, c2 = (Client(headers={"Authorization": f"Token {s}"}) for s in (one, two))
    with override_settings(CLIPWISE_API_TOKEN_RATE="3/minute"):
        assert [c1.get("/api/v1/projects").status_code for _ in range(3)] == [200, 200, 200]
        refused = c1.get("/api/v1/projects")
        assert refused.status_code == 429 and refused.json()["code"] == "throttled" and int(refused["Retry-After"]) > 0
        assert c2.get("/api/v1/projects").status_code == 200  # another token has its own budget


def test_upload_returns_segments_and_status_and_refusals_name_the_field(world):
    client = _client_for("ml_read_write_token", world)
    project = world["project"]
    r = client.post(f"/api/v1/projects/{project.pk}/trajectories", _upload_body(project))
    assert r.status_code == 201
    body = r.json()
    trajectory = Trajectory.objects.get(pk=body["id"])
    assert (
        body["segments"] == list(trajectory.segments.order_by("start").values_list("pk", flat=True))
        and len(body["segments"]) == 2
    )
    assert body["status"] == "rendering" and body["clips"]["pending"] == 2 and body["source"] == "policy"
    status = client.get(f"/api/v1/trajectories/{body['id']}").json()
    assert status["clips"] == {"pending": 2, "rendering": 0, "ready": 0, "failed": 0, "total": 2}

    bad = trajectory_arrays(project.environment, 60, seed=1)
    bad["qvel"] = bad["qvel"][:, :3]
    from django.core.files.uploadedfile import SimpleUploadedFile

    r = client.post(
        f"/api/v1/projects/{project.pk}/trajectories", {"file": SimpleUploadedFile("bad.npz", npz_bytes(**bad))}
    )
    assert r.status_code == 400 and r.json()["field"] == "qvel" and r.json()["code"] == "invalid_trajectory"
    r = client.post(f"/api/v1/projects/{project.pk}/trajectories", {"source": "policy"})
    assert r.status_code == 400 and r.json() == {
        "detail": "file: No file was submitted.",
        "code": "required",
        "field": "file",
    }
    r = client.post(f"/api/v1/projects/{project.pk}/trajectories", {**_upload_body(project), "metadata": "[1, 2]"})
    assert r.status_code == 400 and r.json()["field"] == "metadata"


def test_segments_carry_absolute_media_urls(world):
    client = _client_for("ml_read_token", world)
    page = client.get(f"/api/v1/projects/{world['project'].pk}/segments?limit=2").json()
    assert page["count"] == 8 and len(page["results"]) == 2 and page["next"]
    clip = page["results"][0]["clip"]
    assert clip["status"] == "ready" and clip["video"] == f"http://testserver/api/v1/clips/{clip['id']}/video"
    assert client.get(f"/api/v1/projects/{world['project'].pk}/segments?clip_status=failed").json()["count"] == 0
    r = client.get(f"/api/v1/projects/{world['project'].pk}/segments?clip_status=nope")
    assert r.status_code == 400 and r.json()["field"] == "clip_status"


def test_judgements_are_pseudonymous_and_stable(world):
    client = _client_for("ml_read_token", world)
    rows = client.get(f"/api/v1/projects/{world['project'].pk}/judgements").json()["results"]
    assert len(rows) == 36
    users = {j.annotator_id: j.annotator.username for j in Judgement.objects.all()}
    for row in rows:
        assert row["annotator"].startswith("ann_")
        assert all(str(uid) != row["annotator"] and name not in row["annotator"] for uid, name in users.items())
    again = client.get(f"/api/v1/projects/{world['project'].pk}/judgements").json()["results"]
    assert [r["annotator"] for r in rows] == [r["annotator"] for r in again]
    other = make_project()
    from annotation.datasets.selectors import annotator_anon_id

    uid = world["annotator"].pk
    assert annotator_anon_id(project_id=world["project"].pk, user_id=uid) != annotator_anon_id(
        project_id=other.pk, user_id=uid
    )


def test_next_queries_follow_priority(world):
    project = world["project"]
    segs = list(project.segments.order_by("pk"))
    high = pair_create(project=project, segment_a=segs[0], segment_b=segs[3], priority=5.0)
    client = _client_for("ml_read_token", world)
    ids = [p["id"] for p in client.get(f"/api/v1/projects/{project.pk}/queries/next").json()["results"]]
    assert ids == [high.pk, world["pair"].pk]


def test_export_download_streams_the_zip_with_its_checksum(world):
    import hashlib

    client = _client_for("ml_read_token", world)
    export = world["export"]
    detail = client.get(f"/api/v1/exports/{export.pk}").json()
    assert (
        detail["status"] == "ready"
        and detail["counts"]["preferences"] == 12
        and detail["download"].endswith("/download")
    )
    r = client.get(f"/api/v1/exports/{export.pk}/download")
    body = b"".join(r.streaming_content)
    assert (
        r["Content-Type"] == "application/zip"
        and r["X-Checksum-SHA256"] == hashlib.sha256(body).hexdigest() == export.sha256
    )
    assert 'filename="clipwise-project-' in r["Content-Disposition"]


def test_download_of_an_unfinished_export_is_409(world):
    client = _client_for("ml_read_token", world)
    pending = export_create(project=world["project"], user=None, filters=DatasetFilters())
    r = client.get(f"/api/v1/exports/{pending.pk}/download", HTTP_ACCEPT="application/zip")
    assert r.status_code == 409 and r.json()["code"] == "not_ready" and r["Content-Type"] == "application/json"


def test_export_versions_count_up_and_bad_filters_are_400(world):
    client = _client_for("ml_read_token", world)
    url = f"/api/v1/projects/{world['project'].pk}/exports/start"
    first = client.post(url, {"format": "parquet"}, content_type="application/json").json()
    second = client.post(url, {"include_equal": False}, content_type="application/json").json()
    assert (
        second["version"] == first["version"] + 1
        and first["format"] == "parquet"
        and second["filters"]["include_equal"] is False
    )
    r = client.post(url, {"min_annotator_quality": 2}, content_type="application/json")
    assert r.status_code == 400 and r.json()["field"] == "min_annotator_quality"
    r = client.post(url, {"voters": "robots"}, content_type="application/json")
    assert r.status_code == 400 and r.json()["field"] == "voters" and "human" in r.json()["detail"]
    r = client.post(
        url,
        {"created_after": "2026-12-02T00:00:00Z", "created_before": "2026-12-01T00:00:00Z"},
        content_type="application/json",
    )
    assert r.status_code == 400 and r.json()["field"] == "created_before"


def test_not_found_is_the_uniform_error(world):
    r = _client_for("ml_read_token", world).get("/api/v1/projects/999999")
    assert r.status_code == 404 and r.json() == {"detail": "Not found.", "code": "not_found"}


def test_tokens_page_creates_shows_once_and_revokes(world):
    ml = make_user("mle", role=ML_ENGINEER)
    client = Client()
    client.force_login(ml)
    r = client.post("/account/api-tokens/", {"name": "cluster", "scopes": ["read", "write"]})
    assert r.status_code == 302  # post/redirect/get: a reload of the page after it makes no second token
    r = client.get(r.url)
    assert r.status_code == 200 and r["Cache-Control"] == "no-store"
    secret = r.context["secret"]
    assert secret.startswith("cw_") and secret.encode() in r.content
    listing = client.get("/account/api-tokens/")  # the reload: the secret is gone, still one token
    assert secret.encode() not in listing.content and b"cluster" in listing.content
    token = ApiToken.objects.get(user=ml)  # exactly one
    assert token.scopes == ["read", "write"]
    assert client.post(f"/account/api-tokens/{token.pk}/revoke").status_code == 302
    token.refresh_from_db()
    assert token.is_revoked
    assert Client(headers={"Authorization": f"Token {secret}"}).get("/api/v1/projects").status_code == 401


def test_tokens_page_refuses_annotators(world):
    client = Client()
    client.force_login(world["annotator"])
    assert client.get("/account/api-tokens/").status_code == 403
    assert client.post("/account/api-tokens/", {"name": "x", "scopes": ["read"]}).status_code == 403
    assert not ApiToken.objects.filter(user=world["annotator"]).exists()


def test_admin_creates_a_token_and_shows_the_secret_once(world):
    pm = make_user("boss", role=PROJECT_MANAGER, is_staff=True)
    ml = make_user("mle", role=ML_ENGINEER)
    client = Client()
    client.force_login(pm)
    r = client.post(
        "/admin/annotation/apitoken/add/", {"user": ml.pk, "name": "from admin", "can_read": "on"}, follow=True
    )
    assert r.status_code == 200
    token = ApiToken.objects.get(user=ml)
    shown = [str(m) for m in r.context["messages"]]
    assert any(token.prefix in m and "not shown again" in m for m in shown)
    make_qualified(world["annotator"], world["project"])  # on the PM's project, so the admin offers them
    r = client.post(
        "/admin/annotation/apitoken/add/", {"user": world["annotator"].pk, "name": "nope", "can_read": "on"}
    )
    assert r.status_code == 200 and b"neither a project manager nor an ML engineer" in r.content
    assert not ApiToken.objects.filter(user=world["annotator"]).exists()


def test_runs_start_status_cancel_and_bundle(world):
    client = _client_for("ml_read_write_token", world)
    project = world["project"]
    started = client.post(
        f"/api/v1/projects/{project.pk}/runs/start",
        {"ensemble_size": 2, "hyperparameters": {"max_epochs": 5}, "voters": "human"},
        content_type="application/json",
    )
    assert started.status_code == 202
    run = started.json()
    assert run["status"] == "queued" and run["max_epochs"] == 5 and run["progress"] == 0 and run["bundle"] is None
    assert run["voters"] == "human"
    again = client.post(f"/api/v1/projects/{project.pk}/runs/start", {}, content_type="application/json")
    assert again.status_code == 409 and again.json()["code"] == "run_active"
    bad = client.post(
        f"/api/v1/projects/{project.pk}/runs/start",
        {"hyperparameters": {"momentum": 1}},
        content_type="application/json",
    )
    assert bad.status_code in (400, 409)
    cancelled = client.post(f"/api/v1/runs/{run['id']}/cancel")
    assert cancelled.status_code == 200 and cancelled.json()["status"] == "cancelled"
    assert client.post(f"/api/v1/runs/{run['id']}/cancel").json()["code"] == "run_finished"
    assert client.get(f"/api/v1/runs/{run['id']}/bundle").status_code == 409
    done = client.get(f"/api/v1/runs/{world['run'].pk}").json()
    assert done["progress"] == 1.0 and done["history"] == [{"epoch": 1}] and done["bundle"].endswith("/bundle")
    r = client.get(f"/api/v1/runs/{world['run'].pk}/bundle")
    assert r["Content-Type"] == "application/zip" and len(r["X-Checksum-SHA256"]) == 64
    listed = client.get(f"/api/v1/projects/{project.pk}/runs").json()
    assert [x["id"] for x in listed["results"]] == [run["id"], world["run"].pk]


def test_a_run_needs_enough_preferences(world):
    client = _client_for("ml_read_write_token", world)
    empty = make_project()
    r = client.post(f"/api/v1/projects/{empty.pk}/runs/start", {}, content_type="application/json")
    assert r.status_code == 400 and r.json()["code"] == "too_few_preferences"
