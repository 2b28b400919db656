"""Request dependencies: the service context and the authenticated tenant."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Header, Request, Security
from fastapi.concurrency import run_in_threadpool
from fastapi.security import APIKeyHeader

from app.api.gate import PRINCIPAL
from app.services.context import Context
from app.services.tenants import Principal, authenticate, cached_principal

api_key_header = APIKeyHeader(name="X-API-Key", auto_error=False, description="Your Fictus API key.")


async def get_ctx(request: Request) -> Context:
    return request.app.state.ctx


async def get_principal(request: Request, key: str | None = Security(api_key_header),
                        ctx: Context = Depends(get_ctx)) -> Principal:
    # The gate middleware has already authenticated and rate-limited the request from its headers.
    principal = request.scope.get("state", {}).get(PRINCIPAL)
    if principal is not None:
        return principal
    # A cached key is resolved on the event loop (no I/O, no thread hop); a miss reads the
    # database in the thread pool.
    principal = cached_principal(ctx, key)
    if principal is None:
        principal = await run_in_threadpool(authenticate, ctx, key)
    ctx.limiter.take(principal.key_id)
    return principal


def content_type(*allowed: str):  # noqa: ANN201
    """A dependency answering 415 unless the request body is one of the ``allowed`` media types.

    Without it a JSON body sent as text/plain would fail body validation (422)
    and say nothing about the header that is wrong.
    """
    from app.errors import UnsupportedMedia

    async def check(request: Request) -> None:
        given = request.headers.get("content-type", "").split(";")[0].strip().lower()
        if given in allowed or (given.endswith("+json") and "application/json" in allowed):
            return
        raise UnsupportedMedia(f"Content-Type {given or '(none)'} is not accepted here; send {' or '.join(allowed)}",
                               field="Content-Type")

    return check


IdempotencyKey = Annotated[str | None, Header(description="Retries with the same key return the same job.")]
"""The ``Idempotency-Key`` header of an operation that queues a job."""

JSON_BODY = [Depends(content_type("application/json"))]
"""Route dependencies of an operation with a JSON body."""
MULTIPART_BODY = [Depends(content_type("multipart/form-data"))]
"""Route dependencies of an upload (multipart form)."""
