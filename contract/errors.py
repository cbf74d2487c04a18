"""The errors the services raise: one root, a kind per outcome, no HTTP inside.

`backend.errors` maps them to RFC 9457 problems once: `NotFound` 404, `Conflict` 409, `Invalid`
422, `Gone` 410, `Forbidden` 403. The message is one line that says what is wrong and how to fix
it; ``extra`` holds fields the problem document carries as well (e.g. the ``actuator_id`` of an
unregistered actuator).

>>> raise NotFound("no alarm 7", alarm_id=7)
Traceback (most recent call last):
    ...
contract.errors.NotFound: no alarm 7
"""

from __future__ import annotations

from typing import Any

__all__ = ["Conflict", "EmaError", "Forbidden", "Gone", "Invalid", "NotFound"]


class EmaError(Exception):
    """Something the caller asked for cannot be done; ``detail`` says why in one line."""

    def __init__(self, detail: str, **extra: Any) -> None:
        super().__init__(detail)
        self.detail = detail
        self.extra = extra


class NotFound(EmaError):  # noqa: N818 - the names issue 11 gives the kinds
    """What the request names does not exist (an actuator, a test, an alarm, ...)."""


class Conflict(EmaError):  # noqa: N818
    """The request contradicts what is stored (a reused test uid, other constants, a state)."""


class Invalid(EmaError):  # noqa: N818
    """A value is not acceptable; ``field`` names it when it is one field of the request."""

    def __init__(self, detail: str, *, field: str | None = None, **extra: Any) -> None:
        super().__init__(detail, **extra)
        self.field = field


class Gone(EmaError):  # noqa: N818
    """What the request names existed but its data is no longer kept (raw signals past retention)."""


class Forbidden(EmaError):  # noqa: N818
    """The caller is known but this setting or role does not allow the request."""
