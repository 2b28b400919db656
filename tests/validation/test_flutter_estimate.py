"""Acceptance: the per-crossing flutter error estimate against direct solutions of the store case.

Reference, independent of the FM model and of its rational approximation:
p-k on the lowest 16 modes of the actual structure (no fictitious masses),
with the tabulated strip-theory GAFs projected on them (Eq. 12 on the
actual modes).  The FM answers are the state-space crossings (Eq. 14) of
basic models whose Eq. 13 fits are deliberately coarse, so that the actual
errors reach several tenths of a percent to a few percent; the estimate
(:func:`app.numerics.sensitivity.flutter_error`) must lie within a factor of
3 of the actual error wherever that exceeds 0.05 %.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.examples.wing import make_wing_store
from app.examples.wing_aero import flight_condition, fm_aeroelastic_model
from app.numerics.fm import solve_variations
from app.numerics.sensitivity import flutter_error, rfa_on_axis, structural_error_matrix, table_on_axis
from app.numerics.stability import flutter_search
from tests.helpers import direct_pk

RATIOS = (0.03, 0.1, 0.3, 1.0, 3.0, 21.0)
FITS = {"minimum_state_4": ("minimum_state", -np.geomspace(0.02, 1.5, 4)),
        "roger_3": ("roger", -np.array([0.02, 0.1, 0.5]))}


@pytest.fixture(scope="module")
def wing():
    return make_wing_store()


@pytest.fixture(scope="module")
def direct(wing):
    return {r: direct_pk(wing, r * wing.k_theta)[0].flutter for r in RATIOS}


@pytest.mark.parametrize("fit", sorted(FITS))
def test_flutter_estimate_within_factor_three_of_actual_error(wing, direct, fit):
    fc = flight_condition()
    method, lags = FITS[fit]
    fm = fm_aeroelastic_model(wing, method=method, lag_roots=lags)
    n = fm.reduced.n_f
    aero_fit, aero_tab = rfa_on_axis(fm.rfa, n), table_on_axis(fm.k, fm.Q_bb, n)
    checked = 0
    for r in RATIOS:
        kt = r * wing.k_theta
        system = fm.system(kt)
        f = flutter_search(system, V_range=fc.V_range, condition="matched", rho=fc.rho, n_points=41).flutter
        sol = solve_variations(fm.reduced, [[kt]])
        dGK = structural_error_matrix(sol.GM_ba[0], sol.chi_a[0], sol.lambda_a[0], sol.error[0])
        est = flutter_error(system.GM, system.GB, system.GK, fm.b, f.q, f.omega, dGK_structural=dGK,
                            aero_fit=aero_fit, aero_table=aero_tab, rho=fc.rho)
        ref = direct[r]
        est = {key: float(v[0]) for key, v in est.items()}
        for actual, estimate in ((f.q / ref.q - 1, est["q"]), (f.omega / ref.omega - 1, est["omega"])):
            if abs(actual) > 5e-4:
                checked += 1
                assert abs(actual) / 3 <= estimate <= 3 * abs(actual), (fit, r, actual, est)
        # The sign of the dominant part is the sign of the actual error.
        q_err = f.q / ref.q - 1
        if abs(q_err) > 5e-4:
            part = max(est["structural"], est["aerodynamic"], key=abs)
            assert np.sign(part) == np.sign(q_err), (fit, r, q_err, est)
    # Measured: every q_F and omega_F of both fits but one is above 0.05 %.
    assert checked >= 2 * len(RATIOS) - 2
