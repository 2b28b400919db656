"""``fictus-admin``: migrations, tenants and keys, and the embedded server."""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time

from app.settings import Settings, get_settings

LOCAL_TENANT = "local"


def _ctx(settings: Settings):  # noqa: ANN202
    from app.services.context import Context

    return Context.create(settings)


def cmd_migrate(settings: Settings, _args: argparse.Namespace) -> int:
    from app.db.migrate import upgrade

    settings.data_dir.mkdir(parents=True, exist_ok=True)
    upgrade(settings.resolved_database_url)
    print(f"database at head: {settings.resolved_database_url.split('@')[-1]}")
    return 0


def cmd_create_tenant(settings: Settings, args: argparse.Namespace) -> int:
    from app.services.tenants import create_key, create_tenant

    ctx = _ctx(settings)
    tid = create_tenant(ctx, args.name)
    kid, key = create_key(ctx, tid, label=args.label)
    print(f"tenant {tid}\nkey id {kid}\nAPI key (shown once): {key}")
    return 0


def cmd_create_key(settings: Settings, args: argparse.Namespace) -> int:
    from sqlalchemy import select

    from app.db.models import Tenant
    from app.services.tenants import create_key

    ctx = _ctx(settings)
    with ctx.db.session() as s:
        t = s.get(Tenant, args.tenant) or s.scalar(select(Tenant).where(Tenant.name == args.tenant))
        if t is None:
            print(f"no tenant {args.tenant!r}", file=sys.stderr)
            return 2
        tid = t.id
    kid, key = create_key(ctx, tid, label=args.label)
    print(f"key id {kid}\nAPI key (shown once): {key}")
    return 0


def cmd_revoke_key(settings: Settings, args: argparse.Namespace) -> int:
    from app.services.tenants import revoke_key

    revoke_key(_ctx(settings), args.key_id)
    print(f"revoked {args.key_id}")
    return 0


def load_example(ctx, tenant_id: str) -> str:  # noqa: ANN001
    """Upload the bundled wing+store structure and queue its FM model (idempotent)."""
    import numpy as np

    from app.examples.bundled import EXAMPLE_NAME, example_aero, example_definition, example_wing
    from app.services.aero import store_aero
    from app.schemas.models import ModelCreate
    from app.services.models import create_model
    from app.services.structures import store_structure

    wing = example_wing()
    res = store_structure(
        ctx,
        tenant_id,
        wing.K,
        wing.M,
        labels=np.asarray(wing.dof_labels, dtype=np.int64),
        units=wing.units,
        name=EXAMPLE_NAME,
        meta={"description": wing.description},
    )
    aero, _ = store_aero(ctx, tenant_id, **example_aero(wing))
    defn = example_definition(res.row.id, wing, aero.id)
    model, _job, _created = create_model(ctx, tenant_id, ModelCreate.model_validate(defn))
    return model.id


def local_key(ctx) -> tuple[str, str]:  # noqa: ANN001
    """A fresh key for the local tenant; earlier local keys are revoked (plaintext is never stored)."""
    from sqlalchemy import select

    from app.db.models import ApiKey, utcnow
    from app.services.tenants import create_key, get_or_create_tenant

    tid, _ = get_or_create_tenant(ctx, LOCAL_TENANT)
    with ctx.db.session() as s:
        for k in s.scalars(select(ApiKey).where(ApiKey.tenant_id == tid, ApiKey.label == "local", ApiKey.revoked_at.is_(None))):
            k.revoked_at = utcnow()
    _kid, key = create_key(ctx, tid, label="local")
    return tid, key


def _exit_on_signal(signum: int, _frame) -> None:  # noqa: ANN001
    raise SystemExit(128 + signum)


def _die_with_parent() -> None:
    """In a worker child, before exec: on Linux, have the kernel send it SIGTERM if the serving process
    dies without stopping it (SIGKILL, a crash), so no worker outlives the server."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)       # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass


def cmd_serve(settings: Settings, args: argparse.Namespace) -> int:
    import uvicorn

    cmd_migrate(settings, args)
    ctx = _ctx(settings)
    tid, key = local_key(ctx)
    model_id = None
    if not args.no_example:
        model_id = load_example(ctx, tid)
    ctx.close()
    workers = []
    env = dict(os.environ)
    env.setdefault("FICTUS_DATA_DIR", str(settings.data_dir))
    for _ in range(args.workers):
        workers.append(subprocess.Popen([sys.executable, "-m", "worker"], env=env, preexec_fn=_die_with_parent))
    base = f"http://{args.host}:{args.port}"
    print("\n" + "=" * 72)
    print(f"Fictus is starting at {base}")
    print(f"  API docs:        {base}/docs")
    print(f"  local API key:   {key}")
    if model_id:
        print(f"  example model:   {model_id}  (GET {base}/v1/models/{model_id})")
    print(f"  data directory:  {settings.data_dir.resolve()}")
    print("=" * 72 + "\n", flush=True)
    # uvicorn handles SIGTERM/SIGINT itself, shuts down, restores the handlers found here and raises the
    # signal again: with Python's default SIGTERM action that would end the process before the
    # ``finally`` below stops the workers, so SIGTERM is made to unwind like SIGINT does.
    signal.signal(signal.SIGTERM, _exit_on_signal)
    try:
        uvicorn.run("app.asgi:app", host=args.host, port=args.port, log_level="info", workers=1,
                    limit_concurrency=settings.max_connections)
    finally:
        for w in workers:
            w.send_signal(signal.SIGTERM)
        deadline = time.time() + 10
        for w in workers:
            try:
                w.wait(max(0.1, deadline - time.time()))
            except subprocess.TimeoutExpired:
                w.kill()
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="fictus-admin", description="Administer a Fictus deployment.")
    sub = p.add_subparsers(dest="cmd", required=True)
    sub.add_parser("migrate", help="Apply database migrations.")
    t = sub.add_parser("create-tenant", help="Create a tenant and its first API key.")
    t.add_argument("name")
    t.add_argument("--label", default=None)
    k = sub.add_parser("create-key", help="Create another API key for a tenant (id or name).")
    k.add_argument("tenant")
    k.add_argument("--label", default=None)
    r = sub.add_parser("revoke-key", help="Revoke an API key by id.")
    r.add_argument("key_id")
    s = sub.add_parser("serve", help="Run the API with worker processes (embedded default: SQLite + local blobs).")
    s.add_argument("--host", default="127.0.0.1")
    s.add_argument("--port", type=int, default=8000)
    s.add_argument("--workers", type=int, default=1, help="Worker processes started beside the API.")
    s.add_argument("--no-example", action="store_true", help="Do not load the bundled example model.")
    args = p.parse_args(argv)
    settings = get_settings()
    handlers = {
        "migrate": cmd_migrate,
        "create-tenant": cmd_create_tenant,
        "create-key": cmd_create_key,
        "revoke-key": cmd_revoke_key,
        "serve": cmd_serve,
    }
    return handlers[args.cmd](settings, args)


if __name__ == "__main__":
    sys.exit(main())
