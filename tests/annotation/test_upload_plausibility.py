"""Uploaded states that make no physical sense (qpos times 50) are warned about; the uploader may accept the warnings."""

import numpy as np
import pytest
from django.core.files.uploadedfile import SimpleUploadedFile
from django.test import Client

from annotation.access.roles import ML_ENGINEER
from annotation.access.tokens import token_create
from annotation.core.errors import ClipwiseError
from annotation.media.trajectories import trajectory_create_from_upload
from annotation.models import Trajectory
from annotation.sim.policies import make_policy
from annotation.sim.rollout import rollout
from annotation.sim.validation import plausibility_warnings

from factories import make_project, make_user, npz_bytes

pytestmark = pytest.mark.django_db


def _rollout_arrays(steps: int = 60, *, scale: float = 1.0, seed: int = 0) -> dict[str, np.ndarray]:
    t = rollout("HalfCheetah-v5", make_policy("gait", "HalfCheetah-v5"), steps=steps, rng=np.random.default_rng(seed))
    return {
        "qpos": t.qpos * scale,
        "qvel": t.qvel,
        "observations": t.observations,
        "actions": t.actions,
        "rewards": t.rewards,
    }


@pytest.mark.parametrize("env_id", ["HalfCheetah-v5", "Hopper-v5", "Walker2d-v5", "Ant-v5", "Swimmer-v5", "Reacher-v5"])
def test_real_rollouts_raise_no_warning_and_the_same_states_times_50_do(env_id):
    for policy in ("random", "gait"):
        t = rollout(env_id, make_policy(policy, env_id), steps=400, rng=np.random.default_rng(3))
        assert plausibility_warnings(env_id, t.qpos) == [], (env_id, policy)
        assert plausibility_warnings(env_id, t.qpos * 50), (env_id, policy)


def test_a_floating_cheetah_is_named_with_its_height_and_the_joints_that_break_their_limits():
    warnings = plausibility_warnings("HalfCheetah-v5", _rollout_arrays(scale=50)["qpos"])
    assert warnings[0].startswith("qpos[:, 1] (the root height) is outside -0.5 to 1.5")
    assert any("joint 'fthigh'" in w and "far outside its range -1.00 to 0.70" in w for w in warnings)
    assert len(warnings) <= 6


def test_the_service_refuses_implausible_states_unless_the_warnings_are_accepted():
    project = make_project()
    payload = npz_bytes(**_rollout_arrays(scale=50))
    with pytest.raises(ClipwiseError) as refused:
        trajectory_create_from_upload(project=project, fileobj=payload)
    assert refused.value.code == "implausible_states" and refused.value.field == "qpos"
    assert "root height" in refused.value.message and "accept the warnings" in refused.value.message
    assert not Trajectory.objects.filter(project=project).exists()
    stored = trajectory_create_from_upload(project=project, fileobj=payload, accept_warnings=True)
    assert stored.pk and stored.warnings and stored.warnings[0].startswith("qpos[:, 1]")
    plain = trajectory_create_from_upload(project=project, fileobj=npz_bytes(**_rollout_arrays(seed=1)))
    assert plain.warnings == []


def test_the_api_refuses_with_the_warnings_and_returns_them_once_accepted():
    project = make_project()
    ml = make_user("mle-upload", role=ML_ENGINEER)
    _, secret = token_create(user=ml, name="w", can_read=True, can_write=True)
    client = Client(headers={"Authorization": f"Token {secret}"})
    url = f"/api/v1/projects/{project.pk}/trajectories"
    payload = npz_bytes(**_rollout_arrays(scale=50))

    r = client.post(url, {"file": SimpleUploadedFile("x50.npz", payload)})
    assert r.status_code == 400
    body = r.json()
    assert body["code"] == "implausible_states" and body["field"] == "qpos" and "root height" in body["detail"]

    r = client.post(url, {"file": SimpleUploadedFile("x50.npz", payload), "accept_warnings": "true"})
    assert r.status_code == 201
    assert r.json()["warnings"][0].startswith("qpos[:, 1] (the root height)")
    r = client.post(url, {"file": SimpleUploadedFile("ok.npz", npz_bytes(**_rollout_arrays(seed=2)))})
    assert r.status_code == 201 and r.json()["warnings"] == []


def test_the_admin_upload_shows_the_warnings_and_stores_after_the_box_is_ticked():
    project = make_project()
    admin = make_user("root", is_staff=True, is_superuser=True)
    client = Client()
    client.force_login(admin)
    url = "/admin/annotation/trajectory/add/"
    payload = npz_bytes(**_rollout_arrays(scale=50))
    form = {"project": project.pk, "source": "upload", "policy_name": "", "training_step": ""}
    r = client.post(url, {**form, "upload": SimpleUploadedFile("x50.npz", payload)})
    html = r.content.decode()
    assert r.status_code == 200 and "the root height" in html and "Tick this box to store it anyway." in html
    assert not Trajectory.objects.filter(project=project).exists()
    r = client.post(
        url, {**form, "upload": SimpleUploadedFile("x50.npz", payload), "accept_warnings": "on"}, follow=True
    )
    assert Trajectory.objects.filter(project=project).count() == 1
    assert "Accepted warning: qpos[:, 1] (the root height)" in r.content.decode()
