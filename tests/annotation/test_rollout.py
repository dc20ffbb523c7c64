"""Rollouts: every supported environment yields a stored trajectory of the right shape."""

import pytest

from annotation.media.segments import segment_steps
from annotation.media.trajectories import trajectory_rollout
from annotation.sim.envs import SUPPORTED_ENVS, env_spec

from factories import make_project

pytestmark = pytest.mark.django_db


@pytest.mark.parametrize("env_id", SUPPORTED_ENVS)
@pytest.mark.parametrize("policy", ["random", "gait"])
def test_rollout_is_stored_in_every_environment(env_id, policy):
    project = make_project(environment=env_id, segment_seconds=0.4)
    spec = env_spec(env_id)
    traj = trajectory_rollout(project=project, policy=policy, steps=120, seed=1)
    assert 1 <= traj.length <= 120
    assert (traj.obs_dim, traj.act_dim) == (spec.obs_dim, spec.act_dim)
    assert traj.has_rewards and traj.true_return is not None
    assert traj.segments.count() == traj.length // segment_steps(project)


def test_gait_runs_forward_better_than_random_on_halfcheetah():
    project = make_project()
    random = trajectory_rollout(project=project, policy="random", steps=200, seed=3)
    gait = trajectory_rollout(project=project, policy="gait", steps=200, seed=3)
    assert gait.true_return > random.true_return + 50
