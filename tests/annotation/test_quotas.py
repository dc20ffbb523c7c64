"""Project quotas: uploads and rollouts over a limit are refused with the limit named, and store nothing."""

import io
import itertools
import threading
from pathlib import Path

import numpy as np
import pytest
from django.conf import settings
from django.core.files.uploadedfile import SimpleUploadedFile
from django.db import connection, connections, transaction
from django.test import Client

from annotation.access.roles import ML_ENGINEER, PROJECT_MANAGER
from annotation.access.tokens import token_create
from annotation.core.errors import QuotaExceeded
from annotation.media.trajectories import trajectory_rollout
from annotation.models import Clip, Project, Segment, Trajectory
from annotation.sim.envs import env_spec

from factories import make_project, make_user, mark_clips_ready, npz_bytes, trajectory_arrays, wait_until

pytestmark = pytest.mark.django_db

#: HalfCheetah steps are 0.05 s: a default 1.5 s segment is 30 steps and its clip 45 frames at 30 fps.
SEGMENT_STEPS = 30
CLIP_FRAMES = 45


def _media_files() -> set[Path]:
    root = Path(settings.MEDIA_ROOT) / "trajectories"
    return set(root.rglob("*")) if root.exists() else set()


def _nothing_stored(project: Project) -> bool:
    return not (
        Trajectory.objects.filter(project=project).exists()
        or Segment.objects.filter(project=project).exists()
        or Clip.objects.filter(segment__project=project).exists()
    )


_names = itertools.count()


def _token_client(role: str) -> Client:
    user = make_user(f"{role.split()[0].lower()}-{next(_names)}", role=role)
    _, secret = token_create(user=user, name="t", can_read=True, can_write=True)
    return Client(headers={"Authorization": f"Token {secret}"})


def _upload(client: Client, project: Project, payload: bytes, name: str = "run.npz"):
    return client.post(
        f"/api/v1/projects/{project.pk}/trajectories", {"file": SimpleUploadedFile(name, payload), "source": "policy"}
    )


def _segments_npz(n_segments: int, *, seed: int = 0) -> bytes:
    return npz_bytes(**trajectory_arrays("HalfCheetah-v5", n_segments * SEGMENT_STEPS, seed=seed))


def _zeros_npz(steps: int) -> bytes:
    """A trajectory of `steps` steps standing still: compressed, 100,000 steps are about 24 kB."""
    spec = env_spec("HalfCheetah-v5")
    buf = io.BytesIO()
    np.savez_compressed(
        buf,
        qpos=np.zeros((steps, spec.nq)),
        qvel=np.zeros((steps, spec.nv)),
        observations=np.zeros((steps, spec.obs_dim), np.float32),
        actions=np.zeros((steps, spec.act_dim), np.float32),
    )
    return buf.getvalue()


def test_the_small_file_that_made_3333_segments_is_refused_by_default():
    project = make_project()
    api = _token_client(ML_ENGINEER)
    payload = _zeros_npz(100_000)
    assert len(payload) < 30_000  # the finding: a 25 kB .npz, 3,333 segments and render tasks
    before = _media_files()

    refused = _upload(api, project, payload)

    assert refused.status_code == 413
    body = refused.json()
    assert body["code"] == "quota_exceeded" and body["field"] == "file"
    assert body["quota"] == {
        "name": "max_segments_per_upload",
        "limit": 200,
        "requested": 3333,
        "in_use": None,
        "unit": "segments",
    }
    assert "3,333 segments" in body["detail"] and "at most 200 per upload" in body["detail"]
    assert f"/projects/{project.pk}/settings/" in body["detail"]  # how to raise it
    assert f"PATCH /api/v1/projects/{project.pk}/quotas" in body["detail"]
    assert _nothing_stored(project) and _media_files() == before


def test_raising_one_quota_meets_the_next_one_the_render_queue():
    project = make_project(max_segments_per_upload=5000)
    api = _token_client(ML_ENGINEER)

    refused = _upload(api, project, _zeros_npz(100_000))

    assert refused.status_code == 429 and refused["Retry-After"] == "60"
    body = refused.json()
    assert body["quota"] == {
        "name": "max_render_frames_queued",
        "limit": 36_000,
        "requested": 3333 * CLIP_FRAMES,
        "in_use": 0,
        "unit": "frames",
    }
    assert "149,985 video frames" in body["detail"]
    assert _nothing_stored(project)


def test_project_total_of_segments_counts_what_it_holds():
    project = make_project(max_segments=5)
    api = _token_client(ML_ENGINEER)
    assert _upload(api, project, _segments_npz(3, seed=1)).status_code == 201

    refused = _upload(api, project, _segments_npz(3, seed=2))

    assert refused.status_code == 422
    assert refused.json()["quota"] == {
        "name": "max_segments",
        "limit": 5,
        "requested": 3,
        "in_use": 3,
        "unit": "segments",
    }
    assert "holds 3 of at most 5" in refused.json()["detail"]
    assert Trajectory.objects.filter(project=project).count() == 1 and project.segments.count() == 3
    assert _upload(api, project, _segments_npz(2, seed=3)).status_code == 201  # what still fits is taken


def test_render_queue_refuses_until_clips_have_rendered():
    project = make_project(max_render_frames_queued=100)  # two clips of 45 frames, not three
    api = _token_client(ML_ENGINEER)
    first = _upload(api, project, _segments_npz(2, seed=1))
    assert first.status_code == 201

    refused = _upload(api, project, _segments_npz(1, seed=2))
    assert refused.status_code == 429 and int(refused["Retry-After"]) > 0
    assert refused.json()["quota"]["in_use"] == 2 * CLIP_FRAMES
    assert Trajectory.objects.filter(project=project).count() == 1

    mark_clips_ready(list(Trajectory.objects.filter(project=project)))
    assert _upload(api, project, _segments_npz(1, seed=2)).status_code == 201


def test_upload_bytes_over_the_project_quota_is_413_before_anything_is_read():
    project = make_project(max_upload_mib=1)
    api = _token_client(ML_ENGINEER)
    payload = _segments_npz(180)  # about 1.3 MiB of random floats
    assert len(payload) > 1024 * 1024

    refused = _upload(api, project, payload)

    assert refused.status_code == 413
    assert refused.json()["quota"] == {
        "name": "max_upload_mib",
        "limit": 1024 * 1024,
        "requested": len(payload),
        "in_use": None,
        "unit": "bytes",
    }
    assert "max_upload_mib = 1" in refused.json()["detail"]
    assert _nothing_stored(project)


def test_a_rollout_over_the_quota_is_refused_before_it_is_simulated():
    project = make_project(max_segments_per_upload=10)
    with pytest.raises(QuotaExceeded) as info:
        trajectory_rollout(project=project, policy="random", steps=11 * SEGMENT_STEPS, seed=0)
    assert info.value.field == "steps" and info.value.quota["requested"] == 11
    assert _nothing_stored(project)
    assert trajectory_rollout(project=project, policy="random", steps=10 * SEGMENT_STEPS, seed=0).segments.count() == 10


def test_the_pm_upload_page_answers_the_quota_refusal_as_json():
    project = make_project(max_segments_per_upload=2)
    pm = Client()
    pm.force_login(make_user("pm", role=PROJECT_MANAGER))
    page = pm.get(f"/projects/{project.pk}/upload/")
    assert b"2 segments (3 s) per upload" in page.content

    refused = pm.post(
        f"/projects/{project.pk}/upload/",
        {"file": SimpleUploadedFile("run.npz", _segments_npz(3)), "source": "upload"},
        headers={"Accept": "application/json"},
    )

    assert refused.status_code == 413
    assert refused.json()["code"] == "quota_exceeded" and refused.json()["quota"]["name"] == "max_segments_per_upload"
    assert _nothing_stored(project)


# --- setting the quotas --------------------------------------------------------------------


def test_quotas_are_read_by_ml_engineers_and_changed_by_project_managers():
    project = make_project()
    ml, pm = _token_client(ML_ENGINEER), _token_client(PROJECT_MANAGER)
    assert _upload(ml, project, _segments_npz(2)).status_code == 201

    shown = ml.get(f"/api/v1/projects/{project.pk}/quotas")
    assert shown.status_code == 200
    assert shown.json() == {
        "max_upload_mib": 50,
        "max_segments_per_upload": 200,
        "max_segments": 20_000,
        "max_render_frames_queued": 36_000,
        "site_max_upload_mib": 50,
        "usage": {"segments": 2, "render_frames_queued": 2 * CLIP_FRAMES},
    }
    url = f"/api/v1/projects/{project.pk}/quotas"
    denied = ml.patch(url, {"max_segments_per_upload": 5000}, content_type="application/json")
    assert denied.status_code == 403 and "project managers" in denied.json()["detail"]

    changed = pm.patch(url, {"max_segments_per_upload": 5000, "max_segments": 100}, content_type="application/json")

    assert changed.status_code == 200, changed.content
    assert changed.json()["max_segments_per_upload"] == 5000 and changed.json()["max_segments"] == 100
    project.refresh_from_db()
    assert (project.max_segments_per_upload, project.max_segments, project.max_upload_mib) == (5000, 100, 50)


@pytest.mark.parametrize(
    ("body", "field", "phrase"),
    [
        ({"max_segments": 0}, "max_segments", "greater than or equal to 1"),
        ({"max_segments_per_upload": "many"}, "max_segments_per_upload", "valid integer"),
        ({"max_upload_mib": 51}, "max_upload_mib", "CLIPWISE_UPLOAD_MAX_BYTES"),
        ({"max_render_frames_queued": 10**9}, "max_render_frames_queued", "less than or equal to 100000000"),
        ({"votes_per_pair": 9}, "votes_per_pair", "not a quota"),
    ],
)
def test_bad_quota_values_are_400_with_the_field_and_change_nothing(body, field, phrase):
    project = make_project()
    response = _token_client(PROJECT_MANAGER).patch(
        f"/api/v1/projects/{project.pk}/quotas", body, content_type="application/json"
    )
    assert response.status_code == 400
    assert response.json()["field"] == field and phrase in response.json()["detail"]
    project.refresh_from_db()
    assert (project.max_segments, project.max_upload_mib, project.votes_per_pair) == (20_000, 50, 3)


def test_the_pm_settings_page_edits_the_quotas():
    project = make_project()
    pm = Client()
    pm.force_login(make_user("pm", role=PROJECT_MANAGER))
    page = pm.get(f"/projects/{project.pk}/settings/")
    assert b"<legend>Quotas</legend>" in page.content and b'name="max_render_frames_queued"' in page.content
    form = {name: value for name, value in page.context["form"].initial.items() if value is not None}
    form = {**{k: v for k, v in form.items() if k in page.context["form"].fields}, "max_segments_per_upload": 40}

    saved = pm.post(f"/projects/{project.pk}/settings/", form)
    assert saved.status_code == 302
    project.refresh_from_db()
    assert project.max_segments_per_upload == 40

    too_big = pm.post(f"/projects/{project.pk}/settings/", {**form, "max_upload_mib": 500})
    assert too_big.status_code == 400
    assert "CLIPWISE_UPLOAD_MAX_BYTES" in too_big.context["form"].errors["max_upload_mib"][0]
    project.refresh_from_db()
    assert project.max_upload_mib == 50


# --- two uploads at once -------------------------------------------------------------------


@pytest.mark.django_db(transaction=True)
def test_two_uploads_at_once_over_the_project_total_one_is_refused():
    project = make_project(max_segments=5)  # each upload makes 3: one fits, both do not
    clients = [_token_client(ML_ENGINEER) for _ in range(2)]
    payloads = [_segments_npz(3, seed=s) for s in (1, 2)]
    answers: list[int] = []
    assert clients[0].get(f"/api/v1/projects/{project.pk}/quotas").status_code == 200  # URLs and views loaded

    def upload(i: int) -> None:
        try:
            answers.append(_upload(clients[i], project, payloads[i]).status_code)
        finally:
            connections.close_all()

    # Hold the project's row, start both uploads and let them go once both wait for it: they are
    # then counted one after the other, whatever the order they arrive in.
    with transaction.atomic():
        Project.objects.select_for_update().get(pk=project.pk)
        threads = [threading.Thread(target=upload, args=(i,)) for i in range(2)]
        for t in threads:
            t.start()

        def waiting_for_the_row() -> bool:
            with connection.cursor() as cursor:
                cursor.execute("SELECT pg_stat_clear_snapshot()")  # else this transaction sees its first snapshot
                cursor.execute(
                    "SELECT count(*) FROM pg_stat_activity WHERE datname = current_database() "
                    "AND wait_event_type = 'Lock' AND pid <> pg_backend_pid()"
                )
                return cursor.fetchone()[0] == 2

        wait_until(waiting_for_the_row, timeout=60, what="both uploads to wait for the project's row")
    for t in threads:
        t.join(timeout=60)

    assert sorted(answers) == [201, 422]
    assert Trajectory.objects.filter(project=project).count() == 1 and project.segments.count() == 3
    assert Clip.objects.filter(segment__project=project).count() == 3
