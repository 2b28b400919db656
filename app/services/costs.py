"""Memory estimates that refuse, before any work, a build this deployment cannot hold.

A build's peak memory grows with the DOFs times the modes kept (the mode
vectors, their Lanczos workspace and the projections of Eqs. 6-10) and with
the stored entries of K and M (the sparse factorization's fill).  The
constants are measured by ``benchmarks/bench_build_memory.py`` (a fresh
process per case, growth of its peak resident memory over the build) and
err on the high side.
"""

from __future__ import annotations

from app.errors import PayloadTooLarge
from app.services.context import Context

BUILD_BYTES_PER_DOF_MODE = 210
"""Peak build memory per DOF and mode kept, bytes (measured 210 marginal, 237-375 overall)."""
BUILD_BYTES_PER_NNZ = 150
"""Peak build memory per stored entry of K and M (factorization fill), bytes."""


def build_bytes(n_dof: int, n_modes: int, nnz: int) -> int:
    """Estimated peak memory of one build (or a direct full-order check), bytes."""
    return BUILD_BYTES_PER_DOF_MODE * n_dof * n_modes + BUILD_BYTES_PER_NNZ * nnz


def check_build_memory(ctx: Context, n_dof: int, n_modes: int, nnz: int, *, field: str = "n_modes") -> int:
    """Refuse (413, naming ``FICTUS_MAX_BUILD_BYTES``) a build whose estimate exceeds the limit."""
    need = build_bytes(n_dof, n_modes, nnz)
    limit = ctx.settings.max_build_bytes
    if need > limit:
        most = max(0, (limit - BUILD_BYTES_PER_NNZ * nnz) // (BUILD_BYTES_PER_DOF_MODE * max(n_dof, 1)))
        raise PayloadTooLarge(
            f"a build of {n_modes} modes on {n_dof} DOFs ({nnz} stored matrix entries) needs about "
            f"{need / 2**30:.2f} GiB, more than this deployment's limit of {limit / 2**30:.2f} GiB "
            f"(FICTUS_MAX_BUILD_BYTES); at most {most} modes fit", field=field,
            extra={"limit": limit, "limit_name": "FICTUS_MAX_BUILD_BYTES", "estimate_bytes": need,
                   "max_modes": int(most)})
    return need
