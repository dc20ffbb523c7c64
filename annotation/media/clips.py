"""Rendering a segment's clip: claim it under a row lock, render outside the lock, store once."""

import logging
import tempfile
import time
from datetime import timedelta
from functools import lru_cache
from pathlib import Path

import numpy as np
from django.core.files import File
from django.core.files.storage import default_storage
from django.db import transaction
from django.utils import timezone

from annotation.media.arrays import segment_window, trajectory_arrays_load
from annotation.models import Clip, Project
from annotation.rendering.mjcf import MAX_MJCF_BYTES
from annotation.rendering.renderer import RenderConfig, get_renderer
from annotation.sim.envs import env_spec

logger = logging.getLogger(__name__)

#: A clip claimed longer ago than this is taken over: its worker died mid-render.
RENDER_CLAIM_TIMEOUT = timedelta(minutes=5)


class RenderOutcome:
    """What one call of clip_render did: rendered, skipped (already ready or being rendered), or failed."""

    RENDERED = "rendered"
    ALREADY_READY = "already_ready"
    IN_PROGRESS = "in_progress"
    FAILED = "failed"


def render_config_for(project: Project) -> RenderConfig:
    """The render settings a project asks for."""
    return RenderConfig(width=project.render_width, height=project.render_height, fps=project.fps)


def mjcf_xml_for(project: Project) -> str | None:
    """The project's uploaded MJCF model as text, or None to render the environment's own.

    The text goes to the renderer, which compiles it from memory: nothing of the model is
    read from the render worker's disk by MuJoCo.
    """
    if not project.mjcf_model:
        return None
    return _stored_text(project.mjcf_model.name)


@lru_cache(maxsize=16)
def _stored_text(name: str) -> str:
    """A stored MJCF file's text, read once per name (an upload always gets a new generated name)."""
    with default_storage.open(name, "rb") as fh:
        return fh.read(MAX_MJCF_BYTES + 1).decode("utf-8", errors="replace")


@lru_cache(maxsize=16)
def _trajectory_arrays(name: str, created: float):
    """A trajectory's arrays, kept for the next clips of the same trajectory (keyed by name and creation time)."""
    return trajectory_arrays_load(name)


def _claim(clip_id: int) -> Clip | None:
    """Mark the clip as rendering unless it is done or another worker holds a fresh claim."""
    with transaction.atomic():
        clip = (
            Clip.objects.select_for_update(of=("self",)).select_related("segment__trajectory__project").get(pk=clip_id)
        )
        if clip.status == Clip.Status.READY:
            return None
        if clip.status == Clip.Status.RENDERING and timezone.now() - clip.updated_at < RENDER_CLAIM_TIMEOUT:
            return None
        clip.status = Clip.Status.RENDERING
        clip.attempts += 1
        clip.save(update_fields=["status", "attempts", "updated_at"])
        return clip


def clip_render(*, clip_id: int) -> str:
    """Render one clip if it still needs it; safe to call again for the same clip.

    Returns:
        One of the RenderOutcome values. A failure is recorded on the clip with its
        error (status failed) and re-raised, so the task can retry.
    """
    clip = _claim(clip_id)
    if clip is None:
        status = Clip.objects.filter(pk=clip_id).values_list("status", flat=True).first()
        return RenderOutcome.ALREADY_READY if status == Clip.Status.READY else RenderOutcome.IN_PROGRESS
    segment = clip.segment
    trajectory = segment.trajectory
    project = trajectory.project
    started = time.perf_counter()
    try:
        window = segment_window(
            _trajectory_arrays(trajectory.data.name, trajectory.created_at.timestamp()),
            start=segment.start,
            length=segment.length,
        )
        config = render_config_for(project)
        renderer = get_renderer(project.environment, config, xml=mjcf_xml_for(project))
        with tempfile.TemporaryDirectory(prefix="clipwise-render-") as tmp:
            result = renderer.render_segment(
                window.qpos, window.qvel, src_dt=env_spec(project.environment).dt, out_dir=Path(tmp)
            )
            _store_media(clip, result)
    except Exception as exc:
        Clip.objects.filter(pk=clip.pk).update(
            status=Clip.Status.FAILED, error=f"{type(exc).__name__}: {exc}"[:4000], updated_at=timezone.now()
        )
        logger.exception("render of clip %s failed (attempt %s)", clip.pk, clip.attempts)
        raise
    logger.info("rendered clip %s in %.2fs", clip.pk, time.perf_counter() - started)
    return RenderOutcome.RENDERED


def _store_media(clip: Clip, result) -> None:
    base = f"clips/{clip.token.hex[:2]}/{clip.token.hex}"
    names = {}
    for field, path in (("video", result.video_path), ("poster", result.poster_path), ("frames", result.frames_path)):
        with open(path, "rb") as fh:
            names[field] = default_storage.save(f"{base}/{Path(path).name}", File(fh))
    with transaction.atomic():
        locked = Clip.objects.select_for_update().get(pk=clip.pk)
        old = [getattr(locked, f).name for f in names if getattr(locked, f).name]
        for field, name in names.items():
            setattr(locked, field, name)
        locked.status = Clip.Status.READY
        locked.error = ""
        locked.n_frames = result.n_frames
        locked.duration_s = result.duration_s
        locked.width = result.width
        locked.height = result.height
        locked.fps = result.fps
        locked.render_seconds = result.render_seconds + result.encode_seconds
        locked.save()
        transaction.on_commit(lambda: [default_storage.delete(n) for n in old if n not in names.values()])


def clip_frames(*, clip: Clip) -> np.ndarray:
    """Load a ready clip's small frame array, uint8 (N, H, W, 3)."""
    with default_storage.open(clip.frames.name, "rb") as fh:
        return np.load(fh, allow_pickle=False)
