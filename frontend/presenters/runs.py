"""The reward-model pages' data: run progress (``RunProgress``), durations, the runs list and a run's charts."""

import math
from dataclasses import dataclass

from django.core.files.storage import default_storage
from django.utils import timezone

from annotation.models import Membership, Pair, Project
from annotation.quality.snapshot import quality_snapshot_for_page
from frontend.charts import ERR, MUTED, OK, Series, line_chart, nice_step
from reward_models.ml.thresholds import USABLE_ACCURACY
from reward_models.models import RewardModelRun, SyntheticAnnotator
from reward_models.selectors import project_in_random_phase
from reward_models.services.bundles import bundle_archive_name
from reward_models.services.runs import MIN_PREFERENCES, usable_preference_count
from reward_models.services.synthetic import TEACHER_PARAMS, synthetic_last_task

#: How many of a project's runs its page lists (newest first).
RUNS_LISTED = 50
#: How the run page names hyperparameters.
HP_NAMES = {
    "lr": "Learning rate", "batch_size": "Batch size", "max_epochs": "Max epochs", "patience": "Patience (epochs)",
    "val_fraction": "Held-out share", "noise": "Preference noise", "weight_decay": "Weight decay", "seed": "Seed",
    "head_only": "Head only", "refit": "Refit on every pair",
}  # fmt: skip


@dataclass(frozen=True)
class RunProgress:
    """Where a run is, for the runs list, the run page and ``runs/status.json``."""

    #: queued, running, refitting (the refit on every pair after the selection pass), succeeded, failed or cancelled.
    phase: str
    #: Share done, 0-100: the selection pass's epochs, plus the refit's once it refits.
    percent: int
    #: One line a person reads: "Epoch 3 of at most 100." or "Refitting on all 120 pairs: epoch 5 of 10."
    line: str
    #: {"epoch", "epochs", "pairs"} while the run refits on every pair, else None.
    refit: dict | None


def run_refit(run: RewardModelRun) -> dict | None:
    """{"epoch", "epochs", "pairs"} while a running run refits on every pair, else None."""
    last = (run.history or [{}])[-1]
    if run.finished or last.get("phase") != "refit":
        return None
    return {"epoch": last.get("epoch", 0), "epochs": last.get("refit/epochs", 0), "pairs": last.get("refit/pairs")}


def run_progress(run: RewardModelRun) -> RunProgress:
    """The run's phase, percent done and progress line."""
    refit = run_refit(run)
    if run.status == RewardModelRun.Status.SUCCEEDED:
        percent = 100
    elif refit:  # selection done: its epochs plus the refit's, out of both
        percent = round(100 * (run.epoch + refit["epoch"]) / max(run.epoch + refit["epochs"], 1))
    else:
        percent = round(100 * min(1.0, run.epoch / max(run.max_epochs, 1)))
    if refit:
        line = f"Refitting on all {refit['pairs']} pairs: epoch {refit['epoch']} of {refit['epochs']}."
    else:
        line = f"Epoch {run.epoch} of at most {run.max_epochs}."
    return RunProgress(phase="refitting" if refit else str(run.status), percent=percent, line=line, refit=refit)


def duration(seconds: float | None) -> str | None:
    """A duration as a person reads it: 40 ms, 3.2 s, 85 s, 4 min 10 s."""
    if seconds is None:
        return None
    if seconds < 1:
        return f"{seconds * 1000:.0f} ms"
    if seconds < 10:
        return f"{seconds:.1f} s"
    if seconds < 120:
        return f"{seconds:.0f} s"
    minutes, rest = divmod(round(seconds), 60)
    return f"{minutes} min {rest} s" if minutes < 60 else f"{minutes // 60} h {minutes % 60} min"


def run_bundle_name(run: RewardModelRun) -> str | None:
    """The storage name of the run's bundle zip, or None when it has none (not finished, or failed)."""
    return bundle_archive_name(run)


def project_synthetic(*, project: Project) -> list[SyntheticAnnotator]:
    """The project's synthetic annotators, oldest first, each with ``percent`` of its labels given."""
    users = Membership.objects.filter(project=project, role=Membership.Role.ANNOTATOR).values("user_id")
    rows = list(SyntheticAnnotator.objects.filter(user_id__in=users).select_related("user").order_by("pk"))
    for s in rows:
        last = None if s.busy else synthetic_last_task(s)
        # A task that stopped early says why, and its bar shows how far that task got (not a full bar).
        s.error = last[2] if last and last[2] else ""
        s.retry_n = last[1] - last[0] if s.error and last[1] > last[0] else 0
        if s.error:
            s.percent = round(100 * last[0] / last[1]) if last[1] else 0
        else:
            s.percent = 0 if not s.labels_requested else round(100 * min(1.0, s.labels_given / s.labels_requested))
    return rows


def _label_error(*, project: Project) -> dict | None:
    """The labels' estimated error and the noise setting that matches it (annotation.quality.figures.label_error)."""
    snapshot, _ = quality_snapshot_for_page(project=project)
    if snapshot is None:  # the first figures are being computed
        return None
    figures = (snapshot.data.get("methods") or {}).get("label_error")
    if not figures or figures.get("suggested_noise") is None:
        return None
    return {**figures, "percent": 100 * figures["error"]}


def runs_context(*, project: Project) -> dict:
    """The runs page: the project's runs with their progress, the start form's choices and synthetic annotators."""
    runs = list(RewardModelRun.objects.filter(project=project).select_related("created_by")[:RUNS_LISTED])
    for r in runs:
        r.accuracy = (r.metrics or {}).get("eval/accuracy")
        r.progress = run_progress(r)
    return {
        "project": project,
        "runs": runs,
        "active": next((r for r in runs if not r.finished), None),
        "finished": [r for r in runs if r.status == RewardModelRun.Status.SUCCEEDED],
        "usable": usable_preference_count(project=project),
        "label_error": _label_error(project=project),
        "min_preferences": MIN_PREFERENCES,
        "random_phase": project_in_random_phase(project=project),
        "open_pairs": Pair.objects.filter(project=project, state=Pair.State.OPEN).exclude(kind=Pair.Kind.GOLD).count(),
        "synthetic": project_synthetic(project=project),
        "teachers": [
            (value, label, ", ".join(f"{k} (default {d[0]:g})" for k, d in TEACHER_PARAMS[value].items()))
            for value, label in SyntheticAnnotator.Teacher.choices
        ],
    }


def runs_status(*, project: Project) -> dict:
    """The runs page's live figures as JSON: each run's progress (with its phase) and each synthetic annotator's."""
    runs = RewardModelRun.objects.filter(project=project)[:RUNS_LISTED]
    rows = []
    for r in runs:
        progress = run_progress(r)
        rows.append(
            {
                "id": r.pk, "status": r.status, "status_display": r.get_status_display(), "phase": progress.phase,
                "epoch": r.epoch, "max_epochs": r.max_epochs, "percent": progress.percent, "progress": progress.line,
                "finished": r.finished, "accuracy": (r.metrics or {}).get("eval/accuracy"), "usable": r.usable,
            }
        )  # fmt: skip
    synthetic = [
        {"id": s.pk, "labels_given": s.labels_given, "labels_requested": s.labels_requested, "percent": s.percent,
         "busy": s.busy, "note": s.note, "error": s.error, "retry_n": s.retry_n}
        for s in project_synthetic(project=project)
    ]  # fmt: skip
    return {"runs": rows, "synthetic": synthetic}


def run_detail_context(*, run: RewardModelRun) -> dict:
    """The run page: progress and time to go while it trains, evaluation, charts and traces when done."""
    history = [h for h in run.history or [] if h.get("phase") != "refit"]  # the selection pass
    metrics = run.metrics or {}
    last = history[-1] if history else {}
    progress = run_progress(run)
    refit = progress.refit
    timed = (run.history or []) if refit else history  # during the refit, time its epochs
    epoch_s = [h.get("time/epoch_s") for h in timed if isinstance(h.get("time/epoch_s"), (int, float))]
    per_epoch = sum(epoch_s[-5:]) / len(epoch_s[-5:]) if epoch_s else None
    to_go = (refit["epochs"] - refit["epoch"]) if refit else (run.max_epochs - run.epoch)
    elapsed = None if run.started_at is None else ((run.finished_at or timezone.now()) - run.started_at).total_seconds()
    shown = [(k, metrics[k]) for k in sorted(metrics) if k.startswith(("eval/", "val/", "train/", "data/"))]
    bundle = run_bundle_name(run)
    return {
        "run": run,
        "charts": run_charts(run=run, history=history),
        "metrics": [(k, v) for k, v in shown if not isinstance(v, (str, bool))],
        "stopped_reason": metrics.get("train/stopped_reason"),
        "last": {
            "val_acc": last.get("val/accuracy"),
            "val_loss": last.get("val/loss"),
            "train_loss": last.get("train/loss"),
        },
        "per_epoch": duration(per_epoch),
        "eta": duration(per_epoch * to_go) if per_epoch and not run.finished else None,
        "refit": refit,
        "refit_epochs": metrics.get("train/refit_epochs"),
        "val_unseen": metrics.get("data/val_unseen"),
        "val_pairs": metrics.get("data/val_pairs"),  # runs before it was recorded say "20%"
        "percent": progress.percent,
        "eval": {k.split("/", 1)[1]: metrics.get(k) for k in metrics if k.startswith("eval/")},
        "hyperparameters": [(HP_NAMES.get(k, k), v) for k, v in sorted(run.hyperparameters.items())],
        "elapsed": duration(elapsed),
        "bundle_size": default_storage.size(bundle) if bundle else None,
        "traces": sorted(run.traces or [], key=lambda t: -t["predicted_return"]),
    }


def run_charts(*, run: RewardModelRun, history: list[dict]) -> dict:
    """The run page's charts: loss and accuracy per epoch of the selection pass, and the traced rewards."""
    # evaluate imports torch: load it only when a run page draws its charts, not with the URL configuration.
    charts = {}
    epochs = [str(h.get("epoch", i + 1)) for i, h in enumerate(history)]
    if history:
        losses = [h.get(k) for h in history for k in ("train/loss", "val/loss")]
        top = max([v for v in losses if isinstance(v, (int, float)) and math.isfinite(v)] + [0.7])
        top = math.ceil(top * 11) / 10
        charts["loss"] = line_chart(
            series=[Series("training", [h.get("train/loss") for h in history]),
                    Series("validation", [h.get("val/loss") for h in history], color="#e8590c", dashed=True)],
            x_labels=epochs, label="Cross-entropy loss per epoch (lower is better)", y_min=0.0, y_max=top,
            y_format="{:.1f}" if top > 0.8 else "{:.2f}", x_title="epoch", y_step=nice_step(top),
        )  # fmt: skip
        accs = [h.get(k) for h in history for k in ("train/accuracy", "val/accuracy")]
        low = min([v for v in accs if isinstance(v, (int, float)) and math.isfinite(v)] + [0.5])
        charts["accuracy"] = line_chart(
            series=[Series("training", [h.get("train/accuracy") for h in history]),
                    Series("validation", [h.get("val/accuracy") for h in history], color="#e8590c", dashed=True)],
            x_labels=epochs, label="Accuracy per epoch on decisive pairs", y_min=math.floor(low * 10) / 10, y_max=1.0,
            target=USABLE_ACCURACY, target_label=f"usable above {USABLE_ACCURACY:.0%}", y_format="{:.0%}",
            x_title="epoch",
        )  # fmt: skip
    if run.traces:
        traces = sorted(run.traces, key=lambda t: t["predicted_return"])
        picks = [("best", traces[-1], OK), ("middle", traces[len(traces) // 2], MUTED), ("worst", traces[0], ERR)]
        values = [v for _, t, _ in picks for v in t["rewards"]]
        step = nice_step(max(values) - min(values))
        lo, hi = math.floor(min(values) / step) * step, math.ceil(max(values) / step) * step
        if hi - lo < step:
            lo, hi = lo - step, hi + step

        def name(kind: str, t: dict) -> str:
            true = "" if t.get("true_return") is None else f", true {t['true_return']:.1f}"
            return f"{kind} (segment {t['segment']}): predicted {t['predicted_return']:.1f}{true}"

        charts["traces"] = line_chart(
            series=[Series(name(kind, t), t["rewards"], color=c) for kind, t, c in picks],
            x_labels=[str(i) for i in range(len(picks[0][1]["rewards"]))],
            label="Predicted reward per step (normalized) of the best, a middling and the worst traced segment",
            y_min=lo, y_max=hi, y_format="{:.1f}" if step < 1 else "{:.0f}", x_title="step in the segment",
            y_step=step, width=1100, height=280,
        )  # fmt: skip
    return charts
