"""Units declared on upload: a model's structure and aero table must agree, and the answers echo them."""

from __future__ import annotations

import copy
import json

import pytest

from app.examples.bundled import example_aero, example_definition
from app.services.units import compare_units, normalise, per_length
from tests.api.test_aero_stability import _aero_files
from tests.api.test_rfa_auto import _build
from tests.helpers import is_problem, wing_structure

FLIGHT = {"condition": "matched", "density": 1.225, "V_range": [1.0, 110.0]}


def _aero(client, wing, units=None):  # noqa: ANN001, ANN202
    ex = example_aero(wing)
    extra = {"units": json.dumps(units)} if units is not None else {}
    files, data = _aero_files(ex["Q"], ex["k"], semichord=str(ex["semichord"]), **extra)
    r = client.post("/v1/aero", files=files, data=data)
    assert r.status_code == 201, r.text
    assert r.json()["units"] == (units or {})
    return r.json()["id"]


def test_normalisation_of_unit_spellings() -> None:
    assert {normalise(u) for u in ("kg", " Kilogram ", "KG", "kilograms")} == {"kg"}
    assert {normalise(u) for u in ("m", "meter", "Metre", "metres")} == {"m"}
    assert {normalise(u) for u in ("s", "sec", "Second", "seconds")} == {"s"}
    assert {normalise(u) for u in ("in", "inch", "Inches")} == {"in"}
    assert {normalise(u) for u in ("slinch", "lbf*s^2/in", "lbf·s^2/in", "lbf * s**2 / in")} == {"slinch"}
    assert normalise("lbf") == normalise("pound-force") == "lbf"
    assert normalise("Mg") == "t" != normalise("mg")
    # Different units stay different: no conversion, no guessing.
    assert len({normalise(u) for u in ("kg", "slinch", "slug", "lbm", "t")}) == 5
    assert normalise("m") != normalise("in") != normalise("mm")


def test_derived_units_merge_the_length_factors() -> None:
    # Density and dynamic pressure are derived from the declared units for plot axes and titles:
    # NASTRAN's inch system declares mass as lbf*s^2/in, so density is lbf*s^2/in⁴, not .../in/in³.
    assert per_length("lbf*s^2/in", "in", 3) == "lbf*s^2/in⁴"
    assert per_length("kg", "m", 3) == "kg/m³" and per_length("lbf", "in", 2) == "lbf/in²"
    assert per_length("slug/ft^2", "ft", 3) == "slug/ft⁵" and per_length("a/ft^4", "ft", 3) == "a/ft^7"
    assert per_length("Mg/mm", "m", 3) == "Mg/mm/m³"      # a different length is kept apart, not merged


def test_compare_units_names_each_quantity() -> None:
    si = {"mass": "kg", "length": "m", "time": "s"}
    assert compare_units(si, {"mass": "kilogram", "length": "metre", "time": "sec", "dynamic_pressure": "Pa"}) == ([], [])
    disagree, missing = compare_units(si, {"length": "in", "dynamic_pressure": "psi"})
    assert [d.split(" ")[0] for d in disagree] == ["length", "dynamic_pressure"]
    assert missing == ["the aero table declares no mass unit", "the aero table declares no time unit"]
    # Consistent inch-slinch-second on both sides, with its psi.
    ips = {"mass": "lbf*s^2/in", "length": "inch", "time": "s"}
    assert compare_units(ips, {"mass": "slinch", "length": "in", "time": "sec", "dynamic_pressure": "psi"}) == ([], [])


def test_si_structure_with_an_inch_psi_table_is_refused_unless_overridden(client, ctx):  # noqa: ANN001
    wing, st = wing_structure(client)
    assert wing.units["length"] == "m" and wing.units["mass"] == "kg"
    aid = _aero(client, wing, {"mass": "slinch", "length": "in", "time": "s", "dynamic_pressure": "psi"})
    defn = example_definition(st["id"], wing, aid)
    r = client.post("/v1/models", json=defn)
    is_problem(r, 422, "aero.dataset_id")
    detail = r.json()["detail"]
    for quantity, mine, theirs in (("mass", "'kg'", "'slinch'"), ("length", "'m'", "'in'"),
                                   ("dynamic_pressure", "'psi'", "'Pa'")):
        assert quantity in detail and mine in detail and theirs in detail, detail
    assert "time (" not in detail, detail  # both declare seconds
    assert "units_override" in detail
    assert client.get("/v1/models").json()["total"] == 0

    over = copy.deepcopy(defn)
    over["aero"]["units_override"] = True
    m = _build(client, ctx, over)
    warnings = m["summary"]["warnings"]
    assert len(warnings) == 1 and "aero.units_override" in warnings[0] and "length" in warnings[0], warnings


def test_consistent_units_build_without_warning(client, ctx):  # noqa: ANN001
    wing, st = wing_structure(client)
    aid = _aero(client, wing, {"mass": "kilogram", "length": "metre", "time": "sec", "dynamic_pressure": "Pa"})
    m = _build(client, ctx, example_definition(st["id"], wing, aid))
    assert m["summary"]["warnings"] == []


def test_undeclared_units_are_accepted_with_a_warning(client, ctx):  # noqa: ANN001
    wing, st = wing_structure(client)
    aid = _aero(client, wing, {"length": "m"})
    m = _build(client, ctx, example_definition(st["id"], wing, aid))
    warnings = m["summary"]["warnings"]
    assert len(warnings) == 2, warnings
    assert "aero table declares no mass unit" in warnings[0] and "time unit" in warnings[1]
    assert all("does not guess" in w for w in warnings)


@pytest.fixture
def si_model(client, ctx):  # noqa: ANN001, ANN201
    wing, st = wing_structure(client)
    aid = _aero(client, wing, {"mass": "kg", "length": "m", "time": "s", "dynamic_pressure": "Pa"})
    return wing, _build(client, ctx, example_definition(st["id"], wing, aid))["id"]


def test_flutter_json_and_sweep_csv_carry_the_units(client, si_model):  # noqa: ANN001
    wing, mid = si_model
    one = client.post(f"/v1/models/{mid}/flutter", json={"variation": {"k_theta": wing.k_theta}, "flight": FLIGHT})
    assert one.status_code == 200, one.text
    units = one.json()["units"]
    assert (units["mass"], units["length"], units["time"]) == ("kg", "m", "s")
    assert (units["dynamic_pressure"], units["velocity"]) == ("Pa", "m/s")
    assert units["parameters"] == {"k_theta": wing.units.get("k_theta", "N*m/rad")}
    body = {"parameters": {"k_theta": [wing.k_theta, 2 * wing.k_theta]}, "flutter": {"flight": FLIGHT}, "n_modes": 2}
    csv = client.post(f"/v1/models/{mid}/sweeps", json={**body, "format": "csv"})
    assert csv.status_code == 200, csv.text
    header = csv.text.splitlines()[0].split(",")
    assert header == ["k_theta", "f1_hz", "f2_hz", "flutter_dynamic_pressure [Pa]", "flutter_frequency_hz",
                      "flutter_mode", "divergence_dynamic_pressure [Pa]", "unstable_at_start"]
    first = csv.text.splitlines()[1].split(",")
    assert float(first[3]) == pytest.approx(one.json()["flutter"]["dynamic_pressure"], rel=1e-4)


def test_units_of_an_undeclared_table_come_from_the_structure(client, ctx):  # noqa: ANN001
    from tests.api.test_aero_stability import _upload_aero

    wing, st = wing_structure(client)
    aid = _upload_aero(client, wing).json()["id"]  # the table declares nothing
    mid = _build(client, ctx, example_definition(st["id"], wing, aid))["id"]
    units = client.post(f"/v1/models/{mid}/flutter",
                        json={"variation": {"k_theta": wing.k_theta}, "flight": FLIGHT}).json()["units"]
    # The structure declares force N and length m: q's unit is derived from them, not guessed.
    assert units["dynamic_pressure"] == "N/m²" and units["velocity"] == "m/s"
    body = {"parameters": {"k_theta": [wing.k_theta]}, "flutter": {"flight": FLIGHT}, "n_modes": 1, "format": "csv"}
    header = client.post(f"/v1/models/{mid}/sweeps", json=body).text.splitlines()[0]
    assert header == ("k_theta,f1_hz,flutter_dynamic_pressure [N/m²],flutter_frequency_hz,flutter_mode,"
                      "divergence_dynamic_pressure [N/m²],unstable_at_start")


def test_sweep_csv_header_without_a_known_unit() -> None:
    from app.services.stability import sweep_csv

    result = {"all_parameters": ["p"], "values": [[1.0]], "flutter_dynamic_pressure": [2.0],
              "flutter_frequency_hz": [3.0], "flutter_mode": [1], "divergence_dynamic_pressure": [None],
              "units": {"length": "m", "parameters": {}}}
    assert sweep_csv(result).decode() == ("p,flutter_dynamic_pressure,flutter_frequency_hz,flutter_mode,"
                                          "divergence_dynamic_pressure\n1.0,2.0,3.0,1,\n")
