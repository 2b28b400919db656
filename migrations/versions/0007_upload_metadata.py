"""Uploads keep their own name and units: rows are unique per content and metadata.

Structures, matrices and modal bases get a ``digest`` column (content key plus
name and units) that replaces ``sha256`` in their per-tenant unique
constraint, so the same content uploaded under another name or units is a new
row sharing the blob.  Aero datasets already had a ``digest``; it now covers
name and units too.  Existing rows are back-filled with the formula of
``app.blobs.upload_digest`` (copied here so that the migration stays fixed if
the application code changes).

The downgrade restores the old constraints; it fails if a tenant has since
stored the same content twice under different metadata (delete one first).
Aero digests are not turned back: old rows keep working, they only stop
deduplicating re-uploads.

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-17
"""
import hashlib
import json

import sqlalchemy as sa
from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None

_TABLES = {"structures": "uq_structures_tenant_sha256", "matrices": "uq_matrices_tenant_sha256",
           "modal_bases": "uq_modal_bases_tenant_sha256"}


def _upload_digest(content_key: str, name: str | None, units: dict | None) -> str:
    metadata = json.dumps({"name": name, "units": units or {}}, sort_keys=True)
    return hashlib.sha256(f"{content_key}\0{metadata}".encode()).hexdigest()


def _backfill(table: str, key_column: str, target: str, has_units: bool) -> None:
    cols = [sa.column("id", sa.String), sa.column("name", sa.String), sa.column(key_column, sa.String)]
    if target != key_column:
        cols.append(sa.column(target, sa.String))
    if has_units:
        cols.append(sa.column("units", sa.JSON))
    t = sa.table(table, *cols)
    conn = op.get_bind()
    rows = conn.execute(sa.select(*cols[:3], *([t.c.units] if has_units else []))).all()
    for row in rows:
        units = row.units if has_units else None
        conn.execute(t.update().where(t.c.id == row.id)
                     .values({target: _upload_digest(getattr(row, key_column), row.name, units)}))


def upgrade() -> None:
    for table in _TABLES:
        with op.batch_alter_table(table) as b:
            b.add_column(sa.Column("digest", sa.String(64), nullable=True))
        _backfill(table, "sha256", "digest", has_units=table != "matrices")
    for table, old in _TABLES.items():
        with op.batch_alter_table(table) as b:
            b.alter_column("digest", existing_type=sa.String(64), nullable=False)
            b.drop_constraint(old, type_="unique")
            b.create_unique_constraint(f"uq_{table}_tenant_digest", ["tenant_id", "digest"])
    _backfill("aero_datasets", "digest", "digest", has_units=True)


def downgrade() -> None:
    for table, old in _TABLES.items():
        with op.batch_alter_table(table) as b:
            b.drop_constraint(f"uq_{table}_tenant_digest", type_="unique")
            b.create_unique_constraint(old, ["tenant_id", "sha256"])
            b.drop_column("digest")
