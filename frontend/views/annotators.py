"""One annotator's work on a project, for its project managers: figures, judgements with their clips, and pause/resume/remove."""

from django.contrib import messages
from django.http import HttpRequest, HttpResponse
from django.shortcuts import redirect, render
from django.views.decorators.http import require_GET, require_POST

from annotation.access.memberships import membership_set_status
from annotation.core.errors import ClipwiseError
from annotation.models import Membership
from frontend.permissions import managed_or_404, managed_project_or_404, pm_required
from frontend.presenters.annotators import annotator_context

#: The status each action sets.
ACTIONS = {"pause": Membership.Status.PAUSED, "resume": Membership.Status.ACTIVE, "remove": Membership.Status.REMOVED}


def _membership(request: HttpRequest, pk: int, user_id: int) -> Membership:
    """The annotator's membership of a project the PM manages, else 404."""
    memberships = Membership.objects.select_related("user", "project").filter(role=Membership.Role.ANNOTATOR)
    return managed_or_404(request, memberships, project_id=pk, user_id=user_id)


@require_GET
@pm_required
def annotator_page(request: HttpRequest, pk: int, user_id: int) -> HttpResponse:
    """The annotator's page."""
    project = managed_project_or_404(request, pk)
    context = annotator_context(project=project, membership=_membership(request, pk, user_id))
    return render(request, "frontend/pm/annotator.html", context)


@require_POST
@pm_required
def annotator_status(request: HttpRequest, pk: int, user_id: int) -> HttpResponse:
    """Pause, resume or remove the annotator, with the PM's reason (required to pause or remove)."""
    membership = _membership(request, pk, user_id)
    action = request.POST.get("action", "")
    reason = request.POST.get("reason", "").strip()
    try:
        if action not in ACTIONS:
            raise ClipwiseError(f"Unknown action {action!r}; use pause, resume or remove.", field="action")
        if action != "resume" and not reason:
            raise ClipwiseError(
                f"Say why you {action} {membership.user.username}; they see the reason.", field="reason"
            )
        membership_set_status(membership=membership, status=ACTIONS[action], reason=reason)
    except ClipwiseError as exc:
        messages.error(request, exc.message)
    else:
        verb = {"pause": "is paused", "resume": "can work again", "remove": "is removed from the project"}[action]
        messages.success(request, f"{membership.user.username} {verb}.")
    return redirect("annotator", pk=pk, user_id=user_id)
