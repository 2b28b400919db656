"""Offset pagination shared by the list endpoints."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any

from fastapi import Query
from sqlalchemy import func, select

from app.services.context import Context

Limit = Annotated[int, Query(ge=1, le=500, description="Page size.")]
MAX_OFFSET = 2**53
"""Largest accepted offset: databases take 64-bit offsets, JSON clients exact integers below 2**53."""
Offset = Annotated[int, Query(ge=0, le=MAX_OFFSET, description="Items to skip.")]


def page(
    ctx: Context, model, tenant_id: str, limit: int, offset: int, out: Callable[[Any], Any], *filters,  # noqa: ANN001
    newest_first: bool = False,
) -> dict[str, Any]:
    """One page of a tenant's rows, oldest (or newest) first, with the total and the next offset."""
    with ctx.db.session() as s:
        q = select(model).where(model.tenant_id == tenant_id, *filters)
        total = s.scalar(select(func.count()).select_from(q.subquery()))
        order = (model.created_at.desc(), model.id.desc()) if newest_first else (model.created_at, model.id)
        rows = s.scalars(q.order_by(*order).limit(limit).offset(offset)).all()
        items = [out(r) for r in rows]
    return {"items": items, "total": total, "limit": limit, "offset": offset,
            "next_offset": offset + limit if offset + limit < total else None}
