"""Response documentation shared by the routers: media types with their schemas, and schema names.

``content(...)`` builds a route's ``responses`` entry for an answer that comes
as JSON (described by a pydantic model from :mod:`app.schemas.responses`) or
as a file (CSV, SVG, PNG, .npz); ``rename_schemas`` gives FastAPI's generated
multipart body schemas (``Body_upload_aero_v1_aero_post``) the names a client
generator should see.
"""

from __future__ import annotations

import json
from typing import Any

from pydantic import BaseModel

FILE_SCHEMAS: dict[str, dict[str, Any]] = {
    "text/csv": {"type": "string", "description": "CSV with a header row; units in the column names."},
    "image/svg+xml": {"type": "string", "description": "An SVG document."},
    "image/png": {"type": "string", "format": "binary", "description": "A PNG image."},
    "application/x-npz": {"type": "string", "format": "binary",
                          "description": "A NumPy .npz archive (load with allow_pickle=False)."},
    "text/plain": {"type": "string"},
}


def content(model: type[BaseModel] | None, *media: str, description: str | None = None,
            status: int = 200) -> dict[int, dict[str, Any]]:
    """``responses`` for a route answering ``model`` as JSON and/or the file types ``media``.

    Examples
    --------
    >>> sorted(content(None, "image/png")[200]["content"])
    ['image/png']
    """
    entry: dict[str, Any] = {"content": {m: {"schema": dict(FILE_SCHEMAS[m])} for m in media}}
    if model is not None:
        entry["model"] = model
    if description:
        entry["description"] = description
    return {status: entry}


BODY_NAMES = {
    "upload_structure": "StructureUpload",
    "upload_matrix": "MatrixUpload",
    "upload_aero": "AeroUpload",
    "upload_modal_basis": "ModalBasisUpload",
}
"""Route function name → name of its multipart form schema."""


def rename_schemas(schema: dict[str, Any]) -> dict[str, Any]:
    """Rename FastAPI's ``Body_<function>_<path>_<method>`` schemas after :data:`BODY_NAMES`, in place.

    Examples
    --------
    >>> doc = {"components": {"schemas": {"Body_upload_aero_v1_aero_post": {"title": "Body_upload_aero_v1_aero_post"}}},
    ...        "paths": {"/v1/aero": {"post": {"requestBody": {"content": {"multipart/form-data": {"schema": {
    ...            "$ref": "#/components/schemas/Body_upload_aero_v1_aero_post"}}}}}}}}
    >>> rename_schemas(doc)["components"]["schemas"]["AeroUpload"]["title"]
    'AeroUpload'
    """
    components = schema.get("components", {}).get("schemas", {})
    renames = {}
    for old in list(components):
        if not old.startswith("Body_"):
            continue
        new = next((n for f, n in BODY_NAMES.items() if old.startswith(f"Body_{f}_")), None)
        if new is None:
            raise ValueError(f"no schema name for the generated body {old}: add its route to BODY_NAMES")
        body = components.pop(old)
        body["title"] = new
        components[new] = body
        renames[f'"#/components/schemas/{old}"'] = f'"#/components/schemas/{new}"'
    if not renames:
        return schema
    text = json.dumps(schema.get("paths", {}))
    for old, new in renames.items():
        text = text.replace(old, new)
    schema["paths"] = json.loads(text)
    return schema
