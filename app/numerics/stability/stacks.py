"""The Eq. 14 matrix stacks that the trackers and crossing locators evaluate.

``_Sweep``: one :class:`~app.numerics.statespace.AeroelasticSystem`; ``_Batch``: many
structural variations (Eqs. 16, 17, 21) sharing one Eq. 13 aerodynamic model.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from ..statespace import (
    AeroelasticSystem,
    _aero,
    _affine_dq,
    _affine_eq14,
    _affine_matrix,
    _assemble,
    _assemble_paired,
    _assemble_paired_dq,
    _positive_scalar,
    _structural,
)
from .branches import _identify, _identify_batch, _origin_roots
from .path import _dcoeffs, _flight_coeffs, _FlightPath


@dataclass
class _Sweep(_FlightPath):
    """Flight-condition law ``V(q)`` and the Eq. 14 stack for one system."""

    system: AeroelasticSystem
    V_fixed: float | None
    rho: float | None
    n_eig: int = field(default=0)
    #: Matched flight: Eq. 14's affine terms, formed on first use (:meth:`_affine`).
    _K: np.ndarray | None = field(default=None, init=False, repr=False, compare=False)
    method: ClassVar[str] = "state-space"

    @property
    def N(self) -> int:
        """Number of states of the tracked matrix."""
        return self.system.n_states

    def identify(self, q_ref: float, w: np.ndarray):
        """Branch names of the roots ``w`` at ``q_ref``: ``infos, order`` and the matched ``V = 0`` origin or None.

        ``order[j]`` is the column of ``w`` that starts branch ``j``; the
        origin (matched flight only) is in the column order of ``w``.
        """
        infos, order, is_lag = _identify(self, q_ref, w)
        origin = None
        if self.rho is not None:
            sys_ = self.system
            origin = np.zeros(w.size, complex)
            origin[~is_lag] = _origin_roots(sys_.GM, sys_.GB, sys_.GK, sys_.A2[:, :sys_.n], self.rho, sys_.b,
                                            w[~is_lag])
        return infos, order, origin

    def matrices(self, q) -> np.ndarray:
        q = np.atleast_1d(np.asarray(q, dtype=float))
        return self.system._stack(q, self.V(q), self.rho)

    def _affine(self) -> np.ndarray:
        """Matched flight: Eq. 14's affine terms (:func:`~app.numerics.statespace._affine_eq14`), formed once,
        for the crossing locators' trial points (the grid keeps :meth:`AeroelasticSystem._stack`, so the
        tracked loci, and the unresolved steps they report, are those of a plain assembly)."""
        if self._K is None:
            s, n = self.system, self.system.n
            self._K = _affine_eq14(s.GM, s.GB, s.GK, s.A0[:, :n], s.A1[:, :n], s.A2[:, :n], s.D, s.E[:, :n], s.R,
                                   0.5 * self.rho * s.b * s.b)
        return self._K

    def eigvals(self, q):
        A = self.matrices(q)
        self.n_eig += A.shape[0]
        return np.linalg.eigvals(A)

    def paired(self, idx, q):
        """Eq. 14 at ``q`` for crossing refinement (one structural case: ``idx`` unused)."""
        return self.matrices(q)

    def paired_d(self, idx, q):
        """Eq. 14 at ``q`` and its ``q``-derivative along the sweep (``idx`` unused)."""
        sys_ = self.system
        n = sys_.n
        q = np.atleast_1d(np.asarray(q, dtype=float))
        V = self.V(q)
        b = sys_.b
        if self.rho is not None:
            K = self._affine()
            c1, _c2, vb = _flight_coeffs(self.rho, b, q, V)
            d1, _d2, dv = _dcoeffs(self.rho, b, V)
            return _affine_matrix(K, q, c1, vb), _affine_dq(K, d1, dv)
        shp = (q.size, n, n)
        return _assemble_paired_dq(
            np.broadcast_to(sys_.GM, shp), np.broadcast_to(sys_.GB, shp), np.broadcast_to(sys_.GK, shp),
            sys_.A0[:, :n], sys_.A1[:, :n], sys_.A2[:, :n], sys_.D, sys_.E[:, :n], sys_.R,
            q, *_flight_coeffs(self.rho, b, q, V), *_dcoeffs(self.rho, b, V),
        )


def _sweep_from_args(system, condition, V, rho) -> _Sweep:
    if not isinstance(system, AeroelasticSystem):
        raise ValueError("system: must be an AeroelasticSystem")
    if condition == "nonmatched":
        if V is None:
            raise ValueError("V: the airspeed is required for condition='nonmatched'")
        Vf = float(V)
        if not np.isfinite(Vf) or Vf <= 0.0:
            raise ValueError(f"V: must be positive and finite, got {V}")
        return _Sweep(system, Vf, None)
    if condition == "matched":
        if rho is None:
            raise ValueError("rho: the density is required for condition='matched'")
        r = float(rho)
        if not np.isfinite(r) or r <= 0.0:
            raise ValueError(f"rho: must be positive and finite, got {rho}")
        return _Sweep(system, None, r)
    raise ValueError(f"condition: must be 'nonmatched' or 'matched', got {condition!r}")


@dataclass
class _Batch(_FlightPath):
    """Eq. 14 of ``N_var`` structural variations with shared aerodynamics."""

    GM: np.ndarray  # (N_var, n, n) generalized mass, Eq. 16
    GB: np.ndarray  # (N_var, n, n) generalized damping, Eq. 15 or 21
    GK: np.ndarray  # (N_var, n, n) generalized stiffness, Eq. 17
    A0s: np.ndarray  # structural n x n block of Q(0) (Eq. 13)
    A1s: np.ndarray
    A2s: np.ndarray
    D: np.ndarray
    Es: np.ndarray  # structural columns E_b of Eq. 13
    R: np.ndarray
    b: float
    V_fixed: float | None
    rho: float | None

    @property
    def n(self) -> int:
        return self.GM.shape[-1]

    @property
    def N(self) -> int:
        return 2 * self.n + self.R.size

    def _coeffs(self, q):
        return _flight_coeffs(self.rho, self.b, q, self.V(q))

    def grid(self, q):
        """Eq. 14 for every variation at every ``q``, shape (N_var, n_q, N, N)."""
        q = np.asarray(q, dtype=float)
        c1, c2, vb = self._coeffs(q)
        return _assemble(self.GM, self.GB, self.GK, self.A0s, self.A1s, self.A2s, self.D, self.Es, self.R,
                         q, c1, c2, vb)

    def pairs(self, var, q):
        """Eq. 14 of variation ``var[e]`` at ``q[e]``, shape (E, N, N)."""
        q = np.asarray(q, dtype=float)
        c1, c2, vb = self._coeffs(q)
        return _assemble_paired(self.GM[var], self.GB[var], self.GK[var], self.A0s, self.A1s, self.A2s,
                                self.D, self.Es, self.R, q, c1, c2, vb)

    def pairs_d(self, var, q):
        """Eq. 14 of variation ``var[e]`` at ``q[e]`` and its ``q``-derivative along the sweep."""
        q = np.asarray(q, dtype=float)
        c1, c2, vb = self._coeffs(q)
        dc1, dc2, dvb = _dcoeffs(self.rho, self.b, self.V(q))
        return _assemble_paired_dq(self.GM[var], self.GB[var], self.GK[var], self.A0s, self.A1s, self.A2s,
                                   self.D, self.Es, self.R, q, c1, c2, vb, dc1, dc2, dvb)

    def subset(self, sl) -> "_Batch":
        """The variations ``sl`` (a slice) of this batch."""
        return _Batch(self.GM[sl], self.GB[sl], self.GK[sl], self.A0s, self.A1s, self.A2s, self.D, self.Es,
                      self.R, self.b, self.V_fixed, self.rho)

    def identify(self, q_ref: float) -> np.ndarray:
        """Roots at ``q_ref`` in branch order, shape (N_var, N); see :func:`_identify_batch`."""
        return _identify_batch(self, q_ref)[0]

    def origin(self, W0: np.ndarray) -> np.ndarray:
        """Matched flight: the virtual ``V = 0`` roots in the branch order of ``W0`` (lag roots at 0)."""
        H = np.zeros(W0.shape, complex)
        H[:, :2 * self.n] = _origin_roots(self.GM, self.GB, self.GK, self.A2s, self.rho, self.b, W0[:, :2 * self.n])
        return H


def _sweep_inputs(GM, GB, GK, A0, A1, A2, D, E, R, b, condition, V, rho):
    GM, GB, GK = _structural(GM, GB, GK)
    n = GM.shape[-1]
    shp = (-1, n, n)
    GM, GB, GK = (np.ascontiguousarray(X.reshape(shp)) for X in (GM, GB, GK))
    A0, A1, A2, D, E, R = _aero(A0, A1, A2, D, E, R, n)
    b = _positive_scalar(b, "b")
    if condition == "nonmatched":
        if V is None:
            raise ValueError("V: the airspeed is required for condition='nonmatched'")
        Vf, rh = _positive_scalar(V, "V"), None
    elif condition == "matched":
        if rho is None:
            raise ValueError("rho: the density is required for condition='matched'")
        Vf, rh = None, _positive_scalar(rho, "rho")
    else:
        raise ValueError(f"condition: must be 'nonmatched' or 'matched', got {condition!r}")
    return _Batch(GM, GB, GK, A0[:, :n], A1[:, :n], A2[:, :n], D, E[:, :n], R, b, Vf, rh)
