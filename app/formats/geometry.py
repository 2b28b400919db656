"""Reader of structural grid coordinates: grid id -> (x, y, z).

Accepted text (UTF-8):

* JSON, a list of ``[grid, x, y, z]`` rows, or an object ``{"grid": [x, y, z], ...}``;
* CSV lines ``grid,x,y,z`` (``;`` also separates; an optional header line).

Coordinates are in the structure's length unit, in the frame of the
aerodynamic panels (x aft, y right, z up).  Errors are :class:`FormatError`
on the field ``coordinates``.
"""

from __future__ import annotations

import json

import numpy as np

from app.formats.errors import FormatError

__all__ = ["read_coordinates"]

FIELD = "coordinates"


def _rows_from_text(text: str) -> list:
    if text.startswith("[") or text.startswith("{"):
        try:
            val = json.loads(text)
        except json.JSONDecodeError as exc:
            raise FormatError(FIELD, f"not valid JSON: {exc.msg}") from None
        if isinstance(val, dict):
            return [[g, *xyz] if isinstance(xyz, list) else [g, xyz] for g, xyz in val.items()]
        if not isinstance(val, list):
            raise FormatError(FIELD, "JSON must be a list of [grid, x, y, z] rows or an object grid -> [x, y, z]")
        return val
    rows = [line.replace(";", ",").split(",") for line in text.splitlines() if line.strip()]
    if rows and not rows[0][0].strip().lstrip("-").isdigit():
        rows = rows[1:]
    return rows


def read_coordinates(raw: bytes, *, max_rows: int) -> tuple[np.ndarray, np.ndarray]:
    """Parse grid coordinates.

    Parameters
    ----------
    raw : bytes
        The uploaded text.
    max_rows : int
        Largest accepted number of grids.

    Returns
    -------
    grid_ids : ndarray of int64 (n,)
        Distinct grid ids, in the order given.
    xyz : ndarray of float (n, 3)

    Raises
    ------
    FormatError
        On undecodable text, a row that is not ``grid, x, y, z``, a
        non-integer grid id, non-finite coordinates, repeated grids, or more
        than ``max_rows`` rows.

    Examples
    --------
    >>> ids, xyz = read_coordinates(b"101,0,0.5,0\\n102,0,1.0,0", max_rows=10)
    >>> ids.tolist(), xyz[1].tolist()
    ([101, 102], [0.0, 1.0, 0.0])
    """
    try:
        text = raw.decode("utf-8").strip()
    except UnicodeDecodeError:
        raise FormatError(FIELD, "must be UTF-8 text (JSON or CSV)") from None
    if not text:
        raise FormatError(FIELD, "is empty")
    rows = _rows_from_text(text)
    if len(rows) > max_rows:
        raise FormatError(FIELD, f"{len(rows)} grids exceed the limit of {max_rows}")
    ids, xyz = [], []
    for i, row in enumerate(rows):
        if not isinstance(row, (list, tuple)) or len(row) != 4:
            raise FormatError(f"{FIELD}[{i}]", "each row must be grid, x, y, z")
        try:
            g = float(row[0])
            p = [float(v) for v in row[1:]]
        except (TypeError, ValueError):
            raise FormatError(f"{FIELD}[{i}]", "grid and coordinates must be numbers") from None
        if not g.is_integer():
            raise FormatError(f"{FIELD}[{i}]", f"grid id must be an integer, got {row[0]!r}")
        if not np.all(np.isfinite(p)):
            raise FormatError(f"{FIELD}[{i}]", "coordinates must be finite")
        ids.append(int(g))
        xyz.append(p)
    grid_ids = np.asarray(ids, dtype=np.int64)
    if np.unique(grid_ids).size != grid_ids.size:
        vals, counts = np.unique(grid_ids, return_counts=True)
        raise FormatError(FIELD, f"grid {int(vals[counts > 1][0])} is listed twice")
    return grid_ids, np.asarray(xyz, dtype=float).reshape(-1, 3)
