"""Two stock middlewares, lighter on the annotate loop's hot path (four requests a labelled pair).

``ConstantPolicyCSPMiddleware``: django-csp's middleware with its constant policy built once per
process instead of once per response. django-csp 4 rebuilds the Content-Security-Policy header for every response, twice (the policy and
the report-only one): about 0.2 ms a response, which the annotate loop pays four times a labelled
pair (bench/RESULTS.md#annotate_load). A response whose view asked for nothing of its own (no
``@csp_update``/``@csp_replace``/``@csp`` decorator, no nonce read in a template) gets the
settings' policy, which only changes when the settings do: it is built once and kept until
``setting_changed`` (a test's ``override_settings``) says otherwise. Every other response goes
through django-csp's own path unchanged.

``LazyMessageMiddleware``: Django's MessageMiddleware, with the message storage made when a view or
template first uses it. Django's makes it on every request (the cookie storage derives its signing
key each time: about 0.1 ms), and a JSON or media request never shows a message; an unused storage
has nothing to save, so its response is left as it is.
"""

import http.client
import threading
from functools import partial

from csp.constants import HEADER, HEADER_REPORT_ONLY
from csp.middleware import CheckableLazyObject, CSPMiddleware
from csp.utils import build_policy
from django.conf import settings
from django.contrib.messages.middleware import MessageMiddleware
from django.contrib.messages.storage import default_storage
from django.core.signals import setting_changed
from django.dispatch import receiver
from django.utils.functional import SimpleLazyObject, empty

#: Response attributes django-csp's decorators set: any of them makes the policy the response's own.
_PER_RESPONSE = (
    "_csp_config",
    "_csp_update",
    "_csp_replace",
    "_csp_config_ro",
    "_csp_update_ro",
    "_csp_replace_ro",
)
_CSP_SETTINGS = {"CONTENT_SECURITY_POLICY", "CONTENT_SECURITY_POLICY_REPORT_ONLY", "DEBUG"}

_lock = threading.Lock()
_constant: dict[str, tuple[str, tuple[str, ...]]] | None = None


def _constant_headers() -> dict[str, tuple[str, tuple[str, ...]]]:
    """{header: (value, excluded URL prefixes)} of the settings' policies, built on first use."""
    global _constant
    if _constant is None:
        with _lock:
            built = {}
            for header, name, report_only in (
                (HEADER, "CONTENT_SECURITY_POLICY", False),
                (HEADER_REPORT_ONLY, "CONTENT_SECURITY_POLICY_REPORT_ONLY", True),
            ):
                value = build_policy(report_only=report_only)
                if value:
                    prefixes = (getattr(settings, name, None) or {}).get("EXCLUDE_URL_PREFIXES") or ()
                    built[header] = (value, tuple(prefixes))
            _constant = built
    return _constant


@receiver(setting_changed)
def _settings_changed(*, setting: str, **kwargs) -> None:
    global _constant
    if setting in _CSP_SETTINGS:
        with _lock:
            _constant = None


class ConstantPolicyCSPMiddleware(CSPMiddleware):
    """CSPMiddleware, with the settings' policy built once when a response asks for nothing else."""

    def process_response(self, request, response):
        if getattr(request, "_csp_nonce", None) is not None or any(
            getattr(response, name, None) is not None for name in _PER_RESPONSE
        ):
            return super().process_response(request, response)
        if settings.DEBUG and response.status_code in (http.client.INTERNAL_SERVER_ERROR, http.client.NOT_FOUND):
            return response  # as django-csp: Django's debug pages carry inline scripts
        for header, (value, prefixes) in _constant_headers().items():
            exempt = getattr(response, "_csp_exempt" if header == HEADER else "_csp_exempt_ro", False)
            if header not in response and exempt is False and not request.path_info.startswith(prefixes):
                response[header] = value
        # As django-csp: a nonce read after the header is written is an error, not a silent gap in the policy.
        request.csp_nonce = CheckableLazyObject(self._csp_nonce_post_response)
        return response


class LazyMessageMiddleware(MessageMiddleware):
    """MessageMiddleware, with the storage made on first use; an unused one saves nothing."""

    def process_request(self, request):
        request._messages = SimpleLazyObject(partial(default_storage, request))

    def process_response(self, request, response):
        messages = getattr(request, "_messages", None)
        if isinstance(messages, SimpleLazyObject) and messages._wrapped is empty:
            return response  # never read nor added to: the cookie (or session) keeps what it holds
        return super().process_response(request, response)
