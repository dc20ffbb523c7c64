"""A small per-process cache with a time to live and a size bound (the hot path's sessions and users)."""

import threading
import time
from typing import Any


class TtlCache:
    """Values kept for ttl seconds in this process, at most size of them (the oldest tenth dropped when full).

    Thread-safe for the gunicorn and Celery worker models (one process, a few threads). A value
    is what the caller stores; callers copy mutable values on the way out.
    """

    def __init__(self, *, ttl: float, size: int) -> None:
        self.ttl = ttl
        self.size = size
        self._items: dict[Any, tuple[float, Any]] = {}
        self._lock = threading.Lock()

    def get(self, key: Any) -> Any | None:
        """The value stored under key, or None when there is none or it is older than ttl."""
        hit = self._items.get(key)
        if hit is None or hit[0] < time.monotonic():
            return None
        return hit[1]

    def put(self, key: Any, value: Any) -> None:
        """Store value under key for ttl seconds."""
        with self._lock:
            if len(self._items) >= self.size:
                for old in list(self._items)[: max(1, self.size // 10)]:
                    self._items.pop(old, None)
            self._items[key] = (time.monotonic() + self.ttl, value)

    def forget(self, *keys: Any) -> None:
        """Drop these keys (after the value changed in this process)."""
        with self._lock:
            for key in keys:
                self._items.pop(key, None)

    def clear(self) -> None:
        """Drop everything (tests)."""
        with self._lock:
            self._items.clear()
