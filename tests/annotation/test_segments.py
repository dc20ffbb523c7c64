"""Segmenting: fixed windows of the project's length in simulated seconds, with true returns."""

import numpy as np
import pytest

from annotation.media.segments import segment_steps, segments_cut
from annotation.media.trajectories import trajectory_create_from_upload
from annotation.sim.rollout import from_npz

from factories import make_project, npz_bytes, trajectory_arrays

pytestmark = pytest.mark.django_db


def test_default_segment_is_one_and_a_half_simulated_seconds():
    assert segment_steps(make_project(environment="HalfCheetah-v5")) == 30  # dt 0.05 s
    assert segment_steps(make_project(environment="Reacher-v5")) == 75  # dt 0.02 s
    assert segment_steps(make_project(environment="Hopper-v5")) == 188  # dt 0.008 s


def test_segment_length_is_configurable_per_project_and_returns_are_summed():
    project = make_project(segment_seconds=1.0)
    arrays = trajectory_arrays(steps=70)
    arrays["successes"] = np.zeros(70, bool)
    arrays["successes"][45] = True
    traj = trajectory_create_from_upload(project=project, fileobj=npz_bytes(**arrays))
    segments = list(traj.segments.order_by("start"))
    assert [(s.start, s.length) for s in segments] == [(0, 20), (20, 20), (40, 20)]
    for seg in segments:
        assert seg.true_return == pytest.approx(float(arrays["rewards"][seg.start : seg.start + 20].sum()), rel=1e-5)
    assert [s.success for s in segments] == [False, False, True]


def test_cutting_again_adds_nothing():
    project = make_project()
    traj = trajectory_create_from_upload(project=project, fileobj=npz_bytes(**trajectory_arrays(steps=60)))
    with traj.data.open("rb") as fh:
        arrays = from_npz(fh)
    assert segments_cut(trajectory=traj, arrays=arrays) == []
    assert traj.segments.count() == 2
