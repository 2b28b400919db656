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

BUILD_LIMIT = 1 << 20
"""The live server's FICTUS_MAX_BUILD_BYTES: the example wing's 14-mode build (about 0.3 MB) fits."""

FLIGHT = {"condition": "nonmatched", "velocity": 30.0, "q_range": [0.0, 2000.0]}


@dataclass
class World:
    base: str
    pid: int
    http: httpx.Client
    model: str
    ctx: Context
    tenant: str
    defn: dict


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
    with live_server(settings, FICTUS_RATE_LIMIT_PER_SECOND=0, FICTUS_MAX_BUILD_BYTES=BUILD_LIMIT) as (base, proc):
        http = httpx.Client(base_url=base, headers={"X-API-Key": key}, timeout=120)
        w = World(base, proc.pid, http, model.id, ctx, tid, defn)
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


# --- mode shapes: no repeated DOFs; cases x DOFs x modes bounded before the solve -----------------

def test_repeated_mode_shape_dofs_answer_422(world):  # noqa: ANN001
    wing = example_wing()
    label = [int(x) for x in wing.dof_labels[5]]
    with rss_bound(world):
        # The issue's 28 kB request: 2000 cases x 1000 times the same DOF.
        r = post_raw(world, "/frequencies", json.dumps({"batch": {"k_theta": [100.0] * 2000},
                                                         "mode_shape_dofs": [{"dof": 3}] * 1000}))
        is_problem(r, 422, "mode_shape_dofs[1]")
        # The same DOF by index and by its (grid, component) label.
        r = post_raw(world, "/frequencies", json.dumps({"mode_shape_dofs": [{"dof": 5}, {"dof": 6},
                                                         {"grid": label[0], "component": label[1]}]}))
        is_problem(r, 422, "mode_shape_dofs[2]")
        assert "mode_shape_dofs[0]" in r.json()["detail"]


def test_cases_times_dofs_times_modes_is_bounded_before_the_solve(world):  # noqa: ANN001
    n_dof = example_wing().n_dof
    every_dof = [{"dof": i} for i in range(n_dof)]
    with rss_bound(world):
        # 20000 cases x 73 DOFs x 14 modes: 2.9e7 numbers, about 600 MB of JSON.
        r = post_raw(world, "/frequencies", json.dumps({"batch": {"k_theta": [100.0 + i for i in range(20_000)]},
                                                         "mode_shape_dofs": every_dof}))
        is_problem(r, 413, "mode_shape_dofs")
        body = r.json()
        assert body["limit_name"] == "FICTUS_MAX_RESPONSE_VALUES" and "FICTUS_MAX_RESPONSE_VALUES" in body["detail"]
        assert body["values"] == 20_000 * (2 + 4 * 14 + n_dof * 14)
    # Fewer modes fit under the same limit, and answer with the shapes asked for.
    r = post_raw(world, "/frequencies", json.dumps({"batch": {"k_theta": [100.0, 200.0]}, "n_modes": 3,
                                                     "mode_shape_dofs": every_dof}))
    assert r.status_code == 200, r.text[:300]
    assert np.asarray(r.json()["mode_shapes"]["values"]).shape == (2, n_dof, 3)


def test_large_batches_are_solved_in_chunks_with_the_same_answer(world, monkeypatch):  # noqa: ANN001
    from app.services import queries

    entry = queries.load_reduced(world.ctx, world.tenant, world.model)
    vals = np.tile(entry.basic, (7, 1))
    vals[:, 0] = np.geomspace(10.0, 1e5, 7)
    whole = entry.solve(vals, dofs=[3, 40])
    monkeypatch.setattr(queries, "SOLVE_CHUNK_BYTES", 1)       # one case per chunk
    parts = queries.solve_frequencies(entry, vals, "batch", dofs=[3, 40])
    np.testing.assert_allclose(parts["omega_a"], whole.omega_a, rtol=1e-12)
    np.testing.assert_allclose(parts["mode_shapes"], whole.mode_shapes, rtol=1e-10, atol=1e-14)
    assert np.array_equal(parts["flagged"], whole.flagged)


# --- builds: memory estimated from DOFs x modes before anything is queued -------------------------

def test_a_build_larger_than_the_deployment_holds_is_refused_at_creation(world):  # noqa: ANN001
    from app.services.costs import BUILD_BYTES_PER_DOF_MODE, BUILD_BYTES_PER_NNZ

    jobs0 = _jobs_total(world)
    n_dof = example_wing().n_dof
    with rss_bound(world):
        defn = {**world.defn, "n_modes": 70, "name": "too many modes for this deployment"}
        r = world.http.post("/v1/models", json=defn)
        is_problem(r, 413, "n_modes")
        body = r.json()
        assert body["limit_name"] == "FICTUS_MAX_BUILD_BYTES" and "FICTUS_MAX_BUILD_BYTES" in body["detail"], body
        nnz = body["estimate_bytes"] - BUILD_BYTES_PER_DOF_MODE * n_dof * 70
        assert nnz > 0 and nnz % BUILD_BYTES_PER_NNZ == 0
        assert body["estimate_bytes"] > BUILD_LIMIT
        fits = body["max_modes"]
        assert BUILD_BYTES_PER_DOF_MODE * n_dof * fits + nnz <= BUILD_LIMIT
        assert BUILD_BYTES_PER_DOF_MODE * n_dof * (fits + 1) + nnz > BUILD_LIMIT
    assert _jobs_total(world) == jobs0, "a refused build must not be queued"
    # The most modes the answer says fit are accepted.
    r = world.http.post("/v1/models", json={**world.defn, "n_modes": fits, "name": "fits"})
    assert r.status_code == 202, r.text[:300]


def test_the_model_cache_is_charged_the_bytes_an_entry_holds(world):  # noqa: ANN001
    from app.services import queries
    from app.services.cache import LRUCache

    ctx = world.ctx
    ctx.models.clear()
    entry = queries.load_reduced(ctx, world.tenant, world.model)
    with ctx.db.session() as s:
        from app.db.models import Model

        sha = s.get(Model, world.model).result_sha256
    held = sum(a.nbytes for a in ctx.blobs.get_arrays(sha).values())
    labels = entry.labels.nbytes if entry.labels is not None else 0
    assert ctx.models.nbytes == held + labels > 0
    # A cache too small for the entry does not keep it (the next query loads it again).
    small = LRUCache(32, maxbytes=held // 2)
    ctx_small = type(ctx)(settings=ctx.settings, db=ctx.db, blobs=ctx.blobs, models=small)
    queries.load_reduced(ctx_small, world.tenant, world.model)
    assert small.nbytes == 0 and small.get((world.model, entry.build_version)) is None
