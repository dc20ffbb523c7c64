"""Reward-model pages for project managers: start a run, watch it (per-epoch charts), cancel, download; synthetic labels.

Only PMs (staff, or the "project manager" group) get in; others signed in get 403.
"""

import math
from pathlib import Path

from django.conf import settings
from django.contrib import messages
from django.http import FileResponse, Http404, JsonResponse
from django.shortcuts import get_object_or_404, redirect, render
from django.urls import reverse
from django.utils import timezone
from django.views.decorators.http import require_GET, require_POST

from annotation.core.errors import ClipwiseError
from annotation.models import Membership, Pair, Project
from annotation.quality.snapshot import quality_snapshot_for_page
from frontend.charts import ERR, MUTED, OK, Series, line_chart
from frontend.dashboard import pm_required
from reward_models.models import RewardModelRun, SyntheticAnnotator
from reward_models.services.active import project_in_random_phase
from reward_models.services.synthetic import TEACHER_PARAMS, synthetic_labeling_start
from reward_models.services.training import MIN_PREFERENCES, run_cancel, run_start, usable_preference_count

#: Form fields that become run hyperparameters.
HP_FIELDS = ("lr", "max_epochs", "patience", "noise", "seed")
#: How the run page names hyperparameters.
HP_NAMES = {
    "lr": "Learning rate", "batch_size": "Batch size", "max_epochs": "Max epochs", "patience": "Patience (epochs)",
    "val_fraction": "Held-out share", "noise": "Preference noise", "weight_decay": "Weight decay", "seed": "Seed",
}  # fmt: skip


@pm_required
def project_runs(request, pk: int):
    """A project's runs, the form that starts one, and its synthetic annotators."""
    project = get_object_or_404(Project, pk=pk)
    if request.method == "POST":
        form = request.POST
        try:
            base = RewardModelRun.objects.filter(pk=_int(form.get("base_run")), project=project).first()
            start = RewardModelRun.objects.filter(pk=_int(form.get("init_from")), project=project).first()
            hp = {k: form[k].strip() for k in HP_FIELDS if form.get(k, "").strip()}
            run = run_start(
                project=project, architecture=form.get("architecture", "mlp"), user=request.user,
                ensemble_size=_int(form.get("ensemble_size"), default=3, name="Ensemble members"), hyperparameters=hp,
                label_filter=form.get("label_filter", "majority"), voters=form.get("voters", "all"),
                encoder_mode=form.get("encoder_mode", "frozen"),
                pretrained_weights=form.get("pretrained_weights", ""), base_run=base, init_from=start,
            )  # fmt: skip
        except ClipwiseError as exc:
            messages.error(request, exc.message)
            return redirect("project-runs", pk=project.pk)
        messages.success(request, f"Run {run.pk} is queued on the train workers.")
        return redirect("run-detail", pk=run.pk)
    return render(request, "frontend/runs.html", _runs_context(project=project))


def _runs_context(*, project: Project) -> dict:
    runs = list(RewardModelRun.objects.filter(project=project).select_related("created_by")[:50])
    for r in runs:
        r.accuracy = (r.metrics or {}).get("eval/accuracy")
        r.percent = _percent(r)
        r.progress = _progress_line(r)
        r.refit = _refit_progress(r)
    finished = [r for r in runs if r.status == RewardModelRun.Status.SUCCEEDED]
    active = next((r for r in runs if not r.finished), None)
    return {
        "project": project,
        "runs": runs,
        "active": active,
        "finished": finished,
        "usable": usable_preference_count(project=project),
        "label_error": _label_error(project=project),
        "min_preferences": MIN_PREFERENCES,
        "random_phase": project_in_random_phase(project=project),
        "open_pairs": Pair.objects.filter(project=project, state=Pair.State.OPEN).exclude(kind=Pair.Kind.GOLD).count(),
        "synthetic": _project_synthetic(project=project),
        "teachers": [
            (value, label, ", ".join(f"{k} (default {d[0]:g})" for k, d in TEACHER_PARAMS[value].items()))
            for value, label in SyntheticAnnotator.Teacher.choices
        ],
    }


def _label_error(*, project: Project) -> dict | None:
    """The labels' estimated error and the noise setting that matches it (annotation.quality.figures.label_error)."""
    snapshot, _ = quality_snapshot_for_page(project=project)
    figures = (snapshot.data.get("methods") or {}).get("label_error")
    if not figures or figures.get("suggested_noise") is None:
        return None
    return {**figures, "percent": 100 * figures["error"]}


def _project_synthetic(*, project: Project) -> list[SyntheticAnnotator]:
    users = Membership.objects.filter(project=project).values("user_id")
    rows = list(SyntheticAnnotator.objects.filter(user_id__in=users).select_related("user").order_by("pk"))
    for s in rows:
        s.percent = 100 if not s.labels_requested else round(100 * min(1.0, s.labels_given / s.labels_requested))
    return rows


@require_GET
@pm_required
def project_runs_status(request, pk: int):
    """Progress of the project's runs and synthetic annotators as JSON, polled by the runs page."""
    project = get_object_or_404(Project, pk=pk)
    runs = RewardModelRun.objects.filter(project=project)[:50]
    return JsonResponse(
        {
            "runs": [
                {
                    "id": r.pk,
                    "status": r.status,
                    "status_display": r.get_status_display(),
                    "epoch": r.epoch,
                    "max_epochs": r.max_epochs,
                    "percent": _percent(r),
                    "progress": _progress_line(r),
                    "finished": r.finished,
                    "accuracy": (r.metrics or {}).get("eval/accuracy"),
                    "usable": r.usable,
                }
                for r in runs
            ],  # fmt: skip
            "synthetic": [
                {
                    "id": s.pk,
                    "labels_given": s.labels_given,
                    "labels_requested": s.labels_requested,
                    "percent": s.percent,
                    "busy": s.busy,
                    "note": s.note,
                }
                for s in _project_synthetic(project=project)
            ],  # fmt: skip
        }
    )


@require_POST
@pm_required
def project_synthetic_start(request, pk: int):
    """Start synthetic annotators (a B-Pref teacher, its parameter, how many labels), or ask one for more labels."""
    project = get_object_or_404(Project, pk=pk)
    form = request.POST
    back = reverse("project-runs", args=[project.pk]) + "#synthetic"
    try:
        n_labels = _int(form.get("n_labels"), default=100, name="Labels each")
        existing = None
        if form.get("synthetic"):
            existing = get_object_or_404(SyntheticAnnotator.objects.select_related("user"), pk=_int(form["synthetic"]))
            made = synthetic_labeling_start(project=project, n_labels=n_labels, synthetic=existing)
        else:
            teacher = form.get("teacher", "")
            names = list(TEACHER_PARAMS.get(teacher, {}))
            value = form.get("param", "").strip()
            if value and not names:
                raise ClipwiseError(f"The {teacher} teacher takes no parameter; leave it empty.", field="params")
            made = synthetic_labeling_start(
                project=project, n_labels=n_labels, teacher=teacher, params={names[0]: value} if value else None,
                count=_int(form.get("count"), default=1, name="Annotators"), seed=_int(form.get("seed"), default=0, name="Seed"),
            )  # fmt: skip
    except ClipwiseError as exc:
        messages.error(request, exc.message)
        return redirect(back)
    who = ", ".join(s.user.username for s in made)
    messages.success(request, f"{who}: {n_labels} labels each are queued on the workers.")
    return redirect(back)


@require_GET
@pm_required
def run_detail(request, pk: int):
    """One run: progress while it trains, evaluation and reward traces when done."""
    run = get_object_or_404(
        RewardModelRun.objects.select_related("project", "base_run", "init_from", "created_by"), pk=pk
    )
    history = [h for h in run.history or [] if h.get("phase") != "refit"]  # the selection pass
    metrics = run.metrics or {}
    last = history[-1] if history else {}
    refit = _refit_progress(run)
    timed = (run.history or []) if refit else history  # during the refit, time its epochs
    epoch_s = [h.get("time/epoch_s") for h in timed if isinstance(h.get("time/epoch_s"), (int, float))]
    per_epoch = sum(epoch_s[-5:]) / len(epoch_s[-5:]) if epoch_s else None
    to_go = (refit["epochs"] - refit["epoch"]) if refit else (run.max_epochs - run.epoch)
    elapsed = _elapsed(run)
    shown = [(k, metrics[k]) for k in sorted(metrics) if k.startswith(("eval/", "val/", "train/", "data/"))]
    context = {
        "run": run,
        "charts": _run_charts(run=run, history=history),
        "metrics": [(k, v) for k, v in shown if not isinstance(v, (str, bool))],
        "stopped_reason": metrics.get("train/stopped_reason"),
        "last": {
            "val_acc": last.get("val/accuracy"),
            "val_loss": last.get("val/loss"),
            "train_loss": last.get("train/loss"),
        },
        "per_epoch": _duration(per_epoch),
        "eta": _duration(per_epoch * to_go) if per_epoch and not run.finished else None,
        "refit": refit,
        "refit_epochs": metrics.get("train/refit_epochs"),
        "percent": _percent(run),
        "eval": {k.split("/", 1)[1]: metrics.get(k) for k in metrics if k.startswith("eval/")},
        "hyperparameters": [(HP_NAMES.get(k, k), v) for k, v in sorted(run.hyperparameters.items())],
        "elapsed": _duration(elapsed),
        "bundle_size": _bundle_size(run),
        "traces": sorted(run.traces or [], key=lambda t: -t["predicted_return"]),
    }
    return render(request, "frontend/run_detail.html", context)


def _run_charts(*, run: RewardModelRun, history: list[dict]) -> dict:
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
            y_format="{:.1f}" if top > 0.8 else "{:.2f}", x_title="epoch", y_step=_nice_step(top),
        )  # fmt: skip
        accs = [h.get(k) for h in history for k in ("train/accuracy", "val/accuracy")]
        low = min([v for v in accs if isinstance(v, (int, float)) and math.isfinite(v)] + [0.5])
        charts["accuracy"] = line_chart(
            series=[Series("training", [h.get("train/accuracy") for h in history]),
                    Series("validation", [h.get("val/accuracy") for h in history], color="#e8590c", dashed=True)],
            x_labels=epochs, label="Accuracy per epoch on decisive pairs", y_min=math.floor(low * 10) / 10, y_max=1.0,
            target=0.75, target_label="usable above 75%", y_format="{:.0%}", x_title="epoch",
        )  # fmt: skip
    if run.traces:
        traces = sorted(run.traces, key=lambda t: t["predicted_return"])
        picks = [("best", traces[-1], OK), ("middle", traces[len(traces) // 2], MUTED), ("worst", traces[0], ERR)]
        values = [v for _, t, _ in picks for v in t["rewards"]]
        step = _nice_step(max(values) - min(values))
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


def _nice_step(span: float) -> float:
    """A grid step of 1, 2 or 5 times a power of ten giving about five lines over span."""
    if not span or not math.isfinite(span) or span <= 0:
        return 0.5
    raw = span / 5
    power = 10 ** math.floor(math.log10(raw))
    return next(m * power for m in (1, 2, 5, 10) if m * power >= raw)


def _duration(seconds: float | None) -> str | None:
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


def _percent(run: RewardModelRun) -> int:
    if run.status == RewardModelRun.Status.SUCCEEDED:
        return 100
    refit = _refit_progress(run)
    if refit:  # selection done: its epochs plus the refit's, out of both
        return round(100 * (run.epoch + refit["epoch"]) / max(run.epoch + refit["epochs"], 1))
    return round(100 * min(1.0, run.epoch / max(run.max_epochs, 1)))


def _refit_progress(run: RewardModelRun) -> dict | None:
    """{"epoch", "epochs", "pairs"} while a running run refits on every pair, else None."""
    last = (run.history or [{}])[-1]
    if run.finished or last.get("phase") != "refit":
        return None
    return {"epoch": last.get("epoch", 0), "epochs": last.get("refit/epochs", 0), "pairs": last.get("refit/pairs")}


def _progress_line(run: RewardModelRun) -> str:
    """One line of where a running run is, for the runs list and its JSON."""
    refit = _refit_progress(run)
    if refit:
        return f"Refitting on all {refit['pairs']} pairs: epoch {refit['epoch']} of {refit['epochs']}."
    return f"Epoch {run.epoch} of at most {run.max_epochs}."


def _elapsed(run: RewardModelRun) -> float | None:
    if run.started_at is None:
        return None
    return ((run.finished_at or timezone.now()) - run.started_at).total_seconds()


def _bundle_size(run: RewardModelRun) -> int | None:
    if not run.bundle_archive:
        return None
    path = Path(settings.MEDIA_ROOT) / run.bundle_archive
    return path.stat().st_size if path.is_file() else None


def _int(value, *, default: int | None = None, name: str = "id") -> int | None:
    """An integer form field; blank gives the default, anything else not a whole number is refused."""
    if value is None or str(value).strip() == "":
        return default
    try:
        return int(str(value).strip())
    except ValueError:
        raise ClipwiseError(f"{name} must be a whole number, not {value!r}.") from None


@require_POST
@pm_required
def run_cancel_view(request, pk: int):
    """Cancel a queued or running run."""
    run = get_object_or_404(RewardModelRun, pk=pk)
    try:
        run = run_cancel(run=run)
    except ClipwiseError as exc:
        messages.error(request, exc.message)
    else:
        if run.status == RewardModelRun.Status.CANCELLED:
            messages.info(request, f"Run {run.pk} is cancelled; it had not started.")
        else:
            messages.info(request, f"Run {run.pk} will stop at the end of its current epoch.")
    return redirect("run-detail", pk=run.pk)


@require_GET
@pm_required
def run_bundle(request, pk: int):
    """Download a finished run's bundle as a zip."""
    run = get_object_or_404(RewardModelRun, pk=pk)
    path = Path(settings.MEDIA_ROOT) / run.bundle_archive if run.bundle_archive else None
    if path is None or not path.is_file():
        raise Http404("This run has no bundle (it has not finished, or it failed).")
    return FileResponse(open(path, "rb"), as_attachment=True, filename=f"clipwise-run-{run.pk}.zip")  # noqa: SIM115
