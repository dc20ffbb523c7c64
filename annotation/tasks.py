"""Celery tasks of annotation: thin wrappers that take ids and call one service (published by name, see config.celery)."""

from celery import shared_task
from django.conf import settings

from annotation.core.errors import ClipwiseError
from annotation.core.jobs import enqueue_now
from annotation.datasets.exports import export_build, exports_republish_due
from annotation.labeling import judging, leasing
from annotation.media import clips, trajectories
from annotation.models import Project, Trajectory
from annotation.quality.snapshot import (
    QUALITY_REFRESH_DELAY_S,
    quality_refresh_running,
    quality_refresh_waiting,
    quality_snapshot_refresh,
    quality_switches_apply,
)
from config.celery import (
    TASK_CLIP_RENDER,
    TASK_DATASET_EXPORT_BUILD,
    TASK_LEASES_EXPIRE,
    TASK_OUTBOX_SWEEP,
    TASK_PROJECT_QUALITY_REFRESH,
    TASK_TRAJECTORY_ROLLOUT,
    TASK_VOTE_FOLLOW_UP,
)


@shared_task(
    name=TASK_CLIP_RENDER,
    bind=True,
    acks_late=True,
    reject_on_worker_lost=True,
    soft_time_limit=120,
    time_limit=180,
    max_retries=None,
)
def clip_render(self, clip_id: int) -> str:
    """Render one clip (render queue): this one, or its project's newest waiting one; retried with backoff."""
    try:
        return clips.clip_render(clip_id=clip_id)
    except Exception as exc:
        if self.request.retries + 1 >= settings.CLIPWISE_RENDER_MAX_ATTEMPTS:
            raise
        # The retry names the clip that failed: the message may have rendered a newer one (clips._claim).
        failed = getattr(exc, "clip_id", clip_id)
        raise self.retry(args=(failed,), exc=exc, countdown=min(60, 2 ** (self.request.retries + 1)))


@shared_task(
    name=TASK_TRAJECTORY_ROLLOUT, acks_late=True, reject_on_worker_lost=True, soft_time_limit=600, time_limit=660
)
def trajectory_rollout(project_id: int, policy: str, steps: int, seed: int, policy_path: str | None = None) -> int:
    """Roll out a policy in the project's environment and store the trajectory (default queue).

    Idempotent: the same project, policy and seed give the same content, which is stored once.
    """
    project = Project.objects.get(pk=project_id)
    try:
        return trajectories.trajectory_rollout(
            project=project, policy=policy, steps=steps, seed=seed, policy_path=policy_path
        ).pk
    except ClipwiseError as exc:
        if exc.code == "duplicate":
            existing = Trajectory.objects.filter(project=project, metadata__seed=seed, policy_name=policy).first()
            return existing.pk if existing else 0
        raise


@shared_task(name=TASK_LEASES_EXPIRE, acks_late=True, soft_time_limit=60, time_limit=90)
def leases_expire() -> int:
    """Free the slots of expired leases, finish votes whose follow-up died, and apply method switches (beat, each minute).

    Idempotent. A method switch whose refresh was never queued (the broker was down) gets it here:
    quality_switches_apply.
    """
    freed = leasing.leases_expire()
    judging.pairs_follow_up_due()
    quality_switches_apply()
    return freed


@shared_task(
    name=TASK_DATASET_EXPORT_BUILD, acks_late=True, reject_on_worker_lost=True, soft_time_limit=1800, time_limit=1900
)
def dataset_export_build(export_id: int) -> str:
    """Build one dataset export's file (default queue); idempotent: a ready export is left as it is."""
    return export_build(export_id=export_id)


REFRESH_TIME_LIMIT_S = 180


@shared_task(
    name=TASK_PROJECT_QUALITY_REFRESH,
    acks_late=True,
    reject_on_worker_lost=True,
    soft_time_limit=REFRESH_TIME_LIMIT_S - 60,
    time_limit=REFRESH_TIME_LIMIT_S,
)
def project_quality_refresh(project_id: int, again: bool = False) -> int:
    """Recompute a project's quality figures (quality queue); idempotent: returns early when they are current.

    At most one refresh of a project runs at a time, and at most one waits: a refresh that finds
    another running is queued again for later (``again``, so that the votes that arrived meanwhile
    are counted by the next one) only if no other is waiting already; the waiting one keeps its
    turn until the running one has finished (quality_refresh_waiting).
    """
    project = Project.objects.filter(pk=project_id).first()
    if project is None:
        return 0
    with quality_refresh_running(project_id=project_id, lease_s=REFRESH_TIME_LIMIT_S) as alone:
        if not alone:
            if again or quality_refresh_waiting(project_id=project_id, claim=True, lease_s=REFRESH_TIME_LIMIT_S):
                enqueue_now(TASK_PROJECT_QUALITY_REFRESH, project_id, True, countdown=QUALITY_REFRESH_DELAY_S)
            return -1
        if again:
            quality_refresh_waiting(project_id=project_id, claim=False, lease_s=REFRESH_TIME_LIMIT_S)
        return quality_snapshot_refresh(project=project).judgement_count


@shared_task(name=TASK_VOTE_FOLLOW_UP, acks_late=True, reject_on_worker_lost=True, soft_time_limit=60, time_limit=90)
def vote_follow_up(pair_id: int, judgement_id: int) -> None:
    """Score a honeypot answer and aggregate its pair if due (default queue; judging.honeypot_follow_up); idempotent."""
    judging.pair_vote_follow_up(pair_id=pair_id, judgement_id=judgement_id)


@shared_task(name=TASK_OUTBOX_SWEEP, acks_late=True, soft_time_limit=60, time_limit=90)
def outbox_sweep() -> int:
    """Beat: publish again the renders and export builds whose message was lost or whose worker died."""
    return clips.clips_republish_due() + exports_republish_due()
