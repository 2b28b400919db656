"""Hostile and careless requests against a live server: every one answers 4xx naming the field or the
limit, before the work it would cost, and the server's peak resident memory stays within a stated bound.

One server process (SQLite, the example wing with aerodynamics plus a store-inertia mass variation)
serves the whole module; each test measures the growth of its peak RSS (VmHWM) over its requests,
after a warm-up that loaded the model and the plotting code once.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import httpx
import numpy as np
import pytest

from app.db.migrate import upgrade
from app.examples.bundled import example_aero, example_definition, example_wing
from app.schemas.models import ModelCreate
from app.services.aero import store_aero
from app.services.context import Context
from app.services.models import create_model
from app.services.structures import store_structure
from app.services.tenants import create_key, create_tenant
from app.settings import Settings
from tests.helpers import is_problem
from tests.reliability._support import live_server, peak_rss_mb
from worker.loop import run_once

RSS_BOUND_MB = 64
"""Most the server's peak RSS may grow over one test's hostile requests."""

FLIGHT = {"condition": "nonmatched", "velocity": 30.0, "q_range": [0.0, 2000.0]}


@dataclass
class World:
    base: str
    pid: int
    http: httpx.Client
    model: str
    ctx: Context
    tenant: str


@contextmanager
def rss_bound(world: World, mb: float = RSS_BOUND_MB) -> Iterator[None]:
    before = peak_rss_mb(world.pid)
    yield
    grew = peak_rss_mb(world.pid) - before
    print(f"\nserver peak RSS grew {grew:.1f} MB (bound {mb} MB)")
    assert grew < mb, f"server peak RSS grew {grew:.0f} MB"


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> Iterator[World]:  # noqa: ANN001
    tmp = tmp_path_factory.mktemp("hostile")
    url = f"sqlite:///{tmp / 'fictus.sqlite'}"
    upgrade(url)
    settings = Settings(data_dir=tmp / "var", database_url=url, blob_dir=tmp / "blobs", log_json=False)
    ctx = Context.create(settings)
    tid = create_tenant(ctx, "acme")
    _kid, key = create_key(ctx, tid)
    wing = example_wing()
    st = store_structure(ctx, tid, wing.K, wing.M, labels=np.asarray(wing.dof_labels))
    aero, _ = store_aero(ctx, tid, **example_aero(wing))
    defn = example_definition(st.row.id, wing, aero.id)
    defn["variations"].append({"name": "I_store", "kind": "mass", "sites": [{"dof": int(wing.spring_dofs[1])}],
                               "nominal": 0.0})
    model, _job, _ = create_model(ctx, tid, ModelCreate.model_validate(defn))
    assert run_once(ctx) == "succeeded"
    with live_server(settings, FICTUS_RATE_LIMIT_PER_SECOND=0) as (base, proc):
        http = httpx.Client(base_url=base, headers={"X-API-Key": key}, timeout=120)
        w = World(base, proc.pid, http, model.id, ctx, tid)
        m = f"/v1/models/{model.id}"
        # Warm-up: the model into the cache, the plotting and solver code into memory.
        for path, body in [("/frequencies", {"variation": {"k_theta": 100.0}}),
                           ("/sweeps", {"parameters": {"k_theta": [10.0, 100.0]}, "format": "svg"}),
                           ("/sweeps", {"parameters": {"k_theta": [10.0, 100.0]}, "flutter": {"flight": FLIGHT}}),
                           ("/flutter", {"flight": FLIGHT}),
                           ("/state-space", {"dynamic_pressure": 100.0, "velocity": 30.0})]:
            r = http.post(m + path, json=body)
            assert r.status_code == 200, (path, r.text[:300])
        yield w
        http.close()
    ctx.close()


def post_raw(world: World, path: str, body: str) -> httpx.Response:
    """POST a JSON text as is (NaN and Infinity are not JSON; the stdlib parser on the server reads them)."""
    return world.http.post(f"/v1/models/{world.model}{path}", content=body,
                           headers={"content-type": "application/json"})


def _jobs_total(world: World) -> int:
    r = world.http.get("/v1/jobs", params={"limit": 1})
    assert r.status_code == 200, r.text
    return r.json()["total"]


# --- sweeps: the grid is bounded before it is built; fixed values validated at the request ---------

def _grid_text(n: int) -> str:
    return "[" + ",".join(repr(1.0 + i) for i in range(n)) + "]"


def test_huge_sweep_grids_answer_413_naming_the_limit_before_the_grid_exists(world):  # noqa: ANN001
    g = _grid_text(100_000)
    jobs0 = _jobs_total(world)
    with rss_bound(world):
        for path, limit in (("/sweeps", "FICTUS_MAX_BATCH"), ("/sweep-jobs", "FICTUS_MAX_SWEEP_POINTS")):
            # 10^10 points: 80 GB of values alone, were the grid built.
            r = post_raw(world, path, '{"parameters": {"k_theta": %s, "I_store": %s}}' % (g, g))
            is_problem(r, 413, "parameters")
            body = r.json()
            assert limit in body["detail"] and body["limit_name"] == limit and body["points"] == 10**10, body
        # A flutter sweep job is bounded by its own, lower limit.
        g3 = _grid_text(3000)
        r = post_raw(world, "/sweep-jobs",
                     '{"parameters": {"k_theta": %s, "I_store": %s}, "flutter": {"flight": %s}}'
                     % (g3, g3, json.dumps(FLIGHT)))
        is_problem(r, 413, "parameters")
        assert r.json()["limit_name"] == "FICTUS_MAX_SWEEP_FLUTTER_POINTS" and r.json()["points"] == 9 * 10**6
        r = post_raw(world, "/sweeps", '{"parameters": {"k_theta": %s}, "flutter": {"flight": %s}}'
                     % (_grid_text(401), json.dumps(FLIGHT)))
        is_problem(r, 413, "parameters")
        assert r.json()["limit"] == 400
    assert _jobs_total(world) == jobs0, "a refused sweep job must not be queued"


FIXED_BAD = ["NaN", "Infinity", "-Infinity", "-1", "1e300"]
SWEEP_VARIANTS = {
    "json": ("/sweeps", ""),
    "csv": ("/sweeps", ', "format": "csv"'),
    "flutter": ("/sweeps", ', "flutter": {"flight": %s}' % json.dumps(FLIGHT)),
    "job": ("/sweep-jobs", ""),
    "flutter job": ("/sweep-jobs", ', "flutter": {"flight": %s}' % json.dumps(FLIGHT)),
}


@pytest.mark.parametrize("variant", list(SWEEP_VARIANTS))
def test_bad_fixed_values_answer_422_at_the_request(world, variant):  # noqa: ANN001
    path, extra = SWEEP_VARIANTS[variant]
    jobs0 = _jobs_total(world)
    with rss_bound(world):
        for v in FIXED_BAD:
            r = post_raw(world, path, '{"parameters": {"k_theta": [10.0, 100.0]}, "fixed": {"I_store": %s}%s}'
                         % (v, extra))
            is_problem(r, 422, "fixed")
            detail = r.json()["detail"]
            assert "I_store" in detail, detail
            # -1 makes the actual mass matrix indefinite (a store of negative inertia); the others are
            # not numbers, or beyond any physical magnitude.
            assert ("positive definite" in detail) if v == "-1" else ("finite" in detail), detail
            # The same values swept instead of fixed.
            r = post_raw(world, path, '{"parameters": {"I_store": [0.0, %s]}%s}' % (v, extra))
            is_problem(r, 422, "parameters")
    assert _jobs_total(world) == jobs0, "a refused sweep job must not be queued"
    # A valid sweep still answers.
    r = post_raw(world, "/sweeps", '{"parameters": {"k_theta": [10.0, 100.0]}, "fixed": {"I_store": 0.001}}')
    assert r.status_code == 200 and len(r.json()["frequency_hz"]) == 2, r.text[:300]
