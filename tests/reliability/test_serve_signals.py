"""``./scripts/serve`` (which execs ``python -m app serve``) leaves no process behind.

SIGTERM and SIGINT to the serving process stop the API and every worker it
started; if the serving process is killed outright, the kernel stops the
workers (parent-death signal).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from tests.reliability._support import ROOT, free_port, wait_for

N_WORKERS = 2


def _children(pid: int) -> list[int]:
    kids: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        kids += [int(x) for x in (task / "children").read_text().split()]
    return kids


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL], ids=["SIGTERM", "SIGINT", "SIGKILL"])
def test_serve_stops_every_worker_on_a_signal(tmp_path, sig):  # noqa: ANN001
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("FICTUS_")}
    env.update(FICTUS_DATA_DIR=str(tmp_path / "var"), FICTUS_LOG_JSON="false", FICTUS_POLL_SECONDS="0.1")
    log = open(tmp_path / "serve.log", "w+b")  # noqa: SIM115
    # A session of its own: whatever happens, the cleanup below can end the whole group it started.
    proc = subprocess.Popen([sys.executable, "-m", "app", "serve", "--port", str(port), "--no-example",
                             "--workers", str(N_WORKERS)], cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    try:
        def up() -> bool:
            assert proc.poll() is None, (tmp_path / "serve.log").read_text()
            try:
                return httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1).status_code == 200
            except httpx.HTTPError:
                return False

        wait_for(up, 90, "the server to answer")
        workers = wait_for(lambda: len(_children(proc.pid)) >= N_WORKERS and _children(proc.pid), 30,
                           "the worker processes")
        assert len(workers) == N_WORKERS
        os.kill(proc.pid, sig)                 # the serving process only, never its group
        proc.wait(60)
        wait_for(lambda: not any(_alive(w) for w in workers), 30, f"every worker to stop after {sig.name}")
        if sig != signal.SIGKILL:
            assert proc.returncode != 0 or sig == signal.SIGINT
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(10)
        log.close()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_serve_passes_max_connections_to_uvicorn(monkeypatch, tmp_path):  # noqa: ANN001
    """FICTUS_MAX_CONNECTIONS becomes uvicorn's limit_concurrency (more connections get 503)."""
    import uvicorn

    from app.cli import admin as cli
    from app.settings import Settings

    seen: dict = {}
    monkeypatch.setattr(uvicorn, "run", lambda *a, **k: seen.update(k))
    monkeypatch.setattr(signal, "signal", lambda *a: None)
    settings = Settings(data_dir=tmp_path / "var", max_connections=37, log_json=False)
    args = cli.argparse.Namespace(host="127.0.0.1", port=free_port(), workers=0, no_example=True)
    assert cli.cmd_serve(settings, args) == 0
    assert seen["limit_concurrency"] == 37
