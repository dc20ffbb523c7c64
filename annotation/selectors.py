"""Read-side queries of annotation."""

from django.db.models import Count, Q, QuerySet

from annotation.models import Clip, Project


def project_list_with_progress() -> QuerySet[Project]:
    """All projects, each annotated with its clip counts by status."""
    return Project.objects.annotate(
        clips_total=Count("segments__clip"),
        clips_ready=Count("segments__clip", filter=Q(segments__clip__status=Clip.Status.READY)),
        clips_failed=Count("segments__clip", filter=Q(segments__clip__status=Clip.Status.FAILED)),
        trajectories_total=Count("trajectories", distinct=True),
    )


def project_clip_counts(*, project: Project) -> dict[str, int]:
    """Clip counts of a project by status, with every status present."""
    counts = dict.fromkeys(Clip.Status.values, 0)
    rows = Clip.objects.filter(segment__project=project).values("status").annotate(n=Count("id"))
    for row in rows:
        counts[row["status"]] = row["n"]
    counts["total"] = sum(counts[s] for s in Clip.Status.values)
    return counts


def project_clips(*, project: Project, status: str | None = None) -> QuerySet[Clip]:
    """A project's clips, newest trajectory first, with segment and trajectory loaded."""
    qs = Clip.objects.filter(segment__project=project).select_related("segment__trajectory")
    if status:
        qs = qs.filter(status=status)
    return qs.order_by("-segment__trajectory_id", "segment__start")
