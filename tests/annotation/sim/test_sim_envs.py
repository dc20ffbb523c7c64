"""Supported environments and their sizes."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

from annotation.sim.envs import SUPPORTED_ENVS, EnvSpec, UnknownEnvironment, env_spec, make_env  # noqa: E402

EXPECTED = {
    # env_id: (nq, nv, obs_dim, act_dim, dt)
    "HalfCheetah-v5": (9, 9, 17, 6, 0.05),
    "Hopper-v5": (6, 6, 11, 3, 0.008),
    "Walker2d-v5": (9, 9, 17, 6, 0.008),
    "Swimmer-v5": (5, 5, 8, 2, 0.04),
    "Ant-v5": (15, 14, 105, 8, 0.05),  # default observation includes contact forces
    "Reacher-v5": (4, 4, 10, 2, 0.02),
}


@pytest.mark.parametrize("env_id", SUPPORTED_ENVS)
def test_env_spec_sizes(env_id):
    spec = env_spec(env_id)
    assert isinstance(spec, EnvSpec)
    assert (spec.nq, spec.nv, spec.obs_dim, spec.act_dim) == EXPECTED[env_id][:4]
    assert spec.dt == pytest.approx(EXPECTED[env_id][4])
    assert len(spec.action_low) == len(spec.action_high) == spec.act_dim
    assert all(lo < hi for lo, hi in zip(spec.action_low, spec.action_high, strict=True))


def test_env_spec_is_cached_and_frozen():
    spec = env_spec("HalfCheetah-v5")
    assert env_spec("HalfCheetah-v5") is spec
    with pytest.raises(AttributeError):
        spec.nq = 3  # type: ignore[misc]


@pytest.mark.parametrize("bad", ["HalfCheetah-v4", "CartPole-v1", "", None])
def test_unknown_environment_lists_supported_ids(bad):
    with pytest.raises(UnknownEnvironment) as info:
        env_spec(bad)
    assert isinstance(info.value, ValueError)
    assert "unknown environment" in str(info.value)
    for env_id in SUPPORTED_ENVS:
        assert env_id in str(info.value)
    with pytest.raises(UnknownEnvironment):
        make_env(bad)


def test_make_env_observation_matches_spec():
    env = make_env("Ant-v5")
    try:
        obs, _ = env.reset(seed=0)
        assert obs.shape == (env_spec("Ant-v5").obs_dim,)
    finally:
        env.close()
