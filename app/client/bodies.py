"""Request bodies, built and checked with the service's own request models (:mod:`app.schemas`).

A body that the service would refuse with 422 for its shape (an unknown key,
a missing flight range, a negative velocity) is refused here, before anything
is sent, with the problem the service would answer (:class:`InvalidRequest`,
a :class:`FictusError` with status 422 and the same ``field``; also a
``ValueError``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from pydantic import BaseModel, ValidationError

from app.client.errors import InvalidRequest


def checked_body(model: type[BaseModel], fields: Mapping[str, Any]) -> dict[str, Any]:
    """``fields`` validated by the server's request ``model``, as the JSON to send (unset defaults left out).

    Raises
    ------
    InvalidRequest
        The body the service would refuse: the same 422 problem, fields named
        the same way, raised before anything is sent.

    Examples
    --------
    >>> from app.schemas.models import ValidationCreate
    >>> checked_body(ValidationCreate, {"variation": {"k_theta": 16.45}})
    {'variation': {'k_theta': 16.45}}
    """
    try:
        return model.model_validate(dict(fields)).model_dump(mode="json", exclude_unset=True)
    except ValidationError as exc:
        # The service's own naming of the culprit (a model-level "name: problem" names its field).
        from app.api.problems import _error

        errors = [_error(e) for e in exc.errors()]
        raise InvalidRequest(errors) from None


def variation(v: Mapping[str, float] | None, name: str = "variation") -> dict[str, float]:
    if v is None:
        return {}
    if not isinstance(v, Mapping):
        raise ValueError(f"{name}: must be a mapping of parameter name to value")
    return {str(k): float(x) for k, x in v.items()}


def dof_ref(d: Any) -> dict[str, int]:
    """A DOF as the service's DofRef: a 0-based index, a (grid, component) pair, or a dict."""
    if isinstance(d, Mapping):
        return dict(d)
    if isinstance(d, (int, np.integer)) and not isinstance(d, bool):
        return {"dof": int(d)}
    if isinstance(d, Sequence) and len(d) == 2:
        return {"grid": int(d[0]), "component": int(d[1])}
    raise ValueError(f"mode_shape_dofs: {d!r} is neither a DOF index nor a (grid, component) pair")


def check_choice(value: str, allowed: Sequence[str], name: str = "format") -> str:
    if value not in allowed:
        raise ValueError(f"{name}: must be one of {', '.join(allowed)}, got {value!r}")
    return value


def matched(density: float, V_range: Sequence[float] | None = None, q_range: Sequence[float] | None = None,
            n_points: int | None = None) -> dict[str, Any]:
    """Matched flight conditions: fixed density, variable velocity (or q).

    Parameters
    ----------
    density : float
        ρ in the caller's mass/length³ units.
    V_range, q_range : (low, high), optional
        Exactly one of them.
    n_points : int, optional
        Initial grid size (crossings are refined, not read off the grid).

    Examples
    --------
    >>> matched(1.225, V_range=(1, 110))
    {'condition': 'matched', 'density': 1.225, 'V_range': [1.0, 110.0]}
    """
    if (V_range is None) == (q_range is None):
        raise ValueError("V_range: give exactly one of V_range or q_range")
    out: dict[str, Any] = {"condition": "matched", "density": float(density)}
    if V_range is not None:
        out["V_range"] = [float(v) for v in V_range]
    else:
        out["q_range"] = [float(v) for v in q_range]
    if n_points is not None:
        out["n_points"] = int(n_points)
    return out


def nonmatched(velocity: float, q_range: Sequence[float], n_points: int | None = None) -> dict[str, Any]:
    """Non-matched flight conditions: fixed velocity, variable q (the paper's root loci).

    Examples
    --------
    >>> nonmatched(30.0, (0, 2000))
    {'condition': 'nonmatched', 'velocity': 30.0, 'q_range': [0.0, 2000.0]}
    """
    out: dict[str, Any] = {"condition": "nonmatched", "velocity": float(velocity), "q_range": [float(v) for v in q_range]}
    if n_points is not None:
        out["n_points"] = int(n_points)
    return out
