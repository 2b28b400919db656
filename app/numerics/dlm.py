"""Doublet-lattice aerodynamics of lifting surfaces (box lattice and AICs).

The kernel is DLR's PanelAero (:mod:`panelaero.VLM` for the steady part,
:mod:`panelaero.DLM` for the oscillatory increment, validated by its authors
against MSC Nastran AICs).  This module builds the box lattice from
CAERO1-like panels, calls the kernel with the project's conventions and does
the xz-symmetry reduction itself.

Conventions
-----------
* Axes: x aft (streamwise), y to the right (spanwise), z up.  Lengths in the
  caller's unit.
* Reduced frequency ``k = omega b / V`` with ``b`` the reference semichord
  (the paper's definition, as everywhere in the project).  PanelAero's
  frequency parameter is ``omega / V`` in 1/length, so the kernel receives
  ``k / b``.
* The pressure AIC ``Qjj(ik)`` maps the normalwash at the boxes' 3/4-chord
  points to the lifting pressure coefficient ``dcp = cp_lower - cp_upper``
  (positive lift, acting along +z at the 1/4-chord point)::

      dcp = Qjj w,   w = -(dz/dx + i (k / b) z)          (z up, at 3/4 chord)
      Qjj = -(A_vlm + A_dlm(k / b))^-1

  ``A_vlm`` is the steady vortex-lattice normalwash matrix and ``A_dlm`` the
  oscillatory increment of the doublet lattice (zero at ``k = 0``), as in
  PanelAero's ``calc_Qjj``.
* The force on box ``j`` is ``q * dcp_j * area_j`` along +z.

Symmetry about the xz plane
---------------------------
PanelAero's own ``xz_symmetry`` option mirrors the boxes with the normal
flipped to -z; its VLM handles that, its DLM does not (the image wing's
oscillatory increment gets the wrong sign).  Here the image boxes are built
explicitly, ordered left to right so that their normal stays +z, and the
normalwash matrix of the full configuration is reduced: with the image's
doublet strengths ``p_L = s p_R`` (``s = +1`` symmetric, ``-1``
antisymmetric motion), ``w_R = (A_RR + s A_RL) p_R`` and
``Qjj = -(A_RR + s A_RL)^-1`` on the half model.

Mach number: subsonic only (``0 <= Ma < 1``); the DLM does not apply at or
above Mach 1.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "ControlSurface",
    "Lattice",
    "Panel",
    "SYMMETRIES",
    "build_lattice",
    "control_deflection",
    "modal_gaf",
    "spline_gaf",
    "normalwash_matrix",
    "pressure_aic",
    "rigid_lift",
]

SYMMETRIES = ("none", "symmetric", "antisymmetric")

MAX_DIVISIONS = 200
"""Largest number of boxes along one edge of a panel (spanwise or chordwise)."""


@dataclass(frozen=True)
class ControlSurface:
    """A group of boxes that rotates rigidly about a hinge line.

    Parameters
    ----------
    name : str
        Label of the control column.
    boxes : tuple of int
        Global box indices (in :class:`Lattice` order) that rotate.
    hinge : ((3,), (3,)) array_like
        Two points on the hinge line, inboard first.  A positive deflection
        is a right-handed rotation about the direction from the first point
        to the second; with the hinge along +y that is trailing edge DOWN
        (the sign of Theodorsen's flap angle).
    """

    name: str
    boxes: tuple[int, ...]
    hinge: tuple[tuple[float, float, float], tuple[float, float, float]]


@dataclass(frozen=True)
class Panel:
    """A CAERO1-like trapezoidal lifting-surface panel.

    Parameters
    ----------
    p1 : (3,) array_like
        Leading-edge root (inboard) point.
    chord_root : float
        Streamwise root chord (along +x from ``p1``), > 0.
    p4 : (3,) array_like
        Leading-edge tip (outboard) point.
    chord_tip : float
        Streamwise tip chord (along +x from ``p4``), >= 0.
    n_span, n_chord : int, optional
        Equal divisions spanwise and chordwise (ignored for the direction
        that has an explicit division list).
    span_divisions, chord_divisions : sequence of float, optional
        Explicit box edges as fractions ``0 = s_0 < s_1 < ... < s_n = 1`` of
        the span and of the local chord (like CAERO1's LSPAN/LCHORD lists).
    """

    p1: tuple[float, float, float]
    chord_root: float
    p4: tuple[float, float, float]
    chord_tip: float
    n_span: int = 1
    n_chord: int = 1
    span_divisions: tuple[float, ...] | None = None
    chord_divisions: tuple[float, ...] | None = None

    def divisions(self) -> tuple[np.ndarray, np.ndarray]:
        """Spanwise and chordwise box edges as fractions in ``[0, 1]``."""
        return (_fractions(self.span_divisions, self.n_span, "span"),
                _fractions(self.chord_divisions, self.n_chord, "chord"))


def _fractions(explicit, n: int, name: str) -> np.ndarray:
    if explicit is not None:
        s = np.asarray(explicit, dtype=float)
        if s.ndim != 1 or s.size < 2:
            raise ValueError(f"{name}_divisions: need at least two edges (0 and 1)")
        if not np.all(np.isfinite(s)) or abs(s[0]) > 1e-12 or abs(s[-1] - 1.0) > 1e-12:
            raise ValueError(f"{name}_divisions: must start at 0 and end at 1")
        if np.any(np.diff(s) <= 0.0):
            raise ValueError(f"{name}_divisions: must be strictly increasing")
        if s.size - 1 > MAX_DIVISIONS:
            raise ValueError(f"{name}_divisions: at most {MAX_DIVISIONS} boxes, got {s.size - 1}")
        return s
    if int(n) != n or n < 1:
        raise ValueError(f"n_{name}: need an integer >= 1, got {n}")
    if n > MAX_DIVISIONS:
        raise ValueError(f"n_{name}: at most {MAX_DIVISIONS} boxes, got {n}")
    return np.linspace(0.0, 1.0, int(n) + 1)


@dataclass
class Lattice:
    """Boxes of one or more panels, with the points the kernel needs.

    Attributes
    ----------
    corners : ndarray (n, 4, 3)
        Box corners in the CAERO1 order: 1 leading-edge inboard, 2
        trailing-edge inboard, 3 trailing-edge outboard, 4 leading-edge
        outboard.
    panel : ndarray of int (n,)
        Panel index of each box.
    controls : list of ControlSurface
    """

    corners: np.ndarray
    panel: np.ndarray
    controls: list[ControlSurface] = field(default_factory=list)

    @property
    def n(self) -> int:
        return int(self.corners.shape[0])

    def _edge(self, frac: float, a: int, b: int) -> np.ndarray:
        return (1.0 - frac) * self.corners[:, a] + frac * self.corners[:, b]

    @property
    def doublet_points(self) -> np.ndarray:
        """1/4-chord points at mid span (n, 3): where the box force acts."""
        return 0.5 * (self._edge(0.25, 0, 1) + self._edge(0.25, 3, 2))

    @property
    def downwash_points(self) -> np.ndarray:
        """3/4-chord points at mid span (n, 3): the normalwash collocation points."""
        return 0.5 * (self._edge(0.75, 0, 1) + self._edge(0.75, 3, 2))

    @property
    def normals(self) -> np.ndarray:
        c = self.corners
        nrm = np.cross(c[:, 2] - c[:, 0], c[:, 3] - c[:, 1])
        return nrm / np.linalg.norm(nrm, axis=1, keepdims=True)

    @property
    def areas(self) -> np.ndarray:
        c = self.corners
        return 0.5 * np.linalg.norm(np.cross(c[:, 2] - c[:, 0], c[:, 3] - c[:, 1]), axis=1)

    @property
    def chords(self) -> np.ndarray:
        """Streamwise box chord at mid span (n,)."""
        le = 0.5 * (self.corners[:, 0] + self.corners[:, 3])
        te = 0.5 * (self.corners[:, 1] + self.corners[:, 2])
        return te[:, 0] - le[:, 0]

    def mirrored(self) -> Lattice:
        """Image about the xz plane, boxes ordered left to right (normal stays +z)."""
        c = self.corners.copy()
        c[:, :, 1] *= -1.0
        return Lattice(c[:, [3, 2, 1, 0]], self.panel.copy(), [])

    def aerogrid(self) -> dict:
        """The box description PanelAero's VLM and DLM read."""
        c = self.corners
        P1 = self._edge(0.25, 0, 1)
        P3 = self._edge(0.25, 3, 2)
        ql = 0.5 * (P1 + P3)
        return {
            "offset_j": self.downwash_points,
            "offset_k": ql,
            "offset_l": ql.copy(),
            "offset_P1": P1,
            "offset_P3": P3,
            "N": self.normals,
            "A": self.areas,
            "l": self.chords,
            "n": self.n,
            "corners": c,
        }


def _point(p, name: str) -> np.ndarray:
    arr = np.asarray(p, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: need three finite coordinates")
    return arr


def build_lattice(panels, controls=()) -> Lattice:
    """Boxes of CAERO1-like panels, panel by panel, chordwise fastest.

    Parameters
    ----------
    panels : sequence of Panel
    controls : sequence of ControlSurface, optional
        Box indices refer to the order of the returned lattice: panel ``p``'s
        boxes follow those of panels ``0..p-1``; within a panel, box
        ``i_span * n_chord + i_chord``.

    Returns
    -------
    Lattice

    Raises
    ------
    ValueError
        Naming the offending panel for a non-positive chord, a degenerate
        (zero-area) or crossed panel, or a box outside the lattice.

    Examples
    --------
    >>> lat = build_lattice([Panel((0, 0, 0), 1.0, (0, 2, 0), 1.0, n_span=2, n_chord=3)])
    >>> lat.n, float(lat.areas.sum())
    (6, 2.0)
    """
    panels = list(panels)
    if not panels:
        raise ValueError("panels: at least one panel is needed")
    blocks, owner = [], []
    for ip, pan in enumerate(panels):
        name = f"panels[{ip}]"
        p1, p4 = _point(pan.p1, f"{name}.p1"), _point(pan.p4, f"{name}.p4")
        cr, ct = float(pan.chord_root), float(pan.chord_tip)
        if not np.isfinite(cr) or cr <= 0.0:
            raise ValueError(f"{name}.chord_root: must be > 0, got {cr}")
        if not np.isfinite(ct) or ct < 0.0:
            raise ValueError(f"{name}.chord_tip: must be >= 0, got {ct}")
        if np.hypot(p4[1] - p1[1], p4[2] - p1[2]) <= 1e-12 * max(cr, 1.0):
            raise ValueError(f"{name}: zero span (p1 and p4 coincide in the yz plane)")
        if p4[1] - p1[1] < 0.0:
            raise ValueError(f"{name}: p4 must be outboard of p1 (y increasing), so that the normal is +z")
        try:
            s, c = pan.divisions()
        except ValueError as exc:
            raise ValueError(f"{name}.{exc}") from None
        le = p1[None, :] + s[:, None] * (p4 - p1)[None, :]
        ch = cr + s * (ct - cr)
        # Node (i, j): span station i, chord fraction j.
        nodes = le[:, None, :] + (c[None, :, None] * ch[:, None, None]) * np.array([1.0, 0.0, 0.0])
        corners = np.stack([nodes[:-1, :-1], nodes[:-1, 1:], nodes[1:, 1:], nodes[1:, :-1]], axis=2)
        corners = corners.reshape(-1, 4, 3)
        lat = Lattice(corners, np.zeros(corners.shape[0], dtype=int))
        a = lat.areas
        if np.any(a <= 1e-14 * max(cr, ct) ** 2):
            raise ValueError(f"{name}: a box has zero area (chord_tip = 0 needs chord divisions that leave area)")
        if np.any(lat.normals[:, 2] < 0.0) or np.any(lat.chords <= 0.0):
            raise ValueError(f"{name}: crossed or flipped corners (the panel must not face -z)")
        blocks.append(corners)
        owner.append(np.full(corners.shape[0], ip, dtype=int))
    corners = np.concatenate(blocks)
    n = corners.shape[0]
    checked = []
    for ic, cs in enumerate(controls):
        boxes = tuple(int(b) for b in cs.boxes)
        if not boxes:
            raise ValueError(f"controls[{ic}].boxes: at least one box")
        if min(boxes) < 0 or max(boxes) >= n:
            raise ValueError(f"controls[{ic}].boxes: indices must lie in 0..{n - 1}")
        if len(set(boxes)) != len(boxes):
            raise ValueError(f"controls[{ic}].boxes: a box is listed twice")
        h0, h1 = _point(cs.hinge[0], f"controls[{ic}].hinge[0]"), _point(cs.hinge[1], f"controls[{ic}].hinge[1]")
        if np.linalg.norm(h1 - h0) <= 0.0:
            raise ValueError(f"controls[{ic}].hinge: the two points coincide")
        checked.append(ControlSurface(cs.name, boxes, (tuple(h0), tuple(h1))))
    return Lattice(corners, np.concatenate(owner), checked)


def control_deflection(lattice: Lattice, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Box motion for a unit (1 rad) rotation of control surface ``index``.

    Returns
    -------
    z_k : ndarray (n,)
        Displacement (+z) at the 1/4-chord points.
    z_j : ndarray (n,)
        Displacement (+z) at the 3/4-chord points.
    dzdx_j : ndarray (n,)
        Streamwise slope at the 3/4-chord points.

    Boxes outside the group do not move.
    """
    cs = lattice.controls[index]
    h0, h1 = np.asarray(cs.hinge[0]), np.asarray(cs.hinge[1])
    u = (h1 - h0) / np.linalg.norm(h1 - h0)
    idx = np.asarray(cs.boxes, dtype=int)
    z_k, z_j, dz = (np.zeros(lattice.n) for _ in range(3))
    # (u x r)_z with r the offset from the hinge: the rigid rotation's z motion.
    for out, pts in ((z_k, lattice.doublet_points), (z_j, lattice.downwash_points)):
        r = pts[idx] - h0
        out[idx] = u[0] * r[:, 1] - u[1] * r[:, 0]
    dz[idx] = -u[1]
    return z_k, z_j, dz


def _check_mach(mach: float) -> float:
    m = float(mach)
    if not np.isfinite(m) or m < 0.0 or m >= 1.0:
        raise ValueError(f"mach: the doublet lattice is subsonic, need 0 <= Ma < 1, got {mach}")
    return m


def _steady_normalwash(grid: dict, mach: float) -> np.ndarray:
    from panelaero import VLM

    # VLM.calc_Ajj divides the x coordinates by beta in place: give it a copy.
    A, _ = VLM.calc_Ajj(aerogrid=copy.deepcopy(grid), Ma=mach)
    return A


def _oscillatory_normalwash(grid: dict, mach: float, k_per_length: float) -> np.ndarray:
    from panelaero import DLM

    if k_per_length == 0.0:
        return np.zeros((grid["n"], grid["n"]), dtype=complex)
    # The kernel's removable singularities raise floating-point warnings by design.
    with np.errstate(all="ignore"):
        return DLM.calc_Ajj(aerogrid=copy.deepcopy(grid), Ma=mach, k=float(k_per_length), method="parabolic")


def normalwash_matrix(lattice: Lattice, mach: float, k_per_length: float) -> np.ndarray:
    """``A_vlm + A_dlm``: normalwash at the 3/4-chord points per unit ``dcp``.

    Parameters
    ----------
    lattice : Lattice
    mach : float
        Subsonic Mach number.
    k_per_length : float
        ``omega / V`` (1/length), i.e. the project's ``k / b``.

    Returns
    -------
    ndarray complex (n, n)
    """
    mach = _check_mach(mach)
    grid = lattice.aerogrid()
    A = _steady_normalwash(grid, mach) + _oscillatory_normalwash(grid, mach, k_per_length)
    if not np.all(np.isfinite(A)):
        raise ValueError("lattice: the normalwash matrix is not finite (boxes overlap or coincide)")
    return A


def pressure_aic(lattice: Lattice, mach: float, k, b: float, symmetry: str = "none") -> np.ndarray:
    """Pressure AICs ``Qjj(ik)`` of the lattice for every reduced frequency.

    Parameters
    ----------
    lattice : Lattice
        The modelled boxes; for ``symmetry != "none"`` the right half
        (``y >= 0``), whose image about the xz plane is added here.
    mach : float
        Subsonic Mach number.
    k : array_like (n_k,)
        Reduced frequencies ``omega b / V``, >= 0.
    b : float
        Reference semichord defining ``k`` (length).
    symmetry : {"none", "symmetric", "antisymmetric"}
        Motion of the image half; see the module docstring.

    Returns
    -------
    ndarray complex (n_k, n, n)
        ``dcp = Qjj w`` with ``w = -(dz/dx + i (k/b) z)`` at the 3/4-chord points.

    Examples
    --------
    >>> lat = build_lattice([Panel((0, 0, 0), 1.0, (0, 4, 0), 1.0, n_span=4, n_chord=2)])
    >>> pressure_aic(lat, 0.0, [0.0, 0.5], 0.5).shape
    (2, 8, 8)
    """
    kk = np.atleast_1d(np.asarray(k, dtype=float))
    if kk.ndim != 1 or not np.all(np.isfinite(kk)) or np.any(kk < 0.0):
        raise ValueError("k: need a 1-D array of finite reduced frequencies >= 0")
    b = float(b)
    if not np.isfinite(b) or b <= 0.0:
        raise ValueError(f"b: reference semichord must be > 0, got {b}")
    if symmetry not in SYMMETRIES:
        raise ValueError(f"symmetry: one of {list(SYMMETRIES)}, got {symmetry!r}")
    _check_mach(mach)
    n = lattice.n
    if symmetry != "none":
        if np.any(lattice.corners[:, :, 1] < -1e-9 * np.abs(lattice.corners).max()):
            raise ValueError("symmetry: a half model must lie in y >= 0")
        full = Lattice(np.concatenate([lattice.corners, lattice.mirrored().corners]),
                       np.concatenate([lattice.panel, lattice.panel]))
        s = 1.0 if symmetry == "symmetric" else -1.0
    grid = (lattice if symmetry == "none" else full).aerogrid()
    A0 = _steady_normalwash(grid, mach)
    out = np.empty((kk.size, n, n), dtype=complex)
    for i, ki in enumerate(kk):
        A = A0 + _oscillatory_normalwash(grid, mach, ki / b)
        if not np.all(np.isfinite(A)):
            raise ValueError("lattice: the normalwash matrix is not finite (boxes overlap or coincide)")
        if symmetry != "none":
            A = A[:n, :n] + s * A[:n, n:]
        out[i] = -np.linalg.inv(A)
    return out


def rigid_lift(lattice: Lattice, Qjj: np.ndarray, k, b: float, x_ref: float, boxes=None) -> np.ndarray:
    """Lift and pitching moment over ``q`` for rigid heave and pitch.

    A convenience for checks against closed forms: the rigid lattice plunges
    (``z = -h``, h DOWN) or pitches nose-up by ``alpha`` about ``x = x_ref``
    (``z = -alpha (x - x_ref)``).  ``boxes`` (indices) restricts the sums to
    part of the lattice, e.g. one spanwise strip, while the whole lattice
    moves.

    Returns
    -------
    ndarray complex (n_k, 2, 2)
        ``[[L_h, L_a], [M_h, M_a]] / q`` with lift L up (force), moment M
        nose-up about ``x_ref`` (force x length), per unit h and alpha.
    """
    kk = np.atleast_1d(np.asarray(k, dtype=float))
    xk = lattice.doublet_points[:, 0]
    xj = lattice.downwash_points[:, 0]
    S = lattice.areas
    sel = np.arange(lattice.n) if boxes is None else np.asarray(boxes, dtype=int)
    out = np.empty((kk.size, 2, 2), dtype=complex)
    for i, ki in enumerate(kk):
        # w = -(dz/dx + i k/b z): heave z = -1, pitch z = -(x - x_ref), dz/dx = -1.
        w_h = 1j * ki / b * np.ones(lattice.n)
        w_a = 1.0 + 1j * ki / b * (xj - x_ref)
        for c, w in enumerate((w_h, w_a)):
            f = (S * (Qjj[i] @ w))[sel]
            out[i, 0, c] = f.sum()
            out[i, 1, c] = -(f * (xk[sel] - x_ref)).sum()
    return out


def modal_gaf(lattice: Lattice, Qjj: np.ndarray, k, b: float, z_k, z_j, dzdx_j, *, controls: bool = True) -> np.ndarray:
    """Generalized aerodynamic forces of the boxes' pressure on given shapes.

    Internal (Eq. 14, aerodynamics on the left-hand side) sign, the sign of
    the project's GAF tables: with the shapes ``phi`` splined to the boxes
    (``z_k = G_k phi`` at the 1/4-chord points, ``z_j = G_j phi`` and
    ``dzdx_j = G_x phi`` at the 3/4-chord points, z up)::

        Q(ik) = (G_k phi)^T S Qjj(ik) (G_x phi + i (k / b) G_j phi)

    with ``S = diag(box areas)``.  This is minus the applied-load (NASTRAN
    QHH) form, since ``dcp = Qjj w`` with ``w = -(dz/dx + i (k/b) z)`` is the
    load on the right-hand side.  On the basic modes ``phi_b`` it is the
    paper's ``Q_bb(ik)`` (Eq. 12 with the physical table never formed).

    Parameters
    ----------
    lattice : Lattice
    Qjj : ndarray complex (n_k, n, n)
        From :func:`pressure_aic` at the same ``k`` and ``b``.
    k : array_like (n_k,)
        Reduced frequencies ``omega b / V``.
    b : float
        Reference semichord (length).
    z_k, z_j, dzdx_j : array_like (n, n_m)
        The shapes at the boxes (length per unit generalized coordinate,
        and slope per unit coordinate).
    controls : bool, optional
        Append one column per control surface of the lattice: a unit
        rotation (rad) about its hinge line (``Q_bc``).

    Returns
    -------
    ndarray complex (n_k, n_m, n_m + n_c)
        Units: force / q per unit coordinate (length^2 per length for a
        translation, length^2 per rad for a rotation).
    """
    kk = np.atleast_1d(np.asarray(k, dtype=float))
    Qjj = np.asarray(Qjj)
    n = lattice.n
    if Qjj.shape != (kk.size, n, n):
        raise ValueError(f"Qjj: need shape ({kk.size}, {n}, {n}), got {Qjj.shape}")
    Pk, Pj, Px = (np.asarray(a, dtype=float) for a in (z_k, z_j, dzdx_j))
    if Pk.ndim != 2 or Pk.shape[0] != n or Pj.shape != Pk.shape or Px.shape != Pk.shape:
        raise ValueError(f"z_k, z_j, dzdx_j: need three ({n}, n_m) arrays of the same shape")
    n_m = Pk.shape[1]
    if controls and lattice.controls:
        cols = [control_deflection(lattice, c) for c in range(len(lattice.controls))]
        Cj = np.column_stack([c[1] for c in cols])
        Cx = np.column_stack([c[2] for c in cols])
        Pj_all, Px_all = np.hstack([Pj, Cj]), np.hstack([Px, Cx])
    else:
        Pj_all, Px_all = Pj, Px
    Fk = (lattice.areas[:, None] * Pk).T  # (n_m, n): virtual work of the box forces
    out = np.empty((kk.size, n_m, Pj_all.shape[1]), dtype=complex)
    for i, ki in enumerate(kk):
        out[i] = Fk @ (Qjj[i] @ (Px_all + 1j * (ki / b) * Pj_all))
    return out


def spline_gaf(lattice: Lattice, Qjj: np.ndarray, k, b: float, spline, phi, *, controls: bool = True) -> np.ndarray:
    """:func:`modal_gaf` of shapes given on the spline's structural DOFs.

    Parameters
    ----------
    spline : app.numerics.splines.SplineMatrices
        ``G_k, G_j, G_x`` (n_box, n_s).
    phi : array_like (n_s, n_m)
        The shapes at the spline's DOFs, e.g. the rows of the basic modes
        ``phi_b`` (Eq. 10) there; the identity gives the physical-DOF table.

    Returns
    -------
    ndarray complex (n_k, n_m, n_m + n_c)
        ``Q_bb(ik)`` and, per control surface, ``Q_bc(ik)`` in the internal
        Eq. 14 sign (see :func:`modal_gaf`).
    """
    phi = np.asarray(phi, dtype=float)
    if phi.ndim != 2 or phi.shape[0] != spline.G_k.shape[1]:
        raise ValueError(f"phi: need ({spline.G_k.shape[1]}, n_m) rows at the spline's DOFs, got {phi.shape}")
    return modal_gaf(lattice, Qjj, k, b, spline.G_k @ phi, spline.G_j @ phi, spline.G_x @ phi, controls=controls)
