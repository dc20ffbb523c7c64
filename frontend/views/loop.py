"""The Loop page: how a policy trained on the project's reward is doing, for project managers and ML engineers.

Data from ``frontend.presenters.loop``; charts are server-side SVG, no script.
"""

from django.http import HttpRequest, HttpResponse
from django.shortcuts import render
from django.views.decorators.http import require_GET

from frontend.permissions import ml_project_or_404, pm_or_ml_required
from frontend.presenters.loop import loop_context


@require_GET
@pm_or_ml_required
def project_loop(request: HttpRequest, pk: int) -> HttpResponse:
    """Labels over time, reward-model versions, true and learned returns of the uploaded rollouts, newest clips."""
    project = ml_project_or_404(request, pk)
    return render(request, "frontend/loop.html", loop_context(project=project))
