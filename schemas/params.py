"""Planner parameters: the knobs of the cost function and of the optimisation."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from schemas.common import Finite, PositiveFinite

Method = Literal["smart", "original"]
Optimizer = Literal["nelder-mead", "window", "gradient", "newton"]


class CostWeights(BaseModel):
    """Weights g1..g4 of F = g1*T + g2*R + g3*L + g4*A (paper eq. 4).

    The defaults are the authors' latest run (5T + 0.1R + 0.1L) with the paper's g4 = 1.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    g1: Finite = Field(5.0, ge=0, description="obstacle potential T")
    g2: Finite = Field(0.1, ge=0, description="smoothness R")
    g3: Finite = Field(0.1, ge=0, description="length L")
    g4: Finite = Field(1.0, ge=0, description="safety distance A (only with alpha)")

    @model_validator(mode="before")
    @classmethod
    def _from_sequence(cls, data: object) -> object:
        """Accept ``[g1, g2, g3, g4]`` as well as a mapping."""
        if isinstance(data, list | tuple):
            if len(data) != 4:
                raise ValueError(f"weights need four numbers g1..g4, got {len(data)}")
            return dict(zip(("g1", "g2", "g3", "g4"), data, strict=True))
        return data

    @classmethod
    def parse(cls, text: str) -> CostWeights:
        """Parse ``"g1,g2,g3,g4"`` as given on a command line."""
        parts = [p.strip() for p in text.split(",")]
        if len(parts) != 4:
            raise ValueError(f"weights need four numbers g1,g2,g3,g4, got {text!r}")
        return cls(g1=float(parts[0]), g2=float(parts[1]), g3=float(parts[2]), g4=float(parts[3]))

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.g1, self.g2, self.g3, self.g4)


class PlannerParams(BaseModel):
    """Everything a plan request may set; defaults work at any scene scale."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    method: Method = Field("smart", description="smart: Voronoi initial spline (the paper); original: straight line")
    optimizer: Optimizer = Field(
        "gradient",
        description="nelder-mead: all via points at once (the paper); window: a few via points at a time; "
        "gradient: L-BFGS-B on the analytic gradient of F; newton: damped Newton (Levenberg-Marquardt) on its exact "
        "Hessian",
    )
    weights: CostWeights = Field(default_factory=CostWeights)
    alpha: PositiveFinite | None = Field(
        None, description="desired distance to obstacles (scene units) for the safety term A; None disables A"
    )
    safety: Literal["at-least", "paper"] = Field(
        "at-least", description="A counts clearance below alpha only (at-least) or both ways (paper, eq. 3)")
    homotopies: int = Field(3, ge=1, le=16, description="number of homotopy classes to optimise (K)")
    hysteresis: Finite = Field(
        0.1, ge=0, le=10, description="a replan switches to another class only when it is this much cheaper (relative)")
    max_knots: int = Field(18, ge=1, le=64, description="at most this many optimisation iterations (a knot more each)")
    max_nm_iterations: int = Field(250, ge=1, le=100000, description="Nelder-Mead iterations per iteration")
    time_budget_s: PositiveFinite = Field(10.0, le=3600, description="wall-clock budget of one plan")
