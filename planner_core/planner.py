"""The planner facade: ``plan(world, start, goal, params)`` answers with an explicit status and a checked path.

The way of a request: validate start and goal (bounds, occupancy) -> first spline (smart: Voronoi route and
line-of-sight via points; original: the straight line) -> iterative optimisation -> exact check. OK is only
ever returned for a path that ``safety.check_path`` proved collision free; when the optimisation ends
infeasible the smart method falls back to its via-point polyline, which is collision free by construction.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from threadpoolctl import threadpool_limits

from planner_core.cost import CostFunction
from planner_core.geometry import polyline_length
from planner_core.homotopy import HomotopyClass, References, distinct_routes, homotopy_class
from planner_core.optimize import IterationRecord, Observer, optimize_spline
from planner_core.safety import check_path
from planner_core.spline import SplineBasis, chord_knots
from planner_core.via_points import line_of_sight_via_points
from planner_core.voronoi import VoronoiGraph, build_graph
from planner_core.world import World
from schemas import CandidateResult, CostTerms, PlannerParams, PlanResult, PlanStatus

__all__ = ["Candidate", "IterationRecord", "PlanOutcome", "optimise_candidate", "plan", "refine"]

_EMPTY = np.zeros((0, 2))


@dataclass
class Candidate:
    """One homotopy class, optimised: its path (valid only if the exact check passed) and how it went."""

    homotopy: HomotopyClass
    valid: bool
    path: np.ndarray
    via_points: np.ndarray
    initial_path: np.ndarray
    cost: CostTerms | None
    length: float | None
    min_clearance: float | None
    iterations: int = 0
    evaluations: int = 0
    message: str = ""
    timed_out: bool = False

    def to_result(self) -> CandidateResult:
        return CandidateResult(homotopy=list(self.homotopy), valid=self.valid, path=_points(self.path),
                               cost=self.cost, length=self.length, min_clearance=self.min_clearance,
                               iterations=self.iterations, evaluations=self.evaluations, message=self.message)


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
    homotopy: HomotopyClass = ()
    candidates: list[Candidate] = field(default_factory=list)
    chosen: int | None = None
    graph: VoronoiGraph | None = None
    history: list[IterationRecord] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.status is PlanStatus.OK

    def to_result(self) -> PlanResult:
        """The wire/file model of this outcome."""
        return PlanResult(
            status=self.status, message=self.message, method=self.method,  # type: ignore[arg-type]
            path=_points(self.path), via_points=_points(self.via_points), initial_path=_points(self.initial_path),
            cost=self.cost, length=self.length, min_clearance=self.min_clearance, iterations=self.iterations,
            evaluations=self.evaluations, time_ms=self.time_ms, homotopy=list(self.homotopy),
            candidates=[c.to_result() for c in self.candidates], chosen=self.chosen,
        )


def _points(a: np.ndarray) -> list[tuple[float, float]]:
    return [(float(x), float(y)) for x, y in np.asarray(a).reshape(-1, 2)]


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

    The smart method optimises one candidate per homotopy class (``params.homotopies`` of them, from the
    Voronoi graph) and chooses the valid one of lowest cost F; the original method has one candidate, the
    straight line. ``graph`` is a Voronoi graph already built for ``world`` (a warm world); without it one is
    built. ``observer`` is called with an ``IterationRecord`` after every optimisation iteration.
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

    cost = CostFunction(world, start, goal, params.weights.as_tuple(), params.alpha, params.safety)
    if np.hypot(*(goal - start)) <= 1e-9 * max(world.extent, world.robot_radius):
        path = np.stack([start, goal])
        zero = CostTerms(T=0.0, R=0.0, L=0.0, A=0.0, total=0.0)
        return _finish(PlanOutcome(PlanStatus.OK, "start and goal coincide", method, path=path, length=0.0,
                                   cost=zero, min_clearance=float(world.clearance(start[None])[0]) - world.robot_radius,
                                   homotopy=()), t0)

    refs = References.of(world)
    if method == "smart":
        graph = graph if graph is not None else build_graph(world)
        routes = distinct_routes(graph, start, goal, params.homotopies)
        if not routes:
            return _finish(PlanOutcome(PlanStatus.NO_VALID_PATH, "start and goal are not connected through free "
                                       "space wide enough for the robot (Voronoi graph)", method, graph=graph), t0)
        seeds = [(r.route.points, line_of_sight_via_points(world, r.route.points, r.route.clearance))
                 for r in routes]
    else:
        seeds = [(np.stack([start, goal]), None)]
    history: list[IterationRecord] = []
    candidates = []
    # The optimiser's linear algebra is tiny: BLAS threads cost more than they bring (measured 4x on L-BFGS-B).
    with threadpool_limits(limits=1, user_api="blas"):
        for index, (initial, via) in enumerate(seeds):
            candidates.append(optimise_candidate(cost, initial, via, params, refs, deadline, index, observer,
                                                 history, t0))
    out = _choose(candidates, method, params.homotopies)
    out.graph, out.history = graph, history
    if any(c.timed_out for c in candidates):
        out.status = PlanStatus.TIMEOUT
        out.message = f"time budget of {params.time_budget_s:g} s spent; " + (
            "this is the best valid path found so far" if len(out.path) else "no valid path found yet")
    return _finish(out, t0)


def refine(world: World, start: np.ndarray, goal: np.ndarray, path: np.ndarray, params: PlannerParams, *,
           via: np.ndarray | None = None, observer: Observer | None = None) -> PlanOutcome:
    """Optimise the class of one collision-free polyline ``path`` into a smooth, exactly checked path: the
    refinement of a quick class switch, without searching other classes.

    ``via`` are the first spline's via points (default: the polyline's line-of-sight points); ``path``
    itself is the fallback, so the outcome is never worse than the polyline it refines.
    """
    t0 = time.perf_counter()
    cost = CostFunction(world, start, goal, params.weights.as_tuple(), params.alpha, params.safety)
    if via is None:
        via = line_of_sight_via_points(world, path, world.clearance(path))
    history: list[IterationRecord] = []
    with threadpool_limits(limits=1, user_api="blas"):
        cand = optimise_candidate(cost, path, via, params, References.of(world), t0 + params.time_budget_s,
                                  0, observer, history, t0, fallback=path)
    out = _choose([cand], params.method, 1)
    out.history = history
    if cand.timed_out:
        out.status = PlanStatus.TIMEOUT
    return _finish(out, t0)


def optimise_candidate(cost: CostFunction, initial: np.ndarray, via: np.ndarray | None, params: PlannerParams,
                       refs: References, deadline: float, index: int = 0, observer: Observer | None = None,
                       history: list[IterationRecord] | None = None, t0: float | None = None,
                       fallback: np.ndarray | None = None) -> Candidate:
    """Optimise the spline from the via points ``via`` (None: the straight line) and check it exactly.

    With via points, their polyline is the default fallback: line-of-sight via points make it collision
    free by construction, so a smart candidate is always valid, smooth when the optimisation stays feasible.
    """
    world = cost.world
    start, goal = cost.start, cost.goal
    if fallback is None and via is not None:
        fallback = np.concatenate([start[None], via, goal[None]])
    via0 = via if via is not None and len(via) else 0.5 * (start + goal)[None]

    def observe(record: IterationRecord) -> None:
        record = replace(record, candidate=index)
        if history is not None:
            history.append(record)
        if observer is not None:
            observer(record)

    result = optimize_spline(cost, via0, optimizer=params.optimizer, max_knots=params.max_knots,
                             max_nm_iterations=params.max_nm_iterations, deadline=deadline, observer=observe, t0=t0)
    common = {"initial_path": initial, "iterations": result.iterations, "evaluations": result.evaluations,
              "timed_out": result.timed_out}
    if result.path is not None:
        check = check_path(world, result.path, start, goal)
        if check.valid:  # re-checked here: nothing reaches OK without the exact check
            return Candidate(homotopy_class(result.path, refs), True, result.path, result.via_points,
                             cost=_cost_terms(result.terms), length=polyline_length(result.path),
                             min_clearance=check.min_clearance,
                             message=f"smooth path after {result.iterations} iteration(s)", **common)
    if fallback is not None:
        check = check_path(world, fallback, start, goal)
        if check.valid:
            terms = cost.terms(SplineBasis.create(chord_knots(fallback)), fallback)
            return Candidate(homotopy_class(fallback, refs), True, fallback, fallback[1:-1],
                             cost=_cost_terms(terms), length=polyline_length(fallback),
                             min_clearance=check.min_clearance, message="the optimised spline was not collision "
                             "free; this is the collision-free polyline it started from", **common)
    return Candidate((), False, _EMPTY.copy(), _EMPTY.copy(), cost=None, length=None, min_clearance=None,
                     message="the optimisation did not reach a collision-free spline", **common)


def _choose(candidates: list[Candidate], method: str, k: int) -> PlanOutcome:
    """The valid candidate of lowest total cost (one per class: a class reached twice keeps its cheaper)."""
    best_by_class: dict[HomotopyClass, int] = {}
    for i, c in enumerate(candidates):
        if not c.valid:
            continue
        held = best_by_class.get(c.homotopy)
        if held is None or c.cost.total < candidates[held].cost.total:
            best_by_class[c.homotopy] = i
    iterations = sum(c.iterations for c in candidates)
    evaluations = sum(c.evaluations for c in candidates)
    if not best_by_class:
        return PlanOutcome(PlanStatus.NO_VALID_PATH, candidates[0].message, method, candidates=candidates,
                           iterations=iterations, evaluations=evaluations, initial_path=candidates[0].initial_path)
    chosen = min(best_by_class.values(), key=lambda i: candidates[i].cost.total)
    c = candidates[chosen]
    classes = len(best_by_class)
    # The candidate's message counts its own iterations; the plan's counts are over all classes: say which.
    message = c.message + (f" of the chosen class; lowest cost of {classes} homotopy classes, {iterations} "
                           f"iterations in all" if k > 1 else "")
    return PlanOutcome(PlanStatus.OK, message, method, path=c.path, via_points=c.via_points,
                       initial_path=c.initial_path, cost=c.cost, length=c.length, min_clearance=c.min_clearance,
                       iterations=iterations, evaluations=evaluations, homotopy=c.homotopy, candidates=candidates,
                       chosen=chosen)


def _finish(out: PlanOutcome, t0: float) -> PlanOutcome:
    out.time_ms = (time.perf_counter() - t0) * 1e3
    return out
