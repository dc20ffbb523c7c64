"""Media only the right person can fetch: every kind of media URL and download, asked for by everyone who must not have it.

Anonymous visitors, another annotator, a removed annotator and a member of another project get
403 or 404 (401 from the token API for visitors) for a lease's clip URLs, a test item's clip URLs, the PM clip view, the ML API's clip
files, exports and bundles; nothing under /media/ is served to anyone. The holder of a lease
(or test item) gets its files, only while it is live.
"""

import uuid

import numpy as np
import pytest
from django.core.files.base import ContentFile
from django.core.files.storage import default_storage
from django.test import Client, override_settings
from django.utils import timezone

from annotation.access.roles import ML_ENGINEER, PROJECT_MANAGER
from annotation.labeling.pairs import pairs_sample
from annotation.models import DatasetExport, Membership, Trajectory
from qualification.services import attempt_start, gold_pair_create
from reward_models.models import RewardModelRun

from factories import make_project, make_qualified, make_ready_segments, make_user

pytestmark = pytest.mark.django_db


def _client(user=None) -> Client:
    client = Client()
    if user is not None:
        client.force_login(user)
    return client


def _lease(user, project) -> dict:
    r = _client(user).post(f"/api/v1/projects/{project.pk}/next-pair")
    assert r.status_code == 200, r.content
    return r.json()


@pytest.fixture
def world():
    """A project with pairs and gold, its annotators, a PM, an ML engineer, and another project's member."""
    project = make_project(qualification_size=2)
    segments = make_ready_segments(project, 8)
    for k in range(3):
        gold_pair_create(project=project, segment_a=segments[2 * k], segment_b=segments[2 * k + 1], correct="a",
                         explanation=f"Gold {k}")  # fmt: skip
    pairs_sample(project=project, n=6, rng=np.random.default_rng(0))
    other_project = make_project(name="Other project")
    make_ready_segments(other_project, 4)
    users = {name: make_user(name) for name in ("holder", "other", "removed", "outsider", "taker")}
    for name in ("holder", "other", "removed"):
        make_qualified(users[name], project)
    Membership.objects.create(project=project, user=users["taker"])
    make_qualified(users["outsider"], other_project)
    users["pm"] = make_user("pm", role=PROJECT_MANAGER)
    users["ml"] = make_user("ml", role=ML_ENGINEER)
    return {"project": project, "other_project": other_project, "users": users}


def _refusers(world) -> dict[str, Client]:
    """Everyone who must not fetch the holder's media: anonymous, another annotator, removed, another project's."""
    users = world["users"]
    return {
        "anonymous": _client(),
        "another annotator": _client(users["other"]),
        "a removed annotator": _client(users["removed"]),
        "another project's member": _client(users["outsider"]),
    }


def test_a_leases_clip_urls_open_only_for_its_holder_while_the_lease_is_live(world):
    project, users = world["project"], world["users"]
    lease = _lease(users["holder"], project)
    removed_lease = _lease(users["removed"], project)
    Membership.objects.filter(user=users["removed"]).update(status=Membership.Status.REMOVED)
    urls = [lease[side][f] for side in ("left", "right") for f in ("video", "poster")]
    assert all(u.startswith("/m/") for u in urls)
    holder = _client(users["holder"])
    for url in urls:
        assert holder.get(url).status_code == 200
        for who, client in _refusers(world).items():
            assert client.get(url).status_code in (403, 404), f"{who} fetched {url}"
    # The removed annotator's own lease no longer opens either.
    assert _client(users["removed"]).get(removed_lease["left"]["video"]).status_code == 404
    # A tampered token opens nothing.
    assert holder.get(urls[0][:-2] + ("AA" if not urls[0].endswith("AA") else "BB")).status_code == 404
    # Answered: the lease is over, and so are its URLs.
    r = holder.post(
        "/api/v1/judgements",
        {"assignment": lease["assignment"], "choice": "left", "client_id": str(uuid.uuid4())},
        content_type="application/json",
    )
    assert r.status_code == 201
    assert holder.get(urls[0]).status_code == 404


def test_the_same_clip_gets_unrelated_urls_in_each_presentation(world):
    project, users = world["project"], world["users"]
    a = _lease(users["holder"], project)
    b = _lease(users["other"], project)
    urls = [x[side][f] for x in (a, b) for side in ("left", "right") for f in ("video", "poster")]
    assert len(set(urls)) == len(urls)
    for url in urls:
        assert "clip" not in url and "placeholder" not in url


def test_a_test_items_clip_urls_open_only_for_the_taker_while_it_is_on_screen(world):
    project, users = world["project"], world["users"]
    attempt = attempt_start(annotator=users["taker"], project=project)
    taker = _client(users["taker"])
    served = taker.post(f"/api/v1/qualification/attempts/{attempt.pk}/next").json()["item"]
    urls = [served[side][f] for side in ("left", "right") for f in ("video", "poster")]
    for url in urls:
        assert taker.get(url).status_code == 200
        for who, client in _refusers(world).items():
            assert client.get(url).status_code in (403, 404), f"{who} fetched {url}"
    # Nobody else may ask for the taker's next item either.
    for who, client in _refusers(world).items():
        r = client.post(f"/api/v1/qualification/attempts/{attempt.pk}/next")
        assert r.status_code in (403, 404), f"{who} got the taker's item"
    r = taker.post(
        f"/api/v1/qualification/items/{served['token']}/answer", {"choice": "left"}, content_type="application/json"
    )
    assert r.status_code == 200
    assert taker.get(urls[0]).status_code == 404, "an answered item's clips still open"


def test_the_pm_clip_view_and_ml_clip_files_are_for_their_roles_only(world):
    project, users = world["project"], world["users"]
    clip = project.segments.first().clip
    pm, ml = _client(users["pm"]), _client(users["ml"])
    pm_urls = [f"/projects/{project.pk}/clips/{clip.pk}/{f}" for f in ("video", "poster")]
    ml_urls = [f"/api/v1/clips/{clip.pk}/{f}" for f in ("video", "poster", "frames")]
    for url in pm_urls:
        assert pm.get(url).status_code == 200
    for url in ml_urls:
        assert ml.get(url).status_code == 200
    refusers = {**_refusers(world), "the lease holder": _client(users["holder"])}
    for url in pm_urls + ml_urls:
        for who, client in refusers.items():
            r = client.get(url)
            if who == "anonymous" and url in pm_urls:  # the page gate sends visitors to the login page
                assert r.status_code == 302 and "/accounts/login/" in r["Location"]
            else:
                assert r.status_code in (401, 403, 404), f"{who} fetched {url}"
    # The ML API lists the checked endpoint, not a file path.
    body = ml.get(f"/api/v1/clips/{clip.pk}").json()
    assert body["video"].endswith(f"/api/v1/clips/{clip.pk}/video")


def test_exports_and_bundles_download_only_for_pms_and_ml_engineers(world):
    project, users = world["project"], world["users"]
    name = default_storage.save("exports/test-export.zip", ContentFile(b"PK zip"))
    export = DatasetExport.objects.create(
        project=project, version=1, snapshot_at=timezone.now(), status="ready", file=name, sha256="0" * 64
    )
    bundle = default_storage.save("bundles/run-test.zip", ContentFile(b"PK bundle"))
    run = RewardModelRun.objects.create(project=project, status="succeeded", bundle_archive=bundle)
    downloads = [f"/api/v1/exports/{export.pk}/download", f"/api/v1/runs/{run.pk}/bundle"]
    ml = _client(users["ml"])
    for url in downloads:
        assert ml.get(url).status_code == 200, url
    assert _client(users["pm"]).get(f"/runs/{run.pk}/bundle.zip").status_code == 200
    refusers = {**_refusers(world), "the lease holder": _client(users["holder"])}
    for who, client in refusers.items():
        for url in downloads:
            assert client.get(url).status_code in (401, 403, 404), f"{who} downloaded {url}"
        page = client.get(f"/runs/{run.pk}/bundle.zip")
        assert page.status_code in (302, 403, 404), f"{who} downloaded the bundle page's zip"
        if page.status_code == 302:
            assert "/accounts/login/" in page["Location"]


def test_nothing_under_media_is_served_to_anyone(world):
    project, users = world["project"], world["users"]
    clip = project.segments.first().clip
    trajectory = Trajectory.objects.filter(project=project).first()
    export_name = default_storage.save("exports/open-export.zip", ContentFile(b"PK"))
    names = [clip.video.name, clip.poster.name, clip.frames.name, trajectory.data.name, export_name]
    everyone = {**_refusers(world), "pm": _client(users["pm"]), "ml": _client(users["ml"])}
    for name in names:
        assert default_storage.exists(name)
        for who, client in everyone.items():
            assert client.get(f"/media/{name}").status_code == 404, f"/media/ served {name} to {who}"


@override_settings(CLIPWISE_MEDIA_ACCEL_PREFIX="/_clipwise_media/")
def test_in_production_django_checks_and_nginx_sends_the_file(world):
    project, users = world["project"], world["users"]
    lease = _lease(users["holder"], project)
    r = _client(users["holder"]).get(lease["left"]["video"])
    assert r.status_code == 200 and r.content == b""
    assert r["X-Accel-Redirect"].startswith("/_clipwise_media/clips/") or r["X-Accel-Redirect"].startswith(
        "/_clipwise_media/test-placeholders/"
    )
    assert r["Content-Type"] == "video/mp4"
    assert _client(users["other"]).get(lease["left"]["video"]).status_code == 404
