"""Rendering a segment's clip: claim it under a row lock, render outside the lock, store once."""

from __future__ import annotations

import logging
import tempfile
import time
from collections.abc import Callable
from datetime import timedelta
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from django.conf import settings
from django.core.files import File
from django.core.files.storage import default_storage
from django.db import transaction
from django.db.models import Exists, F, OuterRef
from django.utils import timezone

from annotation.core.jobs import broker_queue_length, publish
from annotation.media.arrays import segment_window, trajectory_arrays_load
from annotation.models import Clip, Project, RenderTurn
from annotation.rendering.encode import cbr_bitrate, clip_padded_size, poster_padded_size
from annotation.rendering.mjcf import MAX_MJCF_BYTES
from annotation.sim.envs import env_spec
from config.celery import QUEUE_RENDER, TASK_CLIP_RENDER

if TYPE_CHECKING:
    from annotation.rendering.renderer import RenderConfig

logger = logging.getLogger(__name__)


def render_claim_expiry() -> timedelta:
    """A render claim whose heartbeat is older than this is taken over: its worker died mid-render."""
    return timedelta(seconds=settings.CLIPWISE_RENDER_CLAIM_EXPIRY_S)


class RenderOutcome:
    """What one call of clip_render did: rendered, skipped (already ready or being rendered), or failed."""

    RENDERED = "rendered"
    ALREADY_READY = "already_ready"
    IN_PROGRESS = "in_progress"
    FAILED = "failed"


def render_config_for(project: Project) -> RenderConfig:
    """The render settings a project asks for."""
    from annotation.rendering.renderer import RenderConfig  # the renderer (MuJoCo, EGL) only where it is used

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
    """Claim a clip to render for this message, under a row lock; None when there is nothing to do.

    A message is one render turn. A clip that is being retried (it failed, or its worker died) is
    rendered by its own message. Otherwise the turn goes to the project whose last turn is the
    oldest among those with a clip waiting (``_next_untried``), and there to its newest clip not yet
    tried: projects sharing the workers take turns, so one project's backlog does not hold up
    another's upload (ADR 0038), and within a project the newest segments render first, which are
    the ones the next queries are chosen among (a training policy's old rollouts describe behaviour
    it has left; ADR 0037). Every message still renders one clip while any is waiting, so every
    waiting clip gets its turn. Claimed clips are rendering, so no two workers take the same one.
    """
    with transaction.atomic():
        clip = (
            Clip.objects.select_for_update(of=("self",)).select_related("segment__trajectory__project").get(pk=clip_id)
        )
        now = timezone.now()
        live_claim = (
            clip.status == Clip.Status.RENDERING
            and now - (clip.heartbeat_at or clip.updated_at) < render_claim_expiry()
        )
        retry = clip.status == Clip.Status.FAILED or (
            clip.status != Clip.Status.READY and clip.attempts and not live_claim
        )
        if not retry:
            clip = _next_untried()
            if clip is None:
                return None  # nothing waits: this clip is ready, or being rendered
        if clip.status == Clip.Status.RENDERING:
            logger.warning(
                "clip %s: the claim of attempt %s expired (worker lost); taking it over", clip.pk, clip.attempts
            )
        clip.status = Clip.Status.RENDERING
        clip.attempts += 1
        clip.claimed_at = clip.heartbeat_at = now
        clip.save(update_fields=["status", "attempts", "claimed_at", "heartbeat_at", "updated_at"])
        RenderTurn.objects.bulk_create(  # an upsert: two workers' first turns for a project do not collide
            [RenderTurn(project_id=clip.segment.project_id, served_at=now)],
            update_conflicts=True,
            unique_fields=["project"],
            update_fields=["served_at"],
        )
        return clip


def _next_untried() -> Clip | None:
    """The newest untried clip of the waiting project served longest ago, locked (SKIP LOCKED); None if none waits.

    Two workers that read the same project at once both take its newest clips, one each; a project
    whose waiting clips are all being claimed by others gives way to the newest untried clip anywhere.
    """
    untried = Clip.objects.filter(status=Clip.Status.PENDING, attempts=0)
    project_id = (
        Project.objects.filter(Exists(untried.filter(segment__project_id=OuterRef("pk"))))
        .order_by(F("render_turn__served_at").asc(nulls_first=True), "pk")
        .values_list("pk", flat=True)
        .first()
    )
    if project_id is None:
        return None
    locked = Clip.objects.select_for_update(of=("self",), skip_locked=True).select_related(
        "segment__trajectory__project"
    )
    return (
        locked.filter(segment__project_id=project_id, status=Clip.Status.PENDING, attempts=0).order_by("-pk").first()
        or locked.filter(status=Clip.Status.PENDING, attempts=0).order_by("-pk").first()
    )


def _heartbeat(clip: Clip) -> None:
    """Tell other workers this render is alive (while the claim is still this worker's)."""
    Clip.objects.filter(pk=clip.pk, status=Clip.Status.RENDERING, claimed_at=clip.claimed_at).update(
        heartbeat_at=timezone.now()
    )


def clip_render(*, clip_id: int) -> str:
    """Render a clip for this message (``_claim`` says which); safe to repeat.

    Returns:
        One of the RenderOutcome values. A failure is recorded on the clip with its
        error (status failed) and re-raised with the clip's id as ``clip_id``, so the task retries that
        clip.
    """
    clip = _claim(clip_id)
    if clip is None:
        status = Clip.objects.filter(pk=clip_id).values_list("status", flat=True).first()
        return RenderOutcome.ALREADY_READY if status == Clip.Status.READY else RenderOutcome.IN_PROGRESS
    started = time.perf_counter()
    try:
        _render_and_store(clip, config=render_config_for(clip.segment.trajectory.project))
    except Exception as exc:
        Clip.objects.filter(pk=clip.pk).update(
            status=Clip.Status.FAILED, error=f"{type(exc).__name__}: {exc}"[:4000], updated_at=timezone.now()
        )
        logger.exception("render of clip %s failed (attempt %s)", clip.pk, clip.attempts)
        exc.clip_id = clip.pk  # the clip this message rendered, which its retry must name
        raise
    logger.info("rendered clip %s in %.2fs", clip.pk, time.perf_counter() - started)
    return RenderOutcome.RENDERED


def _render_and_store(clip: Clip, *, config: RenderConfig) -> None:
    """Render the clip's segment with these settings and store the files on the clip (status ready)."""
    segment = clip.segment
    trajectory = segment.trajectory
    project = trajectory.project
    window = segment_window(
        _trajectory_arrays(trajectory.data.name, trajectory.created_at.timestamp()),
        start=segment.start,
        length=segment.length,
    )
    from annotation.rendering.renderer import get_renderer  # only here: it loads MuJoCo and the encoders

    renderer = get_renderer(project.environment, config, xml=mjcf_xml_for(project))
    _heartbeat(clip)  # the renderer may have taken a while to create (EGL, model compile)
    with tempfile.TemporaryDirectory(prefix="clipwise-render-") as tmp:
        result = renderer.render_segment(
            window.qpos, window.qvel, src_dt=env_spec(project.environment).dt, out_dir=Path(tmp)
        )
        _store_media(clip, result)


def clip_is_padded(*, clip: Clip, config: RenderConfig) -> bool:
    """Whether a ready clip's files have the constant sizes of these render settings (so they say nothing).

    Clips rendered before constant-bit-rate padding, or at other settings than the project's
    current ones, have sizes of their own: in a pair, the larger file may tell the better clip.
    """
    if not config.constant_size:
        return True
    if (clip.width, clip.height, clip.fps) != (config.width, config.height, config.fps) or not clip.n_frames:
        return False
    video = clip_padded_size(
        bitrate=cbr_bitrate(width=config.width, height=config.height, fps=config.fps),
        n_frames=clip.n_frames,
        fps=config.fps,
    )
    poster = poster_padded_size(width=config.width, height=config.height)
    try:
        return default_storage.size(clip.video.name) == video and default_storage.size(clip.poster.name) == poster
    except (FileNotFoundError, ValueError):
        return False


def clip_rerender(*, clip: Clip, config: RenderConfig | None = None) -> None:
    """Render a ready clip again (the project's settings, or ``config``) and swap in the new files.

    The clip stays ready throughout: pairs keep being served, and a presentation URL handed out
    before the swap sends the new files (it names the clip's side of a lease, not a file). The
    old files are deleted once the swap commits.
    """
    _render_and_store(clip, config=config or render_config_for(clip.segment.trajectory.project))


def project_clips_pad(
    *, project: Project, everything: bool = False, dry_run: bool = False, log: Callable[[str], object] = print
) -> tuple[int, int]:
    """Re-render the project's ready clips whose files are not at the constant padded size; returns (checked, due).

    everything: re-render every ready clip (after a change of render settings, say). dry_run:
    only count and list them. Safe to run again: a padded clip is left as it is.
    """
    config = render_config_for(project)
    clips = Clip.objects.filter(segment__project=project, status=Clip.Status.READY).select_related(
        "segment__trajectory__project"
    )
    checked = due = 0
    for clip in clips.order_by("pk").iterator(chunk_size=200):
        checked += 1
        if not everything and clip_is_padded(clip=clip, config=config):
            continue
        due += 1
        if dry_run:
            log(f"clip {clip.pk} (segment {clip.segment_id}) would be rendered again")
            continue
        clip_rerender(clip=clip, config=config)
        log(f"clip {clip.pk} (segment {clip.segment_id}) rendered again: {default_storage.size(clip.video.name)} bytes")
    return checked, due


def clips_republish_due() -> int:
    """Outbox sweep of renders: publish again the clips whose message was lost; returns how many.

    Two kinds: a claim whose heartbeat is older than its expiry (its worker died; the clip goes
    back to pending, and is published at once), and clips pending longer than
    CLIPWISE_OUTBOX_REPUBLISH_AFTER_S while the render queue is empty (the broker was down when
    they were published). A duplicate message is harmless: the claim renders a clip once.
    """
    now = timezone.now()
    stale = list(
        Clip.objects.filter(status=Clip.Status.RENDERING, heartbeat_at__lt=now - render_claim_expiry()).values_list(
            "pk", flat=True
        )[: settings.CLIPWISE_OUTBOX_BATCH]
    )
    if stale:
        # Back to pending, so the next sweeps see it as waiting (and a cancelled claim is visible).
        Clip.objects.filter(
            pk__in=stale, status=Clip.Status.RENDERING, heartbeat_at__lt=now - render_claim_expiry()
        ).update(status=Clip.Status.PENDING, updated_at=now)
        logger.warning("render claims expired (worker lost), published again: clips %s", stale)
    due = stale
    if broker_queue_length(QUEUE_RENDER) == 0:
        waiting = Clip.objects.filter(
            status=Clip.Status.PENDING,
            updated_at__lt=now - timedelta(seconds=settings.CLIPWISE_OUTBOX_REPUBLISH_AFTER_S),
        ).exclude(pk__in=stale)
        due = stale + list(waiting.order_by("pk").values_list("pk", flat=True)[: settings.CLIPWISE_OUTBOX_BATCH])
    sent = sum(publish(TASK_CLIP_RENDER, pk) for pk in due)
    if due:
        logger.info("outbox sweep: published %s of %s waiting renders", sent, len(due))
    return sent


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
