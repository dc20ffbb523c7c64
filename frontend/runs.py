"""Reward-model run pages for project managers: start, watch (per-epoch metrics), cancel, download."""

from pathlib import Path

from django.conf import settings
from django.contrib import messages
from django.contrib.admin.views.decorators import staff_member_required
from django.http import FileResponse, Http404
from django.shortcuts import get_object_or_404, redirect, render
from django.views.decorators.http import require_POST

from annotation.errors import ClipwiseError
from annotation.models import Project
from frontend.charts import Series, line_chart
from reward_models.models import RewardModelRun
from reward_models.selectors import training_preferences
from reward_models.services.training import run_cancel, run_start


@staff_member_required
def project_runs(request, pk: int):
    """A project's runs, and the form that starts one."""
    project = get_object_or_404(Project, pk=pk)
    if request.method == "POST":
        form = request.POST
        base = RewardModelRun.objects.filter(pk=form.get("base_run") or None, project=project).first()
        start = RewardModelRun.objects.filter(pk=form.get("init_from") or None, project=project).first()
        try:
            hp = {k: form[k] for k in ("lr", "max_epochs", "patience", "seed") if form.get(k)}
            run = run_start(
                project=project, architecture=form.get("architecture", "mlp"), user=request.user,
                ensemble_size=int(form.get("ensemble_size") or 3), hyperparameters=hp,
                label_filter=form.get("label_filter", "majority"), encoder_mode=form.get("encoder_mode", "frozen"),
                pretrained_weights=form.get("pretrained_weights", "").strip(), base_run=base, init_from=start,
            )  # fmt: skip
        except (ClipwiseError, ValueError) as exc:
            messages.error(request, getattr(exc, "message", str(exc)))
            return redirect("project-runs", pk=project.pk)
        messages.success(request, f"Run {run.pk} is queued on the train workers.")
        return redirect("run-detail", pk=run.pk)
    runs = list(RewardModelRun.objects.filter(project=project)[:50])
    for r in runs:
        r.accuracy = (r.metrics or {}).get("eval/accuracy")
    usable = sum(1 for *_, mu in training_preferences(project=project) if mu is not None)
    finished = [r for r in runs if r.status == RewardModelRun.Status.SUCCEEDED]
    return render(request, "frontend/runs.html", {"project": project, "runs": runs, "usable": usable, "finished": finished})


@staff_member_required
def run_detail(request, pk: int):
    """One run: progress while it trains, evaluation and reward traces when done."""
    run = get_object_or_404(RewardModelRun.objects.select_related("project", "base_run", "init_from"), pk=pk)
    history = run.history or []
    epochs = [str(h.get("epoch", i + 1)) for i, h in enumerate(history)]
    loss_chart = acc_chart = trace_chart = None
    if history:
        losses = [h.get("train/loss") for h in history] + [h.get("val/loss") for h in history]
        top = max([v for v in losses if isinstance(v, (int, float))] + [0.7])
        loss_chart = line_chart(
            series=[Series("train loss", [h.get("train/loss") for h in history]),
                    Series("validation loss", [h.get("val/loss") for h in history], color="#e8590c", dashed=True)],
            x_labels=epochs, label="Loss per epoch", y_min=0.0, y_max=round(top * 1.1, 2), y_format="{:.2f}", x_title="epoch",
        )  # fmt: skip
        acc_chart = line_chart(
            series=[Series("train accuracy", [h.get("train/accuracy") for h in history]),
                    Series("validation accuracy", [h.get("val/accuracy") for h in history], color="#e8590c", dashed=True)],
            x_labels=epochs, label="Accuracy per epoch", y_min=0.4, y_max=1.0, target=0.75, target_label="usable (75%)",
            y_format="{:.0%}", x_title="epoch",
        )  # fmt: skip
    if run.traces:
        traces = sorted(run.traces, key=lambda t: t["predicted_return"])
        picks = [traces[0], traces[len(traces) // 2], traces[-1]]
        values = [v for t in picks for v in t["rewards"]]
        lo, hi = min(values), max(values)
        colors = ["#c0262d", "#98a2b3", "#1a7f4b"]
        names = ["worst", "middle", "best"]
        trace_chart = line_chart(
            series=[Series(f"{n} segment {t['segment']}", t["rewards"], color=c) for n, t, c in zip(names, picks, colors, strict=True)],
            x_labels=[str(i) for i in range(len(picks[0]["rewards"]))], label="Predicted reward per step",
            y_min=lo - 0.1 * (hi - lo + 1e-9), y_max=hi + 0.1 * (hi - lo + 1e-9), y_format="{:.1f}", x_title="step",
        )  # fmt: skip
    metrics = run.metrics or {}
    shown = [(k, metrics[k]) for k in sorted(metrics) if k.startswith(("eval/", "val/", "train/", "data/"))]
    return render(
        request,
        "frontend/run_detail.html",
        {"run": run, "loss_chart": loss_chart, "acc_chart": acc_chart, "trace_chart": trace_chart, "metrics": shown,
         "last_val_acc": history[-1].get("val/accuracy") if history else None, "eval_acc": metrics.get("eval/accuracy"),
         "progress": round(100 * run.epoch / max(run.max_epochs, 1))},
    )  # fmt: skip


@staff_member_required
@require_POST
def run_cancel_view(request, pk: int):
    """Cancel a queued or running run."""
    run = get_object_or_404(RewardModelRun, pk=pk)
    try:
        run_cancel(run=run)
        messages.info(request, f"Run {run.pk} will stop at the end of its current epoch.")
    except ClipwiseError as exc:
        messages.error(request, exc.message)
    return redirect("run-detail", pk=run.pk)


@staff_member_required
def run_bundle(request, pk: int):
    """Download a finished run's bundle as a zip."""
    run = get_object_or_404(RewardModelRun, pk=pk)
    if not run.bundle_archive:
        raise Http404("This run has no bundle (it has not finished, or it failed).")
    path = Path(settings.MEDIA_ROOT) / run.bundle_archive
    return FileResponse(open(path, "rb"), as_attachment=True, filename=f"clipwise-run-{run.pk}.zip")  # noqa: SIM115
