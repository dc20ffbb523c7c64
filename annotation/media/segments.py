"""Cutting a stored trajectory into segments of the project's length, each with a pending clip and its render queued."""

import numpy as np
from django.db import transaction

from annotation.core.jobs import enqueue
from annotation.models import Clip, Project, Segment, Trajectory
from annotation.sim.envs import env_spec
from annotation.sim.rollout import TrajectoryArrays
from config.celery import TASK_CLIP_RENDER


def segment_steps(project: Project) -> int:
    """The number of environment steps in one segment of this project."""
    dt = env_spec(project.environment).dt
    return max(1, round(project.segment_seconds / dt))


def segments_cut(*, trajectory: Trajectory, arrays: TrajectoryArrays) -> list[Segment]:
    """Cut a stored trajectory into back-to-back segments of the project's length.

    The tail shorter than one segment is dropped. Each segment gets a pending clip,
    whose render is queued once the transaction commits. Cutting twice is a no-op.
    """
    project = trajectory.project
    seg_len = max(1, round(project.segment_seconds / env_spec(project.environment).dt))
    total = int(arrays.actions.shape[0])
    existing = set(trajectory.segments.values_list("start", flat=True))
    rewards = arrays.rewards
    successes = arrays.successes
    new = []
    for start in range(0, total - seg_len + 1, seg_len):
        if start in existing:
            continue
        window = slice(start, start + seg_len)
        new.append(
            Segment(
                trajectory=trajectory,
                project=project,
                start=start,
                length=seg_len,
                true_return=float(np.sum(rewards[window])) if rewards is not None else None,
                success=bool(np.any(successes[window])) if successes is not None else None,
            )
        )
    with transaction.atomic():
        created = Segment.objects.bulk_create(new)
        if not created or created[0].pk is None:  # backends without RETURNING ids
            created = list(trajectory.segments.filter(start__in=[s.start for s in new]))
        clips = Clip.objects.bulk_create([Clip(segment=s) for s in created])
        clip_ids = (
            [c.pk for c in clips]
            if clips and clips[0].pk
            else list(Clip.objects.filter(segment__in=created).values_list("pk", flat=True))
        )
        for clip_id in clip_ids:
            enqueue(TASK_CLIP_RENDER, clip_id)
    return created
