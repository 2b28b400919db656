"""``fictus example export DIR``: the bundled wing-with-store example as upload files.

Writes the files the README's upload walk-through names: ``M.npz`` and ``K.npz``
(scipy.sparse), ``labels.json`` ((grid, component) per DOF) and ``gaf.npz``
(the strip-theory GAF table ``Q`` (n_k, n_dof, n_dof) on the physical DOFs, in
the Eq. 14 sign, with its reduced frequencies ``k``; k = omega b / V with b the
reference semichord).  Works offline: no service is contacted.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from app.cli.args import EXIT_OK, Commands, UsageError
from app.cli.output import emit, key_values


def export_example(directory: Path) -> dict[str, Any]:
    """Write the example's upload files into ``directory``; returns what was written and the upload settings."""
    import numpy as np
    import scipy.sparse as sp

    from app.examples.bundled import example_aero, example_wing

    wing = example_wing()
    aero = example_aero(wing)
    directory.mkdir(parents=True, exist_ok=True)
    files = {"mass": directory / "M.npz", "stiffness": directory / "K.npz", "labels": directory / "labels.json",
             "aero": directory / "gaf.npz"}
    sp.save_npz(files["mass"], sp.csr_matrix(wing.M))
    sp.save_npz(files["stiffness"], sp.csr_matrix(wing.K))
    files["labels"].write_text(json.dumps(np.asarray(wing.dof_labels, dtype=int).tolist()))
    np.savez(files["aero"], Q=np.asarray(aero["Q"]), k=np.asarray(aero["k"], dtype=float))
    labels = np.asarray(wing.dof_labels, dtype=int)
    wing_end, store_end = (labels[d].tolist() for d in wing.spring_dofs)
    return {
        "directory": str(directory),
        "files": {k: str(v) for k, v in files.items()},
        "n_dof": int(wing.K.shape[0]),
        "units": {k: wing.units[k] for k in ("mass", "length", "time")},
        "spring": {"name": "k_theta", "nominal": float(wing.k_theta), "units": wing.units.get("k_theta"),
                   "sites": [{"grid": wing_end[0], "component": wing_end[1]},
                             {"grid": store_end[0], "component": store_end[1]}]},
        "aero": {"mach": aero["mach"], "semichord": aero["semichord"], "convention": aero["convention"],
                 "basis": aero["basis"], "units": aero["units"]},
    }


def cmd_example_export(_fx: Any, args: argparse.Namespace) -> int:
    target = Path(args.directory)
    if target.exists() and not target.is_dir():
        raise UsageError(f"DIR: {target} exists and is not a directory")
    out = export_example(target)
    s, a = out["spring"], out["aero"]
    pairs = [*((f"wrote {k}", v) for k, v in out["files"].items()),
             ("DOFs", str(out["n_dof"])), ("units", json.dumps(out["units"])),
             ("spring k_theta", f"nominal {s['nominal']:g} {s['units']} between "
                                f"{'/'.join(str(x) for x in s['sites'][0].values())} and "
                                f"{'/'.join(str(x) for x in s['sites'][1].values())} (grid/component)"),
             ("aero upload", f"--mach {a['mach']:g} --semichord {a['semichord']:g} --convention {a['convention']} "
                             f"--basis {a['basis']}")]
    emit(args, out, key_values(pairs))
    return EXIT_OK


def register(c: Commands) -> None:
    ex = c.group("example", "The bundled example (wing with a tip store on a pitch spring).")
    q = c.leaf(ex, "export", cmd_example_export, "Write M.npz, K.npz, labels.json and gaf.npz of the example to DIR.")
    q.add_argument("directory", metavar="DIR")
    q.set_defaults(offline=True)
