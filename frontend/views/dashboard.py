"""The PM dashboard: a project's progress, agreement, annotator quality and cost, with the PM's actions.

Views are thin: the page's data comes from ``frontend.presenters.dashboard``, and each POST calls
one service. Only project managers get in (``frontend.permissions.pm_required``).
"""

from django.contrib import messages
from django.http import JsonResponse
from django.shortcuts import redirect, render
from django.urls import reverse
from django.views.decorators.http import require_GET, require_POST

from annotation.access.memberships import membership_set_status
from annotation.core.errors import ClipwiseError
from annotation.models import Membership, QualitySnapshot
from annotation.quality.project_settings import project_quality_settings_update
from annotation.quality.snapshot import quality_refresh_soon
from frontend.permissions import managed_or_404, managed_project_or_404, pm_required
from frontend.presenters.dashboard import dashboard_context

#: Membership actions offered on the dashboard, and the status each sets.
ACTIONS = {"pause": Membership.Status.PAUSED, "resume": Membership.Status.ACTIVE, "remove": Membership.Status.REMOVED}


@require_GET
@pm_required
def project_dashboard(request, pk: int):
    """The dashboard page of one project."""
    project = managed_project_or_404(request, pk)
    return render(request, "frontend/dashboard.html", dashboard_context(project=project))


@require_POST
@pm_required
def dashboard_settings(request, pk: int):
    """Set the project's price per comparison and aggregation method."""
    project = managed_project_or_404(request, pk)
    method_before = project.aggregation_method
    try:
        project_quality_settings_update(
            project=project,
            price_per_comparison=request.POST.get("price_per_comparison"),
            aggregation_method=request.POST.get("aggregation_method") or None,
        )
    except ClipwiseError as exc:
        messages.error(request, exc.message)
    else:
        switched = ""
        if project.aggregation_method != method_before:
            switched = (
                f" The quality worker is rewriting the preferences by {project.get_aggregation_method_display()}"
                " now; exports and training runs started before it finishes use the previous outcomes."
            )
        messages.success(
            request,
            f"Saved: {project.price_per_comparison} per comparison, aggregation by "
            f"{project.get_aggregation_method_display()}.{switched}",
        )
    return redirect(reverse("dashboard", args=[project.pk]) + "#settings")


@require_POST
@pm_required
def dashboard_refresh(request, pk: int):
    """Queue a refresh of the project's quality figures to start now (the quality queue computes it, not the request)."""
    project = managed_project_or_404(request, pk)
    if quality_refresh_soon(project_id=project.pk, countdown=0):
        last = QualitySnapshot.objects.filter(project=project).values_list("compute_ms", flat=True).first()
        took = f" (the last one took {last / 1000:,.1f} s)" if last is not None else ""
        messages.success(request, f"A refresh of the figures is queued{took}; this page shows them when it is done.")
    else:
        messages.info(request, "A refresh of the figures is already queued; this page shows them when it is done.")
    return redirect("dashboard", pk=project.pk)


@require_GET
@pm_required
def dashboard_snapshot(request, pk: int):
    """When the project's stored figures were computed and from how many judgements, polled by the dashboard."""
    project = managed_project_or_404(request, pk)
    row = QualitySnapshot.objects.filter(project=project).values("computed_at", "judgement_count").first()
    return JsonResponse(
        {
            "computed_at": row["computed_at"].isoformat() if row else None,
            "judgement_count": row and row["judgement_count"],
        }
    )


@require_POST
@pm_required
def dashboard_membership(request, pk: int, membership_id: int):
    """Pause, resume or remove one annotator on the project."""
    membership = managed_or_404(
        request,
        Membership.objects.select_related("user", "project"),
        pk=membership_id,
        project_id=pk,
        role=Membership.Role.ANNOTATOR,
    )
    action = request.POST.get("action", "")
    if action not in ACTIONS:
        messages.error(request, f"Unknown action {action!r}; use pause, resume or remove.")
        return redirect("dashboard", pk=pk)
    reason = (
        ""
        if action == "resume"
        else f"{'Paused' if action == 'pause' else 'Removed'} by {request.user.username} on the dashboard"
    )
    membership_set_status(membership=membership, status=ACTIONS[action], reason=reason)
    verb = {"pause": "paused", "resume": "can work again", "remove": "removed from the project"}[action]
    messages.success(request, f"{membership.user.username} {verb}.")
    return redirect(reverse("dashboard", args=[pk]) + "#annotators")
