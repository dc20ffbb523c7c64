"""Rendering through the real Celery worker: real clips, idempotent redelivery, recorded failures, turn order."""

import av
import numpy as np
import pytest
from django.core.files.storage import default_storage
from django.db import transaction

from annotation.media.clips import RenderOutcome, clip_frames
from annotation.media.trajectories import trajectory_rollout
from annotation.models import Clip
from annotation.tasks import clip_render

from factories import make_project, wait_until

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.worker, pytest.mark.slow]


def _ready(project, n):
    return Clip.objects.filter(segment__project=project, status=Clip.Status.READY).count() >= n


def test_worker_renders_playable_clips_of_the_right_length(celery_worker):
    project = make_project()
    traj = trajectory_rollout(project=project, policy="gait", steps=60, seed=0)
    wait_until(lambda: _ready(project, 2), timeout=120, what="2 clips rendered")
    clip = Clip.objects.filter(segment__trajectory=traj).first()
    assert (clip.width, clip.height, clip.fps) == (384, 384, 30)  # the project's render size (default 384)
    # 30 steps of 0.05 s = 1.5 s at 30 fps = 45 frames.
    assert clip.n_frames == 45 and clip.duration_s == pytest.approx(1.5, abs=1 / 30)
    with default_storage.open(clip.video.name, "rb") as fh:
        container = av.open(fh)
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264"
        frames = [f.to_ndarray(format="rgb24") for f in container.decode(stream)]
    assert len(frames) == 45
    assert float(stream.duration * stream.time_base) == pytest.approx(1.5, abs=1 / 30)
    middle = frames[22].astype(np.float32)
    assert middle.std() > 10, "a rendered frame is blank"
    assert np.abs(frames[0].astype(np.float32) - frames[-1]).mean() > 1, "the robot does not move"
    small = clip_frames(clip=clip)
    assert small.shape == (45, 96, 96, 3) and small.dtype == np.uint8
    assert default_storage.exists(clip.poster.name)
    assert clip.token.hex in clip.video.name and str(traj.pk) not in clip.video.name.split("/")[-1]


def test_redelivered_render_task_renders_nothing_twice(celery_worker):
    project = make_project()
    trajectory_rollout(project=project, policy="random", steps=30, seed=5)
    wait_until(lambda: _ready(project, 1), timeout=120, what="the clip rendered")
    clip = Clip.objects.get(segment__project=project)
    video_name, mtime = clip.video.name, default_storage.get_modified_time(clip.video.name)
    outcome = clip_render.apply_async((clip.pk,), ignore_result=False).get(timeout=60)
    assert outcome == RenderOutcome.ALREADY_READY
    clip.refresh_from_db()
    assert clip.attempts == 1
    assert clip.video.name == video_name and default_storage.get_modified_time(video_name) == mtime


def test_failed_render_is_recorded_with_its_error_then_retried(celery_worker):
    project = make_project()
    with transaction.atomic():  # the render is queued only when this block commits
        traj = trajectory_rollout(project=project, policy="random", steps=30, seed=6)
        # Lose the trajectory file before the worker gets to it: every attempt must fail.
        default_storage.delete(traj.data.name)
    clip = Clip.objects.get(segment__trajectory=traj)

    def failed_for_good():
        clip.refresh_from_db()
        return clip.status == Clip.Status.FAILED and clip.attempts >= 2

    wait_until(failed_for_good, timeout=90, what="the clip to fail after its retries")
    assert "FileNotFoundError" in clip.error or "No such file" in clip.error


def test_under_a_backlog_the_newest_upload_renders_first_and_the_older_follow(celery_worker):
    project = make_project()
    with transaction.atomic():  # both uploads' renders are queued at once, the older upload's first
        older = trajectory_rollout(project=project, policy="random", steps=120, seed=7)  # 4 clips
        newer = trajectory_rollout(project=project, policy="gait", steps=120, seed=8)
    wait_until(lambda: _ready(project, 8), timeout=180, what="all 8 clips rendered")
    clips = Clip.objects.filter(segment__project=project).select_related("segment")
    first = {traj: min(c.claimed_at for c in clips if c.segment.trajectory_id == traj.pk) for traj in (older, newer)}
    last = {traj: max(c.claimed_at for c in clips if c.segment.trajectory_id == traj.pk) for traj in (older, newer)}
    # The newer upload's clips were all started before any of the older's (two worker processes).
    assert last[newer] < first[older], (first, last)
    assert all(c.attempts == 1 and c.n_frames == 45 for c in clips)  # each rendered once


def test_projects_take_turns_so_a_backlog_does_not_hold_up_another_projects_upload(celery_worker):
    busy, other = make_project(), make_project()
    with transaction.atomic():  # queued at once: the busy project's 8 renders, then the other's 4
        for seed in (7, 8):
            trajectory_rollout(project=busy, policy="random", steps=120, seed=seed)
        trajectory_rollout(project=other, policy="gait", steps=120, seed=9)
    wait_until(lambda: _ready(busy, 8) and _ready(other, 4), timeout=300, what="all 12 clips rendered")
    claimed = {
        project: sorted(Clip.objects.filter(segment__project=project).values_list("claimed_at", flat=True))
        for project in (busy, other)
    }
    # Turns alternate between the two projects (two worker processes may both take one project's
    # turn at once): the other project's four clips were all started before the busy project's
    # sixth, where first come, first served would have started them after all eight.
    assert claimed[other][-1] < claimed[busy][5], claimed
    assert Clip.objects.filter(segment__project__in=(busy, other), attempts=1).count() == 12  # each rendered once
