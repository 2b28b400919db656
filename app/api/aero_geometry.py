"""/v1/aero-geometry: lifting-surface geometry datasets (doublet-lattice GAFs computed at build)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, Response

from app.api.deps import JSON_BODY, get_ctx, get_principal
from app.api.openapi_docs import content
from app.api.uploads import stored
from app.schemas.aero_geometry import AeroGeometryCreate
from app.schemas.responses import AeroGeometryOut, AeroGeometryUploaded
from app.services import aero_geometry as svc
from app.services.context import Context
from app.services.tenants import Principal

router = APIRouter(prefix="/v1", tags=["aero"])


@router.post("/aero-geometry", status_code=201, response_model=AeroGeometryUploaded, dependencies=JSON_BODY,
             summary="Upload lifting-surface panels, flow and spline (DLM at build)",
             responses=content(AeroGeometryUploaded, description="The same geometry was already stored: the existing one."))
def create_geometry(
    spec: AeroGeometryCreate,
    response: Response,
    principal: Principal = Depends(get_principal),
    ctx: Context = Depends(get_ctx),
) -> dict[str, Any]:
    row, created = svc.store_geometry(ctx, principal.tenant_id, spec)
    response.headers["Location"] = f"/v1/aero-geometry/{row.id}"
    return stored(response, created, svc.geometry_out(row, created))


@router.get("/aero-geometry/{geometry_id}", response_model=AeroGeometryOut, summary="Show an aero geometry dataset")
def get_geometry(geometry_id: str, principal: Principal = Depends(get_principal),
                 ctx: Context = Depends(get_ctx)) -> dict[str, Any]:
    return svc.geometry_out(svc.get_geometry(ctx, principal.tenant_id, geometry_id))
