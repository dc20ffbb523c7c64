"""API tokens of project managers and ML engineers: created with a secret shown once, stored as a hash."""

import hashlib
import secrets
from collections.abc import Iterable
from datetime import datetime, timedelta

from django.db import transaction
from django.utils import timezone

from annotation.access.roles import ML_ENGINEER, PROJECT_MANAGER, user_has_role
from annotation.access.tenancy import projects_of
from annotation.core.errors import ClipwiseError, NotAllowed
from annotation.models import ApiToken

#: Every secret starts with this, so a leaked one is easy to recognise (and to scan for).
SECRET_PREFIX = "cw_"
#: Characters of the secret kept in clear for display.
DISPLAY_PREFIX_LEN = 10
#: last_used_at is written at most this often per token, not on every request.
LAST_USED_RESOLUTION = timedelta(minutes=1)


def token_hash(secret: str) -> str:
    """The sha256 (hex) under which a secret is stored."""
    return hashlib.sha256(secret.encode()).hexdigest()


def token_create(
    *,
    user,
    name: str,
    can_read: bool = True,
    can_write: bool = False,
    expires_at: datetime | None = None,
    project_ids: Iterable[int] = (),
) -> tuple[ApiToken, str]:
    """Create a token for a PM or ML engineer and return it with its secret (shown once, never stored).

    Args:
        project_ids: limit the token to these of the user's projects; empty: every project the user is on.

    Raises:
        NotAllowed: the user is in neither role.
        ClipwiseError: no name, no scope, or a project the user is not on.
    """
    if not (user_has_role(user, PROJECT_MANAGER) or user_has_role(user, ML_ENGINEER)):
        raise NotAllowed(
            f"{user.username} is neither a project manager nor an ML engineer; API tokens are for those roles only.",
            code="role_required",
        )
    name = (name or "").strip()
    if not name:
        raise ClipwiseError("name: give the token a name that says what it is for.", field="name")
    if len(name) > 100:
        raise ClipwiseError("name: at most 100 characters.", field="name")
    if not (can_read or can_write):
        raise ClipwiseError("scopes: choose read, write or both.", field="scopes")
    if expires_at is not None and expires_at <= timezone.now():
        raise ClipwiseError("expires_at: must be in the future.", field="expires_at")
    wanted = set(project_ids)
    projects = list(projects_of(user=user).filter(pk__in=wanted)) if wanted else []
    if len(projects) != len(wanted):
        raise ClipwiseError(
            "projects: a token can be limited only to projects you are a project manager or ML engineer of.",
            field="projects",
        )
    secret = SECRET_PREFIX + secrets.token_urlsafe(32)
    with transaction.atomic():
        token = ApiToken.objects.create(
            user=user,
            name=name,
            prefix=secret[:DISPLAY_PREFIX_LEN],
            key_hash=token_hash(secret),
            can_read=can_read,
            can_write=can_write,
            expires_at=expires_at,
        )
        token.projects.set(projects)
    return token, secret


def token_revoke(*, token: ApiToken, by) -> ApiToken:
    """Revoke a token (its owner, or a project manager); revoking twice is a no-op."""
    if token.user_id != by.pk and not user_has_role(by, PROJECT_MANAGER):
        raise NotAllowed("Only the token's owner or a project manager may revoke it.")
    with transaction.atomic():
        locked = ApiToken.objects.select_for_update().get(pk=token.pk)
        if locked.revoked_at is None:
            locked.revoked_at = timezone.now()
            locked.save(update_fields=["revoked_at"])
    return locked


def token_authenticate(*, secret: str) -> ApiToken | None:
    """The live token with this secret (not revoked, not expired, active user), or None."""
    if not secret.startswith(SECRET_PREFIX):
        return None
    token = ApiToken.objects.select_related("user").filter(key_hash=token_hash(secret)).first()
    now = timezone.now()
    if token is None or token.revoked_at is not None or not token.user.is_active:
        return None
    if token.expires_at is not None and token.expires_at <= now:
        return None
    if token.last_used_at is None or now - token.last_used_at > LAST_USED_RESOLUTION:
        ApiToken.objects.filter(pk=token.pk).update(last_used_at=now)
        token.last_used_at = now
    return token


def tokens_of(*, user) -> list[ApiToken]:
    """A user's tokens, newest first, revoked ones included, each with the projects it is limited to."""
    return list(ApiToken.objects.filter(user=user).prefetch_related("projects").order_by("-created_at"))
