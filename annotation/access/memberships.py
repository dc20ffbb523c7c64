"""Who may do production work on a project, and changing a membership's status."""

from django.contrib.auth import get_user_model
from django.contrib.auth.models import Group

from annotation.access.roles import ANNOTATOR
from annotation.core.errors import ClipwiseError, NotAllowed, NotFound
from annotation.models import Membership, Project


def not_admitted(project_id: int) -> NotFound:
    """The one answer to a project the annotator is not on, or that does not exist: the two read the same (404)."""
    return NotFound(
        f"There is no project {project_id} you are admitted to. Ask its project manager for an invitation.",
        code="not_admitted",
    )


def membership_check(*, annotator, project: Project) -> Membership:
    """The annotator's membership, if they may do production work now; else a NotAllowed saying why.

    Someone not on the project gets not_admitted (404), before anything about the project is said.
    """
    membership = Membership.objects.filter(project=project, user=annotator, role=Membership.Role.ANNOTATOR).first()
    if membership is None:
        raise not_admitted(project.pk)
    if project.status != Project.Status.ACTIVE:
        raise NotAllowed(
            f"Project {project.name!r} is {project.status}; no work is being handed out.", code="project_paused"
        )
    # The row itself, not the request's copy (web processes keep users for a few seconds).
    if not get_user_model().objects.filter(pk=annotator.pk, is_active=True).exists():
        raise NotAllowed(
            "Your account is deactivated. Ask your project manager to reactivate it.", code="account_inactive"
        )
    if membership.status == Membership.Status.REMOVED:
        raise NotAllowed(f"You were removed from project {project.name!r}.", code="removed")
    if membership.status == Membership.Status.PAUSED:
        raise NotAllowed(paused_message(project), code="paused")
    if membership.qualified_at is None:
        raise NotAllowed(
            f"Pass the qualification test of {project.name!r} before labeling production pairs.", code="not_qualified"
        )
    return membership


def paused_message(project: Project) -> str:
    """What a paused annotator is told: paused for review and what happens next, never the reason.

    The reason (honeypot score, speed figures, the PM's note) is for the PM: it stays in
    Membership.status_reason, which the dashboard and the admin show. Telling the annotator
    their score would tell a cheat how close they came.
    """
    return (
        f"Your work on {project.name!r} is paused for review. Your project manager will look at it; "
        "you will be able to continue if the pause is lifted."
    )


def membership_admit(*, project: Project, user) -> Membership:
    """Admit an existing user to a project as an annotator (idempotent)."""
    user.groups.add(Group.objects.get_or_create(name=ANNOTATOR)[0])
    membership, _ = Membership.objects.get_or_create(project=project, user=user)
    return membership


def membership_set_status(*, membership: Membership, status: str, reason: str = "") -> Membership:
    """Pause, resume or remove an annotator on a project."""
    if status not in Membership.Status.values:
        raise ClipwiseError(f"status must be one of {', '.join(Membership.Status.values)}.", field="status")
    membership.status = status
    membership.status_reason = reason[:300]
    membership.save(update_fields=["status", "status_reason"])
    return membership
