"""One error hierarchy for the service, rendered as RFC 9457 problem+json."""

from __future__ import annotations

import re
from typing import Any

_OWN_MESSAGE = re.compile(r"^[A-Za-z_][\w.\[\]]*: \S")
"""The numerics' own messages start with the argument they are about ("V: must be positive...")."""


class FictusError(Exception):
    """Base of every error the service reports to a client."""

    status = 500
    title = "Internal error"
    type_suffix = "internal"

    def __init__(self, detail: str, *, field: str | None = None, extra: dict[str, Any] | None = None) -> None:
        super().__init__(detail)
        self.detail = detail
        self.field = field
        self.extra = extra or {}

    def problem(self, instance: str | None = None) -> dict[str, Any]:
        body: dict[str, Any] = {
            "type": f"https://fictus.dev/problems/{self.type_suffix}",
            "title": self.title,
            "status": self.status,
            "detail": self.detail,
        }
        if self.field is not None:
            body["field"] = self.field
            body["errors"] = [{"field": self.field, "message": self.detail}]
        if instance:
            body["instance"] = instance
        body.update(self.extra)
        return body


class InvalidInput(FictusError):
    status = 422
    title = "Invalid input"
    type_suffix = "invalid-input"


def input_message(exc: BaseException, about: str) -> str:
    """The message of a numerics failure, about the input.

    Failures the numerics raise themselves name their argument and are kept.
    Anything else (numpy's "zero-size array to reduction operation...", LAPACK's
    "SVD did not converge", an overflow) came from values the computation
    could not represent; the client is told which input that was, not which
    library routine noticed.
    """
    msg = str(exc)
    if isinstance(exc, ValueError) and _OWN_MESSAGE.match(msg):
        return msg
    return (f"{about}: the computation failed on these values ({exc.__class__.__name__}): they are out of the range "
            "double precision can represent or leave nothing to compute; check their magnitudes and units")


def invalid_numerics(exc: BaseException, field: str, about: str | None = None) -> "InvalidInput":
    """An :class:`InvalidInput` for a numerics failure on the input named ``field``."""
    return InvalidInput(input_message(exc, about or field), field=field)


class BadRequest(FictusError):
    status = 400
    title = "Bad request"
    type_suffix = "bad-request"


class Unauthorized(FictusError):
    status = 401
    title = "Unauthorized"
    type_suffix = "unauthorized"


class NotFound(FictusError):
    status = 404
    title = "Not found"
    type_suffix = "not-found"


class Conflict(FictusError):
    status = 409
    title = "Conflict"
    type_suffix = "conflict"


class PayloadTooLarge(FictusError):
    status = 413
    title = "Payload too large"
    type_suffix = "payload-too-large"


class UnsupportedMedia(FictusError):
    status = 415
    title = "Unsupported media type"
    type_suffix = "unsupported-media-type"


class ServiceUnavailable(FictusError):
    status = 503
    title = "Service unavailable"
    type_suffix = "unavailable"
