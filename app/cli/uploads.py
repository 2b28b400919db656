"""``fictus structure|matrix|aero|modal-basis``: uploads and listings of the model inputs."""

from __future__ import annotations

import argparse
from typing import Any

from app.cli.args import EXIT_OK, Commands, json_arg, number
from app.cli.output import emit, key_values, list_command, show_command


def _render_upload(up: Any, what: str) -> str:
    d = up.raw
    pairs = [(what, up.id), ("name", up.name or "-"), ("stored", "new" if up.created else "identical content already stored")]
    for key in ("n_dof", "shape", "n_k", "basis", "stored_convention", "n_modes", "sha256"):
        if key in d:
            pairs.append((key, str(d[key])))
    return key_values(pairs)


def cmd_structure_upload(fx: Any, args: argparse.Namespace) -> int:
    units = json_arg(args.units, "--units")
    up = fx.upload_structure(args.mass, args.stiffness, labels=args.labels, units=units, name=args.name, format=args.format,
                             mass_name=args.mass_name, stiffness_name=args.stiffness_name)
    emit(args, up.raw, _render_upload(up, "structure"))
    return EXIT_OK


def cmd_matrix_upload(fx: Any, args: argparse.Namespace) -> int:
    up = fx.upload_matrix(args.file, name=args.name, format=args.format, matrix_name=args.matrix_name)
    emit(args, up.raw, _render_upload(up, "matrix"))
    return EXIT_OK


def cmd_aero_upload(fx: Any, args: argparse.Namespace) -> int:
    k = json_arg(args.k, "--k") if args.k is not None and args.k.lstrip().startswith(("[", "@")) else (
        None if args.k is None else [number(v, "--k") for v in args.k.split(",")])
    dofs = json_arg(args.dofs, "--dofs") if args.dofs is not None and args.dofs.lstrip().startswith(("[", "@")) else (
        None if args.dofs is None else [int(number(v, "--dofs")) for v in args.dofs.split(",")])
    up = fx.upload_aero(args.file, mach=args.mach, semichord=args.semichord, convention=args.convention, basis=args.basis,
                        k=k, n_control=args.n_control, n_gust=args.n_gust, dofs=dofs,
                        units=json_arg(args.units, "--units"), name=args.name)
    emit(args, up.raw, _render_upload(up, "aero"))
    return EXIT_OK


def cmd_modal_upload(fx: Any, args: argparse.Namespace) -> int:
    up = fx.upload_modal_basis(args.file, units=json_arg(args.units, "--units"), name=args.name)
    emit(args, up.raw, _render_upload(up, "modal basis"))
    return EXIT_OK


def register(c: Commands) -> None:
    st = c.group("structure", "Finite-element structures (M, K).")
    q = c.leaf(st, "upload", cmd_structure_upload, "Upload a structure: mass and stiffness matrices.")
    q.add_argument("mass", help="Mass matrix file (.npz, .npy, .mtx, op4, dmig, mat, hdf5).")
    q.add_argument("stiffness", help="Stiffness matrix file.")
    q.add_argument("--labels", help="DOF labels file: JSON [[grid, comp], ...] or CSV.")
    q.add_argument("--units", help='Units as JSON (or @file), e.g. \'{"mass":"kg","length":"m"}\'.')
    q.add_argument("--name")
    q.add_argument("--format", help="File format override.")
    q.add_argument("--mass-name", help="Matrix name inside a multi-matrix mass file.")
    q.add_argument("--stiffness-name", help="Matrix name inside a multi-matrix stiffness file.")
    c.leaf(st, "show", show_command("get_structure", "structure"), "Show a structure.").add_argument("id")
    c.listing(st, list_command("list_structures", ("id", "name", "n_dof", "has_labels", "created_at")), "List structures.")

    mx = c.group("matrix", "Single sparse matrices (ΔK/ΔM patterns).")
    q = c.leaf(mx, "upload", cmd_matrix_upload, "Upload one sparse matrix.")
    q.add_argument("file")
    q.add_argument("--name")
    q.add_argument("--format")
    q.add_argument("--matrix-name", help="Matrix name inside a multi-matrix file.")
    c.leaf(mx, "show", show_command("get_matrix", "matrix"), "Show a matrix.").add_argument("id")
    c.listing(mx, list_command("list_matrices", ("id", "name", "shape", "created_at")), "List matrices.")

    ae = c.group("aero", "Generalized aerodynamic force tables Q(ik).")
    q = c.leaf(ae, "upload", cmd_aero_upload, "Upload a GAF table.")
    q.add_argument("file", help=".npz with Q (n_k, rows, cols) complex and optionally k, or a .npy Q.")
    q.add_argument("--mach", type=float, required=True)
    q.add_argument("--semichord", type=float, required=True, help="Reference semichord b (k = omega b / V).")
    q.add_argument("--convention", choices=("nastran", "eq14"), required=True,
                   help="nastran: M x'' + K x = q Q x; eq14: aero on the left (K + q Q(0)).")
    q.add_argument("--basis", choices=("physical", "modal"), required=True)
    q.add_argument("--k", help="Reduced frequencies, comma separated or JSON, when not in the file.")
    q.add_argument("--n-control", type=int, default=0)
    q.add_argument("--n-gust", type=int, default=0)
    q.add_argument("--dofs", help="Physical basis: 0-based DOF of each row, comma separated or JSON.")
    q.add_argument("--units", help="Units as JSON (or @file).")
    q.add_argument("--name")
    c.leaf(ae, "show", show_command("get_aero", "aero dataset"), "Show an aero dataset.").add_argument("id")
    c.listing(ae, list_command("list_aero", ("id", "name", "basis", "n_k", "mach", "semichord")), "List aero datasets.")

    mb = c.group("modal-basis", "External fictitious-mass modal bases.")
    q = c.leaf(mb, "upload", cmd_modal_upload, "Upload a modal basis (.npz with omega_f, GM_f, phi_f, Mf).")
    q.add_argument("file")
    q.add_argument("--units")
    q.add_argument("--name")
    c.leaf(mb, "show", show_command("get_modal_basis", "modal basis"), "Show a modal basis.").add_argument("id")
