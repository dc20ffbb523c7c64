"""Read-side queries of qualification: pass rates and honeypot accuracy for the PM dashboard, test items' media."""

from django.db.models import Count, Q

from annotation.media.presentations import FILES, MediaGrant, side_file_name
from annotation.models import Membership, Project
from qualification.models import HoneypotAnswer, QualificationAttempt, QualificationItem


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


def item_media_name(*, grant: MediaGrant, user) -> str | None:
    """The stored name a test item's grant opens: the user's served, unanswered item of an open attempt."""
    field = FILES[grant.file]
    row = (
        QualificationItem.objects.filter(
            token=grant.holder,
            attempt__annotator_id=user.pk,
            attempt__submitted_at__isnull=True,
            served_at__isnull=False,
            answered_at__isnull=True,
            attempt__project__memberships__user_id=user.pk,
            attempt__project__memberships__status__in=[Membership.Status.ACTIVE, Membership.Status.PAUSED],
        )
        .values_list("left_is_a", f"gold__pair__segment_a__clip__{field}", f"gold__pair__segment_b__clip__{field}")
        .first()
    )
    if row is None:
        return None
    left_is_a, a, b = row
    return side_file_name(left_is_a=left_is_a, side=grant.side, names={"a": a, "b": b}) or None
