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
