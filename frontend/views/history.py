"""A project's History page: the audit log of what project managers and administrators changed (read-only)."""

from django.http import HttpRequest, HttpResponse
from django.shortcuts import render

from frontend.permissions import managed_project_or_404, pm_required
from frontend.presenters.history import project_history


@pm_required
def history(request: HttpRequest, pk: int) -> HttpResponse:
    """Who changed what on the project and when, with the old and new values; nothing here changes anything."""
    project = managed_project_or_404(request, pk)
    page, rows = project_history(project=project, page=request.GET.get("page"))
    return render(request, "frontend/pm/history.html", {"project": project, "page": page, "rows": rows})
