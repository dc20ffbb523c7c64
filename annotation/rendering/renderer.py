"""MuJoCo offscreen rendering of trajectory segments into browser video, poster and small frames.

Threads and processes: an OpenGL (EGL) context belongs to the thread that made it,
and a process that has rendered and then forks hangs in the child. So renderers are
never made at import time: get_renderer() creates one lazily, the first time a given
process and thread asks, and caches it per (process id, thread id, environment,
config). Under Celery's prefork pool that means inside the worker child, on its first
task. Renderers a child inherited from its parent are left untouched (not even
closed: closing an inherited EGL context can hang too).

The GL backend is chosen when mujoco is first imported: set MUJOCO_GL=egl in the
environment of every process that renders (this package sets it by default, but only
if it is imported before anything else imports mujoco).
"""

from __future__ import annotations

import hashlib
import itertools
import math
import os
import threading
import time
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import mujoco
import numpy as np

from annotation.rendering.encode import ClipEncoder, cbr_bitrate, save_frames, save_poster, shrink
from annotation.rendering.mjcf import MjcfError, mjcf_compile
from annotation.sim.envs import make_env

_X264_PRESETS = (
    "ultrafast",
    "superfast",
    "veryfast",
    "faster",
    "fast",
    "medium",
    "slow",
    "slower",
    "veryslow",
    "placebo",
)


class RenderError(ValueError):
    """Bad input to the renderer (shapes, values, sizes) or a renderer that cannot start."""


@dataclass(frozen=True)
class RenderConfig:
    """How clips look and are encoded. Hashable: renderers are cached per config."""

    width: int = 256
    """Video width in pixels (even, for yuv420p)."""
    height: int = 256
    """Video height in pixels (even, for yuv420p)."""
    fps: int = 30
    """Output frames per second; source steps are resampled to it by nearest step."""
    shadowsize: int = 1024
    """Shadow map size (MuJoCo's default 4096 is far slower on a CPU: bench/RESULTS.md#render)."""
    offsamples: int = 0
    """Multisample anti-aliasing samples of the offscreen buffer (MuJoCo's default is 4, slower: bench/RESULTS.md#render)."""
    shadows: bool = True
    """Cast shadows (contact with the floor reads better; the cost is in bench/RESULTS.md#render)."""
    reflections: bool = False
    """Mirror the robot in reflective floors (MuJoCo's default; slower and distracting)."""
    skybox: bool = True
    """Draw the skybox (off leaves a black sky)."""
    frames_size: int = 96
    """Side of the square frames kept for vision models (frames.npy), pixels."""
    crf: int = 23
    """x264 constant rate factor: 0 lossless .. 51 worst; 23 is x264's default. Used only when constant_size is off."""
    constant_size: bool = True
    """Encode at a constant bit rate and pad clips and posters to one size per settings and length, so sizes say nothing."""
    preset: str = "veryfast"
    """x264 speed preset."""
    encoder_threads: int = 1
    """x264 threads; 1 suits one render worker per core."""
    poster_quality: int = 85
    """JPEG quality of poster.jpg, 1..100."""

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 16 or value > 4096 or value % 2:
                raise ValueError(
                    f"{name} must be an even integer in 16..4096 (yuv420p needs even sizes), got {value!r}"
                )
        if not isinstance(self.fps, int) or not 1 <= self.fps <= 120:
            raise ValueError(f"fps must be an integer in 1..120, got {self.fps!r}")
        if not 8 <= self.frames_size <= 1024:
            raise ValueError(f"frames_size must be in 8..1024, got {self.frames_size!r}")
        if not 0 <= self.crf <= 51:
            raise ValueError(f"crf must be in 0..51, got {self.crf!r}")
        if self.preset not in _X264_PRESETS:
            raise ValueError(f"preset must be one of {', '.join(_X264_PRESETS)}, got {self.preset!r}")
        if self.shadowsize < 1 or self.offsamples < 0 or self.encoder_threads < 0:
            raise ValueError("shadowsize must be >= 1, offsamples and encoder_threads >= 0")
        if not 1 <= self.poster_quality <= 100:
            raise ValueError(f"poster_quality must be in 1..100, got {self.poster_quality!r}")


@dataclass(frozen=True)
class CameraPreset:
    """Where the camera looks from, per environment."""

    track_body: str | None
    """Body the camera follows (mjCAMERA_TRACKING), or None for a fixed free camera."""
    distance: float
    """Distance from the look-at point, metres."""
    elevation: float
    """Degrees; negative looks down."""
    azimuth: float
    """Degrees around the vertical axis; 90 looks along +y, so +x runs to the right."""
    lookat: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Look-at point of a fixed camera (ignored when tracking)."""


CAMERAS: dict[str, CameraPreset] = {
    "HalfCheetah-v5": CameraPreset("torso", distance=3.0, elevation=-20.0, azimuth=90.0),
    "Hopper-v5": CameraPreset("torso", distance=3.0, elevation=-15.0, azimuth=90.0),
    "Walker2d-v5": CameraPreset("torso", distance=3.5, elevation=-15.0, azimuth=90.0),
    "Swimmer-v5": CameraPreset("torso", distance=4.0, elevation=-60.0, azimuth=90.0),
    "Ant-v5": CameraPreset("torso", distance=4.0, elevation=-30.0, azimuth=90.0),
    "Reacher-v5": CameraPreset(None, distance=0.8, elevation=-90.0, azimuth=90.0),
}
_DEFAULT_CAMERA = CameraPreset("torso", distance=3.0, elevation=-20.0, azimuth=90.0)


@dataclass
class RenderResult:
    """The files one render_segment call wrote, and what it cost."""

    video_path: Path
    """clip.mp4: H.264 (yuv420p) in MP4 with the index at the front (faststart)."""
    poster_path: Path
    """poster.jpg: the middle frame."""
    frames_path: Path
    """frames.npy: uint8 (n_frames, frames_size, frames_size, 3) RGB."""
    n_frames: int
    """Video frames written."""
    duration_s: float
    """Video duration, n_frames / fps (within half a frame of steps * src_dt)."""
    width: int
    """Video width in pixels."""
    height: int
    """Video height in pixels."""
    fps: int
    """Video frames per second."""
    render_seconds: float
    """Wall time spent setting states and rendering."""
    encode_seconds: float
    """Wall time spent encoding video, poster and frame array."""
    n_states: int = 0
    """Distinct source steps rendered (a frame repeats when fps exceeds the step rate)."""


def _load_model(env_id: str, xml: str | None) -> mujoco.MjModel:
    """The environment's model, or the uploaded MJCF text compiled from memory by mjcf_compile.

    The upload check compiles the same way, so the workers render exactly what was checked; an
    upload stored before the check was this strict is refused here rather than read from disk.
    """
    if xml is not None:
        try:
            return mjcf_compile(xml)
        except MjcfError as exc:
            raise RenderError(f"could not load the project's MJCF model: {exc}") from exc

    env = make_env(env_id)
    try:
        return env.unwrapped.model  # type: ignore[attr-defined]
    finally:
        env.close()


class ClipRenderer:
    """Renders segments of one environment's model with one config, in the thread that made it."""

    def __init__(self, env_id: str, config: RenderConfig | None = None, *, xml: str | None = None) -> None:
        """Build the model (the env's, or the MJCF text xml) and an offscreen renderer for it.

        Raises:
            UnknownEnvironment: env_id is not supported and no xml was given.
            RenderError: the model cannot be loaded or the GL context cannot start.
        """
        self.env_id = env_id
        self.config = config = config or RenderConfig()
        self.owner = _thread_key()
        model = _load_model(env_id, xml)
        model.vis.quality.shadowsize = config.shadowsize
        model.vis.quality.offsamples = config.offsamples
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), config.width)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), config.height)
        self.model = model
        self.data = mujoco.MjData(model)
        try:
            self._renderer = mujoco.Renderer(model, height=config.height, width=config.width)
        except Exception as exc:
            raise RenderError(
                f"could not start offscreen rendering ({type(exc).__name__}: {exc}); "
                "set MUJOCO_GL=egl before anything imports mujoco"
            ) from exc
        flags = self._renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = config.shadows
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = config.reflections
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = config.skybox
        self.camera = self._make_camera(CAMERAS.get(env_id, _DEFAULT_CAMERA))
        if self.camera.type == mujoco.mjtCamera.mjCAMERA_TRACKING:
            self._lights_follow_robot()
        self._image = np.empty((config.height, config.width, 3), dtype=np.uint8)

    def _make_camera(self, preset: CameraPreset) -> mujoco.MjvCamera:
        cam = mujoco.MjvCamera()
        cam.distance = preset.distance
        cam.elevation = preset.elevation
        cam.azimuth = preset.azimuth
        body = -1
        if preset.track_body is not None:
            body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, preset.track_body)
            if body < 0 and self.model.nbody > 1:
                body = 1  # custom model without a "torso": follow the first body below the world
        if body > 0:
            cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
            cam.trackbodyid = body
        else:
            cam.type = mujoco.mjtCamera.mjCAMERA_FREE
            cam.lookat[:] = preset.lookat
        return cam

    def _lights_follow_robot(self) -> None:
        # The Gymnasium models light the scene from a world-fixed light at the origin; its
        # shadow map covers only a few metres, so a robot that has run 20 m loses its
        # shadows and looks brighter. Lights on the world body that track the model's
        # centre of mass keep every clip lit alike, wherever the robot is.
        model = self.model
        for i in range(model.nlight):
            if model.light_bodyid[i] == 0 and model.light_mode[i] == mujoco.mjtCamLight.mjCAMLIGHT_FIXED:
                model.light_mode[i] = mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM

    def close(self) -> None:
        """Free the GL context (call from the thread that created the renderer)."""
        self._renderer.close()

    def render_state(self, qpos: np.ndarray, qvel: np.ndarray | None = None) -> np.ndarray:
        """Render one state; returns a view of an internal (height, width, 3) uint8 buffer."""
        data = self.data
        data.qpos[:] = qpos
        if qvel is None:
            data.qvel[:] = 0.0
        else:
            data.qvel[:] = qvel
        mujoco.mj_forward(self.model, data)
        self._renderer.update_scene(data, camera=self.camera)
        return self._renderer.render(out=self._image)

    def _check_inputs(self, qpos: np.ndarray, qvel: np.ndarray, src_dt: float) -> tuple[np.ndarray, np.ndarray]:
        nq, nv = self.model.nq, self.model.nv
        try:
            qpos = np.asarray(qpos, dtype=np.float64)
            qvel = np.asarray(qvel, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise RenderError(f"qpos and qvel must be numeric arrays: {exc}") from exc
        if qpos.ndim != 2 or qpos.shape[1] != nq or qpos.shape[0] < 1:
            raise RenderError(f"qpos: expected shape (T, {nq}) with T >= 1 for {self.env_id}, got {qpos.shape}")
        if qvel.shape != (qpos.shape[0], nv):
            raise RenderError(f"qvel: expected shape ({qpos.shape[0]}, {nv}) for {self.env_id}, got {qvel.shape}")
        for name, arr in (("qpos", qpos), ("qvel", qvel)):
            if not np.all(np.isfinite(arr)):
                index = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
                raise RenderError(f"{name}: non-finite value at index {index}")
        if not (isinstance(src_dt, (int, float)) and math.isfinite(src_dt) and src_dt > 0):
            raise RenderError(f"src_dt must be a positive number of seconds, got {src_dt!r}")
        return qpos, qvel

    def render_segment(self, qpos: np.ndarray, qvel: np.ndarray, *, src_dt: float, out_dir: Path) -> RenderResult:
        """Render T source steps (src_dt seconds apart) into clip.mp4, poster.jpg and frames.npy.

        The video has round(T * src_dt * fps) frames (at least one); frame i shows the
        source step nearest to time i / fps. Files go into out_dir (created if missing),
        replacing earlier ones of the same name.

        Raises:
            RenderError: wrong shapes, non-finite states, src_dt <= 0, or a call from
                another thread or process than the one that created this renderer.
        """
        if _thread_key() != self.owner:
            raise RenderError("a renderer can only be used by the thread (and process) that created it")
        qpos, qvel = self._check_inputs(qpos, qvel, src_dt)
        cfg = self.config
        steps = qpos.shape[0]
        n_frames = max(1, round(steps * src_dt * cfg.fps))
        src_index = [min(steps - 1, math.floor(i / (cfg.fps * src_dt) + 0.5 + 1e-9)) for i in range(n_frames)]
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        video_path = out_dir / "clip.mp4"
        poster_path = out_dir / "poster.jpg"
        frames_path = out_dir / "frames.npy"
        small = np.empty((n_frames, cfg.frames_size, cfg.frames_size, 3), dtype=np.uint8)
        poster_frame = n_frames // 2
        poster: np.ndarray | None = None

        render_s = 0.0
        encode_s = 0.0
        n_states = 0
        last = -1
        image = self._image
        t0 = time.perf_counter()
        encoder = ClipEncoder(
            video_path,
            width=cfg.width,
            height=cfg.height,
            fps=Fraction(cfg.fps),
            crf=cfg.crf,
            preset=cfg.preset,
            threads=cfg.encoder_threads,
            bitrate=cbr_bitrate(width=cfg.width, height=cfg.height, fps=cfg.fps) if cfg.constant_size else None,
        )
        encode_s += time.perf_counter() - t0
        try:
            for i, step in enumerate(src_index):
                t0 = time.perf_counter()
                fresh = step != last
                if fresh:
                    image = self.render_state(qpos[step], qvel[step])
                    last = step
                    n_states += 1
                t1 = time.perf_counter()
                encoder.add(image)
                small[i] = shrink(image, cfg.frames_size) if fresh else small[i - 1]
                if i == poster_frame:
                    poster = image.copy()
                t2 = time.perf_counter()
                render_s += t1 - t0
                encode_s += t2 - t1
            t0 = time.perf_counter()
            encoder.finish()
        except BaseException:
            encoder.abort()
            raise
        assert poster is not None
        save_poster(poster_path, poster, quality=cfg.poster_quality, padded=cfg.constant_size)
        save_frames(frames_path, small)
        encode_s += time.perf_counter() - t0
        return RenderResult(
            video_path=video_path,
            poster_path=poster_path,
            frames_path=frames_path,
            n_frames=n_frames,
            duration_s=n_frames / cfg.fps,
            width=cfg.width,
            height=cfg.height,
            fps=cfg.fps,
            render_seconds=render_s,
            encode_seconds=encode_s,
            n_states=n_states,
        )


_cache: dict[tuple, ClipRenderer] = {}
_cache_lock = threading.Lock()
_local = threading.local()
_serials = itertools.count(1)


def _thread_key() -> tuple[int, int]:
    """(process id, serial number of the calling thread); unlike thread idents, serials are never reused."""
    pid = os.getpid()
    if getattr(_local, "pid", None) != pid:
        _local.pid = pid
        _local.serial = next(_serials)
    return pid, _local.serial


def get_renderer(env_id: str, config: RenderConfig | None = None, *, xml: str | None = None) -> ClipRenderer:
    """The calling thread's renderer for (env_id, config, MJCF text xml), created on first use.

    Cached per (process id, thread, env_id, config, digest of xml); see the module
    docstring for why. Entries of other processes (inherited through fork) and of
    threads that have ended are kept but never used or closed.
    """
    config = config or RenderConfig()
    key = (*_thread_key(), env_id, config, None if xml is None else hashlib.sha256(xml.encode()).hexdigest())
    with _cache_lock:
        renderer = _cache.get(key)
    if renderer is None:
        renderer = ClipRenderer(env_id, config, xml=xml)
        with _cache_lock:
            _cache[key] = renderer
    return renderer


def close_renderers() -> int:
    """Close and forget the calling thread's cached renderers; returns how many."""
    me = _thread_key()
    with _cache_lock:
        mine = [k for k in _cache if k[:2] == me]
        renderers = [_cache.pop(k) for k in mine]
    for renderer in renderers:
        renderer.close()
    return len(renderers)
