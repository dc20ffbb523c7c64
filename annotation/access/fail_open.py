"""A shared cache (Redis) that fails open: when it cannot be reached, reads miss and writes are skipped.

The API throttle (annotation.access.drf) keeps soft state in the cache (request counts); the
database holds everything a request needs. So a cache error must
never fail a request: it is logged (once per outage window, not once per call) and the call
behaves as a miss. After an error the cache is not asked again for CACHE_RETRY_SECONDS, so a
Redis that times out costs one timeout per window and process, not one per request.
"""

import logging
import threading
import time
from typing import Any

from django.core.cache import caches

logger = logging.getLogger(__name__)

#: After a cache error, calls skip the cache for this long (seconds) before trying it again.
CACHE_RETRY_SECONDS = 5.0

_MISSING = object()


class FailOpenCache:
    """A Django cache by alias (looked up per call, so per thread): get/set/add/delete/contains that log and miss instead of raising."""

    def __init__(self, alias: str = "default", *, what: str) -> None:
        self._alias = alias
        self._what = what
        self._down_until = 0.0
        self._lock = threading.Lock()

    def _call(self, name: str, default: Any, *args: Any, **kwargs: Any) -> Any:
        if time.monotonic() < self._down_until:
            return default
        try:
            return getattr(caches[self._alias], name)(*args, **kwargs)
        except Exception as exc:  # noqa: BLE001 - any client error: the cache is soft state
            with self._lock:
                first = time.monotonic() >= self._down_until
                self._down_until = time.monotonic() + CACHE_RETRY_SECONDS
            if first:
                logger.warning(
                    "The cache is unreachable (%s: %s); %s go on without it and retry it in %.0f s.",
                    type(exc).__name__,
                    exc,
                    self._what,
                    CACHE_RETRY_SECONDS,
                )
            return default

    def get(self, key: str, default: Any = None) -> Any:
        """The cached value, or default when there is none or the cache cannot be reached."""
        return self._call("get", default, key, default)

    def set(self, key: str, value: Any, timeout: Any = _MISSING) -> None:
        """Store a value; skipped when the cache cannot be reached."""
        if timeout is _MISSING:
            self._call("set", None, key, value)
        else:
            self._call("set", None, key, value, timeout)

    def add(self, key: str, value: Any, timeout: Any = _MISSING) -> bool:
        """Store a value unless the key exists; False when the cache cannot be reached."""
        if timeout is _MISSING:
            return bool(self._call("add", False, key, value))
        return bool(self._call("add", False, key, value, timeout))

    def delete(self, key: str) -> bool:
        """Drop a key; False when the cache cannot be reached."""
        return bool(self._call("delete", False, key))

    def __contains__(self, key: str) -> bool:
        return bool(self._call("has_key", False, key))

    def __getattr__(self, name: str) -> Any:
        return getattr(caches[self._alias], name)
