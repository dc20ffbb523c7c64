"""The home page (projects for a PM or an ML engineer, memberships for an annotator) and a project's page with its clips."""

from django.contrib.auth.decorators import login_required
from django.http import HttpRequest, HttpResponse, JsonResponse
from django.shortcuts import get_object_or_404, render

from annotation.access.roles import ML_ENGINEER, user_has_role
from annotation.access.tenancy import scope_to_projects
from annotation.media.selectors import clip_counts, ml_projects, project_clips, project_list_with_progress
from annotation.models import Clip, Membership, Trajectory
from frontend.permissions import managed_project_or_404, managed_projects, pm_required, user_is_pm
from qualification.services import qualification_status

CLIPS_PER_PAGE = 60


@login_required
def home(request: HttpRequest) -> HttpResponse:
    """PMs see the projects they manage with their progress; ML engineers theirs with what the API has;
    annotators the projects they are admitted to."""
    if user_is_pm(request.user):
        projects = project_list_with_progress().filter(pk__in=managed_projects(request).values("pk"))
        return render(request, "frontend/home.html", {"projects": projects})
    if user_has_role(request.user, ML_ENGINEER):
        projects = scope_to_projects(ml_projects(), user=request.user, roles=(Membership.Role.ML_ENGINEER,), field="pk")
        return render(request, "frontend/ml_home.html", {"projects": projects})
    memberships = (
        Membership.objects.filter(user=request.user, role=Membership.Role.ANNOTATOR)
        .exclude(status=Membership.Status.REMOVED)
        .select_related("project")
        .order_by("project__name")
    )
    rows = [(m, qualification_status(annotator=request.user, project=m.project)) for m in memberships]
    return render(request, "frontend/annotator_home.html", {"rows": rows})


@pm_required
def project_detail(request: HttpRequest, pk: int) -> HttpResponse:
    """A project's clip progress and a grid of its ready clips."""
    project = managed_project_or_404(request, pk)
    counts = clip_counts(project=project)
    clips = list(project_clips(project=project, status=Clip.Status.READY)[: CLIPS_PER_PAGE + 1])
    return render(
        request,
        "frontend/project_detail.html",
        {"project": project, "counts": counts, "clips": clips[:CLIPS_PER_PAGE], "more": len(clips) > CLIPS_PER_PAGE},
    )


@pm_required
def project_progress(request: HttpRequest, pk: int) -> JsonResponse:
    """Clip counts by status as JSON, polled while clips render; ?trajectory=ID counts that trajectory's clips only."""
    project = managed_project_or_404(request, pk)
    trajectory_id = request.GET.get("trajectory", "")
    if trajectory_id:
        trajectory = get_object_or_404(Trajectory, pk=trajectory_id if trajectory_id.isdigit() else 0, project=project)
        return JsonResponse(clip_counts(trajectory=trajectory))
    return JsonResponse(clip_counts(project=project))
