"""Read-side queries behind the ML engineers' REST API: projects, trajectories, segments, pairs, judgements."""

from datetime import datetime

from django.db.models import Count, Exists, IntegerField, OuterRef, QuerySet, Subquery

from annotation.models import Clip, Judgement, Pair, Preference, Project, Segment, Trajectory
from annotation.services.assignment import SERVED_KINDS


def _count(queryset: QuerySet, field: str = "project") -> Subquery:
    """A correlated COUNT(*) subquery of queryset's rows whose field is the outer project."""
    return Subquery(
        queryset.filter(**{field: OuterRef("pk")}).order_by().values(field).annotate(n=Count("*")).values("n"),
        output_field=IntegerField(),
    )


def ml_projects() -> QuerySet[Project]:
    """Every project with its sizes (trajectories, segments, ready clips, pairs, preferences), one subquery each."""
    return Project.objects.annotate(
        n_trajectories=_count(Trajectory.objects.all()),
        n_segments=_count(Segment.objects.all()),
        n_clips_ready=_count(Clip.objects.filter(status=Clip.Status.READY), "segment__project"),
        n_pairs=_count(Pair.objects.exclude(kind=Pair.Kind.GOLD)),
        n_preferences=_count(Preference.objects.all(), "pair__project"),
    ).order_by("name")


def trajectory_clip_counts(*, trajectory: Trajectory) -> dict[str, int]:
    """A trajectory's clips by status (every status present) and their total."""
    counts = dict.fromkeys(Clip.Status.values, 0)
    for row in Clip.objects.filter(segment__trajectory=trajectory).values("status").annotate(n=Count("id")):
        counts[row["status"]] = row["n"]
    counts["total"] = sum(counts[s] for s in Clip.Status.values)
    return counts


def trajectory_render_status(counts: dict[str, int]) -> str:
    """One word for a trajectory's clips: rendering (some pending), ready (all ready), failed (none pending, some failed)."""
    if counts["pending"] or counts["rendering"]:
        return "rendering"
    if counts["failed"]:
        return "failed"
    return "ready"


def segments_of(
    *, project: Project, trajectory_id: int | None = None, clip_status: str | None = None
) -> QuerySet[Segment]:
    """A project's segments with their clips, by trajectory and start."""
    qs = Segment.objects.filter(project=project).select_related("clip", "trajectory")
    if trajectory_id is not None:
        qs = qs.filter(trajectory_id=trajectory_id)
    if clip_status:
        qs = qs.filter(clip__status=clip_status)
    return qs.order_by("trajectory_id", "start")


def pairs_of(*, project: Project, state: str | None = None, kind: str | None = None) -> QuerySet[Pair]:
    """A project's pairs (gold pairs never: their answers stay secret), by id."""
    qs = Pair.objects.filter(project=project).exclude(kind=Pair.Kind.GOLD).select_related("preference")
    if state:
        qs = qs.filter(state=state)
    if kind:
        qs = qs.filter(kind=kind)
    return qs.order_by("id")


def judgements_of(
    *, project: Project, pair_id: int | None = None, created_after: datetime | None = None
) -> QuerySet[Judgement]:
    """A project's judgements (never on gold pairs), oldest first."""
    qs = Judgement.objects.filter(pair__project=project).exclude(pair__kind=Pair.Kind.GOLD)
    if pair_id is not None:
        qs = qs.filter(pair_id=pair_id)
    if created_after is not None:
        qs = qs.filter(created_at__gt=created_after)
    return qs.order_by("created_at", "id")


def queries_next(*, project: Project) -> QuerySet[Pair]:
    """The open pairs annotators will be served next, in serving order (priority from active selection first)."""
    ready = Clip.objects.filter(status=Clip.Status.READY)
    return (
        Pair.objects.filter(project=project, state=Pair.State.OPEN, kind__in=SERVED_KINDS)
        .exclude(kind=Pair.Kind.HONEYPOT)
        .filter(
            Exists(ready.filter(segment_id=OuterRef("segment_a_id"))),
            Exists(ready.filter(segment_id=OuterRef("segment_b_id"))),
        )
        .order_by("-priority", "kind_rank", "remaining", "id")
    )
