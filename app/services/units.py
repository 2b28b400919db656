"""The units a model's uploads declared (structure or modal basis, then the aero dataset), for answers and plot axes.

The service never guesses units: a quantity nobody declared is left out.
"""

from __future__ import annotations

from typing import Any

from app.services.cache import LRUCache
from app.services.context import Context
from app.services.queries import CachedModel

_units = LRUCache(256)
"""Units of a model's uploads per (tenant, model, build version): plot axes echo them."""


def model_units(ctx: Context, tenant_id: str, model_id: str, entry: CachedModel) -> dict[str, Any]:
    """The units recorded on upload (structure or modal basis, then the aero dataset), with the
    plot quantities derived from them: ``dynamic_pressure``, ``velocity``, ``density``, ``length``, ``time``;
    ``parameters`` maps each variation name to the units of its definition.

    A quantity nobody declared is left out (axes then carry no unit rather
    than a guessed one).
    """
    key = (tenant_id, model_id, entry.build_version)
    hit = _units.get(key)
    if hit is not None:
        return hit
    from app.db.models import AeroDataset, ModalBasis, Model, Structure

    units: dict[str, Any] = {}
    with ctx.db.session() as s:
        row = s.get(Model, model_id)
        defn = (row.definition or {}) if row is not None else {}
        sources = [(Structure, defn.get("structure_id")), (ModalBasis, defn.get("modal_basis_id")),
                   (AeroDataset, (defn.get("aero") or {}).get("dataset_id"))]
        for table, ident in sources:
            upload = s.get(table, ident) if ident else None
            if upload is not None and upload.tenant_id == tenant_id:
                units.update({k: str(v) for k, v in (upload.units or {}).items() if isinstance(v, str) and v})
    length, time, mass, force = (units.get(k) for k in ("length", "time", "mass", "force"))
    derived = {"velocity": f"{length}/{time}" if length and time else None,
               "density": f"{mass}/{length}³" if mass and length else None,
               "dynamic_pressure": f"{force}/{length}²" if force and length else None}
    for k, v in derived.items():
        if v and k not in units:
            units[k] = v
    units["parameters"] = {v["name"]: v["units"] for v in defn.get("variations") or []
                           if v.get("name") and v.get("units")}
    _units.put(key, units)
    return units
