"""Dataset exports for project managers: the filters, starting an export, the list with progress, the download.

Only project managers get in. Filters go through ``annotation.datasets.filters`` (the one validator) and
exports through ``annotation.datasets.exports``.
"""

from django.contrib import messages
from django.http import Http404, HttpRequest, HttpResponse, JsonResponse
from django.shortcuts import redirect, render
from django.views.decorators.http import require_GET

from annotation.core.errors import ClipwiseError
from annotation.datasets.exports import export_create, export_filename, export_stored_name
from annotation.datasets.filters import AGREEMENT_LEVELS, VOTER_KINDS, dataset_filters_from_query, quality_metrics
from annotation.media.delivery import send_download
from annotation.models import DatasetExport, Project
from frontend.permissions import managed_or_404, managed_project_or_404, pm_required

#: Exports listed on the page, newest first.
EXPORTS_SHOWN = 50


def _exports(project: Project):
    return (
        DatasetExport.objects.filter(project=project).select_related("created_by").order_by("-version")[:EXPORTS_SHOWN]
    )


@pm_required
def exports(request: HttpRequest, pk: int) -> HttpResponse:
    """The project's exports and the form that starts one; a POST starts it with the form's filters."""
    project = managed_project_or_404(request, pk)
    error = None
    form = request.POST if request.method == "POST" else {}
    if request.method == "POST":
        try:
            filters = dataset_filters_from_query({k: v for k, v in request.POST.items() if k != "format"})
            export = export_create(
                project=project, user=request.user, filters=filters, fmt=request.POST.get("format", "jsonl")
            )
        except ClipwiseError as exc:
            error = exc
        else:
            messages.success(request, f"Export v{export.version} is queued; it appears below when it is built.")
            return redirect("exports", pk=pk)
    return render(
        request,
        "frontend/pm/exports.html",
        {
            "project": project,
            "exports": _exports(project),
            "error": error,
            "form": form,
            "formats": DatasetExport.Format.choices,
            "agreement_levels": AGREEMENT_LEVELS,
            "voter_kinds": VOTER_KINDS,
            "quality_metrics": quality_metrics(),
        },
        status=400 if error else 200,
    )


@require_GET
@pm_required
def exports_status(request: HttpRequest, pk: int) -> JsonResponse:
    """Status and progress of the project's exports, polled by the exports page while one builds."""
    project = managed_project_or_404(request, pk)
    return JsonResponse(
        {"exports": [{"id": e.pk, "status": e.status, "progress": e.progress} for e in _exports(project)]}
    )


@require_GET
@pm_required
def export_download(request: HttpRequest, pk: int, export_id: int) -> HttpResponse:
    """A ready export's file, streamed from storage as an attachment."""
    export = managed_or_404(request, DatasetExport.objects.all(), pk=export_id, project_id=pk)
    try:
        name = export_stored_name(export=export)
    except ClipwiseError as exc:
        raise Http404(exc.message) from exc
    return send_download(name, filename=export_filename(export), content_type="application/zip")
