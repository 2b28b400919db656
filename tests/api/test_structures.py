"""Structure and matrix uploads over HTTP, on SQLite and PostgreSQL."""

from __future__ import annotations

import io
import json
import pickle

import numpy as np
import scipy.sparse as sp
from sqlalchemy import func, select

from app.db.models import Blob, Structure
from tests.helpers import is_problem, npz_bytes, spring_chain, upload_structure


def _stored(ctx) -> tuple[int, int, int]:  # noqa: ANN001
    with ctx.db.session() as s:
        n_st = s.scalar(select(func.count()).select_from(Structure))
        n_blob = s.scalar(select(func.count()).select_from(Blob))
    files = len(list(ctx.blobs.root.glob("??/*.npz")))
    return n_st, n_blob, files


def test_upload_structure_and_dedupe(client, ctx):  # noqa: ANN001
    K, M = spring_chain(12)
    r = upload_structure(client, K, M, units=json.dumps({"mass": "kg", "length": "m"}), name="chain")
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["n_dof"] == 12
    assert body["nnz"] == {"mass": 12, "stiffness": 34}
    assert len(body["sha256"]) == 64
    assert body["units"] == {"mass": "kg", "length": "m"}
    again = upload_structure(client, K, M, units=json.dumps({"mass": "kg", "length": "m"}), name="chain")
    assert again.status_code == 200
    assert again.json()["id"] == body["id"] and again.json()["deduplicated"] is True
    assert _stored(ctx) == (1, 2, 2)
    got = client.get(f"/v1/structures/{body['id']}")
    assert got.status_code == 200 and got.json()["sha256"] == body["sha256"]
    page = client.get("/v1/structures", params={"limit": 1})
    assert page.json()["total"] == 1 and len(page.json()["items"]) == 1


def test_matrix_market_upload(client):  # noqa: ANN001
    import scipy.io

    K, M = spring_chain(6)
    bufs = {}
    for name, A in (("mass", M), ("stiffness", K)):
        b = io.BytesIO()
        scipy.io.mmwrite(b, sp.coo_matrix(A), symmetry="symmetric")
        bufs[name] = (f"{name}.mtx", b.getvalue())
    r = client.post("/v1/structures", files=bufs)
    assert r.status_code == 201, r.text
    assert r.json()["n_dof"] == 6 and r.json()["nnz"]["stiffness"] == 16


def test_auth_required_and_tenant_isolation(client, ctx):  # noqa: ANN001
    from app.services.tenants import create_key, create_tenant

    K, M = spring_chain(5)
    sid = upload_structure(client, K, M).json()["id"]
    key = client.headers.pop("X-API-Key")
    is_problem(client.get("/v1/structures"), 401, "X-API-Key")
    is_problem(client.get("/v1/structures", headers={"X-API-Key": "fx_wrong"}), 401, "X-API-Key")
    other = create_tenant(ctx, "other")
    _kid, other_key = create_key(ctx, other)
    is_problem(client.get(f"/v1/structures/{sid}", headers={"X-API-Key": other_key}), 404)
    assert client.get("/v1/structures", headers={"X-API-Key": other_key}).json()["total"] == 0
    assert client.get(f"/v1/structures/{sid}", headers={"X-API-Key": key}).status_code == 200


def _bad(client, ctx, files, field, status=422, data=None):  # noqa: ANN001
    before = _stored(ctx)
    r = client.post("/v1/structures", files=files, data=data or {})
    is_problem(r, status, field)
    assert _stored(ctx) == before, "nothing may be stored for a rejected upload"
    assert not list(ctx.blobs.tmp_dir().iterdir()), "temporary files must be cleaned up"


def test_bad_structures_are_refused_cleanly(client, ctx):  # noqa: ANN001
    K, M = spring_chain(6)
    good_m = ("M.npz", npz_bytes(M))
    good_k = ("K.npz", npz_bytes(K))
    _bad(client, ctx, {"mass": good_m, "stiffness": ("K.npz", npz_bytes(sp.random(6, 5, 0.5, random_state=1)))}, "stiffness")
    _bad(client, ctx, {"mass": ("M.npz", npz_bytes(sp.eye(5))), "stiffness": good_k}, "mass")
    asym = K.tolil()
    asym[0, 1] = -3.0
    _bad(client, ctx, {"mass": good_m, "stiffness": ("K.npz", npz_bytes(asym))}, "stiffness")
    nan = K.tolil()
    nan[2, 2] = np.nan
    _bad(client, ctx, {"mass": good_m, "stiffness": ("K.npz", npz_bytes(nan))}, "stiffness")
    inf_m = M.tolil()
    inf_m[1, 1] = np.inf
    _bad(client, ctx, {"mass": ("M.npz", npz_bytes(inf_m)), "stiffness": good_k}, "mass")
    # A pickled object array inside an .npz must never be unpickled.
    buf = io.BytesIO()
    np.savez(buf, data=np.array([object()], dtype=object), format=np.array("csr"))
    _bad(client, ctx, {"mass": ("M.npz", buf.getvalue()), "stiffness": good_k}, "mass")
    _bad(client, ctx, {"mass": ("M.pkl", pickle.dumps(M)), "stiffness": good_k}, "mass")
    truncated = npz_bytes(K)[:-40]
    _bad(client, ctx, {"mass": good_m, "stiffness": ("K.npz", truncated)}, "stiffness")
    _bad(client, ctx, {"mass": good_m, "stiffness": good_k, "labels": ("l.json", b"[[1,3],[2,3]]")}, "labels")
    _bad(client, ctx, {"mass": good_m, "stiffness": good_k}, "units", data={"units": "kg"})
    _bad(client, ctx, {"mass": good_m}, "stiffness")
    neg = M.tolil()
    neg[0, 0] = -1.0
    _bad(client, ctx, {"mass": ("M.npz", npz_bytes(neg)), "stiffness": good_k}, "mass")


def test_upload_over_limit(client, ctx, settings):  # noqa: ANN001
    before = _stored(ctx)
    big = b"\0" * (settings.max_upload_bytes + 10)
    r = client.post("/v1/structures", files={"mass": ("M.npz", big), "stiffness": ("K.npz", b"x")})
    is_problem(r, 413)
    assert _stored(ctx) == before


def test_streamed_body_without_length_is_capped(client, ctx, settings):  # noqa: ANN001
    def gen():  # noqa: ANN202
        chunk = b"a" * (1 << 20)
        for _ in range(settings.max_upload_bytes // len(chunk) + 2):
            yield chunk

    r = client.post(
        "/v1/structures",
        content=gen(),
        headers={"content-type": "multipart/form-data; boundary=xyz", "transfer-encoding": "chunked"},
    )
    is_problem(r, 413)


def test_health(client):  # noqa: ANN001
    assert client.get("/healthz").json()["status"] == "ok"
    r = client.get("/readyz")
    assert r.status_code == 200 and r.json()["checks"]["database"] == "ok"


def test_timestamps_always_carry_their_zone(client):  # noqa: ANN001
    """SQLite stores timestamps as text without a zone; every answer still says UTC."""
    from datetime import datetime

    K, M = spring_chain(5)
    r = upload_structure(client, K, M)
    assert r.status_code == 201, r.text
    for body in (r.json(), client.get(f"/v1/structures/{r.json()['id']}").json()):
        ts = datetime.fromisoformat(body["created_at"].replace("Z", "+00:00"))
        assert ts.utcoffset() is not None and ts.utcoffset().total_seconds() == 0, body["created_at"]
