"""Read-side queries of qualification: gold pools, pass rates and honeypot accuracy, for the PM dashboard."""

from collections import Counter

from django.db.models import Count, Q, QuerySet

from annotation.models import Clip, Membership, Project
from qualification.models import GoldPair, GoldPoolSettings, HoneypotAnswer, QualificationAttempt

#: gold_clip_reuse of a project without a GoldPoolSettings row.
DEFAULT_GOLD_CLIP_REUSE = GoldPoolSettings._meta.get_field("gold_clip_reuse").default


def gold_clip_reuse_for(*, project: Project) -> int:
    """How many gold pairs one clip of the project may appear in."""
    value = GoldPoolSettings.objects.filter(project=project).values_list("gold_clip_reuse", flat=True).first()
    return DEFAULT_GOLD_CLIP_REUSE if value is None else value


def gold_clip_uses(*, project: Project, segment_ids: list[int] | None = None) -> dict[int, int]:
    """How many gold pairs (both pools, active or not) each segment's clip is in, by segment id."""
    rows = GoldPair.objects.filter(pair__project=project)
    if segment_ids is not None:
        rows = rows.filter(Q(pair__segment_a__in=segment_ids) | Q(pair__segment_b__in=segment_ids))
    uses: Counter[int] = Counter()
    for a, b in rows.values_list("pair__segment_a_id", "pair__segment_b_id"):
        uses[a] += 1
        uses[b] += 1
    return dict(uses) if segment_ids is None else {s: uses[s] for s in segment_ids if uses[s]}


def gold_pool_ready(*, project: Project, use: str) -> QuerySet[GoldPair]:
    """The active gold pairs of one pool (qualification or honeypot) whose two clips are rendered."""
    return GoldPair.objects.filter(
        pair__project=project,
        use=use,
        active=True,
        pair__segment_a__clip__status=Clip.Status.READY,
        pair__segment_b__clip__status=Clip.Status.READY,
    )


def honeypot_accuracy_by_annotator(*, project: Project) -> dict[int, tuple[int, int]]:
    """Every honeypot answer on the project so far, per annotator id: (answered, correct)."""
    rows = (
        HoneypotAnswer.objects.filter(project=project)
        .values("annotator_id")
        .annotate(n=Count("id"), right=Count("id", filter=Q(correct=True)))
        .values_list("annotator_id", "n", "right")
    )
    return {uid: (n, right) for uid, n, right in rows}


def qualification_figures(*, project: Project) -> dict[str, int]:
    """Submitted and passed attempts, annotators who tried, who passed, and who were admitted."""
    rows = QualificationAttempt.objects.filter(project=project, submitted_at__isnull=False).aggregate(
        n_submitted=Count("id"),
        n_passed=Count("id", filter=Q(passed=True)),
        n_annotators=Count("annotator", distinct=True),
        n_annotators_passed=Count("annotator", filter=Q(passed=True), distinct=True),
        n_first_tries=Count("id", filter=Q(number=1)),
        n_first_tries_passed=Count("id", filter=Q(number=1, passed=True)),
    )
    attempts = {key.removeprefix("n_"): value for key, value in rows.items()}
    members = Membership.objects.filter(project=project).aggregate(
        admitted=Count("id"), qualified=Count("id", filter=Q(qualified_at__isnull=False))
    )
    return {**attempts, **members}
