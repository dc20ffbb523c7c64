"""A project's invitations: sign-up links with a capacity and an expiry, revoking them, and mailing them.

Only project managers get in; each write calls one service of ``annotation.access.invitations``.
"""

from django.contrib import messages
from django.http import HttpRequest, HttpResponse
from django.shortcuts import redirect, render
from django.urls import reverse
from django.views.decorators.http import require_POST

from annotation.access.invitations import invitation_create, invitation_is_usable, invitation_revoke, invitations_send
from annotation.core.errors import ClipwiseError
from annotation.models import Invitation, Project
from frontend.forms import InvitationEmailForm, InvitationForm
from frontend.permissions import managed_or_404, managed_project_or_404, pm_required


def _link(request: HttpRequest, token: str) -> str:
    """The full sign-up address of a token, as the person invited will open it."""
    return request.build_absolute_uri(reverse("join", args=[token]))


def _state(invitation: Invitation) -> str:
    """What the link does now: usable, revoked, expired or used up."""
    if invitation.revoked_at is not None:
        return "revoked"
    if invitation_is_usable(invitation):
        return "usable"
    if invitation.max_uses is not None and invitation.uses >= invitation.max_uses:
        return "used up"
    return "expired"


def _page(request: HttpRequest, project: Project, *, form=None, email_form=None, status: int = 200) -> HttpResponse:
    rows = [
        {"invitation": inv, "link": _link(request, inv.token), "state": _state(inv)}
        for inv in Invitation.objects.filter(project=project).select_related("created_by")
    ]
    return render(
        request,
        "frontend/pm/invitations.html",
        {
            "project": project,
            "rows": rows,
            "form": form or InvitationForm(),
            "email_form": email_form or InvitationEmailForm(),
        },
        status=status,
    )


@pm_required
def invitations(request: HttpRequest, pk: int) -> HttpResponse:
    """The project's links; a POST makes a new link with the form's capacity and expiry."""
    project = managed_project_or_404(request, pk)
    if request.method != "POST":
        return _page(request, project)
    form = InvitationForm(request.POST)
    if form.is_valid():
        try:
            invitation = invitation_create(
                project=project,
                created_by=request.user,
                max_uses=form.cleaned_data["max_uses"],
                expires_at=form.cleaned_data["expires_at"],
            )
        except ClipwiseError as exc:
            form.add_error(exc.field if exc.field in form.fields else None, exc.message)
        else:
            messages.success(request, "A new sign-up link is ready: copy it from the table.")
            return redirect(reverse("invitations", args=[pk]) + f"#invitation-{invitation.pk}")
    return _page(request, project, form=form, status=400)


@require_POST
@pm_required
def invitations_email(request: HttpRequest, pk: int) -> HttpResponse:
    """Mail a single-use link to each address in the form."""
    project = managed_project_or_404(request, pk)
    form = InvitationEmailForm(request.POST)
    if form.is_valid():
        try:
            made = invitations_send(
                project=project,
                emails=form.cleaned_data["emails"],
                link_for=lambda token: _link(request, token),
                created_by=request.user,
                expires_at=form.cleaned_data["expires_at"],
            )
        except ClipwiseError as exc:
            form.add_error(exc.field if exc.field in form.fields else None, exc.message)
        else:
            messages.success(
                request,
                f"Sent {len(made)} invitation{'s' if len(made) != 1 else ''}: {', '.join(i.email for i in made)}.",
            )
            return redirect("invitations", pk=pk)
    return _page(request, project, email_form=form, status=400)


@require_POST
@pm_required
def invitation_revoke_view(request: HttpRequest, pk: int, invitation_id: int) -> HttpResponse:
    """Withdraw one link; those who joined with it stay."""
    invitation = managed_or_404(request, Invitation.objects.all(), pk=invitation_id, project_id=pk)
    invitation_revoke(invitation=invitation)
    messages.success(request, "The link is revoked: nobody else can join with it.")
    return redirect("invitations", pk=pk)
