"""Response bodies of every operation: what the service answers, as pydantic models.

The query endpoints write their answers with orjson straight from numpy arrays
(see ``app/api/models.py``); these models document those answers in the
OpenAPI document and are checked against the live service by
``tests/test_openapi_responses.py``.  The upload and listing endpoints use them
as ``response_model``.

Conventions shared by the fields below: frequencies in Hz and rad/s,
dynamic pressure ``dynamic_pressure`` (q) and velocity in the uploaded units,
reduced frequency k = omega*b/V with b the reference semichord.  A number the
service could not compute (NaN) is written as ``null``, hence ``float | None``
in arrays that can hold one.  Index bases: DOF indices (``dofs``, ``dof``) and
RFA term indices are 0-based; mode numbers (``mode``, ``main_participants``,
``flutter_mode``, ``branch.mode``) are 1-based, counted in ascending basic
frequency.
"""

from __future__ import annotations

from datetime import datetime
from enum import StrEnum
from typing import Any, Generic, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field

Num = float | None
"""A number, or null where the service found none (NaN)."""


class JobStatus(StrEnum):
    """Where a background job is: queued → running → succeeded | failed | cancelled."""

    queued = "queued"
    running = "running"
    succeeded = "succeeded"
    failed = "failed"
    cancelled = "cancelled"


class JobKind(StrEnum):
    """What a background job does; sweep jobs may fan out into parts and a merge."""

    build = "build"
    validate = "validate"
    sweep = "sweep"
    sweep_part = "sweep_part"
    sweep_merge = "sweep_merge"
    monte_carlo = "monte_carlo"
    monte_carlo_part = "monte_carlo_part"
    monte_carlo_merge = "monte_carlo_merge"


class ModelStatus(StrEnum):
    """Build state of a model: queued → building → ready | failed."""

    queued = "queued"
    building = "building"
    ready = "ready"
    failed = "failed"


class _Out(BaseModel):
    model_config = ConfigDict(extra="forbid")


class StoredUpload(_Out):
    """Fields every stored upload has."""

    id: str
    name: str | None
    sha256: str = Field(..., description="Content hash; rows with the same content share it (and the stored blob).")
    created_at: datetime


class _Uploaded(_Out):
    deduplicated: bool = Field(..., description="True when identical content with the same name and units was already stored (status 200); other metadata makes a new row (201).")


class MassStiffnessNnz(_Out):
    mass: int
    stiffness: int


class StructureOut(StoredUpload):
    """A finite-element structure (M, K)."""

    n_dof: int = Field(..., description="Size of M and K.")
    nnz: MassStiffnessNnz = Field(..., description="Stored non-zeros of M and K.")
    has_labels: bool = Field(..., description="Whether the DOFs carry (grid, component) labels: from a labels file or the DMIG files' own.")
    units: dict[str, Any] | None = Field(..., description="Units as declared on upload (recorded, never converted).")
    meta: dict[str, Any] | None = Field(..., description="What the upload recorded besides the matrices (e.g. the format read, grids "
                                                      "with coordinates).")


class MatrixOut(StoredUpload):
    """One sparse matrix, e.g. a ΔK or ΔM variation pattern."""

    shape: list[int] = Field(..., min_length=2, max_length=2)
    nnz: int
    meta: dict[str, Any] | None


class AeroOut(StoredUpload):
    """A generalized aerodynamic force table Q(ik)."""

    mach: float = Field(..., description="Mach number of the table, as declared.")
    semichord: float = Field(..., description="Reference semichord b; k = ω b / V.")
    basis: Literal["physical", "modal"] = Field(
        ..., description="physical: rows and columns are DOFs (`dofs`), projected on the basic modes at build "
                         "(Eq. 12); modal: already generalized on the modal basis's modes.")
    declared_convention: Literal["nastran", "eq14"] = Field(
        ..., description="Sign as uploaded: nastran, M x'' + K x = q Q x; eq14, aero on the left.")
    stored_convention: Literal["eq14"] = Field(..., description="Sign as stored (a nastran table is negated once).")
    n_k: int = Field(..., description="Reduced frequencies tabulated.")
    k: list[float] = Field(..., description="The reduced frequencies k = ω b / V, ascending.")
    shape: list[int] = Field(..., min_length=3, max_length=3, description="[n_k, n_rows, n_cols]")
    n_control: int = Field(..., description="Control-surface columns after the structural ones.")
    n_gust: int = Field(..., description="Gust columns after the control ones.")
    dofs: list[int] | None = Field(..., description="physical basis: the 0-based DOF of each row.")
    units: dict[str, Any] | None = Field(..., description="Units as declared on upload (recorded, never converted).")


class ModalBasisOut(StoredUpload):
    """An external fictitious-mass modal basis."""

    n_modes: int = Field(..., description="Modes of the basis.")
    n_dof: int = Field(..., description="DOFs (rows of φ_f) the basis carries.")
    has_labels: bool = Field(..., description="Whether those DOFs carry (grid, component) labels.")
    units: dict[str, Any] | None = Field(..., description="Units as declared on upload (recorded, never converted).")


class StructureUploaded(StructureOut, _Uploaded):
    """The stored structure, as the upload answers it."""


class MatrixUploaded(MatrixOut, _Uploaded):
    """The stored matrix, as the upload answers it."""


class AeroUploaded(AeroOut, _Uploaded):
    """The stored GAF table, as the upload answers it."""


class AeroGeometryOut(_Out):
    """Lifting-surface panels, flow and spline; the doublet-lattice GAFs are computed at build."""

    id: str
    name: str | None
    structure_id: str | None = Field(..., description="The structure whose grids the spline uses.")
    mach: float = Field(..., description="Mach number of the doublet lattice.")
    semichord: float = Field(..., description="Reference semichord b; k = ω b / V.")
    k: list[float] = Field(..., description="Reduced frequencies of the GAFs (first values).")
    symmetry: str | None = Field(..., description="none, symmetric or antisymmetric about the xz plane.")
    n_boxes: int = Field(..., description="Doublet-lattice boxes (a half model's mirror image included).")
    n_control: int = Field(..., description="Control surfaces, one GAF column each after the structural ones.")
    controls: list[str]
    spline: dict[str, Any] | None = Field(..., description="The spline to the structure's grids, as given.")
    dofs: list[int] = Field(..., description="Structural DOFs the spline uses (first values).")
    panels: list[dict[str, Any]] | None
    aics_cached: bool = Field(..., description="The AICs were computed by an earlier build and are kept.")
    sha256: str
    created_at: datetime


class AeroGeometryUploaded(AeroGeometryOut, _Uploaded):
    """The stored aero geometry, as the upload answers it."""


class ModalBasisUploaded(ModalBasisOut, _Uploaded):
    """The stored modal basis, as the upload answers it."""


T = TypeVar("T")


class Page(_Out, Generic[T]):
    """One page of a list, oldest first unless the operation says otherwise."""

    items: list[T]
    total: int
    limit: int
    offset: int
    next_offset: int | None = Field(..., description="Offset of the next page, null on the last one.")


class StructurePage(Page[StructureOut]):
    pass


class MatrixPage(Page[MatrixOut]):
    pass


class AeroPage(Page[AeroOut]):
    pass


class ModeShapes(_Out):
    dofs: list[int] = Field(..., description="0-based DOF indices of the rows.")
    values: list[list[list[float]]] = Field(..., description="φ_b χ_a, (n_cases, n_dofs, n_modes).")


class FrequencyResult(_Out):
    """Natural frequencies per case (rows) and mode (columns), ascending (Eqs. 16, 17, 23)."""

    model_id: str
    build_version: int
    parameters: list[str] = Field(..., description="Variation names, the columns of `values`.")
    n_cases: int = Field(..., description="Cases answered (rows).")
    n_modes: int = Field(..., description="Modes per case (columns), ascending frequency.")
    values: list[list[float]] = Field(..., description="Variation values of each case, (n_cases, n_parameters).")
    frequency_hz: list[list[float]] = Field(
        ..., description="Natural frequencies; a mode of negative stiffness (an actual structure unstable at rest) "
                         "is written −√|λ|/2π, negative, and marked in `unstable`.")
    omega_rad_s: list[list[float]] = Field(..., description="The same in rad/s (−√|λ| for a negative-stiffness mode).")
    error_estimate: list[list[Num]] = Field(..., description="A-posteriori relative residual per mode.")
    flagged: list[list[bool]] = Field(..., description="error above threshold, unknown, or the case is unstable.")
    error_threshold: float = Field(..., description="Relative residual above which a mode is flagged.")
    unstable: list[list[bool]] | None = Field(None, description="Modes of a case whose stiffness is not positive.")
    domega_dp: list[list[list[Num]]] | None = Field(
        None, description="With sensitivities: dω/dp (rad/s per unit), (n_cases, n_modes, n_parameters).")
    mode_shapes: ModeShapes | None = None
    warnings: list[str] | None = Field(
        None, description="Why this answer may be less accurate than asked (flagged estimates, an uncertified fit).")


class CrossingBranch(_Out):
    kind: str = Field(..., description="'structural' (a mode's branch) or 'lag' (an aerodynamic lag root).")
    mode: int | None = Field(..., description="1-based mode number of the branch at q = 0.")
    frequency_hz_at_q0: Num = Field(..., description="The mode's natural frequency at q = 0 (negative, −√|λ|/2π, for a "
                                                    "mode of negative stiffness, as in the frequency answer).")


class CrossingEstimate(_Out):
    """Estimated relative error of a crossing: FM structural residual plus the RFA mismatch at k_F."""

    q_relative: Num = Field(..., description="Estimated |q - q_true| / q_true: |structural| + |aerodynamic| "
                                             "(null: no estimate could be formed).")
    omega_relative: Num = Field(..., description="Estimated |ω - ω_true| / ω_true, formed the same way.")
    structural: Num = Field(..., description="Signed share (q - q_true) / q_true from the FM modes' structural "
                                             "residual: negative where it puts the answer low.")
    aerodynamic: Num = Field(..., description="Signed share (q - q_true) / q_true from the rational fit's mismatch "
                                              "with the table at k: negative where it puts the answer low.")
    threshold: float = Field(..., description="Relative error above which the crossing is flagged (the request's "
                                              "error_threshold, or the service's default).")
    flagged: bool = Field(..., description="q_relative above threshold or unknown.")


class CrossingSensitivities(_Out):
    """First-order sensitivities of the crossing to each variation parameter (left/right eigenvectors)."""

    dq_dp: dict[str, Num] = Field(..., description="dq / dp in q's units per unit of each parameter.")
    domega_dp: dict[str, Num] = Field(..., description="dω / dp in rad/s per unit of each parameter.")


class Crossing(_Out):
    """A root crossing the imaginary axis (flutter) or the origin (divergence)."""

    type: Literal["flutter", "divergence"] = Field(
        ..., description="'flutter': a complex pair through the imaginary axis; 'divergence': a real root through s = 0.")
    direction: Literal["destabilizing", "stabilizing"] = Field(
        ..., description="Whether Re(s) grows through 0 with q (onset) or falls through it (the root re-stabilizes).")
    dynamic_pressure: float = Field(..., description="q at the crossing (q_F for flutter, q_D for divergence).")
    velocity: float = Field(..., description="V at the crossing, in the uploaded length/time units.")
    density: Num = Field(..., description="ρ of matched flight (fixed density), in the uploaded mass/length³ "
                                          "units; null at fixed V (non-matched).")
    omega_rad_s: float = Field(..., description="Im(s) of the crossing root, rad/s (0 for divergence).")
    frequency_hz: float = Field(..., description="ω/2π, Hz (0 for divergence).")
    reduced_frequency: float = Field(..., description="k = ω b / V.")
    eigenvalue: list[float] = Field(..., min_length=2, max_length=2, description="[Re, Im] of the root, rad/s.")
    slope: Num = Field(..., description="d Re(s) / dq at the crossing, 1/s per unit of q: positive where the root "
                                        "goes unstable with q.")
    branch: CrossingBranch
    participation: list[float] = Field(..., description="Share of each basic mode (0-based position) in the root.")
    main_participants: list[int] = Field(..., description="1-based modes with a share above 0.1.")
    valid: bool = Field(..., description="Inside the tabulated k range and the fit's trusted region.")
    method: Literal["state_space", "pk"] = Field(..., description="As the request's `method`.")
    q_rtol: float = Field(..., description="Relative tolerance to which q was located (the request's).")
    error_estimate: CrossingEstimate | None = Field(
        None, description="Estimated error of q and ω (open or closed loop; absent with `estimates: false`).")
    sensitivities: CrossingSensitivities | None = Field(None, description="dq/dp and dω/dp per parameter.")


class StartRoot(_Out):
    """A root already in the right half-plane at the flight range's low end: the case is unstable from there on."""

    type: Literal["flutter", "divergence"] = Field(
        ..., description="'flutter': a complex root (listed once, by the pair's upper member); 'divergence': a real one.")
    dynamic_pressure: float = Field(..., description="q at the range's low end, where the root is unstable.")
    velocity: float = Field(..., description="V there.")
    eigenvalue: list[float] = Field(..., min_length=2, max_length=2, description=(
        "[Re, Im] of the root, rad/s; Re > 0 (method 'pk', a real root: a root of s² GM + s (GB + q (b/V) "
        "Im dQ/dk(0)) + GK + q Q(0), the table's aerodynamics near k = 0, as its divergence)."))
    frequency_hz: float = Field(..., description="|Im s| / 2π (0 for a real root).")
    damping_ratio: Num = Field(..., description="ζ = −Re(s)/|s|: negative.")
    branch: CrossingBranch


class FlutterResult(_Out):
    """Every crossing of an actual case in the flight range, the lowest flutter and divergence first."""

    model_id: str
    build_version: int = Field(..., description="Build of the model that answered (a rebuild increments it).")
    variation: dict[str, float] = Field(..., description="Every variation parameter's value in this case (the "
                                                         "basic value where the request named none).")
    method: Literal["state_space", "pk"] = Field(
        ..., description="state_space: Eq. 14 with the fitted Eq. 13; pk: p-k on the tabulated GAFs (RFA-free).")
    loop: Literal["open", "closed"] = Field(..., description="Open loop, or closed through the control law.")
    damping: Literal["GB_ba", "GB_b"] = Field(
        ..., description="Structural damping matrix: GB_ba (Eq. 21, the modal damping applied to the actual "
                         "case's modes) or the basic system's GB_b (Eq. 15).")
    modal_damping: list[float] = Field(
        ..., description="Modal damping ratio ζ of each basic mode (Eq. 15) behind the answer: the model "
                         "definition's damping (0: none; NASTRAN's structural damping g = 2ζ).")
    flight: dict[str, Any] = Field(..., description="The flight conditions searched, as requested.")
    flutter: Crossing | None = Field(..., description="The lowest destabilizing flutter crossing, if any.")
    divergence: Crossing | None = Field(..., description="The lowest destabilizing divergence crossing, if any.")
    crossings: list[Crossing] = Field(..., description="Every crossing in the range, both directions, by q.")
    spurious: list[Crossing] = Field(..., description="Crossings rejected as artefacts of the fit or the tracking.")
    unstable_at_start: list[StartRoot] = Field(
        ..., description="Roots already unstable at the flight range's low end (empty when the case is stable "
                         "there). With any, the case is unstable from the start of the range: 'flutter' and "
                         "'divergence' are only the first crossings inside it, and a warning says so.")
    unresolved_steps: int = Field(
        0, description="Steps of the state-space search's tracking left ambiguous at its refinement cap (0 for "
                       "p-k); with any, a warning says a crossing there may be named after the wrong branch.")
    k_range: list[float] = Field(..., min_length=2, max_length=2, description="Tabulated [k_min, k_max].")
    units: dict[str, Any] = Field(
        ..., description="Units recorded on upload (structure or modal basis, then aero table) and those derived "
                         "from them (dynamic_pressure, velocity, density); a quantity nobody declared is absent.")
    warnings: list[str] | None = Field(
        None, description="Why this answer may be less accurate than asked (flagged estimates, an uncertified fit).")


class LocusBranch(_Out):
    """One tracked root of Eq. 14 along the q points of the locus (its identity taken at q = 0)."""

    kind: str = Field(..., description="'structural', 'lag' (an aerodynamic lag root), or, closed loop, 'actuator' "
                                       "or 'controller'.")
    mode: int | None = Field(..., description="1-based mode number, null for a lag branch.")
    member: Literal["upper", "lower"] | None = Field(
        None, description="Structural branches: the pair's upper member (Im s ≥ 0, listed for every mode) or its "
                          "lower one, listed only where it diverges after the pair split on the real axis; null "
                          "for a lag branch.")
    diverges: bool = Field(
        False, description="This branch is a real root that passes through s = 0 toward instability within the "
                           "range (divergence; the flutter query locates q_D). Diverging lower members and lag "
                           "roots are listed even without include_lags.")
    re: list[Num] = Field(..., description="Re(s) at each point, 1/s (positive: unstable).")
    im: list[Num] = Field(..., description="Im(s) at each point, rad/s.")
    frequency_hz: list[Num] = Field(..., description="|Im(s)|/2π at each point, Hz.")
    damping_ratio: list[Num] = Field(..., description="ζ = −Re(s)/|s| (NASTRAN's g ≈ 2ζ with the opposite sign).")


class RootLocusResult(_Out):
    """The tracked root locus of an actual case: branches vs q (the grid refined where roots veer or crowd)."""

    model_id: str
    variation: dict[str, float] = Field(..., description="Every variation parameter's value in this case.")
    dynamic_pressure: list[float] = Field(
        ..., description="q of each point of the branches: the flight's range, from its low end (the branches are "
                         "tracked, and named, from q = 0 or, matched, a tiny q).")
    velocity: list[float] = Field(..., description="V of each point.")
    branches: list[LocusBranch]
    unresolved_steps: int = Field(
        ..., description="Steps whose assignment of roots to branches stayed ambiguous at the refinement limit "
                         "(roots meeting to round-off, where no finer grid tells them apart); there the branches "
                         "are joined by the closest prediction. Which of two coalescing roots continues which "
                         "branch can then be swapped; the roots themselves are exact.")
    warnings: list[str] | None = Field(
        None, description="Why this answer may be less accurate than asked (flagged estimates, an uncertified fit).")


class StateSpaceResult(_Out):
    """Eq. 14's A (and B), or with ``loop`` the actuated system (A, B, C, D)."""

    model_id: str | None = None
    variation: dict[str, float] = Field(..., description="Every variation parameter's value in this case.")
    dynamic_pressure: float = Field(..., description="q of the matrices.")
    velocity: float = Field(..., description="V of the matrices (s̄ = s b / V).")
    loop: Literal["open", "closed"] | None = Field(
        None, description="Absent: Eq. 14 alone; open: with actuators and sensors; closed: through the control law.")
    states: list[str] | None = Field(None, description="Eq. 14 alone: ξ (1-based), ξ̇, then the aerodynamic lag states.")
    inputs: str | None = Field(..., description="What the columns of B are (null without inputs).")
    outputs: str | None = Field(None, description="What the rows of C are.")
    A: list[list[float]] = Field(..., description="State matrix of x' = A x + B u; Eq. 14 alone: x = [ξ, ξ', x_a] "
                                                  "as `states` names them.")
    B: list[list[float]] | None = Field(None, description="Input matrix, columns as `inputs` says.")
    C: list[list[float]] | None = Field(None, description="Output matrix, rows as `outputs` says.")
    D: list[list[float]] | None = Field(None, description="Feed-through matrix.")
    warnings: list[str] | None = Field(
        None, description="Why this answer may be less accurate than asked (flagged estimates, an uncertified fit).")


class Margins(_Out):
    """Classical margins of the single loop L(iω) against −1 (negative feedback), as on a Nyquist plot."""

    gain_margin_db: Num = Field(..., description="−20 log10 |L| at the phase crossover nearest to instability: "
                                                 "positive, the gain may grow by this much; negative, shrink by it "
                                                 "(null without a phase crossover).")
    phase_margin_deg: Num = Field(..., description="180° + ∠L at the gain crossover (|L| = 1) with the smallest "
                                                   "margin (null without one).")
    phase_crossover_rad_s: Num = Field(..., description="Frequency of gain_margin_db, rad/s.")
    gain_crossover_rad_s: Num = Field(..., description="Frequency of phase_margin_deg, rad/s.")


class FrequencyResponseResult(_Out):
    """H(iω) from actuator commands (and gust inputs) to sensors, (n_omega, n_outputs, n_inputs)."""

    variation: dict[str, float] = Field(..., description="Every variation parameter's value in this case.")
    omega_rad_s: list[float] = Field(..., description="Frequencies of the response, rad/s.")
    outputs: list[str] = Field(..., description="Sensor names, the second axis.")
    inputs: list[str] = Field(..., description="Actuator commands, then gust inputs, the third axis.")
    magnitude_db: list[list[list[float]]] = Field(..., description="20 log10 |H|, output units per input unit.")
    phase_deg: list[list[list[float]]] = Field(..., description="∠H, degrees, unwrapped along ω.")
    real: list[list[list[float]]] = Field(..., description="Re H.")
    imag: list[list[list[float]]] = Field(..., description="Im H.")
    margins: Margins | None = Field(..., description="Single-input or single-output loops only.")
    warnings: list[str] | None = Field(
        None, description="Why this answer may be less accurate than asked (flagged estimates, an uncertified fit).")


class TimeResponseResult(_Out):
    """Sensor outputs and surface deflections after the requested input, from rest."""

    variation: dict[str, float] = Field(..., description="Every variation parameter's value in this case.")
    loop: Literal["open", "closed"] = Field(..., description="Open loop, or closed through the control law.")
    t: list[float] = Field(..., description="Time, s.")
    outputs: list[str] = Field(..., description="Sensor names, the columns of y.")
    y: list[list[float]] = Field(..., description="Sensor outputs, (n_t, n_outputs).")
    deflections: list[list[float]] = Field(..., description="Surface deflections, (n_t, n_surfaces).")
    warnings: list[str] | None = Field(
        None, description="Why this answer may be less accurate than asked (flagged estimates, an uncertified fit).")


class SweepResult(_Out):
    """One entry per grid point, the first parameter varying slowest (C order of `shape`)."""

    model_config = ConfigDict(extra="allow")
    model_id: str
    parameters: list[str] = Field(..., description="The swept parameters, slowest first.")
    shape: list[int] = Field(..., description="Grid size along each swept parameter.")
    values: list[list[float]] = Field(..., description="All variation values per point, columns `all_parameters`.")
    all_parameters: list[str] = Field(..., description="Every variation parameter of the model (swept, fixed, basic).")
    frequency_hz: list[list[float]] | None = Field(
        None, description="Natural frequencies per point and mode, ascending (Eqs. 16, 17, 23), as the frequency "
                          "query writes them (−√|λ|/2π for a mode of negative stiffness).")
    flagged: list[list[bool]] | None = Field(None, description="Per point and mode: error estimate above threshold, "
                                                               "unknown, or the case is unstable.")
    flutter_dynamic_pressure: list[Num] | None = Field(None, description="q_F per point, null without flutter in range.")
    flutter_frequency_hz: list[Num] | None = Field(None, description="ω_F/2π per point, Hz.")
    flutter_mode: list[int | None] | None = Field(None, description="1-based mode of the flutter branch.")
    divergence_dynamic_pressure: list[Num] | None = Field(None, description="q_D per point, null without divergence.")
    unstable_at_start: list[bool] | None = Field(
        None, description="Per point: unstable already at the flight range's low end (q_F and q_D are then only the "
                          "first crossings inside the range; a warning counts them).")


class RfaResult(_Out):
    """The fitted Eq. 13 matrices Q(s̄) ≈ A0 + A1 s̄ + A2 s̄² + D (s̄ I − R)⁻¹ E s̄, s̄ = s b / V."""

    model_config = ConfigDict(extra="allow")
    A0: list[list[float]] = Field(..., description="Q(0), (n_modes, n_cols): the structural columns, then control "
                                                   "and gust columns.")
    A1: list[list[float]] = Field(..., description="Coefficient of s̄ (aerodynamic damping), (n_modes, n_cols).")
    A2: list[list[float]] = Field(..., description="Coefficient of s̄² (apparent mass), (n_modes, n_cols).")
    D: list[list[float]] = Field(..., description="(n_modes, n_lags); Minimum-State: fitted; Roger: [I … I], one "
                                                 "identity block per lag root.")
    E: list[list[float]] = Field(..., description="(n_lags, n_cols).")
    R: list[float] = Field(..., description="Lag roots (negative), the diagonal of R, in s̄ = s b / V.")
    method: str = Field(..., description="minimum_state or roger.")
    weighting: str = Field(..., description="Weighting of the fit's tabulated points (normalized or physical).")
    semichord: float = Field(..., description="b of s̄ = s b / V and k = ω b / V.")
    mach: float = Field(..., description="Mach number of the fitted table.")
    design_dynamic_pressure: Num = Field(..., description="q_d of the physical weighting (null without it).")
    design_velocity: Num = Field(..., description="V at q_d of the physical weighting (null without it).")
    n_aero_states: int = Field(..., description="Lag states the fit adds to Eq. 14.")
    n_control: int = Field(..., description="Control-surface columns after the structural ones.")
    n_gust: int = Field(..., description="Gust columns after the control ones.")
    convention: str = Field(..., description="Sign of Q: eq14, aero on the left (GM ξ'' + GB ξ' + GK ξ + q Q ξ = "
                                             "0); a NASTRAN-sign table was negated on upload.")


class Health(_Out):
    status: Literal["ok"]
    version: str


class Readiness(_Out):
    status: Literal["ready", "not ready"]
    checks: dict[str, str]


class JobSummary(_Out):
    """A background job as lists show it: everything but the result."""

    id: str
    kind: JobKind
    status: JobStatus
    attempt: int = Field(..., description="Runs started so far (a worker lost mid-run is retried).")
    max_attempts: int = Field(..., description="Runs allowed before the job fails.")
    progress_stage: str | None = Field(..., description="Current stage: a build's loading, checks, modes, reduce, aero, summarize, "
                                                     "storing; a validation's direct; a sweep's sweep or merging.")
    progress_percent: float = Field(..., description="0-100; a fanned-out job counts its parts.")
    progress_detail: dict[str, Any] | None = Field(
        None, description="What the current stage is doing, when it says (null otherwise): during a build's "
        "'modes' stage 'step' (factorization, lanczos), 'factor_backend', 'operator_applications', "
        "'estimated_applications', 'converged_modes' (null until the solve ends); during 'aero' with the automatic "
        "RFA the p-k 'design_point' of 'design_points' or the fit's 'method', 'lags' and 'q_error'; always a "
        "short 'message'.",
        examples=[{"step": "lanczos", "factor_backend": "cholmod", "operator_applications": 812,
                   "estimated_applications": 1000, "converged_modes": None,
                   "message": "Lanczos: 812 operator applications (about 1000 expected)"}],
    )
    parts: int = Field(0, description="Parts a sweep or Monte-Carlo job was split into (0: it runs in one piece).")
    parts_done: int = Field(0, description="Parts finished so far (progress_percent counts them).")
    error: str | None = Field(..., description="Why the job failed (null otherwise).")
    model_id: str | None = Field(..., description="The model the job belongs to.")
    cancel_requested: bool = Field(False, description="A cancel was asked; a running job stops at its next checkpoint.")
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None


class JobOut(JobSummary):
    """A background job with its result (GET /v1/jobs/{job_id}; null until it succeeded)."""

    result: dict[str, Any] | None = Field(None, description="What the job produced (its kind's answer), null until "
                                                           "it succeeded.")


class ModelOut(_Out):
    id: str
    name: str | None
    structure_id: str | None
    modal_basis_id: str | None = None
    status: ModelStatus
    build_version: int
    definition: dict[str, Any] = Field(..., description="The model definition as created (defaults filled in).")
    summary: dict[str, Any] | None = Field(
        ..., description="When built: basic frequencies (Eq. 9), the fictitious modes, error estimates, the "
                         "aerodynamic fit and its certificate, timings, warnings.")
    error: str | None = Field(..., description="Why the build failed (null otherwise).")
    job: JobOut | None = None
    created_at: datetime


class ModelPage(Page[ModelOut]):
    pass


class JobPage(Page[JobSummary]):
    """Jobs newest first, without their results."""
