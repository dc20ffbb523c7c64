"""MuJoCo offscreen rendering to browser video, poster and small frames."""

import os
import threading

os.environ.setdefault("MUJOCO_GL", "egl")

import av  # noqa: E402
import cv2  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from annotation.rendering.renderer import (  # noqa: E402
    ClipRenderer,
    RenderConfig,
    RenderError,
    close_renderers,
    get_renderer,
)
from annotation.sim.envs import SUPPORTED_ENVS, env_spec  # noqa: E402
from annotation.sim.policies import make_policy  # noqa: E402
from annotation.sim.rollout import rollout  # noqa: E402

ENV = "HalfCheetah-v5"
STEPS = 40  # 2 s at HalfCheetah's 20 steps/s -> 60 frames at 30 fps


@pytest.fixture(scope="module")
def cheetah():
    return rollout(ENV, make_policy("gait", ENV), steps=STEPS, rng=np.random.default_rng(0))


@pytest.fixture(scope="module")
def clip(cheetah, tmp_path_factory):
    renderer = get_renderer(ENV, RenderConfig())
    out = tmp_path_factory.mktemp("clip")
    return renderer.render_segment(cheetah.qpos, cheetah.qvel, src_dt=env_spec(ENV).dt, out_dir=out)


def top_level_atoms(data: bytes) -> list[str]:
    atoms, i = [], 0
    while i + 8 <= len(data):
        size = int.from_bytes(data[i : i + 4], "big")
        kind = data[i + 4 : i + 8].decode("latin-1")
        if size == 1:
            size = int.from_bytes(data[i + 8 : i + 16], "big")
        atoms.append(kind)
        if size < 8:
            break
        i += size
    return atoms


def test_result_describes_the_clip(clip):
    assert clip.n_frames == 60
    assert clip.n_states == STEPS  # 60 frames from 40 steps: repeated states are rendered once
    assert (clip.width, clip.height, clip.fps) == (256, 256, 30)
    assert clip.duration_s == pytest.approx(STEPS * env_spec(ENV).dt, abs=1 / 30)
    assert clip.render_seconds > 0 and clip.encode_seconds > 0
    for path, name in (
        (clip.video_path, "clip.mp4"),
        (clip.poster_path, "poster.jpg"),
        (clip.frames_path, "frames.npy"),
    ):
        assert path.name == name and path.stat().st_size > 0


def test_mp4_is_browser_h264_with_every_frame(clip):
    with av.open(str(clip.video_path)) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264"
        assert stream.codec_context.pix_fmt == "yuv420p"
        assert (stream.codec_context.width, stream.codec_context.height) == (256, 256)
        assert stream.average_rate == 30
        frames = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
        duration = float(container.duration / av.time_base)
    assert len(frames) == clip.n_frames
    assert duration == pytest.approx(STEPS * env_spec(ENV).dt, abs=1 / 30)
    assert frames[0].std() > 20
    assert not np.array_equal(frames[0], frames[-1])  # the robot moved


def test_mp4_is_faststart(clip):
    atoms = top_level_atoms(clip.video_path.read_bytes())
    assert "moov" in atoms and "mdat" in atoms
    assert atoms.index("moov") < atoms.index("mdat")


def test_frames_npy_and_poster(clip):
    frames = np.load(clip.frames_path, allow_pickle=False)
    assert frames.shape == (60, 96, 96, 3) and frames.dtype == np.uint8
    for frame in frames[::10]:
        assert frame.std() > 20  # not blank
        assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 50  # not a flat colour
    poster = cv2.imread(str(clip.poster_path))
    assert poster.shape == (256, 256, 3) and poster.std() > 20
    assert not np.array_equal(frames[0], frames[-1])


def robot_pixels(image: np.ndarray) -> int:
    """Pixels in the cheetah's orange-brown (floor is black/mint, sky grey)."""
    r, g, b = (image[..., i].astype(int) for i in range(3))
    return int(((r - b > 50) & (r > g + 15)).sum())


def test_camera_tracks_the_robot(cheetah):
    renderer = get_renderer(ENV, RenderConfig())
    near = renderer.render_state(cheetah.qpos[0], cheetah.qvel[0]).copy()
    far_q = cheetah.qpos[0].copy()
    far_q[0] += 25.0  # 25 m down the track
    far = renderer.render_state(far_q, cheetah.qvel[0]).copy()
    assert robot_pixels(near) > 300
    assert robot_pixels(far) == pytest.approx(robot_pixels(near), rel=0.2)


def test_resamples_to_the_output_frame_rate(tmp_path):
    renderer = get_renderer("Reacher-v5", RenderConfig(width=64, height=64))
    traj = rollout("Reacher-v5", make_policy("gait", "Reacher-v5"), steps=60, rng=np.random.default_rng(0))
    # 60 steps at 120 steps/s = 0.5 s -> 15 frames, each a distinct state.
    res = renderer.render_segment(traj.qpos, traj.qvel, src_dt=1 / 120, out_dir=tmp_path)
    assert res.n_frames == 15 and res.n_states == 15
    with av.open(str(res.video_path)) as container:
        assert sum(1 for _ in container.decode(video=0)) == 15
    one = renderer.render_segment(traj.qpos[:1], traj.qvel[:1], src_dt=0.001, out_dir=tmp_path / "one")
    assert one.n_frames == 1


@pytest.mark.slow
@pytest.mark.parametrize("env_id", SUPPORTED_ENVS)
def test_every_env_renders_a_visible_robot(env_id, tmp_path):
    config = RenderConfig(width=96, height=64, frames_size=32)
    traj = rollout(env_id, make_policy("gait", env_id), steps=6, rng=np.random.default_rng(0))
    res = get_renderer(env_id, config).render_segment(traj.qpos, traj.qvel, src_dt=1 / 30, out_dir=tmp_path)
    frames = np.load(res.frames_path)
    assert frames.shape == (len(traj), 32, 32, 3)
    assert frames.std() > 10
    with av.open(str(res.video_path)) as container:
        assert (container.streams.video[0].width, container.streams.video[0].height) == (96, 64)


def test_renderer_is_cached_per_thread():
    config = RenderConfig(width=64, height=64)
    mine = get_renderer("Swimmer-v5", config)
    assert get_renderer("Swimmer-v5", config) is mine
    assert get_renderer("Swimmer-v5", RenderConfig(width=32, height=32)) is not mine
    seen = {}

    def worker():
        try:
            theirs = get_renderer("Swimmer-v5", config)
            seen["same_in_thread"] = get_renderer("Swimmer-v5", config) is theirs
            seen["renderer"] = theirs
            seen["image_std"] = float(theirs.render_state(np.zeros(5), np.zeros(5)).std())
        finally:
            seen["closed"] = close_renderers()

    thread = threading.Thread(target=worker)
    thread.start()
    thread.join()
    assert seen["same_in_thread"] and seen["renderer"] is not mine
    assert seen["closed"] == 1 and seen["image_std"] > 10
    # A renderer refuses to be used from a thread that did not create it.
    with pytest.raises(RenderError, match="thread"):
        seen["renderer"].render_segment(np.zeros((2, 5)), np.zeros((2, 5)), src_dt=0.04, out_dir="/tmp/unused")


@pytest.mark.parametrize(
    "qpos, qvel, src_dt, phrase",
    [
        (np.zeros((10, 8)), np.zeros((10, 9)), 0.05, r"qpos: expected shape \(T, 9\)"),
        (np.zeros((0, 9)), np.zeros((0, 9)), 0.05, "T >= 1"),
        (np.zeros((10, 9)), np.zeros((9, 9)), 0.05, r"qvel: expected shape \(10, 9\)"),
        (np.full((10, 9), np.nan), np.zeros((10, 9)), 0.05, r"qpos: non-finite value at index \(0, 0\)"),
        (np.zeros((10, 9)), np.zeros((10, 9)), 0.0, "src_dt must be a positive"),
        (np.array([["a"] * 9] * 10), np.zeros((10, 9)), 0.05, "numeric"),
    ],
)
def test_bad_input_raises_render_error(qpos, qvel, src_dt, phrase, tmp_path):
    renderer = get_renderer(ENV, RenderConfig())
    with pytest.raises(RenderError, match=phrase):
        renderer.render_segment(qpos, qvel, src_dt=src_dt, out_dir=tmp_path)
    assert not (tmp_path / "clip.mp4").exists()


@pytest.mark.parametrize(
    "kwargs", [{"width": 255}, {"height": 10}, {"fps": 0}, {"crf": 60}, {"preset": "warp"}, {"frames_size": 2}]
)
def test_render_config_rejects_bad_values(kwargs):
    with pytest.raises(ValueError):
        RenderConfig(**kwargs)


def test_renders_an_uploaded_mjcf_model(tmp_path):
    xml = """<mujoco>
          <worldbody>
            <light pos="0 0 3" dir="0 0 -1"/>
            <geom type="plane" size="5 5 0.1" rgba="0.2 0.6 0.2 1"/>
            <body name="box" pos="0 0 0.5"><freejoint/><geom type="box" size="0.2 0.2 0.2" rgba="0.9 0.2 0.1 1"/></body>
          </worldbody>
        </mujoco>"""
    renderer = ClipRenderer("custom-box", RenderConfig(width=64, height=64), xml=xml)
    try:
        qpos = np.tile([0, 0, 0.5, 1, 0, 0, 0], (4, 1)).astype(float)
        qpos[:, 0] = np.linspace(0, 3, 4)
        res = renderer.render_segment(qpos, np.zeros((4, 6)), src_dt=0.1, out_dir=tmp_path / "out")
        frames = np.load(res.frames_path)
        assert frames.shape[0] == res.n_frames == 12 and frames.std() > 10
    finally:
        renderer.close()
    bad = "<mujoco><worldbody><geom type='nonsense'/></worldbody></mujoco>"
    with pytest.raises(RenderError, match="could not load the project's MJCF model: MuJoCo cannot compile"):
        ClipRenderer("custom", RenderConfig(), xml=bad)
