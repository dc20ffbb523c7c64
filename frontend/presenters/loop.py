"""The Loop page's data: labels over time, reward-model versions, and the uploaded rollouts' true and learned returns.

The closed loop (docs/FLOWS.md, "Closed loop"): an agent uploads rollouts with their training
step, people and synthetic annotators label pairs among the newest segments, runs retrain,
and each finished run scores every rollout (``reward_models.models.RolloutScore``). This
module shapes that for the template, and ``exploit_warning`` says when the learned return
keeps rising while the true return or the success rate does not.
"""

from __future__ import annotations

import bisect
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from django.db.models import Count, Q

from annotation.models import Clip, Preference, Project, Segment, Trajectory
from frontend import charts
from reward_models.models import RewardModelRun, RolloutScore
from reward_models.selectors import TRAINING_KINDS

#: Points (training steps) the exploit check looks back over, and the fewest it needs.
EXPLOIT_WINDOW = 5
EXPLOIT_MIN_POINTS = 4
#: Slopes are in shares of the series' whole range per point: the learned return "rises" at
#: RISE or more, the true return or success rate "stalls" at STALL or less (falling included).
EXPLOIT_RISE = 0.05
EXPLOIT_STALL = 0.01
#: Clips of the newest rollouts shown on the page.
NEWEST_CLIPS = 6
#: Points of the labels-over-time chart.
LABEL_POINTS = 24


@dataclass(frozen=True)
class ExploitWarning:
    """The policy may be exploiting the reward: what rose, what did not, over which training steps."""

    signal: str
    """"true return" or "success rate": the one that stalled or fell."""
    learned_slope: float
    """Learned return's slope over the window, in shares of its range per point."""
    signal_slope: float
    """The stalled signal's slope, in the same units."""
    first_step: int
    last_step: int


def _slope(values: Sequence[float]) -> float:
    """Least-squares slope of values against 0, 1, 2, ..."""
    n = len(values)
    mx = (n - 1) / 2
    my = sum(values) / n
    den = sum((i - mx) ** 2 for i in range(n))
    return sum((i - mx) * (v - my) for i, v in enumerate(values)) / den if den else 0.0


def _range(values: Sequence[float]) -> float:
    span = max(values) - min(values)
    return span if span > 0 else 1.0


def exploit_warning(
    *,
    steps: Sequence[int],
    learned: Sequence[float | None],
    true: Sequence[float | None] = (),
    success: Sequence[float | None] = (),
    window: int = EXPLOIT_WINDOW,
    rise: float = EXPLOIT_RISE,
    stall: float = EXPLOIT_STALL,
) -> ExploitWarning | None:
    """A warning when, over the last ``window`` points, the learned return rises and the true return or success rate does not.

    Each series is a value per training step (None where unknown). The learned return rises
    when its least-squares slope is at least ``rise`` of its whole range per point; the true
    return stalls when its slope is at most ``stall`` of its whole range per point (success
    rate: of the range 0..1). Points where the learned value or the signal is unknown are
    left out; fewer than EXPLOIT_MIN_POINTS left means no verdict (None).
    """
    for name, signal, fixed_range in (("true return", true, None), ("success rate", success, 1.0)):
        if not signal:
            continue
        both = [
            (s, lv, sv) for s, lv, sv in zip(steps, learned, signal, strict=False) if lv is not None and sv is not None
        ]
        if len(both) < EXPLOIT_MIN_POINTS:
            continue
        all_learned = [lv for _, lv, _ in both]
        all_signal = [sv for _, _, sv in both]
        last = both[-window:]
        if len(last) < EXPLOIT_MIN_POINTS:
            continue
        ls = _slope([lv for _, lv, _ in last]) / _range(all_learned)
        ss = _slope([sv for _, _, sv in last]) / (fixed_range or _range(all_signal))
        if ls >= rise and ss <= stall:
            return ExploitWarning(name, ls, ss, int(last[0][0]), int(last[-1][0]))
    return None


def _labels_over_time(project: Project) -> dict[str, Any]:
    times = list(
        Preference.objects.filter(pair__project=project, pair__kind__in=TRAINING_KINDS)
        .order_by("created_at")
        .values_list("created_at", flat=True)
    )
    if not times:
        return {"count": 0, "chart": None}
    n = len(times)
    picks = sorted({round(i * (n - 1) / max(1, LABEL_POINTS - 1)) for i in range(min(n, LABEL_POINTS))})
    values = [float(i + 1) for i in picks]
    step = charts.nice_step(values[-1], count=4)
    top = step * -(-values[-1] // step)
    chart = charts.line_chart(
        series=[charts.Series("labels", values, points=True,
                              titles=[f"{i + 1} labels by {times[i]:%Y-%m-%d %H:%M:%S}" for i in picks])],
        x_labels=[f"{times[i]:%H:%M}" for i in picks], label="Labels over time", y_min=0.0, y_max=top,
        y_step=step, y_format="{:.0f}", x_title="time (UTC)",
    )  # fmt: skip
    return {"count": n, "chart": chart, "first": times[0], "last": times[-1]}


def _versions(project: Project) -> dict[str, Any]:
    runs = list(
        RewardModelRun.objects.filter(project=project, status=RewardModelRun.Status.SUCCEEDED).order_by(
            "finished_at", "pk"
        )
    )
    rows = [
        {
            "run": r,
            "labels": r.n_preferences,
            "accuracy": r.metrics.get("eval/accuracy"),
            "correlation": r.metrics.get("eval/return_pearson"),
            "usable": r.usable,
        }
        for r in runs
    ]
    chart = None
    if rows:
        chart = charts.line_chart(
            series=[
                charts.Series("held-out accuracy", [x["accuracy"] for x in rows], points=True),
                charts.Series("return correlation", [x["correlation"] for x in rows], color=charts.OK, points=True,
                              dashed=True),
            ],
            x_labels=[f"run {x['run'].pk} · {x['labels']}" for x in rows], label="Reward-model versions",
            y_min=-0.2 if any((x["correlation"] or 0) < 0 for x in rows) else 0.0, y_max=1.0, y_format="{:.1f}",
            x_title="run · labels it trained on",
        )  # fmt: skip
    return {"rows": rows, "chart": chart}


def _return_chart(label: str, x_labels: list[str], x_title: str, series: list[charts.Series]) -> Any:
    lo, hi, step = charts.nice_range([v for s in series for v in s.values])
    fmt = "{:.0f}" if step >= 1 else "{:.1f}" if step >= 0.1 else "{:.2f}"
    return charts.line_chart(
        series=series, x_labels=x_labels, label=label, y_min=lo, y_max=hi, y_step=step, y_format=fmt,
        x_title=x_title,
    )  # fmt: skip


def _rollouts(project: Project) -> dict[str, Any]:
    trajectories = list(
        Trajectory.objects.filter(project=project, training_step__isnull=False)
        .annotate(
            n_success=Count("segments", filter=Q(segments__success=True)),
        )
        .order_by("training_step", "pk")
    )
    if not trajectories:
        return {"count": 0}
    scored_run = (
        RewardModelRun.objects.filter(
            project=project, status=RewardModelRun.Status.SUCCEEDED, rollout_scores__isnull=False
        )
        .order_by("-finished_at", "-pk")
        .first()
    )
    learned_by_traj = (
        dict(RolloutScore.objects.filter(run=scored_run).values_list("trajectory_id", "learned_return"))
        if scored_run
        else {}
    )
    label_times = list(
        Preference.objects.filter(pair__project=project, pair__kind__in=TRAINING_KINDS)
        .order_by("created_at")
        .values_list("created_at", flat=True)
    )
    groups: dict[int, list[Trajectory]] = defaultdict(list)
    for t in trajectories:
        groups[t.training_step].append(t)
    steps = sorted(groups)

    def mean(values: list[float]) -> float | None:
        return sum(values) / len(values) if values else None

    true = [mean([t.true_return for t in groups[s] if t.has_rewards and t.true_return is not None]) for s in steps]
    success = [mean([1.0 if t.n_success else 0.0 for t in groups[s] if t.has_successes]) for s in steps]
    learned = [mean([learned_by_traj[t.pk] for t in groups[s] if t.pk in learned_by_traj]) for s in steps]
    # Labels used: the preferences stored before the step's last rollout was uploaded.
    labels = [bisect.bisect_right(label_times, max(t.created_at for t in groups[s])) for s in steps]
    has_true = any(v is not None for v in true)
    has_success = any(v is not None for v in success)
    step_labels = [f"{s:,}" for s in steps]
    label_labels = [f"{n}" for n in labels]
    out: dict[str, Any] = {
        "count": len(trajectories),
        "points": len(steps),
        "has_true": has_true,
        "has_success": has_success,
        "scored_run": scored_run,
        "table": [
            {"step": s, "rollouts": len(groups[s]), "true": t, "success": sc, "learned": lr, "labels": n}
            for s, t, sc, lr, n in zip(steps, true, success, learned, labels, strict=True)
        ][::-1][:12],
    }
    if has_true:
        out["true_by_step"] = _return_chart(
            "True return against training steps", step_labels, "training step",
            [charts.Series("true return", true, color=charts.INK, points=True)],
        )  # fmt: skip
        out["true_by_labels"] = _return_chart(
            "True return against labels used", label_labels, "labels stored when the rollout was uploaded",
            [charts.Series("true return", true, color=charts.INK, points=True)],
        )  # fmt: skip
    if any(v is not None for v in learned):
        out["learned_by_step"] = _return_chart(
            f"Learned return against training steps (run {scored_run.pk})", step_labels, "training step",
            [charts.Series(f"learned return (run {scored_run.pk})", learned, color=charts.ACCENT, points=True)],
        )  # fmt: skip
    if has_success:
        out["success_by_step"] = charts.line_chart(
            series=[charts.Series("success rate", success, color=charts.OK, points=True)], x_labels=step_labels,
            label="Success rate against training steps", y_min=0.0, y_max=1.0, y_step=0.25, y_format="{:.0%}",
            x_title="training step",
        )  # fmt: skip
    out["warning"] = exploit_warning(
        steps=steps, learned=learned, true=true if has_true else (), success=success if has_success else ()
    )
    return out


def _newest_clips(project: Project) -> list[Clip]:
    segments = (
        Segment.objects.filter(project=project, trajectory__training_step__isnull=False, clip__status=Clip.Status.READY)
        .order_by("-trajectory__training_step", "-trajectory_id", "start")
        .values_list("pk", flat=True)[:NEWEST_CLIPS]
    )
    order = {pk: i for i, pk in enumerate(segments)}
    clips = Clip.objects.filter(segment_id__in=list(order)).select_related("segment__trajectory")
    return sorted(clips, key=lambda c: order[c.segment_id])


def loop_context(*, project: Project) -> dict[str, Any]:
    """Everything the Loop page shows for a project."""
    return {
        "project": project,
        "labels": _labels_over_time(project),
        "versions": _versions(project),
        "rollouts": _rollouts(project),
        "clips": _newest_clips(project),
    }
