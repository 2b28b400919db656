"""Models, their builds, frequency queries (Eqs. 16, 17, 23), full-order validations and jobs."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

from app.client import bodies as b
from app.client.errors import JobFailed
from app.client.results import Frequencies, Job, Model, parse
from app.client.transport import Resources
from app.schemas.models import FrequencyQuery, ModelCreate, ValidationCreate

ProgressCallback = Callable[[str, float], None]
"""Called as ``callback(stage, percent)`` while a build or job runs."""


class Models(Resources):
    """``/v1/models``, ``/v1/models/{id}/frequencies|validations``, ``/v1/jobs``."""

    def create_model(self, definition: Mapping[str, Any]) -> Model:
        """Define a reduced fictitious-mass model and queue its build.

        The same definition again returns the same model.  See the service's
        ``ModelCreate`` schema: ``structure_id`` (or ``modal_basis_id``),
        ``n_modes`` (n_f), ``fictitious_masses`` (M_f of Eq. 1),
        ``variations``, ``basic`` (the basic case of Eq. 8), ``damping`` (ζ
        of Eq. 15/21) and an optional ``aero`` section.

        Examples
        --------
        >>> m = fx.create_model({"structure_id": st.id, "n_modes": 10,
        ...     "fictitious_masses": [{"sites": [{"dof": 29}], "value": 5.0}],
        ...     "variations": [{"name": "k_s", "kind": "spring",
        ...                     "sites": [{"dof": 29}, {"dof": 30}], "nominal": 50.0}]})  # doctest: +SKIP
        >>> m = fx.wait_for_model(m.id)                                 # doctest: +SKIP
        """
        if not isinstance(definition, Mapping):
            raise ValueError("definition: must be a mapping (the JSON model definition)")
        return parse("model", self._post("/v1/models", b.checked_body(ModelCreate, definition), job=True).json())

    def get_model(self, model_id: str) -> Model:
        """Status, build progress and, once ready, the build summary of a model."""
        return parse("model", self._get(f"/v1/models/{model_id}"))

    def list_models(self, status: str | None = None, *, page_size: int = 50,
                    limit: int | None = None) -> Iterator[Model]:
        """Every model (optionally only ``queued``, ``building``, ``ready`` or ``failed``), page by page."""
        if status is not None:
            b.check_choice(status, ("queued", "building", "ready", "failed"), "status")
        return (parse("model", d) for d in self._iterate("/v1/models", page_size, limit, status=status))

    def wait_for_model(self, model_id: str, timeout: float = 300.0, poll: float = 0.5,
                       progress_callback: ProgressCallback | None = None) -> Model:
        """Poll a model until its build finishes.

        Parameters
        ----------
        model_id : str
        timeout : float
            Seconds before :class:`TimeoutError`.
        poll : float
            Seconds between polls.
        progress_callback : callable, optional
            ``callback(stage, percent)`` on every poll while the build runs.

        Returns
        -------
        Model
            The ready model.

        Raises
        ------
        JobFailed
            When the build failed (``field`` is ``model_id``).
        TimeoutError
            When the build did not finish in ``timeout`` seconds.

        Examples
        --------
        >>> m = fx.wait_for_model("md_...", progress_callback=lambda s, p: print(s, p))  # doctest: +SKIP
        modes 10.0
        done 100.0
        """
        if not poll > 0:
            raise ValueError("poll: must be > 0")
        deadline = time.monotonic() + timeout
        while True:
            m = self.get_model(model_id)
            if progress_callback is not None:
                stage = m.job.progress_stage if m.job else m.status
                pct = m.job.progress_percent if m.job else (100.0 if m.ready else 0.0)
                progress_callback(stage or m.status, 100.0 if m.ready else pct)
            if m.ready:
                return m
            if m.status == "failed":
                raise JobFailed("Model build", model_id, m.error or (m.job.error if m.job else None), "model_id")
            if time.monotonic() >= deadline:
                raise TimeoutError(f"model {model_id} still {m.status} after {timeout:g} s")
            time.sleep(max(0.01, min(poll, deadline - time.monotonic())))

    def frequencies(self, model_id: str, variation: Mapping[str, float] | None = None, batch: Mapping[str, Sequence[float]] | None = None,
                    *, variations: Sequence[Mapping[str, float]] | None = None,
                    mode_shape_dofs: Sequence[Any] | None = None, n_modes: int | None = None,
                    error_threshold: float | None = None) -> Frequencies:
        """Natural frequencies of actual cases from the reduced model (Eqs. 16, 17, 23).

        Parameters
        ----------
        model_id : str
        variation : dict, optional
            One case: parameter → value; parameters not given keep their
            basic values.
        batch : dict of sequences, optional
            Columns: parameter → values (all the same length), one case per row.
        variations : list of dict, optional
            Several cases, one dict each.
        mode_shape_dofs : sequence, optional
            DOF indices, (grid, component) pairs or DofRef dicts: the
            reconstructed mode shapes φ_b χ_a at those DOFs are returned.
        n_modes : int, optional
            Only the lowest ``n_modes`` modes.
        error_threshold : float, optional
            Relative residual above which a mode is flagged.

        Returns
        -------
        Frequencies
            (n_cases, n_modes) arrays.

        Examples
        --------
        >>> f = fx.frequencies("md_...", {"k_theta": 16.45})           # doctest: +SKIP
        >>> f.frequency_hz[0, :3]                                       # doctest: +SKIP
        array([ 3.149,  5.044, 25.72 ])
        >>> fx.frequencies("md_...", batch={"k_theta": [10, 100, 1000]}).frequency_hz.shape  # doctest: +SKIP
        (3, 14)
        """
        given = sum(x is not None for x in (variation, batch, variations))
        if given > 1:
            raise ValueError("variation: give only one of variation, batch or variations")
        body: dict[str, Any] = {}
        if batch is not None:
            body["batch"] = {str(k): [float(x) for x in v] for k, v in batch.items()}
        elif variations is not None:
            body["variations"] = [b.variation(v, "variations") for v in variations]
        else:
            body["variation"] = b.variation(variation)
        if mode_shape_dofs is not None:
            body["mode_shape_dofs"] = [b.dof_ref(d) for d in mode_shape_dofs]
        if n_modes is not None:
            body["n_modes"] = int(n_modes)
        if error_threshold is not None:
            body["error_threshold"] = float(error_threshold)
        return parse("frequencies", self._post(f"/v1/models/{model_id}/frequencies",
                                               b.checked_body(FrequencyQuery, body)).json())

    def validate(self, model_id: str, variation: Mapping[str, float] | None = None, *, n_modes: int | None = None,
                 wait: bool = True, timeout: float = 300.0, poll: float = 0.5,
                 progress_callback: ProgressCallback | None = None) -> Job:
        """Check the FM model against a direct full-order eigensolution of one actual case.

        The job's ``result["modes"]`` lists, per mode, the FM and direct
        frequencies and the error in percent.

        Examples
        --------
        >>> job = fx.validate("md_...", {"k_theta": 16.45})            # doctest: +SKIP
        >>> job.result["max_abs_error_percent"]                         # doctest: +SKIP
        1.31
        """
        body: dict[str, Any] = {"variation": b.variation(variation)}
        if n_modes is not None:
            body["n_modes"] = int(n_modes)
        job = parse("job", self._post(f"/v1/models/{model_id}/validations", b.checked_body(ValidationCreate, body),
                                      job=True).json())
        return self.wait_for_job(job.id, timeout=timeout, poll=poll, progress_callback=progress_callback) if wait else job

    def get_job(self, job_id: str) -> Job:
        """Status, attempt, progress and result of a job."""
        return parse("job", self._get(f"/v1/jobs/{job_id}"))

    def wait_for_job(self, job_id: str, timeout: float = 300.0, poll: float = 0.5,
                     progress_callback: ProgressCallback | None = None) -> Job:
        """Poll a job until it finishes; raise :class:`JobFailed` if it failed.

        Examples
        --------
        >>> job = fx.wait_for_job("job_...", timeout=60)               # doctest: +SKIP
        >>> job.status                                                  # doctest: +SKIP
        'succeeded'
        """
        if not poll > 0:
            raise ValueError("poll: must be > 0")
        deadline = time.monotonic() + timeout
        while True:
            job = self.get_job(job_id)
            if progress_callback is not None:
                progress_callback(job.progress_stage or job.status, job.progress_percent)
            if job.status == "succeeded":
                return job
            if job.done:
                raise JobFailed(f"Job ({job.kind})", job_id, job.error, "job_id")
            if time.monotonic() >= deadline:
                raise TimeoutError(f"job {job_id} still {job.status} after {timeout:g} s")
            time.sleep(max(0.01, min(poll, deadline - time.monotonic())))

    def list_jobs(self, *, page_size: int = 50, limit: int | None = None) -> Iterator[Job]:
        """Every job, oldest first, page by page."""
        return (parse("job", d) for d in self._iterate("/v1/jobs", page_size, limit))
