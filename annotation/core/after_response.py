"""Work that follows from a request but that its user must neither wait for nor be able to time.

A honeypot's answer is scored against its gold pair, and the annotator's honeypot standing
checked, after the vote is stored. Done inside the request, that made a honeypot's answer take
about twice as long as a production vote's (bench/lease_timing.py): an annotator could tell which
pairs had been honeypots. ``after_response(fn)`` inside a request runs fn once the response has
been sent; the WSGI server calls the response's ``close()`` after writing its last byte (gunicorn's
sync worker, Django's development and live-test servers and its test client all do), and Django
runs the response's resource closers there. Outside a request (a Celery worker, the shell, a
service called from a test) it returns False and the caller does the work itself.

Keep fn short (the honeypot's only hands its work to a worker): the web process runs it before
it takes the next request, and its CPU competes with the annotator's next request. Only
idempotent work that a sweep repeats belongs here: a process that dies between the response and
the closer loses the call (qualification.honeypots.honeypot_answers_backfill, every minute on
beat, scores what was left). A failure is logged and does not reach the user, who has their answer.
"""

import logging
from collections.abc import Callable
from contextvars import ContextVar

logger = logging.getLogger(__name__)

#: The current request's deferred calls (None outside a request).
_pending: ContextVar[list[Callable[[], None]] | None] = ContextVar("clipwise_after_response", default=None)


def after_response(fn: Callable[[], None]) -> bool:
    """Run fn once the current request's response is sent; False (and fn not run) outside a request."""
    pending = _pending.get()
    if pending is None:
        return False
    pending.append(fn)
    return True


def _run(calls: list[Callable[[], None]]) -> None:
    for fn in calls:
        try:
            fn()
        except Exception:  # the user has their response; a sweep repeats the work
            logger.exception("after-response call %r failed; its sweep will repeat it", fn)


class AfterResponseMiddleware:
    """Collects a request's after_response calls and hands them to the response's closers.

    Outermost in settings.MIDDLEWARE, so that it gets a response even when a view raised (an
    inner middleware's handler has turned the exception into one by then).
    """

    def __init__(self, get_response) -> None:
        self.get_response = get_response

    def __call__(self, request):
        calls: list[Callable[[], None]] = []
        token = _pending.set(calls)
        try:
            response = self.get_response(request)
        finally:
            _pending.reset(token)
        if calls:
            # Django's HttpResponseBase.close() runs these before it sends request_finished (which
            # closes the request's database connections); FileResponse registers its file the same way.
            response._resource_closers.append(lambda: _run(calls))
        return response
