"""The audit log's hooks (django-auditlog): who made a change, and how secrets are shown.

The models logged and their fields are listed in settings.AUDITLOG_INCLUDE_TRACKING_MODELS;
why this library, in docs/adr/0028-audit-log.md.
"""

from functools import partial

from auditlog.cid import set_cid
from auditlog.context import _set_extra_data, auditlog_value
from auditlog.middleware import AuditlogMiddleware
from auditlog.models import LogEntry
from celery import current_task
from django.db.models.signals import pre_save
from django.utils.functional import SimpleLazyObject

from annotation.models import Pair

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

    The request's context goes into auditlog's context variable, read by one pre_save receiver of
    LogEntry connected once (audit_actor_connect, from annotation.apps). auditlog's own middleware
    connects and disconnects a receiver around every request, and each connect or disconnect clears
    Django's receiver caches for pre_save: about 0.5 ms of CPU a request on the annotation cycle's
    four requests, for pages that mostly write nothing logged (bench/RESULTS.md, annotate_load).
    """

    @staticmethod
    def _get_actor(request):
        return SimpleLazyObject(lambda: getattr(request, "user", None))

    def __call__(self, request):
        set_cid(request)
        context = self.get_extra_data(request)
        context["signal_duid"] = REQUEST_CONTEXT
        token = auditlog_value.set(context)
        try:
            return self.get_response(request)
        finally:
            auditlog_value.reset(token)


#: The dispatch id of the request context that AuditActorMiddleware sets and audit_actor_connect reads.
REQUEST_CONTEXT = ("clipwise-request", 0)


def audit_actor_connect() -> None:
    """Connect, once, the receiver that writes a request's actor and address into each new log entry."""
    pre_save.connect(
        partial(_set_extra_data, signal_duid=REQUEST_CONTEXT),
        sender=LogEntry,
        dispatch_uid="clipwise-audit-actor",
        weak=False,
    )


#: Models whose new rows are not logged: the system makes them by the thousand (pairs are sampled and
#: mixed in by tasks), and a PM's later change to one is what the log is for.
CREATES_NOT_LOGGED = (Pair,)


def audit_pre_log(sender, instance, action, **_kwargs) -> bool | None:
    """Receiver of auditlog.signals.pre_log (connected in annotation.apps): False skips the entry.

    Skipped: new rows of CREATES_NOT_LOGGED, and whatever a Celery task writes (a run's status, a
    membership paused by a honeypot sweep): tasks act for nobody, and their rows record what they did
    (status, heartbeat, reason). Changes from the web (pages, admin, API) and from commands and the
    shell are logged.
    """
    if action == LogEntry.Action.CREATE and sender in CREATES_NOT_LOGGED:
        return False
    if current_task and current_task.request.id:  # a proxy: false outside a task
        return False
    return None
