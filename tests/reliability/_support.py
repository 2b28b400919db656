"""Shared machinery of the reliability suite: worker and server processes, waits, blob checks."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import select

from app.blobs import content_hash
from app.db.models import Blob, Job, Model
from app.schemas.models import ModelCreate
from app.services.models import create_model
from app.services.structures import store_structure
from tests.helpers import wing_model_definition

ROOT = Path(__file__).resolve().parents[2]


def process_env(settings, **over: Any) -> dict[str, str]:  # noqa: ANN001
    """Environment of a worker or server process sharing the test's database and blob store."""
    env = dict(os.environ)
    env.update(
        FICTUS_DATABASE_URL=settings.database_url,
        FICTUS_BLOB_DIR=str(settings.blob_dir),
        FICTUS_DATA_DIR=str(settings.data_dir),
        FICTUS_POLL_SECONDS="0.1",
        FICTUS_LOG_JSON="false",
        PYTHONPATH=str(ROOT),
    )
    env.update({k: str(v) for k, v in over.items()})
    return env


def spawn_worker(settings, log: Path | None = None, **env_over: Any) -> subprocess.Popen:  # noqa: ANN001
    out = open(log, "ab") if log else subprocess.DEVNULL  # noqa: SIM115
    return subprocess.Popen([sys.executable, "-m", "worker"], cwd=ROOT, env=process_env(settings, **env_over),
                            stdout=out, stderr=subprocess.STDOUT if log else subprocess.DEVNULL)


def stop_processes(procs: list[subprocess.Popen], timeout: float = 20.0) -> None:
    """SIGTERM each process we started, then SIGKILL any that does not exit."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    deadline = time.time() + timeout
    for p in procs:
        try:
            p.wait(max(0.1, deadline - time.time()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)


def wait_for(pred: Callable[[], Any], timeout: float, what: str, interval: float = 0.05) -> Any:
    end = time.time() + timeout
    while time.time() < end:
        val = pred()
        if val:
            return val
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


def peak_rss_mb(pid: int) -> float:
    """Peak resident set size (VmHWM) of a process, MB."""
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    raise AssertionError("no VmHWM")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def live_server(settings, *, workers: int = 1, **env_over: Any) -> Iterator[tuple[str, subprocess.Popen]]:  # noqa: ANN001
    """A uvicorn server process on a free loopback port; yields (base URL, process)."""
    import httpx

    port = free_port()
    cmd = [sys.executable, "-m", "uvicorn", "app.asgi:app", "--host", "127.0.0.1", "--port", str(port),
           "--log-level", "warning", "--workers", str(workers)]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=process_env(settings, **env_over),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    base = f"http://127.0.0.1:{port}"

    def up() -> bool:
        if proc.poll() is not None:
            raise AssertionError(f"server exited with {proc.returncode}")
        try:
            return httpx.get(base + "/healthz", timeout=1.0).status_code == 200
        except httpx.HTTPError:
            return False

    try:
        wait_for(up, 60, "the API server to start", interval=0.2)
        yield base, proc
    finally:
        stop_processes([proc])


def queue_wing_build(ctx, tenant_id: str, *, n_modes: int = 14, k_theta: float | None = None,  # noqa: ANN001
                     max_attempts: int | None = None, aero_id: str | None = None) -> tuple[str, str]:
    """Store the example wing (idempotent) and queue one build of a definition; returns (model id, job id)."""
    from app.examples.bundled import example_definition, example_wing

    wing = example_wing()
    st = store_structure(ctx, tenant_id, wing.K, wing.M, labels=np.asarray(wing.dof_labels))
    defn = example_definition(st.row.id, wing, aero_id) if aero_id else wing_model_definition(st.row.id, wing)
    defn["n_modes"] = n_modes
    if k_theta is not None:
        defn["basic"] = {"k_theta": float(k_theta)}
    if aero_id:
        defn["aero"]["rfa"] = {"method": "roger", "n_lags": 2}
    model, job, created = create_model(ctx, tenant_id, ModelCreate.model_validate(defn))
    assert created, "each queued build must be a distinct definition"
    if max_attempts is not None:
        with ctx.db.session() as s:
            s.get(Job, job.id).max_attempts = max_attempts
    return model.id, job.id


def assert_blob_store_consistent(ctx) -> dict[str, int]:  # noqa: ANN001
    """Every committed blob is whole: its file loads and its content hashes to its name.

    Temporary files of killed writers may remain in ``tmp/`` but nothing in
    the database may point at them (they have random names, not hashes).
    """
    root = ctx.blobs.root
    finals = [p for p in root.glob("??/*.npz")]
    for p in finals:
        arrays = ctx.blobs.get_arrays(p.stem)
        assert content_hash(arrays) == p.stem, f"blob {p.name} does not hash to its name (half-written?)"
    with ctx.db.session() as s:
        blob_rows = s.scalars(select(Blob.sha256)).all()
        refs = [m.result_sha256 for m in s.scalars(select(Model)).all() if m.result_sha256]
    names = {p.stem for p in finals}
    missing = [b for b in blob_rows if b not in names]
    assert not missing, f"blob rows without a file: {missing}"
    assert set(refs) <= set(blob_rows), "a model points at an unregistered blob"
    tmp = list(ctx.blobs.tmp_dir().iterdir())
    assert not ({p.stem for p in tmp} & set(blob_rows)), "a temporary file is referenced"
    return {"blobs": len(finals), "tmp_leftovers": len(tmp)}
