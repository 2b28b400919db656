"""Identifiers of stored objects: a type prefix and 32 hex digits."""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar

_ID_SCOPE: ContextVar[tuple[str, dict[str, int]] | None] = ContextVar("fictus_id_scope", default=None)


def new_id(prefix: str) -> str:
    """``prefix_`` + 32 hex digits: random, or inside :func:`named_ids` derived from the scope's name."""
    scope = _ID_SCOPE.get()
    if scope is None:
        return f"{prefix}_{uuid.uuid4().hex}"
    name, counts = scope
    n = counts[prefix] = counts.get(prefix, 0) + 1
    return f"{prefix}_{uuid.uuid5(uuid.NAMESPACE_URL, f'fictus:{name}/{prefix}/{n}').hex}"


@contextmanager
def named_ids(name: str) -> Iterator[None]:
    """Rows created inside get identifiers that depend only on ``name`` and their order.

    The bundled example is seeded this way so that every fresh server has it
    under the identifiers its documentation uses; ``name`` includes the tenant's
    name so that two tenants never share one.
    """
    token = _ID_SCOPE.set((name, {}))
    try:
        yield
    finally:
        _ID_SCOPE.reset(token)
