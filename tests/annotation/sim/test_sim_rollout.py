"""Rollouts in every supported environment, and the .npz trajectory format."""

import io
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from annotation.sim.envs import SUPPORTED_ENVS, env_spec  # noqa: E402
from annotation.sim.policies import make_policy  # noqa: E402
from annotation.sim.rollout import TrajectoryArrays, from_npz, rollout, to_npz_bytes  # noqa: E402
from annotation.sim.validation import validate_npz  # noqa: E402


@pytest.mark.parametrize("kind", ["random", "gait"])
@pytest.mark.parametrize("env_id", SUPPORTED_ENVS)
def test_rollout_shapes_in_every_env(env_id, kind):
    spec = env_spec(env_id)
    traj = rollout(env_id, make_policy(kind, spec), steps=20, rng=np.random.default_rng(0))
    t = len(traj)
    assert 1 <= t <= 20
    assert traj.qpos.shape == (t, spec.nq) and traj.qpos.dtype == np.float64
    assert traj.qvel.shape == (t, spec.nv) and traj.qvel.dtype == np.float64
    assert traj.observations.shape == (t, spec.obs_dim) and traj.observations.dtype == np.float32
    assert traj.actions.shape == (t, spec.act_dim) and traj.actions.dtype == np.float32
    assert traj.rewards is not None and traj.rewards.shape == (t,)
    for arr in (traj.qpos, traj.qvel, traj.observations, traj.actions, traj.rewards):
        assert np.all(np.isfinite(arr))
    assert np.all(traj.actions >= spec.low) and np.all(traj.actions <= spec.high)
    if env_id == "Reacher-v5":
        assert traj.successes is not None and traj.successes.shape == (t,) and traj.successes.dtype == bool
    else:
        assert traj.successes is None


def test_row_t_is_the_state_observation_t_was_taken_in():
    # HalfCheetah observes qpos[1:] (root x excluded) then qvel.
    traj = rollout("HalfCheetah-v5", make_policy("gait", "HalfCheetah-v5"), steps=15, rng=np.random.default_rng(3))
    np.testing.assert_allclose(traj.observations[:, :8], traj.qpos[:, 1:], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(traj.observations[:, 8:], traj.qvel, rtol=1e-5, atol=1e-5)
    assert not np.allclose(traj.qpos[0], traj.qpos[-1])


def test_rollout_is_reproducible_from_the_generator():
    a = rollout("Hopper-v5", make_policy("random", "Hopper-v5"), steps=25, rng=np.random.default_rng(7))
    b = rollout("Hopper-v5", make_policy("random", "Hopper-v5"), steps=25, rng=np.random.default_rng(7))
    c = rollout("Hopper-v5", make_policy("random", "Hopper-v5"), steps=25, rng=np.random.default_rng(8))
    np.testing.assert_array_equal(a.qpos, b.qpos)
    np.testing.assert_array_equal(a.actions, b.actions)
    assert not np.array_equal(a.actions[: len(c)], c.actions[: len(a)])


def test_rollout_stops_early_at_termination():
    # A random Hopper falls over well within 1000 steps; the trajectory ends there.
    traj = rollout("Hopper-v5", make_policy("random", "Hopper-v5"), steps=1000, rng=np.random.default_rng(0))
    assert 1 <= len(traj) < 1000
    assert traj.rewards.shape == (len(traj),)


def test_rollout_runs_past_gymnasiums_episode_limit():
    traj = rollout("Reacher-v5", make_policy("gait", "Reacher-v5"), steps=80, rng=np.random.default_rng(0))
    assert len(traj) == 80  # Gymnasium's own limit for Reacher is 50


@pytest.mark.parametrize("steps", [0, -3, 2.5, True])
def test_rollout_rejects_bad_step_counts(steps):
    with pytest.raises(ValueError, match="steps"):
        rollout("Swimmer-v5", make_policy("random", "Swimmer-v5"), steps=steps, rng=np.random.default_rng(0))


def test_rollout_rejects_wrong_action_shape():
    class Bad:
        def reset(self, rng):
            pass

        def act(self, obs, t):
            return np.zeros(3)

    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        rollout("Swimmer-v5", Bad(), steps=5, rng=np.random.default_rng(0))


def test_npz_round_trip_and_validation():
    traj = rollout("Reacher-v5", make_policy("gait", "Reacher-v5"), steps=30, rng=np.random.default_rng(1))
    payload = to_npz_bytes(traj)
    for source in (payload, io.BytesIO(payload)):
        back = from_npz(source)
        for name in ("qpos", "qvel", "observations", "actions", "rewards", "successes"):
            np.testing.assert_array_equal(getattr(back, name), getattr(traj, name))
    checked = validate_npz(payload, "Reacher-v5")
    np.testing.assert_array_equal(checked.qpos, traj.qpos)
    np.testing.assert_array_equal(checked.successes, traj.successes)


def test_npz_without_optional_arrays(tmp_path):
    traj = rollout("Swimmer-v5", make_policy("random", "Swimmer-v5"), steps=10, rng=np.random.default_rng(1))
    traj.rewards = None
    path = tmp_path / "t.npz"
    path.write_bytes(to_npz_bytes(traj))
    back = from_npz(str(path))
    assert back.rewards is None and back.successes is None
    assert len(back) == 10


def test_window_and_length_checks():
    traj = rollout("Swimmer-v5", make_policy("random", "Swimmer-v5"), steps=10, rng=np.random.default_rng(1))
    w = traj.window(2, 5)
    assert w.length == 5
    np.testing.assert_array_equal(w.qpos, traj.qpos[2:7])
    with pytest.raises(ValueError):
        traj.window(8, 5)
    with pytest.raises(ValueError, match="qvel has 9 rows"):
        TrajectoryArrays(qpos=traj.qpos, qvel=traj.qvel[:9], observations=traj.observations, actions=traj.actions)
