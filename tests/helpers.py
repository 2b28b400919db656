"""Test helpers: serialized matrices and the example structure."""

from __future__ import annotations

import contextlib
import io

import numpy as np
import scipy.sparse as sp

from app.examples.bundled import example_definition, example_wing


def npz_bytes(A) -> bytes:  # noqa: ANN001
    buf = io.BytesIO()
    sp.save_npz(buf, sp.csr_matrix(A))
    return buf.getvalue()


def upload_structure(client, K, M, **data):  # noqa: ANN001, ANN003, ANN201
    files = {"mass": ("M.npz", npz_bytes(M)), "stiffness": ("K.npz", npz_bytes(K))}
    if "labels" in data:
        files["labels"] = ("labels.json", data.pop("labels"))
    return client.post("/v1/structures", files=files, data=data)


def wing_structure(client):  # noqa: ANN001, ANN201
    wing = example_wing()
    import json

    labels = json.dumps([list(map(int, x)) for x in wing.dof_labels])
    r = upload_structure(client, wing.K, wing.M, labels=labels, units=json.dumps(wing.units), name="wing")
    assert r.status_code in (200, 201), r.text
    return wing, r.json()


def wing_model_definition(structure_id: str, wing) -> dict:  # noqa: ANN001
    return example_definition(structure_id, wing)


def spring_chain(n: int = 30, k: float = 1000.0, m: float = 1.0):  # noqa: ANN201
    """A fixed-free chain of springs and masses (positive definite)."""
    main = np.full(n, 2 * k)
    main[-1] = k
    K = sp.diags([main, -k * np.ones(n - 1), -k * np.ones(n - 1)], [0, 1, -1]).tocsr()
    M = sp.diags(np.full(n, m)).tocsr()
    return K, M


def is_problem(r, status: int, field: str | None = None) -> None:  # noqa: ANN001
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json"), r.headers["content-type"]
    body = r.json()
    assert body["status"] == status and body["detail"]
    if field is not None:
        assert field in (body.get("field") or "") or any(field in (e.get("field") or "") for e in body.get("errors", [])), body


@contextlib.contextmanager
def embedded_server(data_dir, timeout: float = 120.0):  # noqa: ANN001, ANN201
    """``python -m app serve`` on a free port; yields (base url, local API key, example model id, log text)."""
    import os
    import re
    import signal
    import socket
    import subprocess
    import sys
    import time
    from pathlib import Path

    import httpx

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    data_dir = Path(data_dir)
    data_dir.mkdir(parents=True, exist_ok=True)
    env = {k: v for k, v in os.environ.items() if not k.startswith("FICTUS_")}
    env["FICTUS_DATA_DIR"] = str(data_dir / "var")
    log = open(data_dir / "serve.log", "w+")
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.Popen([sys.executable, "-m", "app", "serve", "--port", str(port)], cwd=root, env=env,
                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    base = f"http://127.0.0.1:{port}"
    try:
        key = model = None
        text = ""
        end = time.time() + timeout
        while time.time() < end and proc.poll() is None:
            log.seek(0)
            text = log.read()
            km = re.search(r"local API key:\s+(\S+)", text)
            mm = re.search(r"example model:\s+(\S+)", text)
            if km and mm:
                key, model = km.group(1), mm.group(1)
                try:
                    if httpx.get(base + "/healthz", timeout=1).status_code == 200:
                        break
                except httpx.HTTPError:
                    pass
            time.sleep(0.2)
        assert key and model, text
        yield base, key, model, text
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
        log.close()


def example_upload_files(scale: float = 1.0) -> dict[tuple[str, str], bytes]:
    """The file parts the multipart OpenAPI examples name, by (path, field), made from the bundled example.

    ``scale`` 1 gives the content a seeded server already holds (uploads answer 200,
    deduplicated); another value gives new content (201).
    """
    import json

    from app.examples.bundled import example_aero
    from app.examples.seed import example_modal_basis, spring_pattern

    def arrays(**a) -> bytes:  # noqa: ANN003
        buf = io.BytesIO()
        np.savez(buf, **a)
        return buf.getvalue()

    wing = example_wing()
    aero = example_aero(wing)
    basis = example_modal_basis(wing)
    return {
        ("/v1/structures", "mass"): npz_bytes(wing.M * scale),
        ("/v1/structures", "stiffness"): npz_bytes(wing.K * scale),
        ("/v1/structures", "labels"): json.dumps([list(map(int, x)) for x in wing.dof_labels]).encode(),
        ("/v1/matrices", "file"): npz_bytes(spring_pattern(wing) * scale),
        ("/v1/aero", "file"): arrays(Q=aero["Q"] * scale, k=aero["k"]),
        ("/v1/modal-bases", "file"): arrays(**{**basis, "phi_f": basis["phi_f"] * scale}),
    }


def seed_local(ctx):  # noqa: ANN001, ANN201
    """What ``./scripts/serve`` does to a fresh data directory: the local tenant, its key, the seeded example."""
    from app.cli.admin import load_example, local_key

    tid, key = local_key(ctx)
    load_example(ctx, tid, run_jobs=True)
    return tid, key
