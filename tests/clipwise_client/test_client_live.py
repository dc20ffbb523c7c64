"""The Python client and its CLI against a live server: upload, export, refusals; the Gym wrapper and SB3 callback."""

import io
import json
import zipfile

import numpy as np
import pytest

from annotation.access.roles import ANNOTATOR, ML_ENGINEER
from annotation.access.tokens import token_create
from annotation.models import Choice, Trajectory
from annotation.sim.envs import env_spec
from annotation.sim.validation import validate_npz
from clipwise_client import Client, ClipwiseApiError, trajectory_npz
from clipwise_client.cli import main as cli_main
from reward_models.models import SyntheticAnnotator

from factories import make_judged_pairs, make_project, make_ready_segments, make_user, trajectory_arrays

live = pytest.mark.django_db(transaction=True)


def _client(live_server, *, read=True, write=True) -> Client:
    user = make_user(f"mle{make_user_counter()}", role=ML_ENGINEER)
    _, secret = token_create(user=user, name="client test", can_read=read, can_write=write)
    return Client(live_server.url, secret, timeout=30)


def make_user_counter(state=[0]) -> int:  # noqa: B006 (a counter across calls)
    state[0] += 1
    return state[0]


@live
def test_upload_and_status_through_the_client(live_server):
    project = make_project()
    client = _client(live_server)
    spec = client.project(project.pk)["spec"]
    assert spec["obs_dim"] == env_spec("HalfCheetah-v5").obs_dim and spec["segment_steps"] == 30
    arrays = trajectory_arrays(project.environment, 95, seed=11)
    result = client.upload_trajectory(
        project.pk, trajectory_npz(**arrays), policy_name="ppo", training_step=5000, metadata={"run": "a"}
    )
    assert len(result["segments"]) == 3 and result["status"] == "rendering"
    stored = Trajectory.objects.get(pk=result["id"])
    assert (stored.policy_name, stored.training_step, stored.metadata) == ("ppo", 5000, {"run": "a"})
    assert client.trajectory(result["id"])["clips"]["total"] == 3
    assert [s["id"] for s in client.segments(project.pk)] == result["segments"]
    with pytest.raises(ClipwiseApiError) as refused:
        client.upload_trajectory(project.pk, trajectory_npz(**arrays))
    assert refused.value.status == 400 and refused.value.code == "duplicate" and refused.value.field == "file"


@live
def test_refusals_reach_the_caller_with_their_message(live_server):
    project = make_project()
    reader = _client(live_server, write=False)
    with pytest.raises(ClipwiseApiError) as refused:
        reader.upload_trajectory(project.pk, trajectory_npz(**trajectory_arrays(project.environment, 40)))
    assert refused.value.status == 403 and "write" in refused.value.detail
    with pytest.raises(ClipwiseApiError) as missing:
        reader.project(999999)
    assert missing.value.status == 404
    with pytest.raises(ClipwiseApiError) as bad:
        Client(live_server.url, "cw_nope").projects()
    assert bad.value.status == 401


@live
def test_export_through_the_client_and_the_cli(live_server, celery_worker, tmp_path, monkeypatch, capsys):
    project = make_project()
    segments = make_ready_segments(project, 8)
    annotators = [make_user(f"ann{i}", role=ANNOTATOR) for i in range(3)]
    votes = [[(a, Choice.A) for a in annotators]] * 5 + [
        [(annotators[0], Choice.A), (annotators[1], Choice.B), (annotators[2], Choice.A)]
    ] * 4
    teachers = [make_user(f"teacher{i}", role=ANNOTATOR) for i in range(3)]
    for user in teachers:
        SyntheticAnnotator.objects.create(user=user, teacher=SyntheticAnnotator.Teacher.ORACLE)
    votes += [[(t, Choice.A) for t in teachers]] * 2
    make_judged_pairs(project, segments, votes)
    client = _client(live_server)
    seen = []
    path = client.export_dataset(project.pk, tmp_path / "d.zip", agreement="unanimous", progress=seen.append)
    assert seen[-1]["status"] == "ready" and seen[-1]["counts"]["preferences"] == 7
    with zipfile.ZipFile(path) as zf:
        rows = [json.loads(line) for line in zf.read("preferences.jsonl").splitlines()]
        assert len(rows) == 7 and all(r["mu"] == [1.0, 0.0] for r in rows)
        seg = json.loads(zf.read("segments.jsonl").splitlines()[0])
        with np.load(io.BytesIO(zf.read(seg["file"]))) as npz:
            assert npz["observations"].shape == (seg["length"], 17)

    monkeypatch.setenv("CLIPWISE_URL", live_server.url)
    monkeypatch.setenv("CLIPWISE_TOKEN", client.token)
    out = tmp_path / "cli.zip"
    assert cli_main(["export", str(project.pk), "--format", "parquet", "-o", str(out)]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["format"] == "parquet" and printed["counts"]["preferences"] == 11 and out.exists()
    assert cli_main(["export", str(project.pk), "--voters", "human", "-o", str(tmp_path / "people.zip")]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["filters"]["voters"] == "human" and printed["counts"]["preferences"] == 9
    assert cli_main(["upload", str(project.pk), str(_write_npz(tmp_path, project))]) == 0
    assert cli_main(["upload", str(project.pk), str(_write_npz(tmp_path, project))]) == 2  # duplicate: refused
    assert "already in project" in capsys.readouterr().err


def _write_npz(tmp_path, project):
    path = tmp_path / "run.npz"
    path.write_bytes(trajectory_npz(**trajectory_arrays(project.environment, 60, seed=99)))
    return path


class _LinearReward:
    """A stand-in bundle: r(obs, action) = sum of obs."""

    def reward(self, obs, action):
        return np.asarray(np.sum(obs, axis=-1), dtype=np.float32)


def test_gym_wrapper_swaps_the_reward_and_keeps_the_true_one():
    gymnasium = pytest.importorskip("gymnasium")
    from clipwise_client.gym import LearnedRewardWrapper

    env = LearnedRewardWrapper(gymnasium.make("HalfCheetah-v5"), _LinearReward(), scale=2.0)
    obs, _ = env.reset(seed=0)
    action = env.action_space.sample()
    _, reward, _, _, info = env.step(action)
    assert reward == pytest.approx(2.0 * float(np.sum(obs)), rel=1e-5)  # r(o_t, a_t): the observation acted in
    assert info["learned_reward"] == pytest.approx(float(np.sum(obs)), rel=1e-5) and "true_reward" in info


def test_gym_wrapper_loads_a_real_bundle(tmp_path):
    gymnasium = pytest.importorskip("gymnasium")
    from clipwise_client.gym import LearnedRewardWrapper
    from reward_models.ml.bundle import save_bundle
    from reward_models.ml.models import Ensemble, ModelConfig, build_member
    from reward_models.ml.normalize import RewardNormalization

    spec = env_spec("HalfCheetah-v5")
    member = build_member(ModelConfig(hidden_sizes=(8,)), obs_dim=spec.obs_dim, act_dim=spec.act_dim)
    save_bundle(
        tmp_path / "b", model=Ensemble([member]), normalization=RewardNormalization(0.0, 1.0), segment_length=30
    )
    env = LearnedRewardWrapper(gymnasium.make("HalfCheetah-v5"), tmp_path / "b")
    env.reset(seed=1)
    _, reward, *_ = env.step(env.action_space.sample())
    assert np.isfinite(reward)


class _RecordingClient(Client):
    """A client that keeps uploads instead of sending them."""

    def __init__(self):
        super().__init__("http://unused.invalid", "cw_x")
        self.payloads = []

    def project(self, project_id):
        return {"spec": {"segment_steps": 30}}

    def upload_trajectory(self, project_id, data, **kwargs):
        self.payloads.append((data, kwargs))
        return {"id": len(self.payloads), "segments": [1]}


@pytest.mark.slow
@pytest.mark.parametrize("algorithm, normalize", [("PPO", False), ("PPO", True), ("SAC", True)])
def test_sb3_callback_records_the_state_each_observation_was_taken_in(algorithm, normalize):
    """Also under VecNormalize (rl-zoo's setting): the environment's own observations go up, not the policy's
    normalised ones, and each one of its own step (PPO's _last_original_obs stays the first reset's)."""
    pytest.importorskip("stable_baselines3")
    import gymnasium
    import stable_baselines3
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    from clipwise_client.sb3 import ClipwiseUploadCallback

    venv = make_vec_env(lambda: gymnasium.make("HalfCheetah-v5", max_episode_steps=50), n_envs=2, seed=0)
    if normalize:
        venv = VecNormalize(venv)
    client = _RecordingClient()
    callback = ClipwiseUploadCallback(client, project_id=1, upload_every=64, policy_name="ppo-test")
    settings = dict(n_steps=32, batch_size=32, n_epochs=1) if algorithm == "PPO" else dict(learning_starts=32)
    model = getattr(stable_baselines3, algorithm)("MlpPolicy", venv, seed=0, device="cpu", **settings)
    model.learn(64, callback=callback)
    model.learn(64, callback=callback, reset_num_timesteps=False)  # a second call goes on where the first ended
    assert client.payloads, "nothing was uploaded"
    for payload, kwargs in client.payloads:
        arrays = validate_npz(payload, "HalfCheetah-v5")  # what the server will check
        assert len(arrays.actions) >= 30 and kwargs["policy_name"] == "ppo-test" and kwargs["training_step"] > 0
        # HalfCheetah observes qpos[1:] and qvel: the stored state must be the one each observation came from.
        np.testing.assert_allclose(
            arrays.observations, np.concatenate([arrays.qpos[:, 1:], arrays.qvel], axis=1), rtol=1e-5, atol=1e-5
        )


@live
@pytest.mark.slow
def test_sb3_callback_uploads_to_a_live_server(live_server):
    pytest.importorskip("stable_baselines3")
    import gymnasium
    from stable_baselines3 import PPO

    from clipwise_client.sb3 import ClipwiseUploadCallback

    project = make_project()
    client = _client(live_server)
    callback = ClipwiseUploadCallback(client, project.pk, upload_every=64)
    env = gymnasium.make("HalfCheetah-v5", max_episode_steps=40)
    PPO("MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu").learn(128, callback=callback)
    assert len(callback.uploaded) >= 2
    assert Trajectory.objects.filter(project=project, source="policy").count() == len(callback.uploaded)


@live
@pytest.mark.slow
@pytest.mark.worker
def test_train_wait_download_and_use_a_bundle(live_server, celery_worker, tmp_path, monkeypatch, capsys):
    gymnasium = pytest.importorskip("gymnasium")
    from clipwise_client.gym import LearnedRewardWrapper

    project = make_project()
    segments = make_ready_segments(project, 8)
    annotators = [make_user(f"t{i}", role=ANNOTATOR) for i in range(3)]
    make_judged_pairs(
        project, segments, [[(a, Choice.A if k % 2 else Choice.B) for a in annotators] for k in range(14)]
    )
    client = _client(live_server)
    run = client.run_start(project.pk, ensemble_size=1, hyperparameters={"max_epochs": 3, "seed": 0})
    seen = []
    done = client.wait_run(run["id"], timeout=240, poll=1.0, progress=seen.append)
    assert done["status"] == "succeeded", done["error"]
    assert done["history"] and done["progress"] == 1.0 and "eval/accuracy" in done["metrics"]
    bundle_dir = client.download_bundle(run["id"], tmp_path / "bundle")
    assert (bundle_dir / "config.json").is_file() and (bundle_dir / "model.safetensors").is_file()
    env = LearnedRewardWrapper(gymnasium.make("HalfCheetah-v5"), bundle_dir)
    env.reset(seed=0)
    _, reward, *_ = env.step(env.action_space.sample())
    assert np.isfinite(reward)

    monkeypatch.setenv("CLIPWISE_URL", live_server.url)
    monkeypatch.setenv("CLIPWISE_TOKEN", client.token)
    assert cli_main(["bundle", str(run["id"]), "-o", str(tmp_path / "cli-bundle")]) == 0
    assert (tmp_path / "cli-bundle" / "config.json").is_file()
    assert cli_main(["train", str(project.pk), "--ensemble-size", "1", "--params", '{"hyperparameters": {"max_epochs": 2}}',
                     "--bundle-dir", str(tmp_path / "trained")]) == 0  # fmt: skip
    assert "run " in capsys.readouterr().err and (tmp_path / "trained" / "config.json").is_file()
