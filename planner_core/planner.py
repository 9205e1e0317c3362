"""The planner facade: ``plan(world, start, goal, params)`` answers with an explicit status and a checked path.

The way of a request: validate start and goal (bounds, occupancy) -> first spline (smart: Voronoi route and
line-of-sight via points; original: the straight line) -> iterative optimisation -> exact check. OK is only
ever returned for a path that ``safety.check_path`` proved collision free; when the optimisation ends
infeasible the smart method falls back to its via-point polyline, which is collision free by construction.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from planner_core.cost import CostFunction
from planner_core.geometry import polyline_length
from planner_core.optimize import IterationRecord, Observer, SplineResult, optimize_spline
from planner_core.safety import check_path
from planner_core.via_points import line_of_sight_via_points
from planner_core.voronoi import VoronoiGraph, build_graph
from planner_core.world import World
from schemas import CostTerms, PlannerParams, PlanResult, PlanStatus

__all__ = ["IterationRecord", "PlanOutcome", "plan"]

_EMPTY = np.zeros((0, 2))


@dataclass
class PlanOutcome:
    """The planner's answer: a status, and when OK the exactly checked path and its spline."""

    status: PlanStatus
    message: str
    method: str
    path: np.ndarray = field(default_factory=lambda: _EMPTY.copy())
    via_points: np.ndarray = field(default_factory=lambda: _EMPTY.copy())
    initial_path: np.ndarray = field(default_factory=lambda: _EMPTY.copy())
    cost: CostTerms | None = None
    length: float | None = None
    min_clearance: float | None = None
    iterations: int = 0
    evaluations: int = 0
    time_ms: float = 0.0
    graph: VoronoiGraph | None = None
    history: list[IterationRecord] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.status is PlanStatus.OK

    def to_result(self) -> PlanResult:
        """The wire/file model of this outcome."""
        return PlanResult(
            status=self.status, message=self.message, method=self.method,  # type: ignore[arg-type]
            path=[tuple(p) for p in self.path.tolist()], via_points=[tuple(p) for p in self.via_points.tolist()],
            initial_path=[tuple(p) for p in self.initial_path.tolist()], cost=self.cost, length=self.length,
            min_clearance=self.min_clearance, iterations=self.iterations, evaluations=self.evaluations,
            time_ms=self.time_ms,
        )


def _endpoint_status(world: World, point: np.ndarray, which: str) -> tuple[PlanStatus, str] | None:
    """Why ``point`` cannot be a start or goal, or None."""
    if point.shape != (2,) or not np.all(np.isfinite(point)):
        return PlanStatus.INVALID_REQUEST, f"{which} must be two finite numbers"
    if not world.inside_bounds(point)[0]:
        code = PlanStatus.START_OUTSIDE_BOUNDS if which == "start" else PlanStatus.GOAL_OUTSIDE_BOUNDS
        return code, f"the robot's disk at the {which} {point.tolist()} is not inside the bounds"
    clearance = float(world.clearance(point[None])[0])
    if clearance < world.robot_radius:
        code = PlanStatus.START_OCCUPIED if which == "start" else PlanStatus.GOAL_OCCUPIED
        return code, (f"the {which} {point.tolist()} is occupied: clearance {clearance:.6g} "
                      f"is below the robot radius {world.robot_radius:.6g}")
    return None


def _cost_terms(terms) -> CostTerms:  # noqa: ANN001 - planner_core.cost.Terms
    return CostTerms(T=terms.T, R=terms.R, L=terms.L, A=terms.A, total=terms.total)


def plan(world: World, start, goal, params: PlannerParams | None = None, *,  # noqa: ANN001 - array-likes
         observer: Observer | None = None, graph: VoronoiGraph | None = None) -> PlanOutcome:
    """Plan a smooth, exactly checked path from ``start`` to ``goal``.

    ``graph`` is a Voronoi graph already built for ``world`` (a warm world); without it the smart method
    builds one. ``observer`` is called with an ``IterationRecord`` after every optimisation iteration.
    """
    params = params or PlannerParams()
    t0 = time.perf_counter()
    deadline = t0 + params.time_budget_s
    method = params.method
    try:
        start = np.asarray(start, dtype=float).reshape(-1)
        goal = np.asarray(goal, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        return _finish(PlanOutcome(PlanStatus.INVALID_REQUEST, "start and goal must be numbers", method), t0)
    for point, which in ((start, "start"), (goal, "goal")):
        problem = _endpoint_status(world, point, which)
        if problem is not None:
            return _finish(PlanOutcome(problem[0], problem[1], method), t0)

    cost = CostFunction(world, start, goal, params.weights.as_tuple(), params.alpha)
    if np.hypot(*(goal - start)) <= 1e-9 * max(world.extent, world.robot_radius):
        path = np.stack([start, goal])
        return _finish(PlanOutcome(PlanStatus.OK, "start and goal coincide", method, path=path, length=0.0,
                                   min_clearance=float(world.clearance(start[None])[0]) - world.robot_radius), t0)

    fallback: np.ndarray | None = None
    if method == "smart":
        graph = graph if graph is not None else build_graph(world)
        route = graph.route(start, goal)
        if route is None:
            return _finish(PlanOutcome(PlanStatus.NO_VALID_PATH, "start and goal are not connected through free "
                                       "space wide enough for the robot (Voronoi graph)", method, graph=graph), t0)
        initial_path = route.points
        via0 = line_of_sight_via_points(world, route.points, route.clearance)
        fallback = np.concatenate([start[None], via0, goal[None]])
    else:
        initial_path = np.stack([start, goal])
        via0 = np.zeros((0, 2))
    if len(via0) == 0:
        via0 = 0.5 * (start + goal)[None]

    result = optimize_spline(cost, via0, optimizer=params.optimizer, max_knots=params.max_knots,
                             max_nm_iterations=params.max_nm_iterations, deadline=deadline, observer=observer,
                             t0=t0)
    out = _choose(world, cost, result, fallback, method)
    out.initial_path, out.graph = initial_path, graph
    out.iterations, out.evaluations, out.history = result.iterations, result.evaluations, result.history
    if result.timed_out:
        out.status = PlanStatus.TIMEOUT
        out.message = f"time budget of {params.time_budget_s:g} s spent; " + (
            "this is the best valid path found so far" if len(out.path) else "no valid path found yet")
    return _finish(out, t0)


def _choose(world: World, cost: CostFunction, result: SplineResult, fallback: np.ndarray | None,
            method: str) -> PlanOutcome:
    """The optimised spline if it is valid, else the smart method's via-point polyline, else no path."""
    if result.path is not None:
        check = check_path(world, result.path, cost.start, cost.goal)
        if check.valid:  # re-checked here: nothing reaches OK without the exact check
            return PlanOutcome(PlanStatus.OK, f"smooth path after {result.iterations} iteration(s)", method,
                               path=result.path, via_points=result.via_points, cost=_cost_terms(result.terms),
                               length=polyline_length(result.path), min_clearance=check.min_clearance)
    if fallback is not None:
        check = check_path(world, fallback, cost.start, cost.goal)
        if check.valid:
            from planner_core.spline import SplineBasis, chord_knots

            terms = cost.terms(SplineBasis.create(chord_knots(fallback)), fallback)
            return PlanOutcome(PlanStatus.OK, "the optimised spline was not collision free; returning the "
                               "via-point polyline of the Voronoi route", method, path=fallback,
                               via_points=fallback[1:-1], cost=_cost_terms(terms), length=polyline_length(fallback),
                               min_clearance=check.min_clearance)
    return PlanOutcome(PlanStatus.NO_VALID_PATH, "the optimisation did not reach a collision-free spline", method)


def _finish(out: PlanOutcome, t0: float) -> PlanOutcome:
    out.time_ms = (time.perf_counter() - t0) * 1e3
    return out
