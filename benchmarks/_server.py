"""Helpers for benchmarks: a temporary embedded deployment and a live uvicorn server."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def deployment():
    """A fresh SQLite database and blob directory, migrated; yields (ctx, env)."""
    from app.db.migrate import upgrade
    from app.services.context import Context
    from app.settings import Settings

    with tempfile.TemporaryDirectory(prefix="fictus-bench-") as d:
        env = {
            "FICTUS_DATA_DIR": d,
            "FICTUS_DATABASE_URL": f"sqlite:///{d}/fictus.sqlite",
            "FICTUS_BLOB_DIR": f"{d}/blobs",
            "FICTUS_LOG_JSON": "false",
            "FICTUS_RATE_LIMIT_PER_SECOND": "0",
        }
        settings = Settings(data_dir=Path(d), database_url=env["FICTUS_DATABASE_URL"], blob_dir=Path(env["FICTUS_BLOB_DIR"]))
        upgrade(settings.resolved_database_url)
        # Jobs run in this process through worker.loop.run_once: cap BLAS threads as a worker does.
        from worker.loop import _cap_threads

        _cap_threads(settings.blas_threads)
        ctx = Context.create(settings)
        try:
            yield ctx, env
        finally:
            ctx.close()


@contextmanager
def server(env: dict[str, str]):
    """Run uvicorn on a free loopback port; yields the base URL."""
    port = free_port()
    full = dict(os.environ)
    full.update(env)
    proc = subprocess.Popen(
        [sys.executable, "-m", "uvicorn", "app.asgi:app", "--host", "127.0.0.1", "--port", str(port),
         "--log-level", "warning", "--no-access-log"],
        cwd=ROOT, env=full,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        for _ in range(200):
            try:
                if httpx.get(base + "/healthz", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                time.sleep(0.05)
        else:
            raise RuntimeError("server did not start")
        yield base
    finally:
        proc.terminate()
        proc.wait(10)


def eigvals_ms(A, reps: int = 300) -> float:  # noqa: ANN001
    """Median time (ms) of one ``numpy.linalg.eigvals`` of ``A``: the unit of the eigvals-equivalent ratios.

    A stability query's limit is this dense solve of its own Eq. 14 state
    matrix; measuring it in the same run makes ratios comparable across
    machines and loads.
    """
    import numpy as np

    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        np.linalg.eigvals(A)
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)) * 1e3


def model_state_matrix(ctx, tenant_id: str, model_id: str, flight: dict):  # noqa: ANN001, ANN201
    """Eq. 14 of a model's nominal case at the middle of ``flight``'s speed range (matched flight)."""
    import numpy as np

    from app.numerics.statespace import FlightConditions
    from app.services import stability as st
    from app.services.queries import load_reduced, values_matrix

    entry = load_reduced(ctx, tenant_id, model_id)
    V = 0.5 * sum(flight["V_range"])
    system = st._system(entry, values_matrix(entry, variation={}), "GB_ba")
    return np.asarray(system.state_matrices(FlightConditions.matched_from_V([V], flight["density"]))[0])


def table(title: str, header: list[str], rows: list[list]) -> str:
    cells = [header] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    line = "+".join("-" * (w + 2) for w in widths)
    out = [title, line]
    for j, r in enumerate(cells):
        out.append("|".join(f" {c:<{w}} " for c, w in zip(r, widths)))
        if j == 0:
            out.append(line)
    out.append(line)
    return "\n".join(out)
