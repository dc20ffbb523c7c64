"""Invitation links and annotator sign-up."""

import secrets
from collections.abc import Callable
from datetime import datetime

from django.contrib.auth import get_user_model
from django.contrib.auth.models import Group
from django.contrib.auth.password_validation import validate_password
from django.core.exceptions import ValidationError
from django.core.mail import send_mass_mail
from django.core.validators import validate_email
from django.db import transaction
from django.db.models import F
from django.utils import timezone

from annotation.access.roles import ANNOTATOR
from annotation.access.usernames import username_normalize
from annotation.core.errors import ClipwiseError
from annotation.models import Invitation, Membership, Project

#: Most addresses one "send invitations" form may mail at once.
MAX_EMAILS = 200


def invitation_create(
    *,
    project: Project,
    created_by=None,
    email: str = "",
    max_uses: int | None = None,
    expires_at: datetime | None = None,
) -> Invitation:
    """A sign-up link for the project: for one person (max_uses=1), up to max_uses people, or an open link (None)."""
    if max_uses is not None and max_uses < 1:
        raise ClipwiseError("The capacity must be at least 1 person; leave it empty for no limit.", field="max_uses")
    return Invitation.objects.create(
        project=project,
        token=secrets.token_urlsafe(24),
        email=email,
        max_uses=max_uses,
        expires_at=expires_at,
        created_by=created_by,
    )


def invitation_revoke(*, invitation: Invitation) -> Invitation:
    """Withdraw a sign-up link: nobody else can join with it (those who joined stay). Idempotent."""
    if invitation.revoked_at is None:
        invitation.revoked_at = timezone.now()
        invitation.save(update_fields=["revoked_at"])
    return invitation


def invitation_is_usable(invitation: Invitation) -> bool:
    """Whether someone could still join with this link now (not revoked, expired or used up)."""
    return (
        invitation.revoked_at is None
        and not (invitation.expires_at and invitation.expires_at < timezone.now())
        and not (invitation.max_uses is not None and invitation.uses >= invitation.max_uses)
    )


def _emails_parse(text: str) -> list[str]:
    """The addresses in a comma-, semicolon- or line-separated list, each checked, duplicates dropped."""
    seen: dict[str, None] = {}
    for raw in text.replace(";", ",").replace("\n", ",").split(","):
        address = raw.strip()
        if not address:
            continue
        try:
            validate_email(address)
        except ValidationError:
            raise ClipwiseError(
                f"{address!r} is not an email address; write one address per line or separate them with commas.",
                field="emails",
            ) from None
        seen.setdefault(address.lower(), None)
    if not seen:
        raise ClipwiseError("Enter at least one email address.", field="emails")
    if len(seen) > MAX_EMAILS:
        raise ClipwiseError(f"Send at most {MAX_EMAILS} invitations at once.", field="emails")
    return list(seen)


def invitations_send(
    *,
    project: Project,
    emails: str,
    link_for: Callable[[str], str],
    created_by=None,
    expires_at: datetime | None = None,
) -> list[Invitation]:
    """One single-use invitation per address in the list, each mailed through Django's mail backend.

    Args:
        emails: addresses separated by commas, semicolons or new lines.
        link_for: the absolute sign-up URL of a token (the web layer knows the site's address).
    """
    addresses = _emails_parse(emails)
    if expires_at is not None and expires_at <= timezone.now():
        raise ClipwiseError("The expiry must be in the future.", field="expires_at")
    with transaction.atomic():
        made = [
            invitation_create(project=project, created_by=created_by, email=a, max_uses=1, expires_at=expires_at)
            for a in addresses
        ]
    until = f" The link works until {expires_at:%Y-%m-%d %H:%M} UTC." if expires_at else ""
    messages = [
        (
            f"You are invited to label robot clips for {project.name}",
            f"Hello,\n\nyou are invited to the Clipwise project {project.name!r}"
            + (f": pick the clip that {project.criterion}" if project.criterion else "")
            + f".\n\nSign up here (the link is for you alone):\n{link_for(inv.token)}\n{until}\n",
            None,
            [inv.email],
        )
        for inv in made
    ]
    send_mass_mail(messages, fail_silently=False)
    return made


def invitation_get_usable(*, token: str) -> Invitation:
    """The invitation behind a sign-up link, if it can still be used."""
    invitation = Invitation.objects.select_related("project").filter(token=token).first()
    if invitation is None:
        raise ClipwiseError(
            "This sign-up link is not valid. Ask your project manager for a new one.", code="bad_invite"
        )
    if invitation.revoked_at is not None:
        raise ClipwiseError(
            "This sign-up link was withdrawn by the project manager. Ask them for a new one.", code="revoked_invite"
        )
    if invitation.expires_at and invitation.expires_at < timezone.now():
        raise ClipwiseError(
            "This sign-up link has expired. Ask your project manager for a new one.", code="expired_invite"
        )
    if invitation.max_uses is not None and invitation.uses >= invitation.max_uses:
        raise ClipwiseError("This sign-up link has been used already. Ask for a new one.", code="used_invite")
    return invitation


def annotator_sign_up(*, token: str, username: str, password: str, email: str = ""):
    """Create an annotator account through an invitation and admit them to its project.

    The username is normalised and checked by username_normalize; the password by Django's
    validators (12 characters at least, not common, not all digits, not like the username).
    """
    User = get_user_model()
    username = username_normalize(username)
    if User.objects.filter(username__iexact=username).exists():
        raise ClipwiseError(f"The username {username!r} is taken; choose another.", field="username", code="taken")
    if "\x00" in email or len(email) > 254:
        raise ClipwiseError("Enter a valid email address, or leave it empty.", field="email", code="invalid")
    try:
        # The user's own name and email count: a password like theirs is refused (UserAttributeSimilarity).
        validate_password(password, user=User(username=username, email=email))
    except ValidationError as exc:
        raise ClipwiseError(" ".join(exc.messages), field="password", code="weak_password") from exc
    with transaction.atomic():
        invitation = invitation_get_usable(token=token)
        updated = Invitation.objects.filter(pk=invitation.pk)
        if invitation.max_uses is not None:
            updated = updated.filter(uses__lt=invitation.max_uses)
        if not updated.update(uses=F("uses") + 1):
            raise ClipwiseError("This sign-up link has been used already. Ask for a new one.", code="used_invite")
        user = User.objects.create_user(username=username, password=password, email=email or invitation.email)
        user.groups.add(Group.objects.get_or_create(name=ANNOTATOR)[0])
        Membership.objects.create(project=invitation.project, user=user)
    return user
