"""The one error type a user can cause; views and the API turn it into a 4xx with its message."""


class ClipwiseError(Exception):
    """A refusal a person can act on: the message says what is wrong and what to do."""

    status_code = 400

    def __init__(self, message: str, *, field: str | None = None, code: str = "invalid") -> None:
        super().__init__(message)
        self.message = message
        self.field = field
        self.code = code


class NotAllowed(ClipwiseError):
    """The caller may not do this (wrong role, not admitted, not qualified, suspended)."""

    status_code = 403

    def __init__(self, message: str, *, code: str = "not_allowed") -> None:
        super().__init__(message, code=code)


class Conflict(ClipwiseError):
    """The request clashes with the current state (already running, already full)."""

    status_code = 409

    def __init__(self, message: str, *, code: str = "conflict") -> None:
        super().__init__(message, code=code)


class NotFound(ClipwiseError):
    """The object named in the request does not exist (or is not visible to the caller)."""

    status_code = 404

    def __init__(self, message: str, *, code: str = "not_found") -> None:
        super().__init__(message, code=code)


class QuotaExceeded(ClipwiseError):
    """The request would go over one of the project's quotas; nothing was stored.

    The answer names the limit (the project setting and its value), what the request asked for and
    how to raise it; the API answers code ``quota_exceeded`` and adds ``quota`` ({"name", "limit",
    "requested", "in_use", "unit"}) to its error body. ``status_code`` is 413 for a request too large by itself, 422 when the project's
    total would go over, and 429 when queued work must drain first (``retry_after`` seconds).
    """

    def __init__(
        self,
        message: str,
        *,
        name: str,
        limit: int,
        requested: int,
        in_use: int | None = None,
        unit: str,
        status_code: int,
        field: str | None = None,
        retry_after: int | None = None,
    ) -> None:
        super().__init__(message, field=field, code="quota_exceeded")
        self.status_code = status_code
        self.quota = {"name": name, "limit": limit, "requested": requested, "in_use": in_use, "unit": unit}
        self.retry_after = retry_after
