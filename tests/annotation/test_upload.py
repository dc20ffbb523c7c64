"""Trajectory upload: a valid .npz is stored and cut; every refusal names the problem and stores nothing."""

from pathlib import Path

import numpy as np
import pytest
from django.conf import settings
from django.core.management import call_command
from django.core.management.base import CommandError

from annotation.core.errors import ClipwiseError
from annotation.media.trajectories import trajectory_create_from_upload
from annotation.models import Clip, Segment, Trajectory

from factories import make_project, npz_bytes, trajectory_arrays

pytestmark = pytest.mark.django_db


def _media_files() -> set[Path]:
    root = Path(settings.MEDIA_ROOT) / "trajectories"
    return set(root.rglob("*")) if root.exists() else set()


def test_valid_upload_is_stored_and_cut_into_pending_clips():
    project = make_project()
    traj = trajectory_create_from_upload(project=project, fileobj=npz_bytes(**trajectory_arrays(steps=95)))
    assert traj.length == 95 and traj.obs_dim == 17 and traj.act_dim == 6
    assert traj.has_rewards and not traj.has_successes
    # HalfCheetah steps are 0.05 s, so a 1.5 s segment is 30 steps: 3 whole segments, the tail dropped.
    assert list(traj.segments.values_list("start", "length")) == [(0, 30), (30, 30), (60, 30)]
    assert Clip.objects.filter(segment__trajectory=traj, status=Clip.Status.PENDING).count() == 3
    assert traj.data.storage.exists(traj.data.name)


def _without(key):
    arrays = trajectory_arrays()
    del arrays[key]
    return npz_bytes(**arrays)


def _with(**changes):
    arrays = trajectory_arrays()
    arrays.update(changes)
    return npz_bytes(**arrays)


def _nan_qvel():
    arrays = trajectory_arrays()
    arrays["qvel"][7, 2] = np.nan
    return npz_bytes(**arrays)


REFUSALS = {
    "not an npz": (b"this is not a numpy archive", "file", "npz"),
    "missing qpos": (_without("qpos"), "qpos", "missing"),
    "missing actions": (_without("actions"), "actions", "missing"),
    "qpos wrong width": (_with(qpos=np.zeros((90, 8))), "qpos", "9"),
    "actions wrong width": (_with(actions=np.zeros((90, 5), np.float32)), "actions", "6"),
    "observations 1-D": (_with(observations=np.zeros(90, np.float32)), "observations", "2-d"),
    "non-finite qvel": (_nan_qvel(), "qvel", "finite"),
    "lengths disagree": (_with(actions=np.zeros((80, 6), np.float32)), "actions", "80"),
    "text dtype": (_with(rewards=np.array(["a"] * 90)), "rewards", "numeric"),
    "unknown key": (_with(extra_stuff=np.zeros(3)), "extra_stuff", "unexpected"),
    "too short for a segment": (npz_bytes(**trajectory_arrays(steps=20)), "actions", "segment"),
}


@pytest.mark.parametrize("case", sorted(REFUSALS))
def test_refusal_names_field_and_problem_and_stores_nothing(case):
    project = make_project()
    payload, field, phrase = REFUSALS[case]
    before = _media_files()
    with pytest.raises(ClipwiseError) as info:
        trajectory_create_from_upload(project=project, fileobj=payload)
    assert info.value.field == field
    assert field in info.value.message
    assert phrase.lower() in info.value.message.lower()
    assert Trajectory.objects.count() == 0 and Segment.objects.count() == 0 and Clip.objects.count() == 0
    assert _media_files() == before


def test_pickled_object_array_is_refused():
    project = make_project()
    arrays = trajectory_arrays()
    arrays["qpos"] = np.array([{"evil": 1}] * 90, dtype=object)
    with pytest.raises(ClipwiseError) as info:
        trajectory_create_from_upload(project=project, fileobj=npz_bytes(**arrays))
    assert info.value.field == "qpos"
    assert Trajectory.objects.count() == 0


def test_oversize_upload_is_refused(settings):
    settings.CLIPWISE_UPLOAD_MAX_BYTES = 10_000
    project = make_project()
    with pytest.raises(ClipwiseError, match="this site accepts at most 10,000 bytes") as info:
        trajectory_create_from_upload(project=project, fileobj=npz_bytes(**trajectory_arrays(steps=200)))
    assert info.value.field == "file" and info.value.status_code == 413
    assert "CLIPWISE_UPLOAD_MAX_BYTES" in info.value.message
    assert Trajectory.objects.count() == 0


def test_same_content_twice_is_refused_and_keeps_the_first():
    project = make_project()
    payload = npz_bytes(**trajectory_arrays())
    first = trajectory_create_from_upload(project=project, fileobj=payload)
    files = _media_files()
    with pytest.raises(ClipwiseError, match="already in project"):
        trajectory_create_from_upload(project=project, fileobj=payload)
    assert list(Trajectory.objects.values_list("pk", flat=True)) == [first.pk]
    assert _media_files() == files


def test_management_command_uploads_and_reports_refusals(tmp_path, capsys):
    project = make_project()
    good = tmp_path / "good.npz"
    good.write_bytes(npz_bytes(**trajectory_arrays(steps=60)))
    call_command("import_trajectory", str(project.pk), str(good))
    assert "2 segments" in capsys.readouterr().out
    bad = tmp_path / "bad.npz"
    bad.write_bytes(_without("qvel"))
    with pytest.raises(CommandError, match="qvel"):
        call_command("import_trajectory", project.name, str(bad))
    assert Trajectory.objects.count() == 1
