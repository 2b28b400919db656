"""Crossing names of the default flutter search against a fully resolved tracking of the same case.

The model is the bundled control example (the wing with its tip store, the outboard flap on a 30 Hz
actuator, tip pitch-rate feedback, and its automatic fit), searched in closed loop at matched flight
(rho = 0.5 kg/m^3, V = 0-250 m/s), where Roger-like crowds of repeated lag roots and the actuator's
roots meet the structural branches.  The reference is the same state-space model tracked with every
step resolved (``exact_branches``) and no practical refinement cap (20 000 points), which leaves no
step unresolved: the search must name each crossing after the same branch, at the same q (to the
crossing tolerance), and report no unresolved step.  Before branches of one repeated lag root were
taken for one name, the guard re-tracked such cases with every step resolved, ran into its
refinement cap (about 40-70 steps left unresolved, with a warning) and named the 14 266 Pa crossing
at k_theta = 50 after the actuator instead of the lag root the resolved tracking follows.
"""

from __future__ import annotations

import pytest

from app.schemas.stability import FlutterQuery
from app.services import stability as svc
from app.services.queries import load_reduced, values_matrix
from tests.api.test_closed_loop_trust import _control_model

pytestmark = pytest.mark.parametrize("db_url", ["sqlite"], indirect=True)

FLIGHT = {"condition": "matched", "density": 0.5, "V_range": [0.0, 250.0]}


@pytest.mark.parametrize("k_theta", [50.0, 100.0, 1500.0])
def test_closed_loop_crossings_are_named_as_the_resolved_tracking_names_them(client, ctx, tenant, k_theta):  # noqa: ANN001
    _wing, mid = _control_model(client, ctx)
    body = {"variation": {"k_theta": k_theta}, "flight": FLIGHT, "loop": "closed"}
    r = client.post(f"/v1/models/{mid}/flutter", json=body)
    assert r.status_code == 200, r.text
    got = r.json()
    assert got["unresolved_steps"] == 0
    assert not [w for w in got["warnings"] if "unresolved_steps" in w]
    entry = load_reduced(ctx, tenant[0], mid)
    ref = svc._solve_flutter(entry, FlutterQuery.model_validate(body), values_matrix(entry, variation=body["variation"]),
                             exact_branches=True, max_points=20000)
    assert ref.root_locus.unresolved_steps == 0
    want = ref.crossings
    assert len(got["crossings"]) == len(want) >= 4
    for c, w in zip(got["crossings"], want):
        assert (c["type"], c["direction"]) == (w.kind, w.direction)
        # (The service names a divergence found on a lag root after its null vector.)
        if not (w.kind == "divergence" and w.branch_kind == "lag"):
            assert (c["branch"]["kind"], c["branch"]["mode"]) == (w.branch_kind, w.mode)
        assert c["dynamic_pressure"] == pytest.approx(w.q, rel=1e-6)
        assert c["omega_rad_s"] == pytest.approx(w.omega, rel=1e-6, abs=1e-6)
