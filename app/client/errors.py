"""Errors of the Fictus client: problem+json answers, unreachable services, failed jobs."""

from __future__ import annotations

from typing import Any

import httpx


class FictusError(Exception):
    """An error reported by the service as ``application/problem+json``.

    Parameters
    ----------
    status : int or None
        HTTP status; ``None`` when no response came back (connection
        failure) or when a background job failed.
    title : str
        Short summary, e.g. ``"Invalid input"``.
    detail : str
        What is wrong, in words.
    field : str or None
        The request field (or header, e.g. ``X-API-Key``) the service blames.
    errors : list of dict, optional
        Every ``{"field", "message"}`` pair when several inputs are wrong.
    body : dict, optional
        The whole problem document.

    Examples
    --------
    >>> err = FictusError(422, "Invalid input", "unknown variation name(s) ['x']", "variation")
    >>> str(err)
    "422 Invalid input: unknown variation name(s) ['x'] [field: variation]"
    """

    def __init__(self, status: int | None, title: str, detail: str, field: str | None = None, *,
                 errors: list[dict[str, Any]] | None = None, body: dict[str, Any] | None = None) -> None:
        self.status = status
        self.title = title
        self.detail = detail
        self.field = field
        self.errors = errors or []
        self.body = body or {}
        super().__init__(str(self))

    def __str__(self) -> str:
        head = f"{self.status} {self.title}" if self.status is not None else self.title
        tail = f" [field: {self.field}]" if self.field else ""
        return f"{head}: {self.detail}{tail}"

    @classmethod
    def from_response(cls, response: httpx.Response) -> "FictusError":
        """Build the error from a non-2xx response, problem+json or not."""
        try:
            body = response.json()
        except ValueError:
            body = None
        if not isinstance(body, dict):
            text = response.text.strip()
            return cls(response.status_code, response.reason_phrase or "HTTP error", text[:500] or "no detail", None)
        return cls(
            int(body.get("status") or response.status_code),
            str(body.get("title") or response.reason_phrase or "HTTP error"),
            str(body.get("detail") or body.get("title") or "no detail"),
            body.get("field"),
            errors=body.get("errors") if isinstance(body.get("errors"), list) else None,
            body=body,
        )


class FictusConnectionError(FictusError):
    """The service could not be reached (refused, DNS, timeout)."""

    def __init__(self, url: str, exc: Exception) -> None:
        super().__init__(None, "Connection failed", f"cannot reach {url}: {exc.__class__.__name__}: {exc}", None)


class JobFailed(FictusError):
    """A background build, validation or sweep ended in failure."""

    def __init__(self, kind: str, ident: str, error: str | None, field: str) -> None:
        super().__init__(None, f"{kind} failed", f"{ident}: {error or 'no error message'}", field)


class UnexpectedResponse(FictusError):
    """A 2xx answer that does not have the shape the service's response model declares."""

    def __init__(self, operation: str, detail: str) -> None:
        super().__init__(None, "Unexpected response", f"{operation}: {detail}", None)


class InvalidRequest(FictusError, ValueError):
    """A request body the service would refuse with 422, refused before it is sent (same fields named)."""

    def __init__(self, errors: list[dict[str, Any]]) -> None:
        first = errors[0] if errors else {"field": None, "message": "invalid request"}
        super().__init__(422, "Invalid input", f"{first['field']}: {first['message']}", first["field"], errors=errors)
