"""Reads of projects, trajectories, segments and clips: counts for the pages and the ML API."""

from django.db.models import Count, IntegerField, OuterRef, Q, QuerySet, Subquery

from annotation.models import Clip, Pair, Preference, Project, Segment, Trajectory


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


def clip_counts(*, project: Project | None = None, trajectory: Trajectory | None = None) -> dict[str, int]:
    """Clips of a project or of one trajectory by status (every status present), and their total."""
    clips = (
        Clip.objects.filter(segment__trajectory=trajectory)
        if trajectory
        else Clip.objects.filter(segment__project=project)
    )
    counts = dict.fromkeys(Clip.Status.values, 0)
    for row in clips.values("status").annotate(n=Count("id")):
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


def project_list_with_progress() -> QuerySet[Project]:
    """All projects, each annotated with its clip counts by status."""
    return Project.objects.annotate(
        clips_total=Count("segments__clip"),
        clips_ready=Count("segments__clip", filter=Q(segments__clip__status=Clip.Status.READY)),
        clips_failed=Count("segments__clip", filter=Q(segments__clip__status=Clip.Status.FAILED)),
        trajectories_total=Count("trajectories", distinct=True),
    )


def project_clips(*, project: Project, status: str | None = None) -> QuerySet[Clip]:
    """A project's clips, newest trajectory first, with segment and trajectory loaded."""
    qs = Clip.objects.filter(segment__project=project).select_related("segment__trajectory")
    if status:
        qs = qs.filter(status=status)
    return qs.order_by("-segment__trajectory_id", "segment__start")
