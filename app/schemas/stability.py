"""Request bodies of the stability queries (flutter, root locus, state space, sweeps)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from app.schemas.models import Flight, LawSpec

__all__ = ["Flight"]  # defined with the model schemas (a model's design flight), re-exported here


class FlutterQuery(BaseModel):
    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "variation": {"k_theta": 16.45},
                    "flight": {"condition": "nonmatched", "velocity": 30.0, "q_range": [0.0, 2000.0]},
                    "method": "state_space",
                }
            ]
        },
    )
    variation: dict[str, float] = Field(default_factory=dict, description="Variation values (others stay basic).")
    flight: Flight
    method: Literal["state_space", "pk"] = Field("state_space", description="Eq. 14 root loci, or p-k on the tabulated GAFs (RFA-free).")
    damping: Literal["GB_ba", "GB_b"] = Field("GB_ba", description="Eq. 21 damping (default) or the basic GB_b (Eq. 15).")
    q_rtol: float = Field(1e-6, gt=0, le=1e-2, description="Relative tolerance of located crossings.")
    loop: Literal["open", "closed"] = Field("open", description="closed: the model's control system in the loop.")
    law: LawSpec | None = Field(None, description="closed loop: override the model's control law (e.g. other gains).")


class RootLocusQuery(FlutterQuery):
    format: Literal["json", "svg", "png"] = "json"
    plot: Literal["root_locus", "vg"] = Field("root_locus", description="Root-locus (Im vs Re) or V-g/V-f plot.")
    symbol_every: float | None = Field(None, gt=0, description="Plot symbols every Δq.")
    include_lags: bool = Field(False, description="Include aerodynamic lag branches.")


class StateSpaceQuery(BaseModel):
    model_config = ConfigDict(extra="forbid")
    variation: dict[str, float] = Field(default_factory=dict)
    dynamic_pressure: float = Field(..., ge=0, description="q")
    velocity: float = Field(..., gt=0, description="V")
    damping: Literal["GB_ba", "GB_b"] = "GB_ba"
    format: Literal["json", "npz"] = "json"
    loop: Literal["none", "open", "closed"] = Field(
        "none", description="none: Eq. 14 alone; open: with actuators, commands → sensors; closed: loop closed."
    )
    law: LawSpec | None = None


class FrequencyResponseQuery(BaseModel):
    """Open-loop frequency responses from actuator commands (and gusts) to sensors at one (q, V)."""

    model_config = ConfigDict(extra="forbid")
    variation: dict[str, float] = Field(default_factory=dict)
    dynamic_pressure: float = Field(..., ge=0)
    velocity: float = Field(..., gt=0)
    omega_range: list[float] = Field([0.1, 1000.0], min_length=2, max_length=2, description="[ω_min, ω_max] rad/s.")
    n_points: int = Field(400, ge=10, le=5000)
    damping: Literal["GB_ba", "GB_b"] = "GB_ba"
    law: LawSpec | None = Field(None, description="Law whose loop margins are computed (default the model's).")
    format: Literal["json", "svg", "png"] = "json"

    @model_validator(mode="after")
    def _w(self) -> "FrequencyResponseQuery":
        lo, hi = self.omega_range
        if not (0 < lo < hi):
            raise ValueError("omega_range: must be [low, high] with 0 < low < high")
        return self


class ResponseInput(BaseModel):
    model_config = ConfigDict(extra="forbid")
    type: Literal["step", "gust"] = "step"
    surface: int = Field(0, ge=0, description="step: command channel (surface index).")
    amplitude: float = Field(1.0, description="Command (rad or your deflection unit) or gust velocity.")
    duration: float | None = Field(None, gt=0, description="gust: length of the 1 − cos gust in seconds.")
    t0: float = Field(0.0, ge=0)


class TimeResponseQuery(BaseModel):
    """Time response to a command step or a discrete (1 − cos) gust at one (q, V)."""

    model_config = ConfigDict(extra="forbid")
    variation: dict[str, float] = Field(default_factory=dict)
    dynamic_pressure: float = Field(..., ge=0)
    velocity: float = Field(..., gt=0)
    loop: Literal["open", "closed"] = "closed"
    law: LawSpec | None = None
    input: ResponseInput = Field(default_factory=ResponseInput)
    t_end: float = Field(2.0, gt=0, le=1e4)
    n_steps: int = Field(1000, ge=10, le=100_000)
    damping: Literal["GB_ba", "GB_b"] = "GB_ba"
    format: Literal["json", "svg", "png"] = "json"


class SweepQuery(BaseModel):
    """A grid over one or two variation parameters."""

    model_config = ConfigDict(extra="forbid")
    parameters: dict[str, list[float]] = Field(..., min_length=1, max_length=2, description="name → grid values (1 or 2 names).")
    fixed: dict[str, float] = Field(default_factory=dict, description="Other parameters held at these values.")
    frequencies: bool = Field(True, description="Include natural frequencies per point.")
    n_modes: int | None = Field(None, ge=1)
    flutter: FlutterQuery | None = Field(None, description="Flight range etc. for flutter per point ('variation' ignored).")
    format: Literal["json", "csv", "svg", "png"] = "json"

    @model_validator(mode="after")
    def _grid(self) -> "SweepQuery":
        for name, vals in self.parameters.items():
            if not vals:
                raise ValueError(f"parameters: '{name}' needs at least one value")
        return self
