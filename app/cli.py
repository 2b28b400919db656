"""``fictus-admin``: migrations, tenants and keys, and the embedded server."""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time

from app.examples.ids import LOCAL_TENANT
from app.settings import Settings, get_settings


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


def load_example(ctx, tenant_id: str, tenant_name: str = LOCAL_TENANT, *, run_jobs: bool = False) -> str:  # noqa: ANN001
    """Seed the bundled example (app.examples.seed) and return its model id (idempotent).

    With ``run_jobs`` the seeded builds, sweep and validation run here, so that
    every example of the API documentation answers as soon as the server is up.
    """
    from app.examples.seed import seed_example

    ids = seed_example(ctx, tenant_id, tenant_name)
    if run_jobs:
        from app.services import jobs as jobq
        from worker.loop import run_job, worker_id

        seeded = tuple(v for k, v in ids.items() if k.endswith("_job"))
        owner = worker_id()
        while (lease := jobq.claim(ctx, owner, job_ids=seeded)) is not None:
            run_job(ctx, lease)
    return ids["model"]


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


def cmd_serve(settings: Settings, args: argparse.Namespace) -> int:
    import uvicorn

    cmd_migrate(settings, args)
    ctx = _ctx(settings)
    tid, key = local_key(ctx)
    model_id = None
    if not args.no_example:
        print("seeding the bundled example ...", flush=True)
        model_id = load_example(ctx, tid, run_jobs=True)
    ctx.close()
    workers = []
    env = dict(os.environ)
    env.setdefault("FICTUS_DATA_DIR", str(settings.data_dir))
    for _ in range(args.workers):
        workers.append(subprocess.Popen([sys.executable, "-m", "worker"], env=env))
    base = f"http://{args.host}:{args.port}"
    print("\n" + "=" * 72)
    print(f"Fictus is starting at {base}")
    print(f"  API docs:        {base}/docs")
    print(f"  local API key:   {key}")
    if model_id:
        print(f"  example model:   {model_id}  (GET {base}/v1/models/{model_id})")
    print(f"  data directory:  {settings.data_dir.resolve()}")
    print("=" * 72 + "\n", flush=True)
    try:
        uvicorn.run("app.asgi:app", host=args.host, port=args.port, log_level="info", workers=1)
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
