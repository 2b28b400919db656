"""Request and response examples for every operation of the OpenAPI document.

The routers declare what they accept; this module adds what a call looks like.
:func:`install_examples` wraps ``app.openapi`` so that the generated document is
post-processed once: each operation gets named request-body examples, an
example of its success response and ``application/problem+json`` examples of
its typical errors (401, 404, 422 ...), replacing FastAPI's default 422 entry,
which describes a body the service never sends.

Every example is taken from the bundled example model
(:mod:`app.examples.bundled`): the 73-DOF wing with a tip store on the pitch
spring ``k_theta`` (nominal 470 N·m/rad, decoupled 16.45 N·m/rad, i.e. 96.5 %
softer), 14 fictitious-mass modes with one fictitious pitch inertia of
0.0316 kg·m² at the wing end of the spring, strip-theory GAFs fitted with
Roger's method (three lag roots, 42 aerodynamic states), matched flight at sea
level (ρ = 1.225 kg/m³, V = 1-110 m/s).  The numbers are those the service
returns for these requests, rounded; long arrays are cut to their first
entries.  ``tests/test_openapi_examples.py`` sends every request example to a
live service and compares each success example with the real answer.

Operations are keyed by ``(METHOD, path template)``; an operation without an
entry still gets generic problem examples, and :func:`missing_examples` lists it.

Examples
--------
>>> from fastapi import FastAPI
>>> app = FastAPI()
>>> @app.get("/healthz")
... def healthz() -> dict[str, str]:
...     return {"status": "ok"}
>>> install_examples(app)
>>> app.openapi()["paths"]["/healthz"]["get"]["responses"]["200"]["content"]["application/json"]["example"]["status"]
'ok'
"""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass, field
from typing import Any

from fastapi import FastAPI

PROBLEM = "application/problem+json"
PROBLEM_BASE = "https://fictus.dev/problems/"

# Identifiers used throughout the examples (the service's own formats: prefix + uuid4 hex).
STRUCTURE_ID = "st_8af91310fbcb44949cb48389ac5f4e10"
AERO_ID = "ae_769ba8e30b824bb58c949c829316bf96"
MATRIX_ID = "mx_d8143c06472d4f069f8455ed20d68da3"
MODAL_BASIS_ID = "mb_fd922b1854484b6d8aa2fdf934e373a1"
MODEL_ID = "md_73488ee807b24027a65885ce3bcc9b9a"
BUILD_JOB_ID = "job_575a3afc61cc4d10a57a9995ec23b2e7"
SWEEP_JOB_ID = "job_9bdd3d235f7f424fb5e69227f47708d1"
VALIDATION_JOB_ID = "job_4b1a150d7cb1497494d65b2b9681ffa8"
CONTROL_AERO_ID = "ae_4f0b2d6c8e1a4b7d9c3e5f7a1b2c3d4e"
CONTROL_MODEL_ID = "md_397247d72b18495d8eddc32fd1f6c39c"
EXAMPLE_IDS = {
    "structure": STRUCTURE_ID,
    "aero": AERO_ID,
    "matrix": MATRIX_ID,
    "modal_basis": MODAL_BASIS_ID,
    "model": MODEL_ID,
    "build_job": BUILD_JOB_ID,
    "sweep_job": SWEEP_JOB_ID,
    "validation_job": VALIDATION_JOB_ID,
    "control_aero": CONTROL_AERO_ID,
    "control_model": CONTROL_MODEL_ID,
}
"""Every identifier the examples use, by what it names (tests substitute real ones)."""

PATH_PARAMETERS = {
    "structure_id": STRUCTURE_ID,
    "aero_id": AERO_ID,
    "matrix_id": MATRIX_ID,
    "basis_id": MODAL_BASIS_ID,
    "model_id": MODEL_ID,
    "job_id": SWEEP_JOB_ID,
}
"""Example value of each path parameter (a sweep job, so that ``/download`` works too)."""

_NOT_FOUND = {
    "structure_id": ("structure_id", "structure {} not found"),
    "aero_id": ("aero_id", "aero dataset {} not found"),
    "matrix_id": ("matrix_id", "matrix {} not found"),
    "basis_id": ("modal_basis_id", "modal basis {} not found"),
    "model_id": ("model_id", "model {} not found"),
    "job_id": ("job_id", "job {} not found"),
}
"""Path parameter → (field, detail) of the service's 404."""

# --- the bundled example model, as the service describes it -----------------------------

K_THETA_NOMINAL = 470.0
"""Nominal pitch-spring stiffness of the bundled example, N·m/rad (coupled store)."""
K_THETA_DECOUPLED = 16.45
"""The decoupled spring, 3.5 % of nominal, N·m/rad."""
MATCHED = {"condition": "matched", "density": 1.225, "V_range": [1.0, 110.0]}
"""Matched flight at sea-level density over the example's speed range (m/s)."""
NONMATCHED = {"condition": "nonmatched", "velocity": 47.6, "q_range": [0.0, 3000.0]}
"""Fixed V near the decoupled flutter speed, q swept (Pa): the paper's root-locus setting."""
UNITS = {"mass": "kg", "length": "m", "time": "s", "angle": "rad", "k_theta": "N*m/rad"}
AERO_UNITS = {"length": "m", "mass": "kg", "time": "s", "dynamic_pressure": "Pa"}
CREATED = "2026-12-13T20:27:01.000544"

_DEFINITION = {
    "structure_id": STRUCTURE_ID,
    "name": "example: wing + tip store on a pitch spring",
    "n_modes": 14,
    "fictitious_masses": [{"sites": [{"dof": 71}], "value": 0.0316}],
    "variations": [
        {"name": "k_theta", "kind": "spring", "sites": [{"dof": 71}, {"dof": 72}], "nominal": K_THETA_NOMINAL,
         "units": "N*m/rad"}
    ],
    "basic": {"k_theta": K_THETA_NOMINAL},
    "damping": 0.01,
    "aero": {"dataset_id": AERO_ID, "rfa": {"method": "roger", "lag_roots": [-0.02, -0.1, -0.5]}},
}

ACTUATOR_THIRD_ORDER = [6.6974e6, 78167.0, 414.69]
"""[a0, a1, a2] of a0/(s³ + a2 s² + a1 s + a0): poles at 30 Hz (real) and 30 Hz, ζ = 0.6 (pair)."""

_CONTROL = {
    "surfaces": [None],
    "actuators": [{"third_order": ACTUATOR_THIRD_ORDER}],
    "sensors": [{"name": "tip_pitch_rate", "sites": [{"grid": 124, "component": 5}], "kind": "velocity"}],
    "law": {"gain": [[0.02]]},
}
"""The example wing's outboard trailing-edge flap with tip pitch-rate feedback (app.examples.wing_control)."""

_CONTROL_DEFINITION = {
    **_DEFINITION,
    "name": "example: wing + tip store, flap and pitch-rate feedback",
    "aero": {"dataset_id": CONTROL_AERO_ID, "rfa": {"method": "roger", "lag_roots": [-0.02, -0.1, -0.5]}},
    "control": _CONTROL,
}

_STORED_DEFINITION = {
    "structure_id": STRUCTURE_ID,
    "modal_basis_id": None,
    "name": "example: wing + tip store on a pitch spring",
    "n_modes": 14,
    "fictitious_masses": [{"sites": [{"dof": 71, "grid": None, "component": None}], "value": 0.0316, "matrix": None}],
    "variations": [
        {"name": "k_theta", "kind": "spring",
         "sites": [{"dof": 71, "grid": None, "component": None}, {"dof": 72, "grid": None, "component": None}],
         "weights": None, "stiffness_matrix_id": None, "mass_matrix_id": None, "nominal": K_THETA_NOMINAL,
         "units": "N*m/rad"}
    ],
    "basic": {"k_theta": K_THETA_NOMINAL},
    "damping": 0.01,
    "error_threshold": None,
    "backend": "auto",
    "aero": {"dataset_id": AERO_ID, "rfa": {
        "method": "roger", "lag_roots": [-0.02, -0.1, -0.5], "n_lags": 8, "k_f": None, "zero_A2_columns": [],
        "weighting": "normalized", "design_dynamic_pressure": None, "design_velocity": None, "widening_cycles": 2,
        "q0": "table", "max_iter": 1000, "tol": 1e-06}},
    "control": None,
}

_SUMMARY = {
    "n_dof": 73,
    "source": "structure",
    "n_modes": 14,
    "parameters": ["k_theta"],
    "nominal": {"k_theta": K_THETA_NOMINAL},
    "basic": {"k_theta": K_THETA_NOMINAL},
    "basic_frequencies_hz": [3.1862, 13.182, 26.417, 49.483],
    "basic_frequencies_rad_s": [20.02, 82.823, 165.98, 310.91],
    "fictitious_frequencies_hz": [3.1861, 8.9263, 26.19, 33.999],
    "fictitious_modes": [13],
    "basic_error_estimate": [5.1402e-11, 1.6841e-06, 1.4473e-07, 3.2341e-05],
    "fictitious_dofs": [71],
    "diagnostics": {"factorization_backend": "dense", "time_modes_s": 0.0054, "time_reduce_s": 0.0035,
                    "time_total_s": 0.0371},
    "aero": {
        "dataset_id": AERO_ID, "mach": 0.0, "semichord": 0.15, "k": [0.0, 0.02, 0.05, 0.1], "method": "roger",
        "weighting": "normalized", "design_dynamic_pressure": None, "design_velocity": None,
        "lag_roots": [-0.02, -0.1, -0.5], "n_aero_states": 42, "n_control": 0, "n_gust": 0,
        "fit_rms_error_max": 0.0095464, "fit_max_error_max": 0.013279,
        "k_rms_error": [0.0, 0.0047005, 0.0055476, 0.0060381], "iterations": 1, "time_fit_s": 0.0343,
    },
}


def _job(job_id: str, kind: str, status: str = "succeeded", result: dict[str, Any] | None = None) -> dict[str, Any]:
    done = status == "succeeded"
    return {
        "id": job_id, "kind": kind, "status": status, "attempt": 1 if done else 0, "max_attempts": 3,
        "progress_stage": "done" if done else "queued", "progress_percent": 100.0 if done else 0.0, "error": None,
        "model_id": MODEL_ID, "result": result,
        "created_at": "2026-12-13T20:27:02.837579Z", "started_at": "2026-12-13T20:27:02.839671Z" if done else None,
        "finished_at": "2026-12-13T20:27:02.849762Z" if done else None,
    }


_BUILD_JOB = _job(BUILD_JOB_ID, "build", result={
    "result_sha256": "8f15065bbdf322e05f90a2f63699191c663f92e9a7d8460bae8349542c951e94"})

_MODEL = {
    "id": MODEL_ID,
    "name": "example: wing + tip store on a pitch spring",
    "structure_id": STRUCTURE_ID,
    "modal_basis_id": None,
    "status": "ready",
    "build_version": 1,
    "definition": _STORED_DEFINITION,
    "summary": _SUMMARY,
    "error": None,
    "job": _BUILD_JOB,
    "created_at": CREATED,
}

_VALIDATION_RESULT = {
    "variation": {"k_theta": K_THETA_DECOUPLED},
    "modes": [
        {"mode": 1, "fm_frequency_hz": 3.1489, "direct_frequency_hz": 3.1489, "error_percent": 0.00047734,
         "error_estimate": 9.3792e-06},
        {"mode": 2, "fm_frequency_hz": 5.0444, "direct_frequency_hz": 5.0439, "error_percent": 0.011081,
         "error_estimate": 0.00011611},
        {"mode": 3, "fm_frequency_hz": 25.721, "direct_frequency_hz": 25.72, "error_percent": 0.00011786,
         "error_estimate": 3.4484e-06},
        {"mode": 4, "fm_frequency_hz": 31.724, "direct_frequency_hz": 31.723, "error_percent": 0.0019767,
         "error_estimate": 3.8088e-05},
    ],
    "max_abs_error_percent": 0.011081,
    "direct_solve_seconds": 0.0104,
}

_SWEEP_RESULT = {
    "model_id": MODEL_ID,
    "parameters": ["k_theta"],
    "shape": [3],
    "values": [[16.45], [100.0], [470.0]],
    "all_parameters": ["k_theta"],
    "frequency_hz": [[3.1489, 5.0444, 25.721], [3.1828, 9.964, 26.146], [3.1862, 13.182, 26.417]],
    "flagged": [[False, False, False], [False, False, False], [False, False, False]],
    "flutter_dynamic_pressure": [1389.9, 2601.5, 4977.8],
    "flutter_frequency_hz": [27.656, 29.322, 7.814],
    "flutter_mode": [4, 4, 2],
    "divergence_dynamic_pressure": [4042.0, 4042.0, 4042.0],
    "warnings": [],
}

_SWEEP_JOB_RESULT = {
    "model_id": MODEL_ID,
    "parameters": ["k_theta"],
    "shape": [12],
    "values": [[16.45], [25.0], [40.0]],
    "all_parameters": ["k_theta"],
    "frequency_hz": [[3.1489, 5.0444, 25.721, 31.724], [3.166, 6.0343, 25.799, 32.261],
                     [3.1753, 7.3011, 25.908, 33.206]],
    "flagged": [[False, False, False, False], [False, False, False, False], [False, False, False, False]],
    "flutter_dynamic_pressure": [1389.9, 1483.8, 1674.0],
    "flutter_frequency_hz": [27.656, 27.837, 28.143],
    "flutter_mode": [4, 4, 4],
    "divergence_dynamic_pressure": [4042.0, 4042.0, 4042.0],
    "warnings": [],
}
"""The sweep-jobs example's result (12 points, 4 modes); lists cut to the first three points."""

_SWEEP_JOB_CSV = (
    "k_theta,f1_hz,f2_hz,f3_hz,f4_hz,flutter_q,flutter_frequency_hz,flutter_mode,divergence_q\n"
    "16.45,3.148943798855771,5.044425848355533,25.720516286064395,31.723901234028588,1389.9136843209474,"
    "27.656247528515653,4,4042.019378288933\n"
    "25.0,3.1660049096752525,6.03431756075703,25.79903344733418,32.261282029197076,1483.846409774893,"
    "27.83677483087312,4,4042.0194317198884\n"
)

_SWEEP_CSV = (
    "k_theta,f1_hz,f2_hz,f3_hz,flutter_q,flutter_frequency_hz,flutter_mode,divergence_q\n"
    "16.45,3.148943798855771,5.044425848355533,25.720516286064395,1389.9136843209474,27.656247528515653,4,4042.019378288933\n"
    "100.0,3.182821335138399,9.963958609800702,26.14629599710715,2601.459749067236,29.322362923330388,4,4042.0195088178057\n"
    "470.0,3.1862141147377865,13.181763747077673,26.416501328586033,4977.762178185063,7.814005740573481,2,4042.0195289551652\n"
)

_SVG = ('<?xml version="1.0" encoding="utf-8" standalone="no"?>\n'
        '<svg xmlns="http://www.w3.org/2000/svg" width="252pt" height="244.8pt" viewBox="0 0 252 244.8" version="1.1">'
        '<g id="figure_1">…</g></svg>')


def _crossing(kind: str, direction: str, q: float, V: float, omega: float, f: float, k: float, eig: list[float],
              slope: float | None, branch: dict[str, Any], participation: list[float], main: list[int],
              density: float | None = 1.225, method: str = "state-space") -> dict[str, Any]:
    return {
        "type": kind, "direction": direction, "dynamic_pressure": q, "velocity": V, "density": density,
        "omega_rad_s": omega, "frequency_hz": f, "reduced_frequency": k, "eigenvalue": eig, "slope": slope,
        "branch": branch, "participation": participation, "main_participants": main, "valid": True,
        "method": method, "q_rtol": 1e-06,
    }


# k_theta = 470 N·m/rad, matched sea-level flight: the store-pitch branch (13.18 Hz at q = 0)
# flutters at 7.81 Hz, after a static divergence of the first lag root.
_FLUTTER_NOMINAL = _crossing(
    "flutter", "destabilizing", 4977.8, 90.15, 49.097, 7.814, 0.081692, [1.8403e-15, 49.097], 0.0068341,
    {"kind": "structural", "mode": 2, "frequency_hz_at_q0": 13.182},
    [1.0, 0.092234, 0.10258, 0.029534, 0.0021512, 0.0019762, 0.00056745, 0.00064814, 0.00012711, 2.8725e-05,
     0.00015118, 2.8463e-05, 2.0688e-05, 2.0102e-06], [1, 3])
_DIVERGENCE_NOMINAL = _crossing(
    "divergence", "destabilizing", 4042.0, 81.236, 0.0, 0.0, 0.0, [-1.1491e-15, 4.6096e-09], 0.0052342,
    {"kind": "lag", "mode": None, "frequency_hz_at_q0": 0.00023343},
    [1.0, 0.011704, 0.018575, 0.0057448, 0.00036229, 0.00031002, 0.00011377, 0.00012533, 2.4671e-05, 1.4184e-06,
     2.8157e-05, 5.3343e-06, 3.9347e-06, 4.7703e-08], [1])

_FLUTTER = {
    "model_id": MODEL_ID,
    "build_version": 1,
    "variation": {"k_theta": K_THETA_NOMINAL},
    "method": "state_space",
    "loop": "open",
    "damping": "GB_ba",
    "flight": {"condition": "matched", "velocity": None, "density": 1.225, "q_range": None, "V_range": [1.0, 110.0],
               "n_points": None},
    "flutter": _FLUTTER_NOMINAL,
    "divergence": _DIVERGENCE_NOMINAL,
    "crossings": [_DIVERGENCE_NOMINAL, _FLUTTER_NOMINAL],
    "spurious": [],
    "k_range": [0.0, 1.5],
    "warnings": [],
}

_FREQUENCIES = {
    "model_id": MODEL_ID,
    "build_version": 1,
    "parameters": ["k_theta"],
    "n_cases": 1,
    "n_modes": 4,
    "values": [[K_THETA_DECOUPLED]],
    "frequency_hz": [[3.1489, 5.0444, 25.721, 31.724]],
    "omega_rad_s": [[19.785, 31.695, 161.61, 199.33]],
    "error_estimate": [[9.3792e-06, 0.00011611, 3.4484e-06, 3.8088e-05]],
    "flagged": [[False, False, False, False]],
    "error_threshold": 0.002,
    "unstable": [[False, False, False, False]],
}

_ROOT_LOCUS = {
    "model_id": MODEL_ID,
    "variation": {"k_theta": K_THETA_DECOUPLED},
    "dynamic_pressure": [7.4112e-05, 0.6125, 12.926],
    "velocity": [0.011, 1.0, 4.5939],
    "branches": [
        {"kind": "structural", "mode": 1, "re": [-0.19542, -0.24519, -0.4591], "im": [19.635, 19.635, 19.687],
         "frequency_hz": [3.125, 3.125, 3.1332], "damping_ratio": [0.0099521, 0.012484, 0.023314]},
        {"kind": "structural", "mode": 2, "re": [-0.31642, -0.32629, -0.36242], "im": [31.661, 31.661, 31.661],
         "frequency_hz": [5.0391, 5.0391, 5.0391], "damping_ratio": [0.0099935, 0.010305, 0.011441]},
    ],
    "unresolved_steps": 0,
    "warnings": [],
}

_STATE_SPACE = {
    "model_id": MODEL_ID,
    "variation": {"k_theta": K_THETA_DECOUPLED},
    "dynamic_pressure": 1389.9,
    "velocity": 47.64,
    "states": ["xi_1", "xi_2", "xi_3"],
    "inputs": None,
    "A": [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
    "warnings": [],
}

_FREQUENCY_RESPONSE = {
    "variation": {"k_theta": K_THETA_NOMINAL},
    "omega_rad_s": [1.0, 1.0353, 1.0719],
    "outputs": ["tip_pitch_rate"],
    "inputs": ["delta_c1"],
    "magnitude_db": [[[-10.836]], [[-10.526]], [[-10.215]]],
    "phase_deg": [[[-86.411]], [[-86.295]], [[-86.177]]],
    "real": [[[0.017979]], [[0.019233]], [[0.020572]]],
    "imag": [[[-0.28664]], [[-0.29703]], [[-0.30782]]],
    "margins": {"gain_margin_db": 8.9935, "phase_margin_deg": 67.64, "phase_crossover_rad_s": 134.49,
                "gain_crossover_rad_s": 88.278},
}
"""Coupled spring at the design point: (n_points, n_outputs, n_inputs) arrays, the first three frequencies."""

_TIME_RESPONSE = {
    "variation": {"k_theta": K_THETA_NOMINAL},
    "loop": "closed",
    "t": [0.0, 0.002004, 0.004008],
    "outputs": ["tip_pitch_rate"],
    "y": [[0.0], [-0.0012929], [-0.0077399]],
    "deflections": [[0.0], [7.2772e-05], [0.00046876]],
}

_RFA = {
    "A0": [[-0.020992, 3.0221, 0.23696], [0.0041315, -0.59875, -0.042429], [0.022157, -3.4598, -0.027922]],
    "A1": [[1.1806, 2.8176, -0.83059], [-0.24054, 1.4343, 0.32041], [-1.0483, -3.1424, 2.9323]],
    "A2": [[1.185, 0.498, -1.0014], [0.52159, 0.49915, -0.59487], [-0.99975, -0.56815, 2.921]],
    "D": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
    "E": [[-0.0062805, -0.12144, -0.00328], [0.0012036, 0.02406, 0.0003441], [0.0054493, 0.13922, -0.016343]],
    "R": [-0.02, -0.02, -0.02],
    "lag_roots": [-0.02, -0.1, -0.5],
    "k": [0.0, 0.02, 0.05],
    "rms_error": [[0.0011099, 0.0044552, 0.0016578], [0.00050779, 0.0013633, 0.00059498]],
    "max_error": [[0.0015767, 0.005978, 0.0023422], [0.00072137, 0.0018293, 0.00084182]],
    "k_rms_error": [0.0, 0.0047005, 0.0055476],
    "k_max_error": [0.0, 0.0099198, 0.012572],
    "history": [0.035853],
    "k_f": [None, None, None],
    "zero_A2_columns": [],
    "method": "roger",
    "weighting": "normalized",
    "semichord": 0.15,
    "mach": 0.0,
    "design_dynamic_pressure": None,
    "design_velocity": None,
    "n_aero_states": 42,
    "n_control": 0,
    "n_gust": 0,
    "convention": "eq14: M x'' + B x' + K x + q Q(s b/V) x = 0",
}

_STRUCTURE = {
    "id": STRUCTURE_ID,
    "name": "wing + tip store",
    "n_dof": 73,
    "nnz": {"mass": 541, "stiffness": 307},
    "sha256": "c95919898972d7e262b716cdde24fdd318cb66e31a3bf9d0f37076f5315ec4bb",
    "has_labels": True,
    "units": UNITS,
    "meta": {},
    "created_at": CREATED,
}

_MATRIX = {
    "id": MATRIX_ID,
    "name": "dK per unit k_theta, grid 124 to 900 (R2)",
    "shape": [73, 73],
    "nnz": 4,
    "sha256": "224228ab8ad5b769d1ad8c16c23f724db772aed5aead6f487bb56f9b3ab35de4",
    "meta": {},
    "created_at": CREATED,
}

_AERO = {
    "id": AERO_ID,
    "name": "example: strip theory (Theodorsen) on the wing",
    "mach": 0.0,
    "semichord": 0.15,
    "basis": "physical",
    "declared_convention": "eq14",
    "stored_convention": "eq14",
    "n_k": 14,
    "k": [0.0, 0.02, 0.05, 0.1],
    "shape": [14, 73, 73],
    "n_control": 0,
    "n_gust": 0,
    "dofs": [0, 1, 2, 3],
    "units": AERO_UNITS,
    "sha256": "4c3b08dd0882056f5411bc15e066e56002c85ceb7959c1aca611a228bd08e957",
    "created_at": CREATED,
}

_MODAL_BASIS = {
    "id": MODAL_BASIS_ID,
    "name": "wing FM modes at the spring ends and the tip",
    "n_modes": 14,
    "n_dof": 3,
    "has_labels": True,
    "units": UNITS,
    "sha256": "4b2a07d847c61e726b8773fdaecd8fcad35003fa6fada553b0c351f57b1e2033",
    "created_at": CREATED,
}


def _page(items: list[dict[str, Any]]) -> dict[str, Any]:
    return {"items": items, "total": len(items), "limit": 50, "offset": 0, "next_offset": None}


def _named(**examples: tuple[str, Any]) -> dict[str, dict[str, Any]]:
    """Named OpenAPI examples from ``name=(summary, value)``; the first is the primary one."""
    return {name: {"summary": summary, "value": value} for name, (summary, value) in examples.items()}


def _created(body: dict[str, Any]) -> dict[str, Any]:
    return {**body, "deduplicated": False}


# --- the per-operation table ---------------------------------------------------------------


@dataclass(frozen=True)
class OperationExamples:
    """Examples of one operation.

    ``request``: named JSON body examples (the first is sent by the tests and
    matches ``success``); ``form``: multipart field values, files named by
    their file name, with ``files`` giving each file part's content type;
    ``success``: media type → example of the success response;
    ``errors``: status → (description, problem detail, field) of typical
    errors beyond the generic 401/404/422; ``extra``: further documented
    responses, status → (description, JSON example).
    """

    success: dict[str, Any]
    request: dict[str, dict[str, Any]] | None = None
    form: dict[str, Any] | None = None
    files: dict[str, str] = field(default_factory=dict)
    errors: dict[int, tuple[str, str, str | None]] = field(default_factory=dict)
    extra: dict[int, tuple[str, Any]] = field(default_factory=dict)
    drop_media: tuple[str, ...] = ()
    path_params: dict[str, str] = field(default_factory=dict)
    """Path parameters other than :data:`PATH_PARAMETERS` (e.g. a model with a control system)."""
    invalid: tuple[str, str] | None = None
    """(field, detail) of the operation's typical 422."""


NPZ = "application/x-npz, application/octet-stream"

EXAMPLES: dict[tuple[str, str], OperationExamples] = {
    ("POST", "/v1/structures"): OperationExamples(
        form={"mass": "M.npz", "stiffness": "K.npz", "labels": "labels.json", "units": json.dumps(UNITS),
              "name": "wing + tip store"},
        files={"mass": NPZ, "stiffness": NPZ, "labels": "application/json, text/csv"},
        success={"application/json": _created(_STRUCTURE)},
        extra={200: ("Identical content was already stored: the existing structure.", {**_STRUCTURE, "deduplicated": True})},
        invalid=("mass", "unrecognised matrix file format (expected npz, npy, mtx, mat, hdf5, op4 or dmig)"),
    ),
    ("GET", "/v1/structures"): OperationExamples(success={"application/json": _page([_STRUCTURE])},
                                                 invalid=("limit", "limit: Input should be less than or equal to 500")),
    ("GET", "/v1/structures/{structure_id}"): OperationExamples(success={"application/json": _STRUCTURE}),
    ("POST", "/v1/matrices"): OperationExamples(
        form={"file": "dK_k_theta.npz", "name": _MATRIX["name"]},
        files={"file": NPZ},
        success={"application/json": _created(_MATRIX)},
        extra={200: ("Identical content was already stored: the existing matrix.", {**_MATRIX, "deduplicated": True})},
        invalid=("file", "unrecognised matrix file format (expected npz, npy, mtx, mat, hdf5, op4 or dmig)"),
    ),
    ("GET", "/v1/matrices"): OperationExamples(success={"application/json": _page([_MATRIX])},
                                               invalid=("limit", "limit: Input should be less than or equal to 500")),
    ("GET", "/v1/matrices/{matrix_id}"): OperationExamples(success={"application/json": _MATRIX}),
    ("POST", "/v1/aero"): OperationExamples(
        form={"file": "strip_theory_gaf.npz", "mach": 0.0, "semichord": 0.15, "convention": "eq14", "basis": "physical",
              "units": json.dumps(AERO_UNITS), "name": _AERO["name"]},
        files={"file": NPZ},
        success={"application/json": _created(_AERO)},
        extra={200: ("Identical table was already stored: the existing dataset.", {**_AERO, "deduplicated": True})},
        invalid=("semichord", "reference semichord b must be > 0"),
    ),
    ("GET", "/v1/aero"): OperationExamples(success={"application/json": _page([_AERO])},
                                           invalid=("limit", "limit: Input should be less than or equal to 500")),
    ("GET", "/v1/aero/{aero_id}"): OperationExamples(success={"application/json": _AERO}),
    ("POST", "/v1/modal-bases"): OperationExamples(
        form={"file": "fm_modes.npz", "units": json.dumps(UNITS), "name": _MODAL_BASIS["name"]},
        files={"file": NPZ},
        success={"application/json": _created(_MODAL_BASIS)},
        extra={200: ("Identical basis was already stored: the existing one.", {**_MODAL_BASIS, "deduplicated": True})},
        invalid=("file", "the archive lacks ['omega_f', 'GM_f'] (found ['KHH'])"),
    ),
    ("GET", "/v1/modal-bases/{basis_id}"): OperationExamples(success={"application/json": _MODAL_BASIS}),
    ("POST", "/v1/models"): OperationExamples(
        request=_named(
            bundled_wing_store=("The bundled example: pitch spring, one fictitious inertia, Roger RFA", _DEFINITION),
            grid_labels=("Sites by (grid, component) labels, frequencies only (no aerodynamics)", {
                "structure_id": STRUCTURE_ID,
                "name": "wing + store, sites by grid",
                "n_modes": 14,
                "fictitious_masses": [{"sites": [{"grid": 124, "component": 5}], "value": 0.0316}],
                "variations": [{"name": "k_theta", "kind": "spring", "nominal": K_THETA_NOMINAL, "units": "N*m/rad",
                                "sites": [{"grid": 124, "component": 5}, {"grid": 900, "component": 5}]}],
                "basic": {"k_theta": K_THETA_DECOUPLED},
                "damping": 0.02,
            }),
            minimum_state=("Minimum-State fit (Eq. 13) with Karpel's physical weighting at the design point", {
                **_DEFINITION,
                "name": "wing + store, Minimum-State RFA",
                "aero": {"dataset_id": AERO_ID, "rfa": {
                    "method": "minimum_state", "n_lags": 8, "k_f": 0.5, "weighting": "physical",
                    "design_dynamic_pressure": 3000.0, "design_velocity": 70.0, "widening_cycles": 2}},
            }),
            flap_control=("With a flap (one control column of the GAF table), actuator, sensor and law",
                          _CONTROL_DEFINITION),
        ),
        success={"application/json": {**_MODEL, "status": "queued", "build_version": 0, "summary": None,
                                       "job": _job(BUILD_JOB_ID, "build", "queued")}},
        extra={200: ("The same definition was submitted before: the existing model.", _MODEL)},
        invalid=("structure_id", "structure_id: give exactly one of structure_id or modal_basis_id"),
    ),
    ("GET", "/v1/models"): OperationExamples(success={"application/json": _page([{**_MODEL, "job": None}])},
                                             invalid=("status", "status: String should match pattern '^(queued|building|ready|failed)$'")),
    ("GET", "/v1/models/{model_id}"): OperationExamples(success={"application/json": _MODEL}),
    ("POST", "/v1/models/{model_id}/frequencies"): OperationExamples(
        request=_named(
            decoupled=("One case: the decoupled spring, lowest four modes", {
                "variation": {"k_theta": K_THETA_DECOUPLED}, "n_modes": 4}),
            with_mode_shapes=("One case with φ_b χ_a at both ends of the spring", {
                "variation": {"k_theta": K_THETA_DECOUPLED}, "n_modes": 4,
                "mode_shape_dofs": [{"grid": 124, "component": 5}, {"grid": 900, "component": 5}]}),
            batch=("A batch: k_theta from decoupled to ten times nominal", {
                "batch": {"k_theta": [16.45, 47.0, 141.0, 470.0, 1410.0, 4700.0]}, "n_modes": 4}),
            cases=("Several cases, one object each", {
                "variations": [{"k_theta": K_THETA_NOMINAL}, {"k_theta": K_THETA_DECOUPLED}], "n_modes": 3}),
        ),
        success={"application/json": _FREQUENCIES},
        errors={413: ("Too many cases in one request (FICTUS_MAX_BATCH).",
                      "100001 variations exceed the limit of 100000 per request", "batch")},
        invalid=("variation", "unknown variation name(s) ['k_phi']; this model has ['k_theta']"),
    ),
    ("POST", "/v1/models/{model_id}/validations"): OperationExamples(
        request=_named(
            decoupled=("Compare the lowest four modes with a direct solution at the decoupled spring", {
                "variation": {"k_theta": K_THETA_DECOUPLED}, "n_modes": 4}),
            basic=("The basic case, all modes but the fictitious one", {"variation": {}}),
        ),
        success={"application/json": _job(VALIDATION_JOB_ID, "validate", "queued")},
        errors={409: ("The model is not ready, or has no finite-element model.",
                      f"model {MODEL_ID} is building; validations need a ready model", "model_id")},
        invalid=("variation", "unknown variation name(s) ['k_phi']; this model has ['k_theta']"),
    ),
    ("GET", "/v1/jobs"): OperationExamples(
        success={"application/json": _page([_BUILD_JOB, _job(VALIDATION_JOB_ID, "validate", result=_VALIDATION_RESULT)])},
        invalid=("limit", "limit: Input should be less than or equal to 500")),
    ("GET", "/v1/jobs/{job_id}"): OperationExamples(
        success={"application/json": _job(SWEEP_JOB_ID, "sweep", result=_SWEEP_JOB_RESULT)}),
    ("POST", "/v1/models/{model_id}/flutter"): OperationExamples(
        request=_named(
            matched_nominal=("Matched sea-level flight, nominal spring (470 N·m/rad)", {
                "variation": {"k_theta": K_THETA_NOMINAL}, "flight": MATCHED}),
            matched_decoupled=("Matched sea-level flight, decoupled spring (16.45 N·m/rad)", {
                "variation": {"k_theta": K_THETA_DECOUPLED}, "flight": MATCHED}),
            nonmatched_decoupled=("Nonmatched: fixed V = 47.6 m/s, q from 0 to 3000 Pa", {
                "variation": {"k_theta": K_THETA_DECOUPLED}, "flight": NONMATCHED, "method": "state_space"}),
            pk_decoupled=("p-k on the tabulated GAFs (no RFA), matched flight", {
                "variation": {"k_theta": K_THETA_DECOUPLED}, "flight": MATCHED, "method": "pk"}),
        ),
        success={"application/json": _FLUTTER},
        errors={409: ("The model has no aerodynamics.", "this model has no aerodynamics; define it with an 'aero' section",
                      "model_id")},
        invalid=("flight.V_range", "flight.V_range: must be [low, high] with 0 <= low < high"),
    ),
    ("POST", "/v1/models/{model_id}/root-locus"): OperationExamples(
        request=_named(
            json_matched=("Branches vs q as JSON, decoupled spring, matched flight", {
                "variation": {"k_theta": K_THETA_DECOUPLED}, "flight": MATCHED}),
            svg_nonmatched=("Root-locus plot (SVG) at fixed V, symbols every 250 Pa", {
                "variation": {"k_theta": K_THETA_DECOUPLED}, "flight": NONMATCHED, "format": "svg",
                "symbol_every": 250.0}),
            vg_png=("V-g / V-f plot (PNG), nominal spring", {
                "variation": {"k_theta": K_THETA_NOMINAL}, "flight": MATCHED, "format": "png", "plot": "vg"}),
        ),
        success={"application/json": _ROOT_LOCUS, "image/svg+xml": _SVG},
        errors={409: ("The model has no aerodynamics.", "this model has no aerodynamics; define it with an 'aero' section",
                      "model_id")},
        invalid=("flight.q_range", "flight.q_range: nonmatched conditions need q_range"),
    ),
    ("POST", "/v1/models/{model_id}/state-space"): OperationExamples(
        request=_named(
            at_flutter=("A (70 states: 14 + 14 + 42 lags) at the decoupled flutter point", {
                "variation": {"k_theta": K_THETA_DECOUPLED}, "dynamic_pressure": 1389.9, "velocity": 47.64}),
            npz=("The same as an .npz download", {
                "variation": {"k_theta": K_THETA_DECOUPLED}, "dynamic_pressure": 1389.9, "velocity": 47.64,
                "format": "npz"}),
        ),
        success={"application/json": _STATE_SPACE},
        errors={409: ("The model has no aerodynamics.", "this model has no aerodynamics; define it with an 'aero' section",
                      "model_id")},
        invalid=("velocity", "velocity: Input should be greater than 0"),
    ),
    ("POST", "/v1/models/{model_id}/sweeps"): OperationExamples(
        request=_named(
            with_flutter=("k_theta from decoupled to nominal, frequencies and matched-flight flutter", {
                "parameters": {"k_theta": [16.45, 100.0, 470.0]}, "n_modes": 3, "flutter": {"flight": MATCHED}}),
            frequencies_only=("Frequencies only, six spring values", {
                "parameters": {"k_theta": [16.45, 47.0, 141.0, 470.0, 1410.0, 4700.0]}, "n_modes": 3}),
            csv=("The same with flutter, as CSV", {
                "parameters": {"k_theta": [16.45, 100.0, 470.0]}, "n_modes": 3, "flutter": {"flight": MATCHED},
                "format": "csv"}),
        ),
        success={"application/json": _SWEEP_RESULT, "text/csv": _SWEEP_CSV, "image/svg+xml": _SVG},
        errors={413: ("Too many flutter points for a synchronous sweep: submit a sweep job.",
                      f"401 sweep points exceed the synchronous limit of 400; submit it as a job with "
                      f"POST /v1/models/{MODEL_ID}/sweep-jobs", "parameters")},
        invalid=("parameters", "unknown variation name(s) ['k_phi']; this model has ['k_theta']"),
    ),
    ("POST", "/v1/models/{model_id}/sweep-jobs"): OperationExamples(
        request=_named(
            spring_range=("Twelve spring values, 16.45-4700 N·m/rad, with matched-flight flutter", {
                "parameters": {"k_theta": [16.45, 25.0, 40.0, 63.0, 100.0, 160.0, 250.0, 470.0, 750.0, 1200.0,
                                           2500.0, 4700.0]},
                "n_modes": 4, "flutter": {"flight": MATCHED}}),
        ),
        success={"application/json": _job(SWEEP_JOB_ID, "sweep", "queued")},
        invalid=("parameters", "unknown variation name(s) ['k_phi']; this model has ['k_theta']"),
    ),
    ("POST", "/v1/models/{model_id}/frequency-response"): OperationExamples(
        request=_named(
            design_point=("Flap command to tip pitch rate at q = 3000 Pa, V = 70 m/s (sea level), with loop margins", {
                "variation": {"k_theta": K_THETA_NOMINAL}, "dynamic_pressure": 3000.0, "velocity": 69.98,
                "omega_range": [1.0, 1000.0], "n_points": 200}),
            bode_svg=("The same as a Bode plot (SVG), with another gain for the margins", {
                "variation": {"k_theta": K_THETA_NOMINAL}, "dynamic_pressure": 3000.0, "velocity": 69.98,
                "law": {"gain": [[0.04]]}, "format": "svg"}),
        ),
        success={"application/json": _FREQUENCY_RESPONSE, "image/svg+xml": _SVG},
        path_params={"model_id": CONTROL_MODEL_ID},
        errors={409: ("The model has no control system.",
                      "this model has no control system; define it with a 'control' section", "loop")},
        invalid=("omega_range", "omega_range: must be [low, high] with 0 < low < high"),
    ),
    ("POST", "/v1/models/{model_id}/time-response"): OperationExamples(
        request=_named(
            flap_step=("Closed loop: a 0.01 rad flap command step at q = 3000 Pa, V = 70 m/s", {
                "variation": {"k_theta": K_THETA_NOMINAL}, "dynamic_pressure": 3000.0, "velocity": 69.98,
                "loop": "closed", "input": {"type": "step", "surface": 0, "amplitude": 0.01}, "t_end": 1.0,
                "n_steps": 500}),
            open_loop_png=("The same open loop, decoupled spring, as a plot (PNG)", {
                "variation": {"k_theta": K_THETA_DECOUPLED}, "dynamic_pressure": 3000.0, "velocity": 69.98,
                "loop": "open", "input": {"type": "step", "amplitude": 0.01}, "t_end": 1.0, "n_steps": 500,
                "format": "png"}),
        ),
        success={"application/json": _TIME_RESPONSE, "image/svg+xml": _SVG},
        path_params={"model_id": CONTROL_MODEL_ID},
        errors={409: ("The model has no control system.",
                      "this model has no control system; define it with a 'control' section", "loop")},
        invalid=("input.type", "this model's aero table has no gust column"),
    ),
    ("GET", "/v1/jobs/{job_id}/download"): OperationExamples(
        success={"application/json": _SWEEP_JOB_RESULT, "text/csv": _SWEEP_JOB_CSV},
        errors={409: ("The job has not finished.", f"job {SWEEP_JOB_ID} is running", "job_id")},
        invalid=("job_id", "only sweep jobs have downloadable results"),
    ),
    ("GET", "/v1/models/{model_id}/rfa"): OperationExamples(
        success={"application/json": _RFA},
        errors={409: ("The model has no aerodynamics.", "this model has no aerodynamics; define it with an 'aero' section",
                      "model_id")},
        invalid=("format", "format: String should match pattern '^(json|npz)$'"),
    ),
    ("GET", "/v1/models/{model_id}/rfa/plot"): OperationExamples(
        success={"image/svg+xml": _SVG},
        drop_media=("application/json",),
        errors={409: ("The model has no aerodynamics.", "this model has no aerodynamics; define it with an 'aero' section",
                      "model_id")},
        invalid=("terms", "terms [(99, 0)] outside the 14 x 14 table"),
    ),
    ("GET", "/metrics"): OperationExamples(
        success={"text/plain": (
            "# HELP fictus_request_duration_seconds HTTP request latency by route template.\n"
            "# TYPE fictus_request_duration_seconds histogram\n"
            'fictus_request_duration_seconds_bucket{le="0.005",method="POST",route="/v1/models/{model_id}/frequencies",'
            'status="200"} 1.0\n'
            'fictus_request_duration_seconds_count{method="POST",route="/v1/models/{model_id}/frequencies",status="200"} 2.0\n'
            "# HELP fictus_jobs Jobs by kind and status.\n"
            "# TYPE fictus_jobs gauge\n"
            'fictus_jobs{kind="build",status="succeeded"} 1.0\n'
            "# HELP fictus_queue_depth Queued jobs waiting for a worker.\n"
            "# TYPE fictus_queue_depth gauge\n"
            "fictus_queue_depth 0.0\n")},
        drop_media=("application/json",),
    ),
    ("GET", "/healthz"): OperationExamples(success={"application/json": {"status": "ok", "version": "0.1.0"}}),
    ("GET", "/readyz"): OperationExamples(
        success={"application/json": {"status": "ready", "checks": {"database": "ok", "blobs": "ok"}}},
        extra={503: ("The database or the blob store is unreachable.",
                     {"status": "not ready", "checks": {"database": "unavailable: OperationalError", "blobs": "ok"}})},
    ),
}
"""Examples of every known operation, by (METHOD, path template)."""

_TITLES = {400: ("bad-request", "Bad request"), 401: ("unauthorized", "Unauthorized"), 404: ("not-found", "Not found"),
           409: ("conflict", "Conflict"), 413: ("payload-too-large", "Payload too large"),
           422: ("invalid-input", "Invalid input"), 429: ("rate-limited", "Too many requests")}

PROBLEM_SCHEMA = {
    "title": "Problem",
    "description": "RFC 9457 problem details; `field` names the offending input, `errors` lists every one.",
    "type": "object",
    "properties": {
        "type": {"type": "string", "format": "uri"},
        "title": {"type": "string"},
        "status": {"type": "integer"},
        "detail": {"type": "string"},
        "field": {"type": ["string", "null"]},
        "errors": {"type": "array", "items": {"type": "object", "properties": {
            "field": {"type": ["string", "null"]}, "message": {"type": "string"}}}},
        "instance": {"type": "string"},
    },
    "required": ["type", "title", "status", "detail"],
    "additionalProperties": True,
}


def problem_example(status: int, detail: str, field_: str | None, instance: str) -> dict[str, Any]:
    """A problem+json body as the service renders it (``app.errors.FictusError.problem``).

    Examples
    --------
    >>> problem_example(404, "model md_x not found", "model_id", "/v1/models/md_x")["title"]
    'Not found'
    """
    suffix, title = _TITLES.get(status, ("about:blank", "Error"))
    body: dict[str, Any] = {"type": PROBLEM_BASE + suffix, "title": title, "status": status, "detail": detail}
    if field_ is not None:
        body["field"] = field_
        body["errors"] = [{"field": field_, "message": detail.split(": ", 1)[-1] if detail.startswith(field_ + ": ") else detail}]
    body["instance"] = instance
    return body


def example_path(path: str, method: str | None = None) -> str:
    """The path template with the example identifiers of the operation filled in.

    Examples
    --------
    >>> example_path("/v1/models/{model_id}/flutter")
    '/v1/models/md_73488ee807b24027a65885ce3bcc9b9a/flutter'
    """
    spec = EXAMPLES.get((method.upper(), path)) if method else None
    params = {**PATH_PARAMETERS, **(spec.path_params if spec else {})}
    for name, value in params.items():
        path = path.replace("{" + name + "}", value)
    return path


def _problems(method: str, path: str, op: dict[str, Any], spec: OperationExamples | None) -> dict[int, tuple[str, dict]]:
    """Status → (description, problem example) of the operation's typical errors."""
    instance = example_path(path, method)
    params = op.get("parameters", [])
    out: dict[int, tuple[str, dict]] = {}
    if op.get("security"):
        out[401] = ("Missing, invalid or revoked API key.",
                    problem_example(401, "invalid or revoked API key", "X-API-Key", instance))
    path_params = [p["name"] for p in params if p.get("in") == "path"]
    if path_params:
        name = path_params[0]
        fld, message = _NOT_FOUND.get(name, (name, name + " {} not found"))
        value = (spec.path_params if spec else {}).get(name, PATH_PARAMETERS.get(name, "..."))
        out[404] = ("No such resource for this API key's tenant.",
                    problem_example(404, message.format(value), fld, instance))
    if params or "requestBody" in op:
        if spec is not None and spec.invalid is not None:
            fld, detail = spec.invalid
        elif "requestBody" in op:
            fld, detail = "body", "body: Field required"
        else:
            fld = params[0]["name"]
            detail = f"{fld}: Input should be a valid value"
        out[422] = ("Invalid input: `field` names it, `errors` lists every problem.",
                    problem_example(422, detail, fld, instance))
    for status, (description, detail, fld) in (spec.errors if spec else {}).items():
        out[status] = (description, problem_example(status, detail, fld, instance))
    return out


def _success_status(op: dict[str, Any]) -> str | None:
    """The route's own 2xx status: FastAPI lists it before any added response."""
    return next((c for c in op.get("responses", {}) if c.startswith("2")), None)


def _apply(method: str, path: str, op: dict[str, Any], spec: OperationExamples | None) -> None:
    responses = op.setdefault("responses", {})
    ids = {**PATH_PARAMETERS, **(spec.path_params if spec else {})}
    for param in op.get("parameters", []):
        if param.get("in") == "path" and param["name"] in ids:
            param["example"] = ids[param["name"]]
    if spec is not None:
        body = op.get("requestBody", {}).get("content", {})
        if spec.request and "application/json" in body:
            body["application/json"]["examples"] = copy.deepcopy(spec.request)
        if spec.form is not None and "multipart/form-data" in body:
            media = body["multipart/form-data"]
            media["example"] = copy.deepcopy(spec.form)
            if spec.files:
                media["encoding"] = {name: {"contentType": ctype} for name, ctype in spec.files.items()}
        status = _success_status(op)
        if status is not None:
            content = responses[status].setdefault("content", {})
            for media_type in spec.drop_media:
                content.pop(media_type, None)
            for media_type, value in spec.success.items():
                content.setdefault(media_type, {})["example"] = copy.deepcopy(value)
        for code, (description, value) in spec.extra.items():
            entry = responses.setdefault(str(code), {"description": description})
            entry.setdefault("content", {}).setdefault("application/json", {})["example"] = copy.deepcopy(value)
    for code, (description, value) in _problems(method, path, op, spec).items():
        entry = responses.setdefault(str(code), {"description": description})
        if code == 422:
            # FastAPI's default entry documents a JSON body the problem handler never sends.
            entry["description"] = description
            entry["content"] = {}
        content = entry.setdefault("content", {})
        content[PROBLEM] = {"schema": {"$ref": "#/components/schemas/Problem"}, "example": value}


def _drop_unreferenced(schema: dict[str, Any], names: tuple[str, ...]) -> None:
    components = schema.get("components", {}).get("schemas", {})
    for name in names:
        if name not in components:
            continue
        others = {k: v for k, v in schema.items() if k != "components"}
        others["components"] = {"schemas": {k: v for k, v in components.items() if k != name}}
        if f"#/components/schemas/{name}" not in json.dumps(others):
            del components[name]


def add_examples(schema: dict[str, Any]) -> dict[str, Any]:
    """Add the examples to an OpenAPI document in place, and return it.

    Examples
    --------
    >>> doc = {"paths": {"/healthz": {"get": {"responses": {"200": {"content": {"application/json": {}}}}}}}}
    >>> add_examples(doc)["paths"]["/healthz"]["get"]["responses"]["200"]["content"]["application/json"]["example"]
    {'status': 'ok', 'version': '0.1.0'}
    """
    for path, item in schema.get("paths", {}).items():
        for method, op in item.items():
            if not isinstance(op, dict) or "responses" not in op:
                continue
            _apply(method.upper(), path, op, EXAMPLES.get((method.upper(), path)))
    schema.setdefault("components", {}).setdefault("schemas", {}).setdefault("Problem", copy.deepcopy(PROBLEM_SCHEMA))
    # After the 422 entries are replaced, FastAPI's validation-error schemas describe nothing.
    _drop_unreferenced(schema, ("HTTPValidationError", "ValidationError"))
    return schema


def missing_examples(schema: dict[str, Any]) -> list[str]:
    """Operations of an OpenAPI document that lack a request or a success example.

    Examples
    --------
    >>> missing_examples({"paths": {"/x": {"get": {"responses": {"200": {"content": {"application/json": {}}}}}}}})
    ['GET /x: no success-response example']
    """
    problems = []
    for path, item in schema.get("paths", {}).items():
        for method, op in item.items():
            if not isinstance(op, dict) or "responses" not in op:
                continue
            name = f"{method.upper()} {path}"
            for media_type, media in op.get("requestBody", {}).get("content", {}).items():
                if not (media.get("examples") or "example" in media):
                    problems.append(f"{name}: no {media_type} request example")
            status = _success_status(op)
            content = op["responses"].get(status, {}).get("content", {}) if status else {}
            if not any("example" in (m or {}) or (m or {}).get("examples") for m in content.values()):
                problems.append(f"{name}: no success-response example")
    return problems


def install_examples(app: FastAPI) -> None:
    """Make ``app.openapi()`` return the generated document with the examples added.

    FastAPI's generator runs once; the post-processed document is cached in
    ``app.openapi_schema`` as FastAPI itself does, so /docs and /openapi.json
    serve it without further work.

    Examples
    --------
    >>> from fastapi import FastAPI
    >>> app = FastAPI()
    >>> install_examples(app)
    >>> "Problem" in app.openapi()["components"]["schemas"]
    True
    """
    original = app.openapi
    done: dict[str, Any] = {}

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None or app.openapi_schema is not done.get("schema"):
            app.openapi_schema = add_examples(original())
            done["schema"] = app.openapi_schema
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
