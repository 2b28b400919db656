"""/v1/models: definitions, builds, frequency queries and validations."""

from __future__ import annotations

import numpy as np
import orjson
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Header, Query, Response

from app.api.deps import JSON_BODY, IdempotencyKey, get_ctx, get_principal
from app.api.openapi_docs import content
from app.api.pagination import Limit, Offset, page
from app.db.models import Job, Model
from app.errors import Conflict, InvalidInput
from app.schemas.models import FrequencyQuery, ModelCreate
from app.schemas.responses import FrequencyResult, JobKind, JobOut, JobPage, JobStatus, ModelOut, ModelPage, ModelStatus
from app.schemas.validation import ValidationRequest
from app.services import jobs as jobq
from app.services import models as svc
from app.services import queries
from app.services.context import Context
from app.services.tenants import Principal

router = APIRouter(prefix="/v1", tags=["models"])


def job_out(job: Job | None) -> JobOut | None:
    if job is None:
        return None
    return JobOut(
        id=job.id,
        kind=job.kind,
        status=job.status,
        attempt=job.attempt,
        max_attempts=job.max_attempts,
        progress_stage=job.progress_stage,
        progress_percent=job.progress_percent,
        progress_detail=job.progress_detail,
        parts=job.n_parts or 0,
        parts_done=job.parts_done or 0,
        error=job.error,
        model_id=job.model_id,
        cancel_requested=bool(job.cancel_requested),
        result=job.result,
        created_at=job.created_at,
        started_at=job.started_at,
        finished_at=job.finished_at,
    )


def model_out(model: Model, job: Job | None) -> ModelOut:
    return ModelOut(
        id=model.id,
        name=model.name,
        structure_id=model.structure_id,
        modal_basis_id=model.modal_basis_id,
        status=model.status,
        build_version=model.build_version,
        definition=model.definition,
        summary=model.summary,
        error=model.error,
        job=job_out(job),
        created_at=model.created_at,
    )


@router.post("/models", status_code=202, response_model=ModelOut, summary="Define a reduced FM model and queue its build",
             responses=content(ModelOut, description="The same definition was submitted before: the existing model."),
             dependencies=JSON_BODY)
def create_model(
    body: ModelCreate,
    response: Response,
    idempotency_key: Annotated[str | None, Header(description="Retries with the same key return the same model.")] = None,
    principal: Principal = Depends(get_principal),
    ctx: Context = Depends(get_ctx),
) -> ModelOut:
    from app.services.idempotency import check_key

    model, job, created = svc.create_model(ctx, principal.tenant_id, body, idempotency_key=check_key(idempotency_key))
    if not created:
        response.status_code = 200
    response.headers["Location"] = f"/v1/models/{model.id}"
    return model_out(model, job)


@router.get("/models", response_model=ModelPage, summary="List models")
def list_models(
    limit: Limit = 50,
    offset: Offset = 0,
    status: Annotated[ModelStatus | None, Query(description="Only models in this build state.")] = None,
    principal: Principal = Depends(get_principal),
    ctx: Context = Depends(get_ctx),
) -> dict[str, Any]:
    filters = [Model.status == status.value] if status else []
    return page(ctx, Model, principal.tenant_id, limit, offset, lambda r: model_out(r, None).model_dump(mode="json"), *filters)


@router.get("/models/{model_id}", response_model=ModelOut, summary="Status, progress and build summary of a model")
def get_model(model_id: str, principal: Principal = Depends(get_principal), ctx: Context = Depends(get_ctx)) -> ModelOut:
    model, job = svc.get_model(ctx, principal.tenant_id, model_id)
    return model_out(model, job)


@router.post("/models/{model_id}/frequencies",
             responses=content(FrequencyResult, description="Frequencies (Hz, rad/s) per case and mode, ascending, with a-posteriori error estimates."),
             dependencies=JSON_BODY,
             summary="Natural frequencies of actual cases (Eqs. 16-23)")
def frequencies(
    model_id: str, body: FrequencyQuery, principal: Principal = Depends(get_principal), ctx: Context = Depends(get_ctx)
) -> Response:
    out = queries.frequencies(
        ctx,
        principal.tenant_id,
        model_id,
        variation=body.variation,
        variations=body.variations,
        batch=body.batch,
        mode_shape_dofs=body.mode_shape_dofs,
        n_modes=body.n_modes,
        error_threshold=body.error_threshold,
        sensitivities=body.sensitivities,
    )
    # A 10^4-case batch is ~10^6 numbers: orjson writes numpy arrays directly,
    # ~20x faster than converting them to Python lists for a response model.
    return Response(orjson.dumps(out, option=orjson.OPT_SERIALIZE_NUMPY), media_type="application/json")


@router.post("/models/{model_id}/validations", status_code=202, response_model=JobOut, dependencies=JSON_BODY,
             summary="Check the FM model against a direct full-order solution")
def create_validation(
    model_id: str,
    body: ValidationRequest,
    response: Response,
    idempotency_key: IdempotencyKey = None,
    principal: Principal = Depends(get_principal),
    ctx: Context = Depends(get_ctx),
) -> JobOut:
    model, _ = svc.get_model(ctx, principal.tenant_id, model_id)
    if model.status != "ready":
        raise Conflict(f"model {model_id} is {model.status}; validations need a ready model", field="model_id")
    if body.flutter is not None:
        from app.services.validation_flutter import check_request

        check_request(ctx, model, body.flutter.model_dump())
    if model.structure_id is None:
        raise Conflict("a model built from a modal basis has no finite-element model to validate against",
                       field="model_id")
    from app.services.costs import check_build_memory
    from app.services.structures import get_structure

    # The direct full-order check solves as many modes as the build did, at most: the same memory bound.
    st = get_structure(ctx, principal.tenant_id, model.structure_id)
    n_cmp = min(body.n_modes or model.definition["n_modes"], model.definition["n_modes"])
    check_build_memory(ctx, st.n_dof, n_cmp, st.nnz_mass + st.nnz_stiffness)
    entry = queries.load_reduced(ctx, principal.tenant_id, model_id)
    # The FM solve of the case refuses what the full-order check would (an indefinite actual mass).
    sol = queries.solve_checked(entry, queries.values_matrix(entry, variation=body.variation), "variation")
    if sol.unstable.any():
        # A negative FM eigenvalue bounds the full-order one from above (Rayleigh-Ritz): K is indefinite.
        modes = [int(j) + 1 for j in np.flatnonzero(sol.unstable[0])]
        raise InvalidInput(f"the actual structure of this variation has negative stiffness (mode(s) {modes}: "
                           "unstable at rest), and the direct full-order reference solves positive "
                           "semi-definite structures only; the frequency answer (negative frequency, "
                           "'unstable') and the flutter answer ('unstable_at_start') report it", field="variation")
    return enqueue_once(ctx, principal.tenant_id, "validate", model_id, body.model_dump(mode="json"),
                        idempotency_key, f"POST /v1/models/{model_id}/validations", response)


def enqueue_once(ctx: Context, tenant_id: str, kind: str, model_id: str, params: dict[str, Any],
                 idempotency_key: str | None, endpoint: str, response: Response | None = None) -> JobOut:
    """Queue a job; with an Idempotency-Key, retries return the first job.  ``response`` gets its Location."""
    job = _enqueue_once(ctx, tenant_id, kind, model_id, params, idempotency_key, endpoint)
    if response is not None:
        response.headers["Location"] = f"/v1/jobs/{job.id}"
    return job


def _enqueue_once(ctx: Context, tenant_id: str, kind: str, model_id: str, params: dict[str, Any],
                  idempotency_key: str | None, endpoint: str) -> JobOut:
    from sqlalchemy.exc import IntegrityError

    from app.services import idempotency

    key = idempotency.check_key(idempotency_key)
    digest = idempotency.request_hash(endpoint, params)
    for _ in range(2):
        try:
            with ctx.db.session() as s:
                if key:
                    rid = idempotency.existing(s, tenant_id, key, endpoint, digest)
                    if rid is not None:
                        return job_out(s.get(Job, rid))
                job = jobq.enqueue(s, tenant_id=tenant_id, kind=kind, model_id=model_id, params=params,
                                   max_attempts=ctx.settings.max_attempts)
                s.flush()
                if key:
                    idempotency.remember(s, tenant_id, key, endpoint, digest, job.id)
                return job_out(job)
        except IntegrityError:
            continue
    raise RuntimeError("idempotent enqueue did not settle")


jobs_router = APIRouter(prefix="/v1", tags=["jobs"])


@jobs_router.get("/jobs", response_model=JobPage, summary="List jobs, newest first, without their results")
def list_jobs(
    limit: Limit = 50,
    offset: Offset = 0,
    status: Annotated[JobStatus | None, Query(description="Only jobs in this state.")] = None,
    kind: Annotated[JobKind | None, Query(description="Only jobs of this kind.")] = None,
    model_id: Annotated[str | None, Query(max_length=64, description="Only the jobs of this model.")] = None,
    principal: Principal = Depends(get_principal),
    ctx: Context = Depends(get_ctx),
) -> dict[str, Any]:
    """The parts of a fanned-out sweep are listed only when asked for by kind (sweep_part, sweep_merge)."""
    filters = [Job.parent_id.is_(None)] if kind not in (JobKind.sweep_part, JobKind.sweep_merge) else []
    if status is not None:
        filters.append(Job.status == status.value)
    if kind is not None:
        filters.append(Job.kind == kind.value)
    if model_id is not None:
        filters.append(Job.model_id == model_id)
    return page(ctx, Job, principal.tenant_id, limit, offset,
                lambda r: job_out(r).model_dump(mode="json", exclude={"result"}),
                *filters, newest_first=True)


@jobs_router.get("/jobs/{job_id}", response_model=JobOut, summary="Status, progress and result of a job")
def get_job(job_id: str, principal: Principal = Depends(get_principal), ctx: Context = Depends(get_ctx)) -> JobOut:
    from app.errors import NotFound

    with ctx.db.session() as s:
        job = jobq.get_job(s, principal.tenant_id, job_id)
        if job is None:
            raise NotFound(f"job {job_id} not found", field="job_id")
        return job_out(job)


@jobs_router.post("/jobs/{job_id}/cancel", status_code=202, response_model=JobOut, summary="Cancel a job",
                  responses={409: {"description": "The job has already finished."}})
def cancel_job(job_id: str, response: Response, principal: Principal = Depends(get_principal),
               ctx: Context = Depends(get_ctx)) -> JobOut:
    """A queued job ends at once (cancelled); a running one at its next checkpoint, and its parts with it."""
    from app.errors import NotFound

    was = None
    with ctx.db.session() as s:
        job = jobq.get_job(s, principal.tenant_id, job_id)
        if job is None:
            raise NotFound(f"job {job_id} not found", field="job_id")
        was = job.status
    if was in jobq.TERMINAL:
        raise Conflict(f"job {job_id} is {was}; only queued or running jobs can be cancelled", field="job_id")
    jobq.request_cancel(ctx, principal.tenant_id, job_id)
    response.headers["Location"] = f"/v1/jobs/{job_id}"
    with ctx.db.session() as s:
        return job_out(jobq.get_job(s, principal.tenant_id, job_id))


@router.delete("/models/{model_id}", status_code=204, response_class=Response, summary="Delete a model and its jobs",
               responses={409: {"description": "One of its jobs is queued or running: cancel it or wait."}})
def delete_model(model_id: str, principal: Principal = Depends(get_principal), ctx: Context = Depends(get_ctx)) -> Response:
    """Delete the model, its finished jobs and the build result (unless another model shares it)."""
    from app.services import lifecycle

    lifecycle.delete_model(ctx, principal.tenant_id, model_id)
    return Response(status_code=204)
