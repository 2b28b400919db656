"""DOF references resolved to 0-based indices on a structure (or on a modal basis's rows).

A reference is either a plain index (``dof``) or a NASTRAN-style (grid, component)
pair looked up in the labels uploaded with the structure. Model definitions,
control systems and per-variation queries all resolve their references here.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from app.errors import InvalidInput
from app.schemas.models import DofRef


def resolve_dof(ref: DofRef, n: int, labels: np.ndarray | None, field: str) -> int:
    """Map a DOF reference to a 0-based index, refusing anything out of range."""
    if ref.dof is not None:
        if ref.dof >= n:
            raise InvalidInput(f"DOF {ref.dof} out of range: the structure has {n} DOFs (0..{n - 1})", field=field)
        return int(ref.dof)
    if labels is None:
        raise InvalidInput("grid/component references need DOF labels uploaded with the structure", field=field)
    hit = np.nonzero((labels[:, 0] == ref.grid) & (labels[:, 1] == ref.component))[0]
    if hit.size == 0:
        raise InvalidInput(f"no DOF labelled grid {ref.grid} component {ref.component}", field=field)
    return int(hit[0])


def resolve_dofs(refs: Sequence[DofRef], n: int, labels: np.ndarray | None, field: str) -> list[int]:
    """:func:`resolve_dof` of every reference; an error names ``field[i]``."""
    return [resolve_dof(r, n, labels, f"{field}[{i}]") for i, r in enumerate(refs)]
