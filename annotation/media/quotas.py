"""Project quotas: how much one upload, and the whole project, may ask of storage and of the render workers.

Four limits, set per project (the PM's settings page, ``PATCH /api/v1/projects/{id}/quotas``):

- ``max_upload_mib``: the file one upload sends (capped by the site's ``CLIPWISE_UPLOAD_MAX_BYTES``);
- ``max_segments_per_upload``: the segments (each a clip to render) one trajectory makes;
- ``max_segments``: the segments the project holds;
- ``max_render_frames_queued``: the video frames of the project's clips waiting for a render worker
  (``pending`` or ``rendering``), the render work the project may have queued at once.

A request over one is refused with ``QuotaExceeded`` (413 too large by itself, 422 over the project's
total, 429 wait for the render queue to drain) and stores nothing. The project totals are checked by
``quota_check_new_segments`` while the caller holds the project's row lock, so two uploads at once
cannot both pass a check that only one of them fits.
"""

from django.conf import settings
from django.db.models import Count
from django.urls import reverse

from annotation.core.errors import QuotaExceeded
from annotation.models import Clip, Project, Segment
from annotation.sim.envs import env_spec

MIB = 1024 * 1024
#: The project settings that are quotas, in the order pages and the API show them.
QUOTA_FIELDS = ("max_upload_mib", "max_segments_per_upload", "max_segments", "max_render_frames_queued")
#: Upper bounds a PM may set (beyond them a quota no longer protects anything).
QUOTA_MAXIMA = {
    "max_segments_per_upload": 100_000,
    "max_segments": 10_000_000,
    "max_render_frames_queued": 100_000_000,
}
#: Retry-After (seconds) of a refusal for a full render queue: about what a worker needs for a few clips.
RENDER_QUEUE_RETRY_AFTER_S = 60
#: Clip states that are render work still to do.
QUEUED_CLIP_STATES = (Clip.Status.PENDING, Clip.Status.RENDERING)


def site_max_upload_mib() -> int:
    """The largest project upload quota the site allows, in whole MiB (from CLIPWISE_UPLOAD_MAX_BYTES)."""
    return max(1, settings.CLIPWISE_UPLOAD_MAX_BYTES // MIB)


def upload_max_bytes(*, project: Project) -> int:
    """The largest file one upload to the project may send: its quota, within the site's limit."""
    return min(project.max_upload_mib * MIB, settings.CLIPWISE_UPLOAD_MAX_BYTES)


def _mib(n_bytes: int) -> str:
    return f"{n_bytes // MIB} MiB" if n_bytes % MIB == 0 else f"{n_bytes / MIB:.2f} MiB"


def _how_to_raise(project: Project, name: str) -> str:
    return (
        f"A project manager can raise {name} on the project's settings page "
        f"({reverse('project-edit', args=[project.pk])}) or with PATCH "
        f"{reverse('api-project-quotas', args=[project.pk])}."
    )


def quota_check_upload_bytes(*, project: Project, size: int, at_least: bool = False) -> None:
    """Refuse (413) a file larger than the project's upload quota or the site's limit.

    at_least: size is only where reading stopped (a stream of unknown length); the file is larger.
    """
    limit = upload_max_bytes(project=project)
    if size <= limit:
        return
    sent = f"over {limit:,} bytes" if at_least else f"{size:,} bytes"
    if limit < project.max_upload_mib * MIB:  # the site's limit is the lower one: only its operator can raise it
        raise QuotaExceeded(
            f"file: the upload is {sent}; this site accepts at most {limit:,} bytes ({_mib(limit)}, "
            "CLIPWISE_UPLOAD_MAX_BYTES). Split the trajectory into shorter ones, or ask the site's operator to "
            "raise that setting.",
            name="max_upload_mib", limit=limit, requested=size, unit="bytes", status_code=413, field="file",
        )  # fmt: skip
    raise QuotaExceeded(
        f"file: the upload is {sent}; project {project.name!r} accepts at most {limit:,} bytes "
        f"(max_upload_mib = {project.max_upload_mib}). Split the trajectory into shorter ones. "
        + _how_to_raise(project, "max_upload_mib"),
        name="max_upload_mib", limit=limit, requested=size, unit="bytes", status_code=413, field="file",
    )  # fmt: skip


def clip_frames(*, project: Project, segment_length: int) -> int:
    """The video frames the renderer makes for a segment of segment_length steps (RenderResult.n_frames)."""
    return max(1, round(segment_length * env_spec(project.environment).dt * project.fps))


def render_frames_queued(*, project: Project) -> int:
    """Video frames of the project's clips that wait for a render worker or are being rendered."""
    by_length = (
        Clip.objects.filter(segment__project=project, status__in=QUEUED_CLIP_STATES)
        .values("segment__length")
        .annotate(n=Count("pk"))
    )
    return sum(row["n"] * clip_frames(project=project, segment_length=row["segment__length"]) for row in by_length)


def quota_usage(*, project: Project) -> dict[str, int]:
    """What the project holds against its totals: segments, and video frames queued for rendering."""
    return {
        "segments": Segment.objects.filter(project=project).count(),
        "render_frames_queued": render_frames_queued(project=project),
    }


def quota_check_new_segments(*, project: Project, n_segments: int, segment_length: int, field: str = "file") -> None:
    """Refuse new segments (and their renders) that would go over one of the project's quotas.

    Call it inside the transaction that creates them, holding the project's row lock
    (``Project.objects.select_for_update()``), so concurrent uploads are counted one after the other.

    Raises:
        QuotaExceeded: 413 over max_segments_per_upload; 422 over max_segments; 429 over
            max_render_frames_queued (with Retry-After: the queue drains as workers render).
    """
    if n_segments > project.max_segments_per_upload:
        seconds = f"{n_segments * segment_length * env_spec(project.environment).dt:,.1f}".removesuffix(".0")
        raise QuotaExceeded(
            f"This trajectory would make {n_segments:,} segments ({seconds} simulated seconds); project "
            f"{project.name!r} takes at most {project.max_segments_per_upload:,} per upload "
            "(max_segments_per_upload). Upload it as shorter trajectories. "
            + _how_to_raise(project, "max_segments_per_upload"),
            name="max_segments_per_upload", limit=project.max_segments_per_upload, requested=n_segments,
            unit="segments", status_code=413, field=field,
        )  # fmt: skip
    usage = quota_usage(project=project)
    if usage["segments"] + n_segments > project.max_segments:
        raise QuotaExceeded(
            f"This trajectory would make {n_segments:,} segments; project {project.name!r} holds "
            f"{usage['segments']:,} of at most {project.max_segments:,} (max_segments). Delete trajectories "
            "it no longer needs, or start a new project. " + _how_to_raise(project, "max_segments"),
            name="max_segments", limit=project.max_segments, requested=n_segments, in_use=usage["segments"],
            unit="segments", status_code=422, field=field,
        )  # fmt: skip
    frames = n_segments * clip_frames(project=project, segment_length=segment_length)
    if usage["render_frames_queued"] + frames > project.max_render_frames_queued:
        raise QuotaExceeded(
            f"This trajectory would queue {frames:,} video frames for rendering; project {project.name!r} has "
            f"{usage['render_frames_queued']:,} queued already, of at most {project.max_render_frames_queued:,} "
            f"(max_render_frames_queued). Try again once its clips have rendered (Retry-After: "
            f"{RENDER_QUEUE_RETRY_AFTER_S} s). " + _how_to_raise(project, "max_render_frames_queued"),
            name="max_render_frames_queued", limit=project.max_render_frames_queued, requested=frames,
            in_use=usage["render_frames_queued"], unit="frames", status_code=429, field=field,
            retry_after=RENDER_QUEUE_RETRY_AFTER_S,
        )  # fmt: skip
