"""Read-side helpers of reward_models: segment arrays, preferences as training triples, agreement, phase."""

from collections.abc import Iterable
from typing import Any

from django.db.models import Avg, Count, Q, QuerySet

from annotation.datasets.selectors import preferences_by_voters
from annotation.media.arrays import SegmentArrays, segments_with_arrays
from annotation.models import Clip, Pair, Preference, Project, Segment

#: Pairs whose preferences may train a model (gold and honeypot pairs test people, not robots).
TRAINING_KINDS = (Pair.Kind.PRODUCTION, Pair.Kind.OVERLAP)


def segment_arrays(*, segments: Iterable[Segment]) -> dict[int, SegmentArrays]:
    """Each segment's arrays by segment id (annotation.media.arrays slices them), reading every file once."""
    ordered = sorted(segments, key=lambda seg: (seg.trajectory_id, seg.pk))
    return {seg.pk: arrays for seg, arrays in segments_with_arrays(ordered)}


def project_segments(*, project: Project, ready_only: bool = False) -> QuerySet[Segment]:
    """A project's segments with their trajectories loaded (optionally only those with a ready clip)."""
    qs = Segment.objects.filter(project=project).select_related("trajectory").order_by("pk")
    if ready_only:
        qs = qs.filter(clip__status=Clip.Status.READY)
    return qs


def training_preferences(
    *, project: Project, label_filter: str = "majority", voters: str = "all"
) -> list[tuple[int, int, float | None]]:
    """(segment_a_id, segment_b_id, mu_a) of the project's aggregated pairs; mu None when unusable.

    voters: "all", or only pairs labelled by people ("human") or by synthetic annotators ("synthetic").
    """
    qs = Preference.objects.filter(pair__project=project, pair__kind__in=TRAINING_KINDS)
    if label_filter == "unanimous":
        qs = qs.filter(agreement__gte=1.0)
    qs = preferences_by_voters(qs, voters=voters)
    return list(qs.order_by("pk").values_list("pair__segment_a_id", "pair__segment_b_id", "mu_a"))


def preference_pairs_since(*, project: Project, since) -> set[tuple[int, int]]:
    """(segment_a_id, segment_b_id) of the project's preferences aggregated after ``since``."""
    qs = Preference.objects.filter(pair__project=project, created_at__gt=since)
    return set(qs.values_list("pair__segment_a_id", "pair__segment_b_id"))


def project_agreement(*, project: Project) -> dict[str, Any]:
    """How much the project's aggregated preferences agree: their count, unanimous share and mean agreement."""
    agg = Preference.objects.filter(pair__project=project).aggregate(
        n=Count("pk"), unanimous=Count("pk", filter=Q(agreement__gte=1.0)), mean=Avg("agreement")
    )
    n = agg["n"] or 0
    return {
        "preferences": n,
        "unanimous_fraction": (agg["unanimous"] / n) if n else None,
        "mean_agreement": agg["mean"],
    }


def project_in_random_phase(*, project: Project) -> bool:
    """Whether the project still samples pairs at random (random strategy, or too few preferences yet)."""
    if project.selection_strategy != Project.Selection.ACTIVE:
        return True
    done = Preference.objects.filter(pair__project=project, pair__kind__in=TRAINING_KINDS).count()
    return done < project.random_phase_pairs
