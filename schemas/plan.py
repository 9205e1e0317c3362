"""The plan result: what a plan request answers, on the command line and on the wire."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from schemas.common import PlanStatus, Point
from schemas.params import Method


class CostTerms(BaseModel):
    """The four terms of F and their weighted sum (all dimensionless, see planner_core.optimisation.cost)."""

    model_config = ConfigDict(frozen=True)

    T: float = Field(description="obstacle potential")
    R: float = Field(description="smoothness")
    L: float = Field(description="length")
    A: float = Field(description="safety distance")
    total: float = Field(description="g1*T + g2*R + g3*L + g4*A")


HomotopySignature = list[tuple[str, int]]
"""A homotopy class: (reference circle id, winding number) for every compound obstacle the path winds around
differently from the straight start-goal segment; [] is the straight line's class."""


class CandidateResult(BaseModel):
    """One optimised candidate of one homotopy class."""

    homotopy: HomotopySignature
    valid: bool
    path: list[Point] = Field(default_factory=list)
    cost: CostTerms | None = None
    length: float | None = None
    min_clearance: float | None = None
    iterations: int = 0
    evaluations: int = 0
    message: str = ""
    via_points: list[Point] = Field(default_factory=list, description="the spline's interior knots (filled in "
                                    "checkpoints: what a refinement or a quick switch starts from)")
    initial_path: list[Point] = Field(default_factory=list, description="the first spline's polyline (checkpoints)")


class ReplanResult(BaseModel):
    """The plan after one obstacle event: repaired, kept, switched to another class, or NO_VALID_PATH."""

    event: dict = Field(description="the event as given (op, id, circle)")
    status: PlanStatus
    message: str
    path: list[Point] = Field(default_factory=list)
    homotopy: HomotopySignature = Field(default_factory=list)
    switched: bool = Field(description="the homotopy class changed")
    time_ms: float = Field(description="from the event to the final path of this step")
    update_ms: float = Field(description="obstacle table and incremental Voronoi graph update")
    switch_ms: float | None = Field(None, description="blocked path -> first valid path of another class")
    refine_ms: float | None = Field(None, description="blocked path -> refined (optimised) path")


class PlanResult(BaseModel):
    """Outcome of one plan; ``path`` is non-empty only when ``status`` is OK or TIMEOUT with a path."""

    status: PlanStatus
    message: str
    method: Method
    path: list[Point] = Field(default_factory=list, description="polyline from start to goal, exactly checked")
    via_points: list[Point] = Field(default_factory=list, description="the spline's interior knots")
    initial_path: list[Point] = Field(
        default_factory=list, description="the first spline's polyline (Voronoi route or straight line)")
    cost: CostTerms | None = None
    length: float | None = None
    min_clearance: float | None = Field(
        None, description="exact minimum clearance minus the robot radius (>= 0 when safe)")
    iterations: int = 0
    evaluations: int = 0
    time_ms: float = 0.0
    homotopy: HomotopySignature = Field(default_factory=list, description="class of the chosen path")
    candidates: list[CandidateResult] = Field(default_factory=list, description="every optimised class")
    chosen: int | None = Field(None, description="index of the chosen candidate")
    replans: list[ReplanResult] = Field(default_factory=list, description="one per scenario event, in order")
