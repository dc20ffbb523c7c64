"""One annotator's page: their timeline, decision times, honeypots, agreement and judgements with the clips."""

from collections import Counter
from datetime import timedelta
from statistics import median

from django.db.models import Count, Max, Min, QuerySet
from django.db.models.functions import TruncDay, TruncHour

from annotation.models import Judgement, Membership, Project
from frontend import charts
from qualification.models import HoneypotAnswer

#: Judgements listed with their clips, newest first.
JUDGEMENTS_SHOWN = 40
#: Bucket edges (seconds) of the decision-time chart.
DECISION_EDGES_S = (1, 2, 3, 5, 8, 13, 20, 30)
#: Above this span the timeline counts per day, below it per hour.
HOURLY_SPAN = timedelta(hours=48)

_SHOWN = {"a": "left", "b": "right"}


def _judgements(*, project: Project, user) -> QuerySet[Judgement]:
    return Judgement.objects.filter(pair__project=project, annotator=user)


def _timeline(judgements: QuerySet[Judgement]):
    """Answers per hour (a short span) or per day, as an SVG bar chart; None when there are none."""
    span = judgements.aggregate(first=Min("created_at"), last=Max("created_at"))
    if span["first"] is None:
        return None
    hourly = span["last"] - span["first"] <= HOURLY_SPAN
    trunc = TruncHour if hourly else TruncDay
    counts = {
        row["t"]: row["n"]
        for row in judgements.annotate(t=trunc("created_at")).values("t").annotate(n=Count("id")).order_by("t")
    }
    step = timedelta(hours=1) if hourly else timedelta(days=1)
    start = min(counts)
    buckets, t = [], start
    while t <= max(counts):
        buckets.append(t)
        t += step
    fmt = "%H:%M" if hourly else "%m-%d"
    return charts.bar_chart(
        values=[counts.get(b, 0) for b in buckets],
        x_labels=[b.strftime(fmt) for b in buckets],
        titles=[f"{b:%Y-%m-%d %H:%M}: {counts.get(b, 0)} answers" for b in buckets],
        label=f"Answers per {'hour' if hourly else 'day'} (UTC)",
    )


def _decision_chart(times_ms: list[int]):
    """How long the annotator took to answer, as a histogram in seconds; None without timed answers."""
    if not times_ms:
        return None
    edges = (0, *DECISION_EDGES_S)
    labels = [f"{lo}–{hi} s" for lo, hi in zip(edges, edges[1:], strict=False)] + [f"> {edges[-1]} s"]
    counts = [0] * len(labels)
    for ms in times_ms:
        s = ms / 1000
        i = next((k for k, hi in enumerate(edges[1:]) if s < hi), len(labels) - 1)
        counts[i] += 1
    return charts.bar_chart(
        values=counts,
        x_labels=labels,
        titles=[f"{lab}: {n} answers" for lab, n in zip(labels, counts, strict=True)],
        label="Decision time per answer",
        color="#9b7bff",
    )


def annotator_context(*, project: Project, membership: Membership) -> dict:
    """Everything the annotator's page shows."""
    user = membership.user
    judgements = _judgements(project=project, user=user)
    total = judgements.count()
    times = list(judgements.exclude(decision_ms__isnull=True).values_list("decision_ms", flat=True))
    answers = Counter(judgements.values_list("choice", flat=True))
    compared = judgements.filter(pair__preference__outcome__in=["a", "b", "equal"]).values_list(
        "choice", "pair__preference__outcome"
    )
    agreed = sum(c == o for c, o in compared)
    honeypots = HoneypotAnswer.objects.filter(project=project, annotator=user)
    hp_total, hp_right = honeypots.count(), honeypots.filter(correct=True).count()
    honeypot_of = dict(honeypots.values_list("judgement_id", "correct"))
    rows = []
    recent = judgements.select_related("pair__segment_a__clip", "pair__segment_b__clip", "pair__preference").order_by(
        "-created_at"
    )[:JUDGEMENTS_SHOWN]
    for j in recent:
        a, b = j.pair.segment_a, j.pair.segment_b
        clip_a, clip_b = getattr(a, "clip", None), getattr(b, "clip", None)
        left, right = (clip_a, clip_b) if j.left_is_a else (clip_b, clip_a)
        picked = _SHOWN.get(j.choice) if j.left_is_a else {"a": "right", "b": "left"}.get(j.choice)
        preference = getattr(j.pair, "preference", None)
        rows.append(
            {
                "judgement": j,
                "picked": picked or j.get_choice_display().lower(),
                "left": left if left and left.video else None,
                "right": right if right and right.video else None,
                "outcome": preference.get_outcome_display() if preference else "",
                "agrees": None
                if preference is None or preference.outcome not in ("a", "b", "equal")
                else preference.outcome == j.choice,
                "honeypot": honeypot_of.get(j.pk),
            }
        )
    return {
        "project": project,
        "membership": membership,
        "member": user,
        "total": total,
        "answers": {k: answers.get(k, 0) for k in ("a", "b", "equal", "cant_tell")},
        "median_s": median(times) / 1000 if times else None,
        "timed": len(times),
        "agreement": agreed / len(compared) if compared else None,
        "agreement_n": len(compared),
        "agreed": agreed,
        "honeypot_total": hp_total,
        "honeypot_right": hp_right,
        "honeypot": hp_right / hp_total if hp_total else None,
        "flagged": judgements.filter(flagged=True).count(),
        "charts": {"timeline": _timeline(judgements), "decisions": _decision_chart(times)},
        "rows": rows,
    }
