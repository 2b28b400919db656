"""Property-based fuzzing of every operation in the live OpenAPI schema (schemathesis).

With a valid API key, no generated request may produce a 5xx, and every 4xx
must be application/problem+json.  Half of the cases that take a resource id
get the id of a real, ready resource, so bodies reach the numerics.
"""

from __future__ import annotations

import itertools
import tempfile
from pathlib import Path

import schemathesis
from hypothesis import HealthCheck, Phase, given, settings

from app.db.migrate import upgrade
from app.main import create_app
from app.services.context import Context
from app.services.tenants import create_key, create_tenant
from app.settings import Settings as AppSettings
from tests.reliability._support import queue_wing_build
from worker.loop import run_once

MAX_EXAMPLES = 50          # per operation; 29 operations, ~40 s in all
_STATE: dict = {}


def _world() -> dict:
    if _STATE:
        return _STATE
    tmp = Path(tempfile.mkdtemp(prefix="fictus-fuzz-"))
    url = f"sqlite:///{tmp / 'fictus.sqlite'}"
    upgrade(url)
    s = AppSettings(data_dir=tmp / "var", database_url=url, blob_dir=tmp / "blobs", max_upload_bytes=8 * 2**20,
                    rate_limit_per_second=0, log_json=False, max_batch=2000)
    ctx = Context.create(s)
    tid = create_tenant(ctx, "fuzz")
    _kid, key = create_key(ctx, tid)
    from app.examples.bundled import example_aero, example_wing
    from app.services.aero import store_aero

    aero, _ = store_aero(ctx, tid, **example_aero(example_wing()))
    mid, jid = queue_wing_build(ctx, tid, aero_id=aero.id)
    assert run_once(ctx) == "succeeded"
    from app.db.models import Model

    with ctx.db.session() as ss:
        st_id = ss.get(Model, mid).structure_id
    _STATE.update(ctx=ctx, key=key, app=create_app(s, ctx=ctx),
                  ids={"model_id": mid, "job_id": jid, "structure_id": st_id, "aero_id": aero.id})
    return _STATE


def _operations():  # noqa: ANN202
    sch = schemathesis.openapi.from_asgi("/openapi.json", _world()["app"])
    return [r.ok() for r in sch.get_all_operations()]


def _check(case, stats: dict) -> None:  # noqa: ANN001
    w = _world()
    if case.path_parameters and next(_flip) % 2 == 0:
        for name in list(case.path_parameters):
            if name in w["ids"]:
                case.path_parameters[name] = w["ids"][name]
    response = case.call(headers={"X-API-Key": w["key"]})
    stats[response.status_code] = stats.get(response.status_code, 0) + 1
    assert response.status_code < 500, (
        f"{case.method} {case.formatted_path} -> {response.status_code}\n"
        f"body={case.body!r:.500}\nquery={case.query}\nresponse={response.text[:500]}"
    )
    if 400 <= response.status_code < 500:
        ctype = response.headers.get("content-type", [""])
        ctype = ctype[0] if isinstance(ctype, list) else ctype
        assert ctype.startswith("application/problem+json"), (case.method, case.formatted_path, response.status_code, ctype)
        body = response.json()
        assert body["status"] == response.status_code and body.get("detail")


_flip = itertools.count()


def test_no_5xx_and_problem_json_4xx_on_every_operation():
    ops = _operations()
    assert len(ops) >= 25, [f"{o.method} {o.path}" for o in ops]
    stats: dict[int, int] = {}
    failures = []
    for op in ops:
        @given(op.as_strategy())
        @settings(max_examples=MAX_EXAMPLES, deadline=None, derandomize=True, database=None,
                  suppress_health_check=list(HealthCheck), phases=[Phase.explicit, Phase.generate])
        def run(case):  # noqa: ANN001
            _check(case, stats)

        try:
            run()
        except AssertionError as exc:
            failures.append(f"{op.method.upper()} {op.path}: {exc}")
    print(f"\n{len(ops)} operations, {sum(stats.values())} requests, status counts {dict(sorted(stats.items()))}")
    assert not failures, "\n\n".join(failures)


HOSTILE_NUMBERS = [float("nan"), float("inf"), float("-inf"), 1e300, -1e300, 1e-320, -1e-320, 2**63, -(2**63) - 1,
                   10**30, 0, -1]
"""Non-finite numbers (written NaN / Infinity, which the server's JSON parser reads), magnitudes that
overflow double precision or 64-bit integers, subnormals, and the small integers that are out of
range for most fields."""
HOSTILE_EXAMPLES = 25      # per operation with a JSON body or query parameters


def _number_paths(node, path=()):  # noqa: ANN001, ANN202
    """Paths to every number leaf of a JSON value (booleans are not numbers here)."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _number_paths(v, path + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _number_paths(v, path + (i,))
    elif isinstance(node, (int, float)) and not isinstance(node, bool):
        yield path


def _set(node, path, value):  # noqa: ANN001, ANN202
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value


def test_non_finite_and_huge_numbers_never_answer_5xx():
    """Generated requests with their numbers replaced by hostile ones: 4xx problem+json or a success."""
    import copy
    import json

    from hypothesis import strategies as st
    from starlette.testclient import TestClient

    w = _world()
    client = TestClient(w["app"], raise_server_exceptions=False)
    client.headers["X-API-Key"] = w["key"]
    ops = [op for op in _operations()
           if op.body or any(p.location == "query" for p in getattr(op, "query", []) or [])]
    assert len(ops) >= 15, [f"{o.method} {o.path}" for o in ops]
    stats: dict[int, int] = {}
    failures = []
    for op in ops:
        @given(op.as_strategy(), st.sampled_from(HOSTILE_NUMBERS), st.integers(0, 10**6))
        @settings(max_examples=HOSTILE_EXAMPLES, deadline=None, derandomize=True, database=None,
                  suppress_health_check=list(HealthCheck), phases=[Phase.generate])
        def run(case, hostile, pick):  # noqa: ANN001
            for name in list(case.path_parameters or {}):
                if name in w["ids"]:
                    case.path_parameters[name] = w["ids"][name]   # reach the numerics
            query = dict(case.query or {})
            body = copy.deepcopy(case.body) if case.media_type == "application/json" else None
            paths = list(_number_paths(body)) if body is not None else []
            if paths:
                for p in (paths if pick % 3 == 0 else [paths[pick % len(paths)]]):
                    _set(body, p, hostile)
            elif query:
                key = sorted(query)[pick % len(query)]
                query[key] = str(hostile)
            else:
                return
            content = None if body is None else json.dumps(body)        # NaN / Infinity written as such
            headers = {"content-type": "application/json"} if content is not None else {}
            r = client.request(case.method, case.formatted_path, params=query, content=content, headers=headers)
            stats[r.status_code] = stats.get(r.status_code, 0) + 1
            assert r.status_code < 500, (f"{case.method} {case.formatted_path} -> {r.status_code}\n"
                                         f"body={content!r:.500}\nquery={query}\nresponse={r.text[:500]}")
            if 400 <= r.status_code < 500:
                assert r.headers["content-type"].startswith("application/problem+json"), (case.method, r.text[:200])
                assert r.json()["status"] == r.status_code and r.json().get("detail")

        try:
            run()
        except AssertionError as exc:
            failures.append(f"{op.method.upper()} {op.path}: {exc}")
    print(f"\n{len(ops)} operations with hostile numbers, {sum(stats.values())} requests, "
          f"status counts {dict(sorted(stats.items()))}")
    assert sum(stats.values()) >= 10 * len(ops)
    assert not failures, "\n\n".join(failures)


def test_documented_examples_with_hostile_numbers_never_answer_5xx():
    """Every documented request example, each of its numbers in turn replaced by a hostile one (and all
    of them at once by NaN, Infinity and 1e300): valid bodies reach the numerics with the bad value."""
    import copy
    import json

    from starlette.testclient import TestClient

    w = _world()
    client = TestClient(w["app"], raise_server_exceptions=False)
    client.headers["X-API-Key"] = w["key"]
    from app.schemas.examples import EXAMPLE_IDS

    # The examples name the seeded deployment's objects; here they name this world's.
    real = {EXAMPLE_IDS[k]: w["ids"][v] for k, v in (("structure", "structure_id"), ("aero", "aero_id"),
                                                       ("control_aero", "aero_id"), ("model", "model_id"))}

    def with_ids(node):  # noqa: ANN001, ANN202
        if isinstance(node, dict):
            return {k: with_ids(v) for k, v in node.items()}
        if isinstance(node, list):
            return [with_ids(v) for v in node]
        return real.get(node, node) if isinstance(node, str) else node

    stats: dict[int, int] = {}
    failures: list[str] = []
    n_examples = 0
    for path, ops in w["app"].openapi()["paths"].items():
        for method, op in ops.items():
            examples = op.get("requestBody", {}).get("content", {}).get("application/json", {}).get("examples") or {}
            url = path.replace("{model_id}", w["ids"]["model_id"])
            for name, ex in examples.items():
                n_examples += 1
                base = with_ids(ex["value"])
                leaves = list(_number_paths(base))
                variants = []
                for i, p in enumerate(leaves):
                    body = copy.deepcopy(base)
                    _set(body, p, HOSTILE_NUMBERS[i % len(HOSTILE_NUMBERS)])
                    variants.append(body)
                for hostile in (float("nan"), float("inf"), 1e300):
                    body = copy.deepcopy(base)
                    for p in leaves:
                        _set(body, p, hostile)
                    variants.append(body)
                for body in variants:
                    content = json.dumps(body)
                    r = client.request(method, url, content=content, headers={"content-type": "application/json"})
                    stats[r.status_code] = stats.get(r.status_code, 0) + 1
                    if r.status_code >= 500 or (r.status_code >= 400 and not
                                                r.headers["content-type"].startswith("application/problem+json")):
                        failures.append(f"{method.upper()} {path} ({name}) -> {r.status_code}\n"
                                        f"body={content:.400}\nresponse={r.text[:400]}")
    print(f"\n{n_examples} documented examples with hostile numbers, {sum(stats.values())} requests, "
          f"status counts {dict(sorted(stats.items()))}")
    assert n_examples >= 20 and sum(stats.values()) >= 5 * n_examples
    assert not failures, "\n\n".join(failures[:10])
