"""Uploads and listings: structures, matrices, GAF tables and modal bases."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

from app.client.bodies import check_choice
from app.client.results import Upload
from app.client.transport import FileInput, Resources


class Uploads(Resources):
    """``/v1/structures``, ``/v1/matrices``, ``/v1/aero``, ``/v1/modal-bases``."""

    def upload_structure(self, mass_path: FileInput, stiffness_path: FileInput,
                         labels: FileInput | Sequence[Sequence[int]] | None = None,
                         units: Mapping[str, str] | str | None = None, name: str | None = None,
                         format: str | None = None, *, mass_name: str | None = None,
                         stiffness_name: str | None = None) -> Upload:
        """Upload a finite-element structure: mass M and stiffness K (Eq. 1 without M_f).

        Parameters
        ----------
        mass_path, stiffness_path : path, bytes or binary file
            Sparse matrices: scipy.sparse ``.npz``, ``.npy``, Matrix Market,
            OP4, DMIG, MATLAB or HDF5 (detected from content unless
            ``format`` is given).
        labels : path, bytes, or sequence of (grid, component), optional
            DOF labels; a sequence is sent as JSON ``[[grid, comp], ...]``.
        units : dict or JSON string, optional
            Units metadata, recorded and never converted.
        name : str, optional
        format : str, optional
            File format override.
        mass_name, stiffness_name : str, optional
            Matrix names inside multi-matrix files.

        Returns
        -------
        Upload
            ``created`` is False when identical content already existed.

        Examples
        --------
        >>> st = fx.upload_structure("M.npz", "K.npz", labels=[[1, 3], [1, 5]],
        ...                          units={"mass": "kg", "length": "m"})  # doctest: +SKIP
        >>> st.id, st.raw["n_dof"]                                      # doctest: +SKIP
        ('st_...', 2)
        """
        if labels is not None and not isinstance(labels, (str, os.PathLike, bytes, bytearray)) and not hasattr(labels, "read"):
            labels = json.dumps([[int(g), int(c)] for g, c in labels]).encode()
        return self._upload("/v1/structures", {"mass": mass_path, "stiffness": stiffness_path, "labels": labels},
                            {"units": units, "name": name, "format": format, "mass_name": mass_name,
                             "stiffness_name": stiffness_name})

    def upload_matrix(self, path: FileInput, name: str | None = None, format: str | None = None, *,
                      matrix_name: str | None = None) -> Upload:
        """Upload one sparse matrix, e.g. a per-unit ΔK or ΔM pattern of a ``pattern`` variation.

        Examples
        --------
        >>> dk = fx.upload_matrix("dK_hinge.npz", name="hinge stiffness")   # doctest: +SKIP
        >>> {"name": "hinge", "kind": "pattern", "stiffness_matrix_id": dk.id, "nominal": 1.0}  # doctest: +SKIP
        """
        return self._upload("/v1/matrices", {"file": path}, {"name": name, "format": format, "matrix_name": matrix_name})

    def upload_aero(self, path: FileInput, mach: float, semichord: float, convention: str, basis: str,
                    k: Sequence[float] | None = None, n_control: int = 0, n_gust: int = 0,
                    dofs: Sequence[int] | None = None, units: Mapping[str, str] | str | None = None,
                    name: str | None = None, *, format: str | None = None, matrix_name: str | None = None) -> Upload:
        """Upload a generalized aerodynamic force table Q(ik).

        Parameters
        ----------
        path : path, bytes or binary file
            ``.npz`` with ``Q`` (n_k, n_rows, n_cols) complex and optionally
            ``k``, or a ``.npy`` Q.
        mach : float
        semichord : float
            Reference semichord b of k = ω b / V.
        convention : {'nastran', 'eq14'}
            ``nastran``: M ẍ + K x = q Q x; ``eq14``: aero on the left-hand
            side, K̄ = GK + q Q(0) (Eq. 14).  Stored internally in the Eq. 14 sign.
        basis : {'physical', 'modal'}
            FE DOFs (then ``dofs`` names each row) or fictitious-mass modal
            coordinates (Q_fb of Eq. 12).
        k : sequence of float, optional
            Ascending reduced frequencies, when not in the file.
        n_control, n_gust : int
            Trailing control-surface and gust columns (Q_fc, Q_fg).
        dofs : sequence of int, optional
            Physical basis: 0-based DOF of each row.
        units : dict or JSON string, optional
        name : str, optional
        format, matrix_name : str, optional
            File format override (npz, op4, mat, hdf5) and the name of Q in a
            multi-matrix file (e.g. ``QHHL``).

        Examples
        --------
        >>> ae = fx.upload_aero("gaf.npz", mach=0.0, semichord=0.15,
        ...                     convention="eq14", basis="physical")    # doctest: +SKIP
        """
        check_choice(convention, ("nastran", "eq14"), "convention")
        check_choice(basis, ("physical", "modal"), "basis")
        form = {"mach": float(mach), "semichord": float(semichord), "convention": convention, "basis": basis,
                "k": None if k is None else [float(x) for x in k], "n_control": int(n_control), "n_gust": int(n_gust),
                "dofs": None if dofs is None else [int(x) for x in dofs], "units": units, "name": name,
                "format": format, "matrix_name": matrix_name}
        return self._upload("/v1/aero", {"file": path}, form)

    def upload_modal_basis(self, path: FileInput, units: Mapping[str, str] | str | None = None,
                           name: str | None = None, *, format: str | None = None, stiffness_name: str | None = None,
                           mass_name: str | None = None) -> Upload:
        """Upload an external fictitious-mass modal basis (φ_f, ω_f, GM_f of Eqs. 1-3).

        The ``.npz`` holds ``omega_f`` (n_f,), ``GM_f`` (n_f,) or (n_f, n_f),
        ``phi_f`` (n_dofs, n_f) at the DOFs where fictitious masses, variations
        and sensors act, ``Mf`` (n_dofs, n_dofs), optionally ``labels`` and ``GK_f``;
        or a matrix file (OP4, MATLAB, HDF5...) with generalized stiffness and
        mass, named by ``stiffness_name`` and ``mass_name`` (default KHH, MHH).

        Examples
        --------
        >>> mb = fx.upload_modal_basis("nastran_fm_modes.npz")        # doctest: +SKIP
        >>> fx.create_model({"modal_basis_id": mb.id, "n_modes": 14, ...})  # doctest: +SKIP
        """
        return self._upload("/v1/modal-bases", {"file": path}, {"units": units, "name": name, "format": format,
                                                                 "stiffness_name": stiffness_name, "mass_name": mass_name})

    def get_structure(self, structure_id: str) -> dict[str, Any]:
        """``GET /v1/structures/{id}``."""
        return self._get(f"/v1/structures/{structure_id}")

    def get_matrix(self, matrix_id: str) -> dict[str, Any]:
        """``GET /v1/matrices/{id}``."""
        return self._get(f"/v1/matrices/{matrix_id}")

    def get_aero(self, aero_id: str) -> dict[str, Any]:
        """``GET /v1/aero/{id}``."""
        return self._get(f"/v1/aero/{aero_id}")

    def get_modal_basis(self, basis_id: str) -> dict[str, Any]:
        """``GET /v1/modal-bases/{id}``."""
        return self._get(f"/v1/modal-bases/{basis_id}")

    def list_structures(self, *, page_size: int = 50, limit: int | None = None) -> Iterator[dict[str, Any]]:
        """Every structure of the tenant, fetched page by page.

        Examples
        --------
        >>> names = [s["name"] for s in fx.list_structures()]        # doctest: +SKIP
        """
        return self._iterate("/v1/structures", page_size, limit)

    def list_matrices(self, *, page_size: int = 50, limit: int | None = None) -> Iterator[dict[str, Any]]:
        """Every uploaded matrix, page by page."""
        return self._iterate("/v1/matrices", page_size, limit)

    def list_aero(self, *, page_size: int = 50, limit: int | None = None) -> Iterator[dict[str, Any]]:
        """Every aero dataset, page by page."""
        return self._iterate("/v1/aero", page_size, limit)
