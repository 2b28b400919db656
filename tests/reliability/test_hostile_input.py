"""Hostile requests: lying lengths, endless chunks, deep JSON, huge batches, absurd headers, pickles.

Each must answer 4xx (never 5xx) with bounded memory, and leave the server healthy.
"""

from __future__ import annotations

import io
import json
import pickle
import socket
import tracemalloc
import zipfile

import httpx
import numpy as np
import pytest

from app.services.tenants import create_key, create_tenant
from tests.helpers import is_problem
from tests.reliability._support import live_server, peak_rss_mb as _peak_rss_mb, queue_wing_build
from worker.loop import run_once

LAST = b""
LIMIT = 1 << 20          # the live server's FICTUS_MAX_UPLOAD_BYTES


def _raw(base: str, payload: bytes, *, half_close: bool = False, timeout: float = 10.0) -> list[int]:
    global LAST  # noqa: PLW0603  (the last raw reply, for failure messages)
    """Send raw bytes; return the status codes of every response read back."""
    host, port = base.removeprefix("http://").split(":")
    statuses: list[int] = []
    with socket.create_connection((host, int(port)), timeout=timeout) as s:
        try:
            s.sendall(payload)
            if half_close:
                s.shutdown(socket.SHUT_WR)
        except (BrokenPipeError, ConnectionResetError):
            pass                     # the server answered and closed before we finished: fine
        data = b""
        try:
            while True:
                chunk = s.recv(65536)
                if not chunk:
                    break
                data += chunk
        except (TimeoutError, ConnectionResetError):
            pass
    LAST = data
    for line in data.split(b"\r\n"):
        if line.startswith(b"HTTP/1.1 "):
            statuses.append(int(line.split()[1]))
    return statuses


@pytest.fixture
def server(ctx, settings, tenant):  # noqa: ANN001
    mid, _ = queue_wing_build(ctx, tenant[0])
    assert run_once(ctx) == "succeeded"
    with live_server(settings, FICTUS_MAX_UPLOAD_BYTES=LIMIT, FICTUS_RATE_LIMIT_PER_SECOND=0) as (base, proc):
        yield base, proc, tenant[1], mid


def _req(method: str, path: str, key: str, headers: dict[str, str], body: bytes) -> bytes:
    headers = {"Content-Type": "application/json", **headers}
    head = f"{method} {path} HTTP/1.1\r\nHost: x\r\nX-API-Key: {key}\r\n"
    head += "".join(f"{k}: {v}\r\n" for k, v in headers.items())
    return (head + "\r\n").encode() + body


def test_lying_lengths_and_endless_chunks_are_refused(server):  # noqa: ANN001
    base, proc, key, mid = server
    path = f"/v1/models/{mid}/frequencies"
    body = json.dumps({"variation": {"k_theta": 100.0}}).encode()
    rss0 = _peak_rss_mb(proc.pid)

    # Declares less than it sends: the request is cut short (bad JSON), the rest is garbage.
    st = _raw(base, _req("POST", path, key, {"Content-Length": "10", "Connection": "close"}, body))
    assert st and st[0] in (400, 422) and all(s < 500 for s in st), st
    # Declares more than it sends, then stops: no answer or a 4xx, never a 5xx.
    st = _raw(base, _req("POST", path, key, {"Content-Length": str(len(body) + 500)}, body), half_close=True)
    assert all(400 <= s < 500 for s in st), st
    # Declares more than the limit: refused before reading.
    st = _raw(base, _req("POST", path, key, {"Content-Length": str(10**12)}, body))
    assert st == [413], st
    # Not a number.
    st = _raw(base, _req("POST", path, key, {"Content-Length": "lots"}, body))
    assert st and all(400 <= s < 500 for s in st), st
    # Chunked, no length at all, 4x over the limit.
    chunk = b"[" + b"1," * 32767 + b"1]"
    chunks = b"".join(f"{len(chunk):x}\r\n".encode() + chunk + b"\r\n" for _ in range(4 * LIMIT // len(chunk)))
    st = _raw(base, _req("POST", path, key, {"Transfer-Encoding": "chunked", "Connection": "close"}, chunks + b"0\r\n\r\n"))
    assert st == [413], st
    # A multipart upload streamed chunked over the limit.
    bnd = "xyz"
    mp = (f"--{bnd}\r\nContent-Disposition: form-data; name=\"file\"; filename=\"a.mtx\"\r\n\r\n").encode()
    mp_chunks = f"{len(mp):x}\r\n".encode() + mp + b"\r\n" + chunks
    st = _raw(base, _req("POST", "/v1/matrices", key, {"Transfer-Encoding": "chunked", "Connection": "close",
                                                          "Content-Type": f"multipart/form-data; boundary={bnd}"},
                         mp_chunks + b"0\r\n\r\n"))
    assert st == [413], (st, LAST[-600:])

    r = httpx.post(base + path, headers={"X-API-Key": key}, json={"variation": {"k_theta": 100.0}}, timeout=10)
    assert r.status_code == 200, "the server must stay healthy"
    grew = _peak_rss_mb(proc.pid) - rss0
    print(f"\nserver peak RSS grew {grew:.1f} MB over the lying-length and chunked requests")
    assert grew < 64


def test_deep_json_is_refused_with_bounded_memory(server):  # noqa: ANN001
    base, proc, key, mid = server
    url = f"{base}/v1/models/{mid}/frequencies"
    h = {"X-API-Key": key, "content-type": "application/json"}
    rss0 = _peak_rss_mb(proc.pid)
    for deep in ("[" * 100_000 + "]" * 100_000, '{"variation": ' + "[" * 100_000 + "]" * 100_000 + "}"):
        r = httpx.post(url, content=deep, headers=h, timeout=30)
        is_problem(r, r.status_code)
        assert 400 <= r.status_code < 500, r.text
    grew_deep = _peak_rss_mb(proc.pid) - rss0
    assert grew_deep < 64, f"deep JSON cost {grew_deep:.0f} MB"

    print(f"\npeak RSS growth over two 10^5-deep JSON bodies: {grew_deep:.1f} MB")


@pytest.mark.parametrize("shape", ["batch", "variations"])
def test_million_variations_in_one_request_is_413(client, ctx, tenant, shape):  # noqa: ANN001
    mid, _ = queue_wing_build(ctx, tenant[0])
    assert run_once(ctx) == "succeeded"
    if shape == "batch":
        body = json.dumps({"batch": {"k_theta": [1.0] * 10**6}})
    else:
        body = '{"variations": [' + ",".join(['{"k_theta": 1.0}'] * 10**6) + "]}"
    r = client.post(f"/v1/models/{mid}/frequencies", content=body, headers={"content-type": "application/json"})
    # Refused by the JSON body limit before parsing ("body"), or by the batch limit (the field).
    is_problem(r, 413)
    assert r.json()["field"] in (shape, "body")


def _npy_header(shape: tuple[int, ...], descr: str = "<f8") -> bytes:
    b = io.BytesIO()
    np.lib.format.write_array_header_1_0(b, {"descr": descr, "fortran_order": False, "shape": shape})
    return b.getvalue() + b"\0" * 64


def _npz(members: dict[str, bytes]) -> bytes:
    zb = io.BytesIO()
    with zipfile.ZipFile(zb, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
    return zb.getvalue()


def _saved(**arrays) -> bytes:  # noqa: ANN003
    b = io.BytesIO()
    np.savez(b, **arrays)
    return b.getvalue()


HUGE = 10**12
ABSURD = {
    "mtx coordinate 10^12 x 10^12": b"%%MatrixMarket matrix coordinate real general\n1000000000000 1000000000000 1\n1 1 1.0\n",
    "mtx array 10^12 x 10^12": b"%%MatrixMarket matrix array real general\n1000000000000 1000000000000\n1.0\n",
    "npy header 10^12 x 10^12": _npy_header((HUGE, HUGE)),
    "npy header 10^6 x 10^6": _npy_header((10**6, 10**6)),
    "npz dense member 10^6 x 10^6": _npz({"A.npy": _npy_header((10**6, 10**6))}),
    "scipy npz shape 10^12": _saved(data=np.ones(1), indices=np.zeros(1, np.int32), indptr=np.array([0, 1], np.int32),
                                    shape=np.array([HUGE, HUGE]), format=np.array("csr")),
    "scipy npz indptr 10^12 long (header only)": _npz({"data.npy": _npy_header((1,)), "indices.npy": _npy_header((1,), "<i4"),
                                                      "indptr.npy": _npy_header((HUGE,), "<i8"),
                                                      "shape.npy": _npy_header((2,), "<i8"),
                                                      "format.npy": _npy_header((), "<U3")}),
}
OBJECTS = {
    "npy object array": (lambda: (lambda b: (np.save(b, np.array([[{"a": 1}, None]], dtype=object), allow_pickle=True), b.getvalue())[1])(io.BytesIO())),
    "npz object data": (lambda: _saved(data=np.array([1, "x", None], dtype=object), indices=np.zeros(3, np.int32),
                                       indptr=np.array([0, 3]), shape=np.array([1, 3]), format=np.array("csr"))),
    "raw pickle": (lambda: pickle.dumps(np.eye(3))),
    "pickle in npz": (lambda: _npz({"A.npy": pickle.dumps(np.eye(3))})),
}


@pytest.mark.parametrize("name", list(ABSURD) + list(OBJECTS))
def test_absurd_headers_and_pickles_are_refused_cheaply(client, name):  # noqa: ANN001
    payload = ABSURD[name] if name in ABSURD else OBJECTS[name]()
    tracemalloc.start()
    try:
        r = client.post("/v1/matrices", files={"file": ("upload.bin", payload)})
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert 400 <= r.status_code < 500, (r.status_code, r.text[:300])
    is_problem(r, r.status_code)
    assert peak < 64 * 2**20, f"{name}: peak traced memory {peak / 2**20:.0f} MB"
    if name in OBJECTS:
        detail = r.json()["detail"]
        # A pickle under a member name a sparse matrix does not use is never even opened.
        assert any(w in detail for w in ("pickle", "unrecognised", "not a .npy", "not a scipy sparse")), detail
