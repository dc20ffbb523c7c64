"""What the label page shows besides the clips: the task criterion in one line, and the annotator's progress."""

import re
from datetime import datetime, time

from django.db.models import Exists, OuterRef, Q
from django.utils import timezone

from annotation.models import Assignment, Clip, Judgement, Pair, Project, Slot

#: Shown when a project states no criterion and has no instructions.
DEFAULT_CRITERION = "Pick the clip that does the task better."

_BOLD = re.compile(r"\*\*(.+?)\*\*|__(.+?)__")
_MARKUP = re.compile(r"[*_`#>]+")


def project_criterion(project: Project) -> str:
    """The task in one line: the project's criterion field, else its instructions' first bold sentence or first line."""
    criterion = (getattr(project, "criterion", "") or "").strip()
    if criterion:
        return criterion
    text = project.instructions or ""
    bold = _BOLD.search(text)
    if bold:
        return (bold.group(1) or bold.group(2)).strip()
    for line in text.splitlines():
        line = _MARKUP.sub("", line).strip(" -")
        if line:
            return line
    return DEFAULT_CRITERION


def label_progress(*, annotator, project: Project) -> dict[str, int]:
    """How many pairs the annotator answered on the project today, and how many are still open to them.

    "Open to them" counts the production and overlap pairs they have never been shown whose clips are
    ready and which have a slot free now (honeypots are left out, so the count does not give them away).
    """
    start = timezone.make_aware(datetime.combine(timezone.localdate(), time.min))
    answered_today = Judgement.objects.filter(annotator=annotator, pair__project=project, created_at__gte=start).count()
    now = timezone.now()
    ready = Clip.objects.filter(status=Clip.Status.READY)
    free = Slot.objects.filter(pair_id=OuterRef("pk"), filled=False).filter(
        Q(holder__isnull=True) | Q(lease_expires_at__lt=now)
    )
    work = Pair.objects.filter(
        project=project, state=Pair.State.OPEN, kind__in=(Pair.Kind.PRODUCTION, Pair.Kind.OVERLAP)
    )
    held = Assignment.objects.filter(
        annotator=annotator, state=Assignment.State.LIVE, expires_at__gt=now, pair__in=work
    ).count()
    open_to_them = held + (
        work.exclude(Exists(Assignment.objects.filter(pair_id=OuterRef("pk"), annotator=annotator)))
        .filter(
            Exists(free),
            Exists(ready.filter(segment_id=OuterRef("segment_a_id"))),
            Exists(ready.filter(segment_id=OuterRef("segment_b_id"))),
        )
        .count()
    )
    return {"answered_today": answered_today, "open": open_to_them}
