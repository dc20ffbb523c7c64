"""The audit log's hooks (django-auditlog): who made a change, and how secrets are shown.

The models logged and their fields are listed in settings.AUDITLOG_INCLUDE_TRACKING_MODELS;
why this library, in docs/adr/0026-audit-log.md.
"""

from auditlog.middleware import AuditlogMiddleware
from django.utils.functional import SimpleLazyObject

#: What a masked field (a password hash, a token's hash) shows in the log: only that it changed.
MASKED = "(secret, changed)"


def mask(value: str) -> str:
    """AUDITLOG_MASK_CALLABLE: a secret's value is never written to the log, not even half of it."""
    return MASKED if value and value != "None" else ""  # the log passes values as text, an empty one as "None"


class AuditActorMiddleware(AuditlogMiddleware):
    """django-auditlog's middleware with the actor read when an entry is written, not when the request starts.

    An API call authenticates its token inside the DRF view, which then sets the request's user;
    read lazily, the token's owner is the actor of the changes that call makes. Pages that change
    nothing never load the user for the log.
    """

    @staticmethod
    def _get_actor(request):
        return SimpleLazyObject(lambda: getattr(request, "user", None))
