"""Honeypot accuracy as an annotator quality measure for dataset filters (min_annotator_quality)."""

from datetime import datetime

from django.db.models import Count, Q

from annotation.datasets.filters import quality_metric_register
from annotation.models import Project
from qualification.models import HoneypotAnswer


def honeypot_accuracy(*, project: Project, as_of: datetime | None = None) -> dict[int, float]:
    """Each annotator's share of honeypots answered right in the project (answers up to as_of)."""
    answers = HoneypotAnswer.objects.filter(project=project)
    if as_of is not None:
        answers = answers.filter(created_at__lte=as_of)
    rows = answers.values("annotator_id").annotate(n=Count("id"), right=Count("id", filter=Q(correct=True)))
    return {row["annotator_id"]: row["right"] / row["n"] for row in rows}


def register() -> None:
    """Offer "honeypot" to the dataset filters; annotators with no honeypot answer do not pass a quality bar."""
    quality_metric_register(name="honeypot", fn=honeypot_accuracy)
