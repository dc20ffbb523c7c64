"""Login backend that keeps signed-in users' rows in process memory for a few seconds.

Every authenticated request loads its user. On the annotation hot path that was one of
the few round trips left per request, and on a 2-core box a round trip to another process
costs far more than the query itself (docs/adr/0005-three-second-session-and-user-cache.md). So each web
process keeps the rows it loaded for USER_CACHE_SECONDS, drops a row at once when this
process saves or deletes that user, and hands every request its own copy.

What this allows: after a user is deactivated, has a password changed or loses a role in
one process, the other web processes may accept their existing session for up to
USER_CACHE_SECONDS. Production work is not affected even then: the lease and submit
statements check `is_active` and the membership in the database on every request.

Login throttling is django-axes' (AxesStandaloneBackend runs before this backend, settings
AXES_* in config.settings.base): 10 failures of one username from one address lock that pair
out for 15 minutes; ``lockout_response`` says until when, ``client_ip`` says which address.
"""

import copy
from datetime import timedelta

from axes.helpers import get_cool_off
from django.conf import settings
from django.contrib.auth import get_user_model
from django.contrib.auth.backends import ModelBackend
from django.contrib.auth.forms import AuthenticationForm
from django.db.models.signals import post_delete, post_save
from django.shortcuts import render
from django.utils import timezone

from annotation.core.cache import TtlCache

#: How long a process trusts a user row it loaded.
USER_CACHE_SECONDS = 3.0
#: Rows kept per process at most (the oldest are dropped first).
USER_CACHE_SIZE = 5000

#: This process's user rows, by id.
USERS = TtlCache(ttl=USER_CACHE_SECONDS, size=USER_CACHE_SIZE)


class CachedModelBackend(ModelBackend):
    """Django's ModelBackend (username and password), with get_user served from process memory."""

    def get_user(self, user_id):
        user = USERS.get(user_id)
        if user is None:
            user = super().get_user(user_id)  # checks is_active
            if user is None:
                user_cache_forget(user_id=user_id)
                return None
            USERS.put(user_id, user)
        # A copy per request: permission caches and attributes set during a request stay in it.
        return copy.copy(user)


def user_cache_forget(*, user_id) -> None:
    """Drop this process's row of a user (after any save or delete of it)."""
    USERS.forget(user_id, str(user_id))


def _forget(sender, instance, **kwargs) -> None:
    user_cache_forget(user_id=instance.pk)


def connect_signals() -> None:
    """Drop the cached row whenever a user is saved (password, is_active, last login ...) or deleted."""
    user_model = get_user_model()
    post_save.connect(_forget, sender=user_model, dispatch_uid="clipwise-user-cache-save")
    post_delete.connect(_forget, sender=user_model, dispatch_uid="clipwise-user-cache-delete")


# --- Login throttling (django-axes: config.settings.base AXES_*) -------------------------
#: Shown when sign-ins of a username from an address are locked; {until} and {minutes} filled in.
LOCKOUT_MESSAGE = (
    "Too many failed sign-ins for this username from your address. Sign-in is locked until {until} UTC "
    "(in {minutes} minutes); try again then, or ask an administrator to unlock the account."
)


def client_ip(request) -> str | None:
    """The caller's address for login throttling: REMOTE_ADDR, or behind our proxy its last X-Forwarded-For hop.

    Only the hop our own nginx appended is trusted (CLIPWISE_BEHIND_PROXY, on in production):
    the entries before it are whatever the client sent.
    """
    if getattr(settings, "CLIPWISE_BEHIND_PROXY", False):
        forwarded = request.META.get("HTTP_X_FORWARDED_FOR", "")
        hops = [hop.strip() for hop in forwarded.split(",") if hop.strip()]
        if hops:
            return hops[-1]
    return request.META.get("REMOTE_ADDR") or None


def lockout_response(request, original_response=None, credentials=None):
    """The answer to a locked-out sign-in: the login page again, status 429, saying when to retry."""
    cool_off = get_cool_off(request) or timedelta(minutes=15)
    until = timezone.now() + cool_off
    minutes = max(1, round(cool_off.total_seconds() / 60))
    message = LOCKOUT_MESSAGE.format(until=until.strftime("%H:%M"), minutes=minutes)
    # Unbound: validating the posted form again would count one more failed attempt.
    form = AuthenticationForm(request, initial={"username": (credentials or {}).get("username", "")})
    response = render(
        request,
        "registration/login.html",
        {"form": form, "lockout_message": message, "next": request.POST.get("next", "")},
        status=429,
    )
    response["Retry-After"] = str(int(cool_off.total_seconds()))
    return response
