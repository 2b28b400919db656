"""State-space aeroelastic model of Karpel & Wieseman (1994), Eq. 14.

With the Minimum-State rational approximation of Eq. 13,

    Q~(s_bar) = A0 + A1 s_bar + A2 s_bar^2 + D (s_bar I - R)^-1 E s_bar,
    s_bar = s b / V,  A0 = Q(0),

the free equation of motion ``GM xi'' + GB xi' + GK xi + q Q~ xi = 0``
becomes the constant-coefficient system ``x' = A x`` with states
``x = [xi, xi', x_a]`` (Eq. 14)::

        [      0          I           0      ]
    A = [ -Mbar^-1 Kbar  -Mbar^-1 Bbar  -q Mbar^-1 D ]
        [      0          E_b      (V/b) R   ]

    Mbar = GM + (q b^2 / V^2) A2_b
    Bbar = GB + (q b / V) A1_b
    Kbar = GK + q A0_b

Only the structural ``n x n`` blocks (the first ``n`` columns) of A0, A1, A2
and E enter the free system; the remaining columns (control surface and gust
modes of Eq. 13) are inputs, see :func:`input_matrices`.

Flight conditions are either *non-matched* (fixed ``V``, ``q`` varied, the
paper's root loci) or *matched* (fixed density, ``q = rho V^2 / 2``), see
:class:`FlightConditions`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "AeroelasticSystem",
    "FlightConditions",
    "aeroelastic_state_matrix",
    "input_matrices",
    "output_matrices",
    "structural_roots",
]


# ---------------------------------------------------------------------------
# validation helpers
# ---------------------------------------------------------------------------
def _real_array(x, name: str, ndim_min: int | None = None, *, ndim: int | None = None) -> np.ndarray:
    """``x`` as a finite float array with at least ``ndim_min`` (or exactly ``ndim``) axes; errors name ``name``."""
    arr = np.asarray(x)
    if arr.dtype.kind not in "biuf":
        raise ValueError(f"{name}: must be a real numeric array, got dtype {arr.dtype}")
    arr = arr.astype(float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains non-finite values")
    if ndim_min is not None and arr.ndim < ndim_min:
        raise ValueError(f"{name}: needs at least {ndim_min} dimensions, got shape {arr.shape}")
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name}: must be {ndim}-D, got shape {arr.shape}")
    return arr


def _sweep_values(x, name: str, what: str) -> np.ndarray:
    """``x`` as the 1-D array of non-negative ``what`` (dynamic pressures, airspeeds) of a sweep."""
    v = np.atleast_1d(_real_array(x, name))
    if v.ndim != 1 or np.any(v < 0.0):
        raise ValueError(f"{name}: must be a 1-D array of non-negative {what}")
    return v


def _positive_scalar(x, name: str) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: must be a real scalar") from exc
    if not np.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name}: must be positive and finite, got {x}")
    return v


def _structural(GM, GB, GK) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate and broadcast the generalized structural matrices to one batch shape."""
    GM = _real_array(GM, "GM", 2)
    GB = _real_array(GB, "GB", 2)
    GK = _real_array(GK, "GK", 2)
    n = GM.shape[-1]
    for name, X in (("GM", GM), ("GB", GB), ("GK", GK)):
        if X.shape[-2:] != (n, n):
            raise ValueError(f"{name}: trailing shape must be ({n}, {n}), got {X.shape}")
    try:
        batch = np.broadcast_shapes(GM.shape[:-2], GB.shape[:-2], GK.shape[:-2])
    except ValueError as exc:
        raise ValueError(
            f"GM, GB, GK: batch shapes {GM.shape[:-2]}, {GB.shape[:-2]}, "
            f"{GK.shape[:-2]} do not broadcast"
        ) from exc
    shp = batch + (n, n)
    return (np.broadcast_to(GM, shp), np.broadcast_to(GB, shp), np.broadcast_to(GK, shp))


def _aero(A0, A1, A2, D, E, R, n: int):
    """Validate the Eq. 13 coefficients; return them with ``R`` as a 1-D array."""
    A0 = _real_array(A0, "A0")
    A1 = _real_array(A1, "A1")
    A2 = _real_array(A2, "A2")
    for name, X in (("A0", A0), ("A1", A1), ("A2", A2)):
        if X.ndim != 2 or X.shape[0] != n or X.shape[1] < n:
            raise ValueError(
                f"{name}: shape must be ({n}, n_cols) with n_cols >= {n}, got {X.shape}"
            )
    n_cols = A0.shape[1]
    if A1.shape != A0.shape or A2.shape != A0.shape:
        raise ValueError(f"A1, A2: must have the shape of A0 {A0.shape}, got {A1.shape}, {A2.shape}")
    R = _real_array(R, "R")
    if R.ndim == 2:
        if R.shape[0] != R.shape[1] or np.any(R - np.diag(np.diag(R))):
            raise ValueError("R: a 2-D R must be a diagonal matrix of lag roots")
        R = np.diag(R).copy()
    if R.ndim != 1:
        raise ValueError(f"R: must be 1-D (the lag roots) or diagonal, got shape {R.shape}")
    if np.any(R >= 0.0):
        raise ValueError("R: aerodynamic lag roots must be negative (stable lags)")
    m = R.size
    D = _real_array(D, "D").reshape(n, m) if np.size(D) == n * m else _real_array(D, "D")
    E = _real_array(E, "E").reshape(m, n_cols) if np.size(E) == m * n_cols else _real_array(E, "E")
    if D.shape != (n, m):
        raise ValueError(f"D: shape must be ({n}, {m}), got {D.shape}")
    if E.shape != (m, n_cols):
        raise ValueError(f"E: shape must be ({m}, {n_cols}), got {E.shape}")
    return A0, A1, A2, D, E, R


def _assemble(GM, GB, GK, A0s, A1s, A2s, D, Es, R, q, c1, c2, vb) -> np.ndarray:
    """Eq. 14 from pre-validated blocks.

    ``GM, GB, GK`` have shape ``batch + (n, n)``; ``q, c1 = q b / V,
    c2 = q b^2 / V^2, vb = V / b`` are 1-D of length ``n_q``.  The aero
    coefficients are the structural blocks (``A*s`` n x n, ``Es`` m x n).
    Returns ``batch + (n_q, N, N)`` with ``N = 2 n + m``.  Passing ``c1, c2``
    rather than ``V`` keeps the matched ``V -> 0`` limit finite.
    """
    n = GM.shape[-1]
    m = R.size
    N = 2 * n + m
    batch = GM.shape[:-2]
    nq = q.size
    qa = q[:, None, None]
    Mbar = GM[..., None, :, :] + c2[:, None, None] * A2s  # Eq. 14, M_bar
    Bbar = GB[..., None, :, :] + c1[:, None, None] * A1s  # Eq. 14, B_bar
    Kbar = GK[..., None, :, :] + qa * A0s  # Eq. 14, K_bar
    rhs = np.concatenate(
        [Kbar, Bbar, np.broadcast_to(qa * D, batch + (nq, n, m))], axis=-1
    )
    try:
        if nq > 1 and np.all(c2 == c2[0]):
            # Matched flight (c2 = rho b^2 / 2) or q = 0: one M_bar per case serves every q.
            sol = np.linalg.inv(Mbar[..., :1, :, :]) @ rhs
        else:
            sol = np.linalg.solve(Mbar, rhs)
    except np.linalg.LinAlgError as exc:
        raise ValueError("GM: M_bar = GM + q b^2/V^2 A2 is singular") from exc
    A = np.zeros(batch + (nq, N, N))
    A[..., :n, n : 2 * n] = np.eye(n)
    A[..., n : 2 * n, :] = -sol
    A[..., 2 * n :, n : 2 * n] = Es
    A[..., 2 * n :, 2 * n :] = vb[:, None, None] * np.diag(R)
    return A


def _assemble_paired(GM, GB, GK, A0s, A1s, A2s, D, Es, R, q, c1, c2, vb) -> np.ndarray:
    """Eq. 14 for element-wise pairs: structural case ``e`` at flight condition ``e``.

    ``GM, GB, GK`` have shape ``(n_e, n, n)`` and ``q, c1, c2, vb`` shape
    ``(n_e,)``; returns ``(n_e, N, N)``.  Used where every structural
    variation sits at its own dynamic pressure (crossing refinement), so
    the ``batch x n_q`` product of :func:`_assemble` would be wasted.
    """
    Mbar, rhs = _paired_bar(GM, GB, GK, A0s, A1s, A2s, D, q, c1, c2)
    try:
        sol = np.linalg.solve(Mbar, rhs)
    except np.linalg.LinAlgError as exc:
        raise ValueError("GM: M_bar = GM + q b^2/V^2 A2 is singular") from exc
    return _paired_state(sol, Es, R, vb)


def _paired_bar(GM, GB, GK, A0s, A1s, A2s, D, q, c1, c2) -> tuple[np.ndarray, np.ndarray]:
    """``M_bar`` and the right-hand side ``[K_bar B_bar qD]`` of Eq. 14 for element-wise pairs."""
    qa = q[:, None, None]
    Mbar = GM + c2[:, None, None] * A2s  # Eq. 14, M_bar
    Bbar = GB + c1[:, None, None] * A1s  # Eq. 14, B_bar
    Kbar = GK + qa * A0s  # Eq. 14, K_bar
    return Mbar, np.concatenate([Kbar, Bbar, qa * D], axis=-1)


def _paired_state(sol: np.ndarray, Es, R, vb) -> np.ndarray:
    """The Eq. 14 state matrices ``(n_e, N, N)`` from ``sol = M_bar^-1 [K_bar B_bar qD]``."""
    ne, n, N = sol.shape
    A = np.zeros((ne, N, N))
    A[:, :n, n : 2 * n] = np.eye(n)
    A[:, n : 2 * n, :] = -sol
    A[:, 2 * n :, n : 2 * n] = Es
    A[:, 2 * n :, 2 * n :] = vb[:, None, None] * np.diag(R)
    return A


def _assemble_paired_dq(GM, GB, GK, A0s, A1s, A2s, D, Es, R, q, c1, c2, vb, dc1, dc2, dvb):
    """Eq. 14 and its derivative along the flight-condition path, element-wise pairs.

    As :func:`_assemble_paired`, plus ``dc1, dc2, dvb``: the derivatives of
    ``c1, c2, vb`` with respect to ``q`` along the sweep (non-matched:
    ``b/V, b^2/V^2, 0``; matched: ``b/(2V), 0, 1/(rho V b)``).  Returns
    ``(A, dA/dq)``, each ``(n_e, N, N)``; with ``S = -Mbar^-1 [Kbar Bbar qD]``
    the derivative of the second block row is
    ``-Mbar^-1 ([A0 dc1*A1 D] + dc2 A2 S)``, the lag block ``dvb R``.
    """
    n = GM.shape[-1]
    m = R.size
    ne = q.size
    Mbar, rhs = _paired_bar(GM, GB, GK, A0s, A1s, A2s, D, q, c1, c2)
    try:
        sol = np.linalg.solve(Mbar, rhs)
        drhs = np.concatenate(
            [np.broadcast_to(A0s, (ne, n, n)), dc1[:, None, None] * A1s, np.broadcast_to(D, (ne, n, m))], axis=-1
        ) - dc2[:, None, None] * (A2s @ sol)
        dsol = np.linalg.solve(Mbar, drhs)
    except np.linalg.LinAlgError as exc:
        raise ValueError("GM: M_bar = GM + q b^2/V^2 A2 is singular") from exc
    A = _paired_state(sol, Es, R, vb)
    dA = np.zeros_like(A)
    dA[:, n : 2 * n, :] = -dsol
    dA[:, 2 * n :, 2 * n :] = dvb[:, None, None] * np.diag(R)
    return A, dA


def _affine_eq14(GM, GB, GK, A0s, A1s, A2s, D, Es, R, c2) -> np.ndarray:
    """``K`` (4, N, N) with Eq. 14 ``A = K_0 + q K_q + c1 K_c1 + vb K_vb`` at a fixed ``c2`` (one case).

    With ``M_bar = GM + c2 A2`` fixed (matched flight: ``c2 = rho b^2 / 2``),
    ``A`` is affine in ``q, c1 = rho V b / 2`` and ``vb = V / b``: the
    right-hand side ``[K_bar B_bar qD]`` splits by parts, each solved once,
    so ``A`` and ``dA/dq`` then cost no solve per point
    (:func:`_affine_matrix`, :func:`_affine_dq`).  Blocks as :func:`_assemble`.
    """
    n, m = GM.shape[-1], R.size
    N = 2 * n + m
    try:
        M_inv = np.linalg.inv(GM + c2 * A2s)
    except np.linalg.LinAlgError as exc:
        raise ValueError("GM: M_bar = GM + q b^2/V^2 A2 is singular") from exc
    Z, Zm = np.zeros((n, n)), np.zeros((n, m))
    K = np.zeros((4, N, N))
    K[0, :n, n:2 * n] = np.eye(n)
    K[0, 2 * n:, n:2 * n] = Es
    for i, rhs in enumerate(([GK, GB, Zm], [A0s, Z, D], [Z, A1s, Zm])):
        K[i, n:2 * n, :] = -M_inv @ np.concatenate(rhs, axis=1)
    K[3, 2 * n:, 2 * n:] = np.diag(R)
    return K


def _affine_matrix(K, q, c1, vb, c0=1.0):
    """``c0 K_0 + q K_q + c1 K_c1 + vb K_vb`` (:func:`_affine_eq14`, closed loop: :func:`~.control.loop._affine_terms`).

    Coefficients of shape ``bs`` broadcast against ``K``'s own batch
    ``K.shape[:-3]``; the four terms are combined in one matrix product.
    """
    N = K.shape[-1]
    parts = (c0, q, c1, vb)
    c = np.empty(np.broadcast_shapes(*(np.shape(x) for x in parts)) + (4,))
    for i, x in enumerate(parts):
        c[..., i] = x
    out = np.matmul(c[..., None, :], K.reshape(K.shape[:-2] + (N * N,)))
    return out[..., 0, :].reshape(out.shape[:-2] + (N, N))


def _affine_dq(K, dc1, dvb):
    """``dA/dq = K_q + c1' K_c1 + vb' K_vb`` along a sweep (``c1' = dc1/dq``, ``vb' = d(V/b)/dq``)."""
    return _affine_matrix(K, 1.0, dc1, dvb, c0=0.0)


def aeroelastic_state_matrix(GM, GB, GK, A0, A1, A2, D, E, R, q, V, b) -> np.ndarray:
    """System matrix ``A`` of the free aeroelastic equation, Eq. 14.

    Parameters
    ----------
    GM, GB, GK : array_like, shape (..., n, n)
        Generalized mass, damping (Eq. 15 or 21) and stiffness matrices.  A
        leading batch (many structural variations, Eqs. 16, 17, 21) is
        broadcast; the aerodynamics is shared.
    A0, A1, A2 : array_like, shape (n, n_cols)
        Eq. 13 coefficients, ``A0 = Q(0)``; ``n_cols >= n``, only the first
        ``n`` columns (structural modes) enter ``A``.
    D : array_like, shape (n, m)
        Eq. 13 lag-state output matrix.
    E : array_like, shape (m, n_cols)
        Eq. 13 lag-state input matrix; its first ``n`` columns are ``E_b``.
    R : array_like, shape (m,) or (m, m) diagonal
        Negative aerodynamic lag roots in ``s_bar = s b / V``.  ``m = 0`` is
        allowed (quasi-steady model).
    q : float or array_like, shape (n_q,)
        Dynamic pressure(s), ``q >= 0``.
    V : float or array_like, shape (n_q,)
        True airspeed, positive; a vector pairs element-wise with ``q``
        (matched conditions, see :class:`FlightConditions`).
    b : float
        Reference semichord of the aerodynamic data.

    Returns
    -------
    ndarray, shape batch + (N, N) or batch + (n_q, N, N)
        ``N = 2 n + m``; the ``n_q`` axis is present when ``q`` is a vector.
        States are ``[xi, xi', x_a]``.  The stack is ready for
        :func:`numpy.linalg.eig`.

    Raises
    ------
    ValueError
        On inconsistent shapes, non-finite values, non-negative lag roots,
        negative ``q``, non-positive ``V`` or ``b``, or a singular ``M_bar``.

    Examples
    --------
    >>> import numpy as np
    >>> A = aeroelastic_state_matrix(np.eye(1), [[0.0]], [[4.0]], [[0.0]], [[0.0]],
    ...     [[0.0]], np.zeros((1, 0)), np.zeros((0, 1)), np.zeros(0), 0.0, 1.0, 1.0)
    >>> np.sort(np.linalg.eigvals(A).imag)
    array([-2.,  2.])
    """
    GM, GB, GK = _structural(GM, GB, GK)
    n = GM.shape[-1]
    A0, A1, A2, D, E, R = _aero(A0, A1, A2, D, E, R, n)
    b = _positive_scalar(b, "b")
    q_arr = _real_array(q, "q")
    scalar_q = q_arr.ndim == 0
    q1 = np.atleast_1d(q_arr)
    if q1.ndim != 1:
        raise ValueError(f"q: must be a scalar or 1-D, got shape {q_arr.shape}")
    if np.any(q1 < 0.0):
        raise ValueError("q: dynamic pressure must be non-negative")
    V1 = np.atleast_1d(_real_array(V, "V"))
    if V1.ndim != 1 or V1.size not in (1, q1.size):
        raise ValueError(f"V: must be a scalar or match q's length {q1.size}, got shape {V1.shape}")
    if np.any(V1 <= 0.0):
        raise ValueError("V: airspeed must be positive")
    V1 = np.broadcast_to(V1, q1.shape)
    A = _assemble(
        GM, GB, GK, A0[:, :n], A1[:, :n], A2[:, :n], D, E[:, :n], R,
        q1, q1 * b / V1, q1 * b * b / V1**2, V1 / b,
    )
    return A[..., 0, :, :] if scalar_q else A


def input_matrices(GM, A0, A1, A2, D, E, R, q, V, b, M_c=None) -> np.ndarray:
    """Input matrix ``B`` of Eq. 14 for the extra (control / gust) columns.

    The columns of Eq. 13 beyond the first ``n`` belong to ``n_u`` input
    modes ``u`` (control-surface deflections, or gust velocities already
    scaled as the GAF table was).  Moving their aerodynamic (and, for
    controls, inertial ``M_c``, Eq. 11) forces to the right-hand side gives
    ``x' = A x + B [u; u'; u'']`` with::

        rows xi'  : -Mbar^-1 [q A0_u,  q b/V A1_u,  q b^2/V^2 A2_u + M_c]
        rows x_a  :          [0,       E_u,         0]

    Parameters
    ----------
    GM : array_like, shape (..., n, n)
        Generalized mass (batch allowed, as in :func:`aeroelastic_state_matrix`).
    A0, A1, A2, D, E, R, b :
        As in :func:`aeroelastic_state_matrix`, ``n_cols > n``.
    q, V : float
        One flight condition (scalars).
    M_c : array_like, shape (n, n_u), optional
        Control mass-coupling matrix (Eq. 11); zero for gust columns.

    Returns
    -------
    ndarray, shape (..., N, 3 n_u)
        Columns ordered ``[u, u', u'']``.

    Raises
    ------
    ValueError
        On inconsistent shapes or invalid flight condition.

    Examples
    --------
    >>> import numpy as np
    >>> B = input_matrices(np.eye(1), [[0.0, 2.0]], [[0.0, 0.0]], [[0.0, 0.0]],
    ...     np.zeros((1, 0)), np.zeros((0, 2)), np.zeros(0), q=1.0, V=1.0, b=1.0)
    >>> B[:, 0]
    array([ 0., -2.])
    """
    GM = _real_array(GM, "GM", 2)
    n = GM.shape[-1]
    A0, A1, A2, D, E, R = _aero(A0, A1, A2, D, E, R, n)
    n_u = A0.shape[1] - n
    if n_u == 0:
        raise ValueError("A0: has no columns beyond the n structural modes, no inputs to build")
    q = float(_real_array(q, "q"))
    if q < 0.0:
        raise ValueError("q: dynamic pressure must be non-negative")
    V = _positive_scalar(V, "V")
    b = _positive_scalar(b, "b")
    Mc = np.zeros((n, n_u)) if M_c is None else _real_array(M_c, "M_c")
    if Mc.shape != (n, n_u):
        raise ValueError(f"M_c: shape must be ({n}, {n_u}), got {Mc.shape}")
    m = R.size
    N = 2 * n + m
    Mbar = GM + (q * b * b / V**2) * A2[:, :n]
    forces = np.concatenate(
        [q * A0[:, n:], (q * b / V) * A1[:, n:], (q * b * b / V**2) * A2[:, n:] + Mc], axis=1
    )
    try:
        sol = np.linalg.solve(Mbar, np.broadcast_to(forces, GM.shape[:-2] + forces.shape))
    except np.linalg.LinAlgError as exc:
        raise ValueError("GM: M_bar = GM + q b^2/V^2 A2 is singular") from exc
    B = np.zeros(GM.shape[:-2] + (N, 3 * n_u))
    B[..., n : 2 * n, :] = -sol
    B[..., 2 * n :, n_u : 2 * n_u] = E[:, n:]
    return B


def output_matrices(phi_s, A, B=None, kind: str = "displacement"):
    """Sensor output matrices ``y = C x + D_y [u; u'; u'']`` of Eq. 14.

    Sensor rows are modal deflections selected from ``phi_b`` (Eq. 10).

    Parameters
    ----------
    phi_s : array_like, shape (n_s, n)
        Modal deflections (or slopes) of the sensors.
    A : array_like, shape (..., N, N)
        State matrix from :func:`aeroelastic_state_matrix` (``n`` is taken
        from ``phi_s``).
    B : array_like, shape (..., N, n_in), optional
        Input matrix from :func:`input_matrices`; needed for a feed-through
        term of accelerations.
    kind : {"displacement", "velocity", "acceleration"}
        Measured quantity.

    Returns
    -------
    C : ndarray, shape (..., n_s, N)
    D_y : ndarray, shape (..., n_s, n_in) or None when ``B`` is None

    Raises
    ------
    ValueError
        On shape mismatch or an unknown ``kind``.

    Examples
    --------
    >>> import numpy as np
    >>> C, _ = output_matrices([[2.0]], np.zeros((2, 2)), kind="velocity")
    >>> C
    array([[0., 2.]])
    """
    phi_s = _real_array(phi_s, "phi_s")
    if phi_s.ndim != 2:
        raise ValueError(f"phi_s: must be 2-D (n_s, n), got shape {phi_s.shape}")
    n_s, n = phi_s.shape
    A = _real_array(A, "A", 2)
    N = A.shape[-1]
    if A.shape[-2] != N or N < 2 * n:
        raise ValueError(f"A: must be square with at least {2 * n} states, got {A.shape}")
    if B is not None:
        B = _real_array(B, "B", 2)
        if B.shape[-2] != N:
            raise ValueError(f"B: must have {N} rows, got {B.shape}")
    batch = A.shape[:-2]
    if kind == "displacement":
        C = np.zeros(batch + (n_s, N))
        C[..., :n] = phi_s
        Dy = None if B is None else np.zeros(B.shape[:-2] + (n_s, B.shape[-1]))
    elif kind == "velocity":
        C = np.zeros(batch + (n_s, N))
        C[..., n : 2 * n] = phi_s
        Dy = None if B is None else np.zeros(B.shape[:-2] + (n_s, B.shape[-1]))
    elif kind == "acceleration":
        # xi'' is the second block row of the state equation.
        C = phi_s @ A[..., n : 2 * n, :]
        Dy = None if B is None else phi_s @ B[..., n : 2 * n, :]
    else:
        raise ValueError(f"kind: must be 'displacement', 'velocity' or 'acceleration', got {kind!r}")
    return C, Dy


def structural_roots(GM, GB, GK) -> np.ndarray:
    """Roots of ``det(s^2 GM + s GB + GK) = 0`` (the ``q = 0`` structure, Eq. 18).

    Parameters
    ----------
    GM, GB, GK : array_like, shape (..., n, n)

    Returns
    -------
    ndarray, complex, shape (..., 2 n)

    Examples
    --------
    >>> import numpy as np
    >>> np.sort(structural_roots(np.eye(1), [[0.0]], [[9.0]]).imag)
    array([-3.,  3.])
    """
    GM, GB, GK = _structural(GM, GB, GK)
    n = GM.shape[-1]
    z = np.zeros(0)
    A = _assemble(
        GM, GB, GK, np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n)),
        np.zeros((n, 0)), np.zeros((0, n)), z, np.zeros(1), np.zeros(1), np.zeros(1), np.ones(1),
    )
    return np.linalg.eigvals(A[..., 0, :, :])


# ---------------------------------------------------------------------------
# flight conditions and the system container
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class FlightConditions:
    """A set of flight conditions along a stability sweep.

    Attributes
    ----------
    q : ndarray, shape (n_q,)
        Dynamic pressures.
    V : ndarray, shape (n_q,)
        True airspeeds (``0`` allowed only for matched ``q = 0``).
    rho : float or None
        Air density for matched conditions (``q = rho V^2 / 2``), else None.
    """

    q: np.ndarray
    V: np.ndarray
    rho: float | None = None

    @property
    def matched(self) -> bool:
        """True when the density is fixed and ``V`` follows ``q``."""
        return self.rho is not None

    @classmethod
    def nonmatched(cls, q, V) -> "FlightConditions":
        """Fixed airspeed ``V`` (fixed Mach, the GAF's), variable ``q``.

        Examples
        --------
        >>> FlightConditions.nonmatched([0.0, 1.0], 2.0).V
        array([2., 2.])
        """
        q1 = _sweep_values(q, "q", "dynamic pressures")
        V = _positive_scalar(V, "V")
        return cls(q=q1, V=np.full(q1.shape, V), rho=None)

    @classmethod
    def matched_from_q(cls, q, rho) -> "FlightConditions":
        """Fixed density ``rho``; ``V = sqrt(2 q / rho)``.

        Examples
        --------
        >>> FlightConditions.matched_from_q([2.0], 1.0).V
        array([2.])
        """
        rho = _positive_scalar(rho, "rho")
        q1 = _sweep_values(q, "q", "dynamic pressures")
        return cls(q=q1, V=np.sqrt(2.0 * q1 / rho), rho=rho)

    @classmethod
    def matched_from_V(cls, V, rho) -> "FlightConditions":
        """Fixed density ``rho``; ``q = rho V^2 / 2``.

        Examples
        --------
        >>> FlightConditions.matched_from_V([2.0], 1.0).q
        array([2.])
        """
        rho = _positive_scalar(rho, "rho")
        V1 = _sweep_values(V, "V", "airspeeds")
        return cls(q=0.5 * rho * V1**2, V=V1, rho=rho)


@dataclass(frozen=True)
class AeroelasticSystem:
    """Structural matrices plus an Eq. 13 approximation: everything Eq. 14 needs.

    Attributes
    ----------
    GM, GB, GK : ndarray, shape (n, n)
        Generalized mass, damping and stiffness (basic, Eqs. 8, 9, 15, or
        actual, Eqs. 16, 17, 21).
    A0, A1, A2 : ndarray, shape (n, n_cols)
        Eq. 13 coefficients.
    D : ndarray, shape (n, m)
    E : ndarray, shape (m, n_cols)
    R : ndarray, shape (m,)
        Negative lag roots in ``s_bar``.
    b : float
        Reference semichord.
    k_range : tuple of float or None
        ``(k_min, k_max)`` of the tabulated GAF the approximation was fitted
        to; roots outside it are flagged as outside the data's validity.
    """

    GM: np.ndarray
    GB: np.ndarray
    GK: np.ndarray
    A0: np.ndarray
    A1: np.ndarray
    A2: np.ndarray
    D: np.ndarray
    E: np.ndarray
    R: np.ndarray
    b: float
    k_range: tuple[float, float] | None = field(default=None)

    def __post_init__(self):
        GM, GB, GK = _structural(self.GM, self.GB, self.GK)
        if GM.ndim != 2:
            raise ValueError("GM, GB, GK: an AeroelasticSystem holds a single structural case")
        n = GM.shape[0]
        A0, A1, A2, D, E, R = _aero(self.A0, self.A1, self.A2, self.D, self.E, self.R, n)
        b = _positive_scalar(self.b, "b")
        kr = self.k_range
        if kr is not None:
            kr = tuple(float(x) for x in kr)
            if len(kr) != 2 or not (0.0 <= kr[0] < kr[1]) or not np.isfinite(kr[1]):
                raise ValueError(f"k_range: must be (k_min, k_max) with 0 <= k_min < k_max, got {self.k_range}")
        for name, val in (("GM", GM), ("GB", GB), ("GK", GK), ("A0", A0), ("A1", A1),
                          ("A2", A2), ("D", D), ("E", E), ("R", R), ("b", b), ("k_range", kr)):
            object.__setattr__(self, name, np.array(val) if isinstance(val, np.ndarray) else val)

    @classmethod
    def from_rfa(cls, GM, GB, GK, rfa, b, k_range=None) -> "AeroelasticSystem":
        """Build from any object with ``A0, A1, A2, D, E, R`` attributes (Eq. 13).

        Examples
        --------
        >>> import numpy as np
        >>> from types import SimpleNamespace
        >>> z = np.zeros((1, 1))
        >>> fit = SimpleNamespace(A0=z, A1=z, A2=z, D=np.zeros((1, 0)), E=np.zeros((0, 1)), R=np.zeros(0))
        >>> AeroelasticSystem.from_rfa(np.eye(1), z, np.eye(1), fit, b=1.0).n_states
        2
        """
        try:
            parts = (rfa.A0, rfa.A1, rfa.A2, rfa.D, rfa.E, rfa.R)
        except AttributeError as exc:
            raise ValueError("rfa: needs attributes A0, A1, A2, D, E, R (Eq. 13)") from exc
        return cls(GM, GB, GK, *parts, b=b, k_range=k_range)

    @property
    def n(self) -> int:
        """Number of generalized (structural) coordinates."""
        return self.GM.shape[0]

    @property
    def m(self) -> int:
        """Number of aerodynamic lag states."""
        return self.R.size

    @property
    def n_states(self) -> int:
        """Size ``2 n + m`` of the Eq. 14 state vector."""
        return 2 * self.n + self.m

    def state_matrices(self, conditions: FlightConditions) -> np.ndarray:
        """Stack of Eq. 14 matrices, shape ``(n_q, N, N)``, for the conditions."""
        return self._stack(conditions.q, conditions.V, conditions.rho)

    def _stack(self, q, V, rho=None) -> np.ndarray:
        """Eq. 14 stack; with ``rho`` the matched ``V = 0`` limit is finite."""
        n, b = self.n, self.b
        q = np.atleast_1d(np.asarray(q, dtype=float))
        V = np.broadcast_to(np.atleast_1d(np.asarray(V, dtype=float)), q.shape)
        if rho is not None:
            c1 = 0.5 * rho * V * b
            c2 = np.full(q.shape, 0.5 * rho * b * b)
        else:
            if np.any(V <= 0.0):
                raise ValueError("V: airspeed must be positive for non-matched conditions")
            c1 = q * b / V
            c2 = q * b * b / V**2
        return _assemble(
            self.GM, self.GB, self.GK, self.A0[:, :n], self.A1[:, :n], self.A2[:, :n],
            self.D, self.E[:, :n], self.R, q, c1, c2, V / b,
        )
