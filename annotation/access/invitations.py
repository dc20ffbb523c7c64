"""Invitation links and annotator sign-up."""

import secrets
from datetime import datetime

from django.contrib.auth import get_user_model
from django.contrib.auth.models import Group
from django.contrib.auth.password_validation import validate_password
from django.core.exceptions import ValidationError
from django.db import transaction
from django.db.models import F
from django.utils import timezone

from annotation.access.roles import ANNOTATOR
from annotation.access.usernames import username_normalize
from annotation.core.errors import ClipwiseError
from annotation.models import Invitation, Membership, Project


def invitation_create(
    *,
    project: Project,
    created_by=None,
    email: str = "",
    max_uses: int | None = None,
    expires_at: datetime | None = None,
) -> Invitation:
    """A sign-up link for the project: for one person (max_uses=1) or an open link (None)."""
    return Invitation.objects.create(
        project=project,
        token=secrets.token_urlsafe(24),
        email=email,
        max_uses=max_uses,
        expires_at=expires_at,
        created_by=created_by,
    )


def invitation_get_usable(*, token: str) -> Invitation:
    """The invitation behind a sign-up link, if it can still be used."""
    invitation = Invitation.objects.select_related("project").filter(token=token).first()
    if invitation is None:
        raise ClipwiseError(
            "This sign-up link is not valid. Ask your project manager for a new one.", code="bad_invite"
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
