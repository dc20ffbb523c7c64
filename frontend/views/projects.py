"""Creating and editing a project, pausing and resuming it, and the live Markdown preview of its instructions.

Only project managers get in (``frontend.permissions.pm_required``); each write calls one service of
``annotation.quality.project_settings``.
"""

from django.contrib import messages
from django.http import HttpRequest, HttpResponse, JsonResponse
from django.shortcuts import redirect, render
from django.utils.http import url_has_allowed_host_and_scheme
from django.views.decorators.http import require_POST

from annotation.core.errors import ClipwiseError
from annotation.models import Project
from annotation.quality.project_settings import project_create, project_set_status, project_update
from frontend.forms import ProjectForm
from frontend.markdown import render_instructions
from frontend.permissions import managed_project_or_404, pm_required

#: Longest instructions the preview renders (characters).
PREVIEW_MAX_CHARS = 50_000


def _save(request: HttpRequest, form: ProjectForm, *, project: Project | None) -> Project | None:
    """Validate the form and call the service; problems are attached to their field on the form."""
    if not form.is_valid():
        return None
    values = {name: form.cleaned_data[name] for name in form.fields}
    try:
        if project is None:
            return project_create(created_by=request.user, values=values)
        return project_update(project=project, values=values)
    except ClipwiseError as exc:
        form.add_error(exc.field if exc.field in form.fields else None, exc.message)
        return None


def _page(request: HttpRequest, form: ProjectForm, *, project: Project | None) -> HttpResponse:
    return render(
        request,
        "frontend/pm/project_form.html",
        {"form": form, "project": project, "preview": render_instructions(form["instructions"].value() or "")},
        status=400 if form.errors else 200,
    )


@pm_required
def project_new(request: HttpRequest) -> HttpResponse:
    """The form that creates a project."""
    form = ProjectForm(request.POST or None, creating=True)
    if request.method == "POST":
        project = _save(request, form, project=None)
        if project is not None:
            messages.success(
                request, f"Project {project.name!r} is created. Invite annotators and upload trajectories next."
            )
            return redirect("project-detail", pk=project.pk)
    return _page(request, form, project=None)


@pm_required
def project_edit(request: HttpRequest, pk: int) -> HttpResponse:
    """The project's settings form."""
    project = managed_project_or_404(request, pk)
    if request.method == "GET":
        form = ProjectForm(instance=project, creating=False)
    else:
        form = ProjectForm(request.POST, creating=False)
        if _save(request, form, project=project) is not None:
            messages.success(request, "Settings saved.")
            return redirect("project-edit", pk=project.pk)
        project.refresh_from_db()
    return _page(request, form, project=project)


@require_POST
@pm_required
def project_status(request: HttpRequest, pk: int) -> HttpResponse:
    """Pause the project or make it active again."""
    project = managed_project_or_404(request, pk)
    try:
        project_set_status(project=project, status=request.POST.get("status", ""))
    except ClipwiseError as exc:
        messages.error(request, exc.message)
    else:
        if project.status == Project.Status.PAUSED:
            messages.success(request, f"{project.name} is paused: no pairs are handed out until you resume it.")
        else:
            messages.success(request, f"{project.name} is active: annotators get pairs again.")
    back = request.POST.get("next", "")
    if url_has_allowed_host_and_scheme(back, allowed_hosts={request.get_host()}) and back.startswith("/"):
        return redirect(back)
    return redirect("project-edit", pk=pk)


@require_POST
@pm_required
def markdown_preview(request: HttpRequest) -> JsonResponse:
    """Instructions rendered as annotators will see them (sanitised HTML), for the form's live preview."""
    text = request.POST.get("text", "")
    if len(text) > PREVIEW_MAX_CHARS:
        return JsonResponse({"detail": f"Keep the instructions under {PREVIEW_MAX_CHARS:,} characters."}, status=400)
    return JsonResponse({"html": render_instructions(text)})
