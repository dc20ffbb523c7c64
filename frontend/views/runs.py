"""Reward-model pages for project managers: start a run, watch it (per-epoch charts), cancel, download; synthetic labels.

Only project managers get in (``frontend.permissions.pm_required``); the pages' data comes from
``frontend.presenters.runs``.
"""

from django.contrib import messages
from django.http import Http404, HttpRequest, HttpResponse, JsonResponse
from django.shortcuts import get_object_or_404, redirect, render
from django.urls import reverse
from django.views.decorators.http import require_GET, require_POST

from annotation.core.errors import ClipwiseError
from annotation.media.delivery import send_download
from annotation.models import Project
from frontend.permissions import managed_or_404, managed_project_or_404, pm_required
from frontend.presenters.runs import run_bundle_name, run_detail_context, runs_context, runs_status
from reward_models.models import RewardModelRun, SyntheticAnnotator
from reward_models.services.runs import run_cancel, run_start
from reward_models.services.synthetic import NOT_QUEUED, TEACHER_PARAMS, synthetic_labeling_start

#: Form fields that become run hyperparameters.
HP_FIELDS = ("lr", "max_epochs", "patience", "noise", "seed", "head_only")


def _int(value, *, default: int | None = None, name: str = "id") -> int | None:
    """An integer form field; blank gives the default, anything else not a whole number is refused."""
    if value is None or str(value).strip() == "":
        return default
    try:
        return int(str(value).strip())
    except ValueError:
        raise ClipwiseError(f"{name} must be a whole number, not {value!r}.") from None


def _project_run(project: Project, value) -> RewardModelRun | None:
    """The project's run with the id in a form field, or None when the field is blank or names no such run."""
    return RewardModelRun.objects.filter(pk=_int(value), project=project).first()


@pm_required
def project_runs(request: HttpRequest, pk: int) -> HttpResponse:
    """A project's runs, the form that starts one, and its synthetic annotators."""
    project = managed_project_or_404(request, pk)
    if request.method == "POST":
        form = request.POST
        try:
            base = _project_run(project, form.get("base_run"))
            start = _project_run(project, form.get("init_from"))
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
    return render(request, "frontend/runs.html", runs_context(project=project))


@require_GET
@pm_required
def project_runs_status(request: HttpRequest, pk: int) -> JsonResponse:
    """Progress of the project's runs and synthetic annotators as JSON, polled by the runs page."""
    project = managed_project_or_404(request, pk)
    return JsonResponse(runs_status(project=project))


@require_POST
@pm_required
def project_synthetic_start(request: HttpRequest, pk: int) -> HttpResponse:
    """Start synthetic annotators (a B-Pref teacher, its parameter, how many labels), or ask one for more labels."""
    project = managed_project_or_404(request, pk)
    form = request.POST
    back = reverse("project-runs", args=[project.pk]) + "#synthetic"
    try:
        n_labels = _int(form.get("n_labels"), default=100, name="Labels each")
        existing = None
        if form.get("synthetic"):
            existing = get_object_or_404(
                SyntheticAnnotator.objects.select_related("user"),
                pk=_int(form["synthetic"]),
                user__memberships__project=project,
            )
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
    if not all(s.busy for s in made):  # the broker did not take the task: the request was taken back
        messages.error(request, f"{who}: {NOT_QUEUED}")
        return redirect(back)
    messages.success(request, f"{who}: {n_labels} labels each are queued on the workers.")
    return redirect(back)


@require_GET
@pm_required
def run_detail(request: HttpRequest, pk: int) -> HttpResponse:
    """One run: progress while it trains, evaluation and reward traces when done."""
    run = managed_or_404(
        request, RewardModelRun.objects.select_related("project", "base_run", "init_from", "created_by"), pk=pk
    )
    return render(request, "frontend/run_detail.html", run_detail_context(run=run))


@require_POST
@pm_required
def run_cancel_view(request: HttpRequest, pk: int) -> HttpResponse:
    """Cancel a queued or running run."""
    run = managed_or_404(request, RewardModelRun.objects.all(), pk=pk)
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
def run_bundle(request: HttpRequest, pk: int) -> HttpResponse:
    """Download a finished run's bundle as a zip (streamed, or a presigned redirect to the object store)."""
    run = managed_or_404(request, RewardModelRun.objects.all(), pk=pk)
    name = run_bundle_name(run)
    if name is None:
        raise Http404("This run has no bundle (it has not finished, or it failed).")
    return send_download(name, filename=f"clipwise-run-{run.pk}.zip", content_type="application/zip")
