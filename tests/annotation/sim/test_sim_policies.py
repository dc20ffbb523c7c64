"""Random, scripted and TorchScript policies."""

import os
import warnings

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from annotation.sim.envs import env_spec  # noqa: E402
from annotation.sim.policies import (  # noqa: E402
    GaitPolicy,
    Policy,
    RandomPolicy,
    TorchScriptPolicy,
    make_policy,
)
from annotation.sim.rollout import rollout  # noqa: E402

SEGMENT = 30


def segment_returns(env_id, kind, *, seeds, steps):
    """True return of each back-to-back 30-step segment over a few rollouts."""
    out = []
    for seed in seeds:
        traj = rollout(env_id, make_policy(kind, env_id), steps=steps, rng=np.random.default_rng(seed))
        n = len(traj) // SEGMENT
        out.extend(traj.rewards[: n * SEGMENT].reshape(n, SEGMENT).sum(axis=1))
    return np.asarray(out)


def test_halfcheetah_gait_runs_forward_much_better_than_random():
    gait = segment_returns("HalfCheetah-v5", "gait", seeds=[0, 1], steps=300)
    rand = segment_returns("HalfCheetah-v5", "random", seeds=[0, 1], steps=300)
    # Measured: gait about +66 per segment (about 2.2 m/s), random about -11.
    assert gait.mean() > 30.0
    assert gait.mean() > rand.mean() + 30.0
    assert (gait > rand.max()).mean() > 0.9


def test_halfcheetah_gait_moves_forward_and_stays_upright():
    traj = rollout("HalfCheetah-v5", make_policy("gait", "HalfCheetah-v5"), steps=200, rng=np.random.default_rng(5))
    assert traj.qpos[-1, 0] - traj.qpos[0, 0] > 10.0 * 0.5  # > 0.5 m/s over 10 s
    assert np.abs(traj.qpos[:, 2]).max() < 1.2  # torso pitch: never on its back


@pytest.mark.parametrize("env_id", ["Hopper-v5", "Walker2d-v5"])
def test_walker_gaits_stay_up_longer_than_random(env_id):
    gait = rollout(env_id, make_policy("gait", env_id), steps=300, rng=np.random.default_rng(0))
    rand = rollout(env_id, make_policy("random", env_id), steps=300, rng=np.random.default_rng(0))
    assert len(gait) == 300
    assert len(rand) < len(gait)


def test_reacher_gait_reaches_the_target():
    rng = np.random.default_rng(0)
    reached, gait_ret, rand_ret = 0, [], []
    for _ in range(4):
        seed = int(rng.integers(1 << 30))
        g = rollout("Reacher-v5", make_policy("gait", "Reacher-v5"), steps=50, rng=np.random.default_rng(seed))
        r = rollout("Reacher-v5", make_policy("random", "Reacher-v5"), steps=50, rng=np.random.default_rng(seed))
        reached += bool(g.successes.any())
        gait_ret.append(g.rewards.sum())
        rand_ret.append(r.rewards.sum())
    assert reached >= 2
    assert np.mean(gait_ret) > np.mean(rand_ret) + 10.0


def test_gait_start_phase_varies_with_the_generator():
    spec = env_spec("Swimmer-v5")
    a, b = GaitPolicy(spec), GaitPolicy(spec)
    a.reset(np.random.default_rng(1))
    b.reset(np.random.default_rng(2))
    obs = np.zeros(spec.obs_dim)
    assert not np.allclose(a.act(obs, 0), b.act(obs, 0))


def test_random_policy_stays_in_bounds_and_follows_the_generator():
    spec = env_spec("Ant-v5")
    p, q = RandomPolicy(spec), RandomPolicy(spec)
    p.reset(np.random.default_rng(4))
    q.reset(np.random.default_rng(4))
    acts = np.stack([p.act(np.zeros(spec.obs_dim), t) for t in range(200)])
    assert acts.shape == (200, spec.act_dim)
    assert acts.min() >= -1.0 and acts.max() <= 1.0 and acts.std() > 0.4
    np.testing.assert_array_equal(acts[0], q.act(np.zeros(spec.obs_dim), 0))


def test_noise_is_clipped_to_bounds():
    p = make_policy("gait", "HalfCheetah-v5", noise_std=5.0)
    p.reset(np.random.default_rng(0))
    acts = np.stack([p.act(np.zeros(17), t) for t in range(50)])
    assert acts.min() >= -1.0 and acts.max() <= 1.0


def _scripted(tmp_path, in_dim, out_dim, name="policy.pt"):
    torch = pytest.importorskip("torch")
    torch.manual_seed(0)
    module = torch.nn.Sequential(torch.nn.Linear(in_dim, 16), torch.nn.Tanh(), torch.nn.Linear(16, out_dim))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # torch 2.14 deprecates TorchScript
        scripted = torch.jit.script(module)
        path = tmp_path / name
        scripted.save(str(path))
    return module, path


def test_torchscript_policy_drives_a_rollout(tmp_path):
    torch = pytest.importorskip("torch")
    spec = env_spec("HalfCheetah-v5")
    module, path = _scripted(tmp_path, spec.obs_dim, spec.act_dim)
    policy = make_policy("torchscript", spec, path=path)
    assert isinstance(policy, TorchScriptPolicy) and isinstance(policy, Policy)
    traj = rollout("HalfCheetah-v5", policy, steps=10, rng=np.random.default_rng(0))
    assert len(traj) == 10
    with torch.no_grad():
        expected = module(torch.from_numpy(traj.observations[:1])).numpy()[0]
    np.testing.assert_allclose(traj.actions[0], np.clip(expected, -1, 1), rtol=1e-5, atol=1e-6)


def test_torchscript_policy_refuses_bad_checkpoints(tmp_path):
    spec = env_spec("HalfCheetah-v5")
    _module, wrong = _scripted(tmp_path, spec.obs_dim, 3, name="wrong.pt")
    policy = make_policy("torchscript", spec, path=wrong)
    policy.reset(np.random.default_rng(0))
    with pytest.raises(RuntimeError, match="needs 6 action values"):
        policy.act(np.zeros(spec.obs_dim), 0)
    with pytest.raises(FileNotFoundError):
        make_policy("torchscript", spec, path=tmp_path / "missing.pt")
    with pytest.raises(ValueError, match="local file"):
        make_policy("torchscript", spec, path="https://example.com/policy.pt")
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint")
    with pytest.raises(RuntimeError, match="could not load"):
        make_policy("torchscript", spec, path=garbage)


def test_make_policy_rejects_unknown_kinds_and_misplaced_paths():
    with pytest.raises(ValueError, match="random, gait, torchscript"):
        make_policy("ppo", "HalfCheetah-v5")
    with pytest.raises(ValueError, match="needs the path"):
        make_policy("torchscript", "HalfCheetah-v5")
    with pytest.raises(ValueError, match="no checkpoint path"):
        make_policy("random", "HalfCheetah-v5", path="x.pt")
    assert isinstance(make_policy("gait", "HalfCheetah-v5", path=None), GaitPolicy)
