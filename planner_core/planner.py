"""The planner facade: ``plan(world, start, goal, params)`` answers with an explicit status and a checked path.

The way of a request: validate start and goal (bounds, occupancy) -> first spline (smart: Voronoi route and
line-of-sight via points; original: the straight line) -> iterative optimisation -> exact check. OK is only
ever returned for a path that ``safety.check_path`` proved collision free; when the optimisation ends
infeasible the smart method falls back to its via-point polyline, which is collision free by construction.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import ThreadpoolController

from planner_core import kernels
from planner_core.optimisation.cost import CostFunction
from planner_core.optimisation.optimizer import (
    Interrupt,
    Interrupted,
    IterationRecord,
    Observer,
    SplineResult,
    optimize_spline,
)
from planner_core.optimisation.spline import SplineBasis, chord_knots
from planner_core.roadmap import compiled
from planner_core.roadmap.homotopy import HomotopyClass, References, distinct_routes, homotopy_class
from planner_core.roadmap.via_points import line_of_sight_via_points
from planner_core.roadmap.voronoi import VoronoiGraph, build_graph
from planner_core.world.geometry import polyline_length
from planner_core.world.obstacles import World
from planner_core.world.safety import check_path
from schemas import CandidateResult, CostTerms, PlannerParams, PlanResult, PlanStatus

__all__ = ["Candidate", "IterationRecord", "PlanOutcome", "first_path", "optimise_candidate", "plan", "refine"]

_EMPTY = np.zeros((0, 2))
_TIE = 1e-4  # relative cost difference below which two classes are a tie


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

    def result_fields(self, spline: bool = False) -> dict:
        """This candidate as plain data for ``CandidateResult``: the one conversion, validated by the model that
        takes it (a CLI result, a plan reply, a checkpoint); ``spline`` adds its via points and first polyline."""
        out = {"homotopy": _signature(self.homotopy), "valid": self.valid, "path": _points(self.path),
               "cost": self.cost, "length": self.length, "min_clearance": self.min_clearance,
               "iterations": self.iterations, "evaluations": self.evaluations, "message": self.message}
        if spline:
            out.update(via_points=_points(self.via_points), initial_path=_points(self.initial_path))
        return out

    def to_result(self, spline: bool = False) -> CandidateResult:
        return CandidateResult.model_validate(self.result_fields(spline))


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

    def result_fields(self) -> dict:
        """This outcome as plain data for ``PlanResult`` (and ``PlanReply``, which adds map, request, revision)."""
        return {"status": self.status, "message": self.message, "method": self.method, "path": _points(self.path),
                "via_points": _points(self.via_points), "initial_path": _points(self.initial_path),
                "cost": self.cost, "length": self.length, "min_clearance": self.min_clearance,
                "iterations": self.iterations, "evaluations": self.evaluations, "time_ms": self.time_ms,
                "homotopy": _signature(self.homotopy), "candidates": [c.result_fields() for c in self.candidates],
                "chosen": self.chosen}

    def to_result(self) -> PlanResult:
        """The wire/file model of this outcome."""
        return PlanResult.model_validate(self.result_fields())


def _points(a: np.ndarray | None) -> list[list[float]]:
    """Points as plain lists (``tolist`` is ten times faster than a tuple per row)."""
    return [] if a is None else np.asarray(a, dtype=float).reshape(-1, 2).tolist()


def _signature(h: HomotopyClass | None) -> list[tuple[str, int]]:
    """A homotopy class as in the schemas: (reference circle id, winding number) pairs."""
    return [(str(ref), int(m)) for ref, m in (h or ())]


def _endpoint_status(world: World, point: np.ndarray, which: str,
                     clearance: float | None = None) -> tuple[PlanStatus, str] | None:
    """Why ``point`` cannot be a start or goal, or None (``clearance``: the point's, when known)."""
    if point.shape != (2,) or not (math.isfinite(point[0]) and math.isfinite(point[1])):
        return PlanStatus.INVALID_REQUEST, f"{which} must be two finite numbers"
    x, y = float(point[0]), float(point[1])
    rr = world.robot_radius
    xmin, ymin, xmax, ymax = world.bounds.tolist()
    if not (x >= xmin + rr and x <= xmax - rr and y >= ymin + rr and y <= ymax - rr):  # ``World.inside_bounds``
        code = PlanStatus.START_OUTSIDE_BOUNDS if which == "start" else PlanStatus.GOAL_OUTSIDE_BOUNDS
        return code, f"the robot's disk at the {which} {point.tolist()} is not inside the bounds"
    if clearance is None:  # exact; the grid's where the kernels are on
        clearance = float(compiled.point_clearance(world, point[None])[0])
    if clearance < world.robot_radius:
        code = PlanStatus.START_OCCUPIED if which == "start" else PlanStatus.GOAL_OCCUPIED
        return code, (f"the {which} {point.tolist()} is occupied: clearance {clearance:.6g} "
                      f"is below the robot radius {world.robot_radius:.6g}")
    return None


def _length(path: np.ndarray) -> float:
    """``polyline_length(path)``, in one compiled call where the kernels are on (the same number)."""
    if kernels.active() is None or len(path) < 2:
        return polyline_length(path)
    from planner_core import kernels_plan  # loaded with the kernels (numba)

    return float(kernels_plan.polyline_length(kernels.arg(path)))


def _cost_terms(terms) -> CostTerms:  # noqa: ANN001 - planner_core.optimisation.cost.Terms
    return CostTerms(T=terms.T, R=terms.R, L=terms.L, A=terms.A, total=terms.total)


def plan(world: World, start, goal, params: PlannerParams | None = None, *,  # noqa: ANN001 - array-likes
         observer: Observer | None = None, graph: VoronoiGraph | None = None,
         interrupt: Interrupt | None = None) -> PlanOutcome:
    """Plan a smooth, exactly checked path from ``start`` to ``goal``.

    The smart method optimises one candidate per homotopy class (``params.homotopies`` of them, from the
    Voronoi graph) and chooses the valid one of lowest cost F; the original method has one candidate, the
    straight line. ``graph`` is a Voronoi graph already built for ``world`` (a warm world); without it one is
    built. ``observer`` is called with an ``IterationRecord`` after every optimisation iteration;
    ``interrupt`` before every cost evaluation or compiled chunk of them (True: ``optimize.Interrupted`` is
    raised, nothing returned).
    """
    params = params or PlannerParams()
    t0 = time.perf_counter()
    deadline = t0 + params.time_budget_s
    method = params.method
    early = _trivial(world, start, goal, method, t0)
    if isinstance(early, PlanOutcome):
        return early
    start, goal, ends = early
    cost = CostFunction(world, start, goal, params.weights.as_tuple(), params.alpha, params.safety)

    refs = References.of(world)
    if method == "smart":
        graph = graph if graph is not None else build_graph(world)
        routes = distinct_routes(graph, start, goal, params.homotopies, ends_clearance=ends)
        if not routes:
            return _finish(PlanOutcome(PlanStatus.NO_VALID_PATH, "start and goal are not connected through free "
                                       "space wide enough for the robot (Voronoi graph)", method, graph=graph), t0)
        seeds = []
        for r in routes:  # via points of a route cost milliseconds on a large map: a place to stop, too
            _check_interrupt(interrupt)
            seeds.append((r.route.points, line_of_sight_via_points(world, r.route.points, r.route.clearance)))
    else:
        seeds = [(np.stack([start, goal]), None)]
    history: list[IterationRecord] = []
    # The optimiser's linear algebra is tiny: BLAS threads cost more than they bring (measured 4x on L-BFGS-B).
    with _one_blas_thread():
        candidates = _optimise_classes(cost, seeds, params, refs, deadline, observer, history, t0, interrupt)
    out = _choose(candidates, method, params.homotopies)
    out.graph, out.history = graph, history
    if any(c.timed_out for c in candidates):
        out.status = PlanStatus.TIMEOUT
        out.message = f"time budget of {params.time_budget_s:g} s spent; " + (
            "this is the best valid path found so far" if len(out.path) else "no valid path found yet")
    return _finish(out, t0)


_BLAS: list[list] = []


class _OneBlasThread:
    """BLAS limited to one thread inside, each BLAS library's own count restored after: what
    ``ThreadpoolController.limit(limits=1, user_api="blas")`` does, without its per-call inventory of every
    library's version and configuration (some 30 us, more than the rest of this context)."""

    def __init__(self, libraries: list) -> None:  # threadpoolctl's LibController objects of the BLAS libraries
        self.libraries = libraries
        self.saved: list[tuple[object, int]] = []

    def __enter__(self) -> _OneBlasThread:
        self.saved = [(lib, lib.get_num_threads()) for lib in self.libraries]
        for lib, _ in self.saved:
            lib.set_num_threads(1)
        return self

    def __exit__(self, *exc: object) -> None:
        for lib, count in self.saved:
            lib.set_num_threads(count)


def _one_blas_thread() -> _OneBlasThread:
    """BLAS limited to one thread, with the libraries found once per process (``threadpool_limits`` looks them
    up on every call, a third of a millisecond: a tenth of a warm plan)."""
    if not _BLAS:
        _BLAS.append([lib for lib in ThreadpoolController().lib_controllers if lib.user_api == "blas"])
    return _OneBlasThread(_BLAS[0])


def _check_interrupt(interrupt: Interrupt | None) -> None:
    if interrupt is not None and interrupt():
        raise Interrupted


def _trivial(world: World, start, goal, method: str,  # noqa: ANN001 - array-likes
             t0: float) -> PlanOutcome | tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The answer when there is nothing to plan (bad numbers, start or goal outside or occupied, start == goal),
    else start and goal as arrays and their clearance (``compiled.point_clearance``: the route search takes it)."""
    try:
        start = np.asarray(start, dtype=float).reshape(-1)
        goal = np.asarray(goal, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        return _finish(PlanOutcome(PlanStatus.INVALID_REQUEST, "start and goal must be numbers", method), t0)
    both = start.shape == (2,) and goal.shape == (2,) and all(math.isfinite(v) for v in (*start, *goal))
    measured = compiled.point_clearance(world, np.stack([start, goal])) if both else None
    clear = measured.tolist() if both else [None, None]
    for point, which, c in ((start, "start", clear[0]), (goal, "goal", clear[1])):
        problem = _endpoint_status(world, point, which, c)
        if problem is not None:
            return _finish(PlanOutcome(problem[0], problem[1], method), t0)
    if np.hypot(*(goal - start)) <= 1e-9 * max(world.extent, world.robot_radius):
        path = np.stack([start, goal])
        zero = CostTerms(T=0.0, R=0.0, L=0.0, A=0.0, total=0.0)
        return _finish(PlanOutcome(PlanStatus.OK, "start and goal coincide", method, path=path, length=0.0,
                                   cost=zero, min_clearance=float(world.clearance(start[None])[0]) - world.robot_radius,
                                   homotopy=()), t0)
    return start, goal, measured


def first_path(world: World, start, goal, params: PlannerParams | None = None, *,  # noqa: ANN001 - array-likes
               graph: VoronoiGraph | None = None, interrupt: Interrupt | None = None) -> PlanOutcome:
    """A valid path at once, without the optimiser: the via-point polyline of the shortest Voronoi route
    (collision free by construction, exactly checked), or the status that says why there is none.

    A server hands it to a robot while the optimisation (``refine`` of its class) waits for a free moment, so a
    goal costs a route search, not a plan, in the lane that world updates share. Its cost is left None (not
    optimised). ``interrupt`` is asked between its steps (route search, via points, check), as ``plan`` asks it.
    """
    params = params or PlannerParams()
    t0 = time.perf_counter()
    early = _trivial(world, start, goal, params.method, t0)
    if isinstance(early, PlanOutcome):
        return early
    start, goal, ends = early
    graph = graph if graph is not None else build_graph(world)
    _check_interrupt(interrupt)
    routes = distinct_routes(graph, start, goal, 1, ends_clearance=ends)
    if not routes:
        return _finish(PlanOutcome(PlanStatus.NO_VALID_PATH, "start and goal are not connected through free space "
                                   "wide enough for the robot (Voronoi graph)", params.method, graph=graph), t0)
    route = routes[0].route
    _check_interrupt(interrupt)
    via = line_of_sight_via_points(world, route.points, route.clearance)
    _check_interrupt(interrupt)
    path = np.concatenate([start[None], via, goal[None]])
    check = check_path(world, path, start, goal)
    if not check.valid:
        return _finish(PlanOutcome(PlanStatus.NO_VALID_PATH, f"the shortest route's polyline fails the exact check "
                                   f"({check.reason})", params.method, graph=graph), t0)
    cls = homotopy_class(path, References.of(world))
    length = _length(path)
    cand = Candidate(cls, True, path, via, route.points, None, length, check.min_clearance,
                     message="first valid path: the via-point polyline of the shortest Voronoi route (not optimised)")
    return _finish(PlanOutcome(PlanStatus.OK, cand.message, params.method, path=path, via_points=via,
                               initial_path=route.points, length=length, min_clearance=check.min_clearance,
                               homotopy=cls, candidates=[cand], chosen=0, graph=graph), t0)


LAZY_CLASS_MARGIN = 0.2
"""Lazy classes (a heuristic, see ``_optimise_classes``): a class is refined beyond its first iteration only
while that iteration's F is within this fraction of the best class's final F. On the benchmark scenes, every
class optimised in full ends at most 16 % (dynamic_block's first class: 0.689 -> 0.581) below its first
iteration's F."""


def _optimise_classes(cost: CostFunction, seeds: list[tuple[np.ndarray, np.ndarray | None]], params: PlannerParams,
                      refs: References, deadline: float, observer: Observer | None,
                      history: list[IterationRecord], t0: float,
                      interrupt: Interrupt | None = None) -> list[Candidate]:
    """One optimised candidate per seed, returned in the seeds' order.

    The gradient, Newton and window optimisers run every class's first iteration, then refine the classes in the
    order of that iteration's F: a class beyond the lowest only while its first F is within ``LAZY_CLASS_MARGIN``
    of the best final F so far, or its first iteration was not collision free (``_worth_refining``). This is a
    heuristic, not a bound: F after the first iteration is not a lower bound of what more knots reach, but a class
    cut short still gives a valid candidate (its first iteration), so every class keeps a path for quick switches.
    Ordering by the first iteration's F (not the first spline's) takes the class that ends best first on the
    benchmark scenes (on forest_200 and forest_1000 the first spline's F put it last), so the cut falls where it
    saves. Each class's iterations are the same as when run alone. The paper's Nelder-Mead runs every class in
    full, in order, as before.
    """
    if params.optimizer == "nelder-mead" or len(seeds) < 2 or not np.isfinite(LAZY_CLASS_MARGIN):
        return [optimise_candidate(cost, initial, via, params, refs, deadline, index, observer, history, t0,
                                   interrupt=interrupt) for index, (initial, via) in enumerate(seeds)]
    firsts = [first_iteration(cost, via, params, deadline, index, observer, history, t0, interrupt)
              for index, (_, via) in enumerate(seeds)]
    found: dict[int, Candidate] = {}
    best = np.inf
    for index in sorted(range(len(seeds)), key=lambda i: _first_cost(firsts[i])):
        initial, via = seeds[index]
        partial, go_on = firsts[index], _worth_refining(firsts[index], best)
        extra = 0
        while not go_on and partial.path is None and partial.next_via is not None and extra < BLOCKED_EXTRA:
            partial = first_iteration(cost, via, params, deadline, index, observer, history, t0, interrupt,
                                      resume=partial)  # behind, but blocked so far: refined once it clears
            go_on, extra = partial.path is not None, extra + 1
        cand = optimise_candidate(cost, initial, via, params, refs, deadline, index, observer, history, t0,
                                  interrupt=interrupt, partial=partial, go_on=go_on)
        found[index] = cand
        if cand.valid and cand.cost is not None:
            best = min(best, cand.cost.total)
    return [found[i] for i in range(len(seeds))]


BLOCKED_EXTRA = 2
"""Lazy classes (a heuristic, like the margin): iterations a class behind the margin gets, beyond its first, while
its splines stay blocked; once one clears, the class is refined in full, else it takes the dense retry. On the
forest strips of ``bench scaling`` a class that clears does so by its third iteration (the 400-long strip's
winner), and one that does not stays blocked through all 18 (the 200- and 800-long strips' third classes)."""


def _worth_refining(first: SplineResult, best: float) -> bool:
    """Whether a class goes on past its first iteration: when that iteration's F is within the margin of the
    best final F. A class behind the margin whose first spline was not collision free gets up to ``BLOCKED_EXTRA``
    more iterations first (``_optimise_classes``), and goes on once one is: cut at once it would need the dense retry,
    which costs more than refining where the second iteration clears (corridor_safety's second class, 217
    evaluations against 208, 6674 against 1173 with the window optimiser), while refining one that stays blocked
    runs every knot iteration before the same retry (a 200-long forest strip's third class: 1499 evaluations
    against 230)."""
    return _first_cost(first) <= best * (1 + LAZY_CLASS_MARGIN)


def _first_cost(result: SplineResult) -> float:
    """F of a run's first iteration (infinite when it has none: out of time)."""
    return result.history[0].terms.total if result.history else np.inf


def first_iteration(cost: CostFunction, via: np.ndarray | None, params: PlannerParams, deadline: float,
                    index: int = 0, observer: Observer | None = None, history: list[IterationRecord] | None = None,
                    t0: float | None = None, interrupt: Interrupt | None = None,
                    resume: SplineResult | None = None) -> SplineResult:
    """The first iteration of ``optimise_candidate``'s optimisation, resumable (``partial=``); with ``resume``, the
    iteration after the ones that run has done."""
    return optimize_spline(cost, _first_via(cost, via), optimizer=params.optimizer, max_knots=params.max_knots,
                           max_nm_iterations=params.max_nm_iterations, deadline=deadline,
                           observer=_observe_as(index, observer, history), t0=t0, interrupt=interrupt, iterations=1,
                           resume=resume)


def _first_via(cost: CostFunction, via: np.ndarray | None) -> np.ndarray:
    """The first spline's via points: ``via``, or without any the midpoint of the straight line."""
    return via if via is not None and len(via) else 0.5 * (cost.start + cost.goal)[None]


def _observe_as(index: int, observer: Observer | None, history: list[IterationRecord] | None) -> Observer:
    """An observer that labels records with the candidate ``index``, keeps them in ``history`` and passes them on."""
    def observe(record: IterationRecord) -> None:
        # ``replace(record, candidate=index)`` without its field introspection (a tenth of an iteration's glue)
        record = IterationRecord(record.iteration, record.via_points, record.path, record.terms, record.evaluations,
                                 record.elapsed_s, record.feasible, record.min_clearance, index)
        if history is not None:
            history.append(record)
        if observer is not None:
            observer(record)

    return observe


def refine(world: World, start: np.ndarray, goal: np.ndarray, path: np.ndarray, params: PlannerParams, *,
           via: np.ndarray | None = None, observer: Observer | None = None,
           interrupt: Interrupt | None = None) -> PlanOutcome:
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
    with _one_blas_thread():
        cand = optimise_candidate(cost, path, via, params, References.of(world), t0 + params.time_budget_s,
                                  0, observer, history, t0, fallback=path, interrupt=interrupt)
    out = _choose([cand], params.method, 1)
    out.history = history
    if cand.timed_out:
        out.status = PlanStatus.TIMEOUT
    return _finish(out, t0)


def optimise_candidate(cost: CostFunction, initial: np.ndarray, via: np.ndarray | None, params: PlannerParams,
                       refs: References, deadline: float, index: int = 0, observer: Observer | None = None,
                       history: list[IterationRecord] | None = None, t0: float | None = None,
                       fallback: np.ndarray | None = None,
                       interrupt: Interrupt | None = None, first_basis: SplineBasis | None = None,
                       partial: SplineResult | None = None, go_on: bool = True) -> Candidate:
    """Optimise the spline from the via points ``via`` (None: the straight line) and check it exactly.

    With via points, their polyline is the default fallback: line-of-sight via points make it collision
    free by construction, so a smart candidate is always valid, smooth when the optimisation stays feasible.
    ``partial``: the run's start (``first_iteration`` of the same arguments), continued when ``go_on``, else
    taken as it is.
    """
    world = cost.world
    start, goal = cost.start, cost.goal
    if fallback is None and via is not None:
        fallback = np.concatenate([start[None], via, goal[None]])
    observe = _observe_as(index, observer, history)
    if partial is not None and not go_on:
        result = partial
    else:
        result = optimize_spline(cost, _first_via(cost, via), optimizer=params.optimizer,
                                 max_knots=params.max_knots, max_nm_iterations=params.max_nm_iterations,
                                 deadline=deadline, observer=observe, t0=t0, interrupt=interrupt,
                                 first_basis=first_basis, resume=partial)
    common = {"initial_path": initial, "iterations": result.iterations, "evaluations": result.evaluations,
              "timed_out": result.timed_out}
    if result.path is not None:
        check = check_path(world, result.path, start, goal)
        if check.valid:  # re-checked here: nothing reaches OK without the exact check
            return Candidate(homotopy_class(result.path, refs), True, result.path, result.via_points,
                             cost=_cost_terms(result.terms), length=_length(result.path),
                             min_clearance=check.min_clearance,
                             message=f"smooth path after {result.iterations} iteration(s)", **common)
    retry = _dense_retry(cost, initial, params, deadline, observe, t0) if via is not None else None
    common["timed_out"] = common["timed_out"] or time.perf_counter() > deadline
    if retry is not None:
        res, path, check = retry
        common["iterations"] += res.iterations
        common["evaluations"] += res.evaluations
        return Candidate(homotopy_class(path, refs), True, path, res.via_points, cost=_cost_terms(res.terms),
                         length=_length(path), min_clearance=check.min_clearance,
                         message=f"smooth path after {common['iterations']} iteration(s), the last from "
                         f"{len(res.via_points)} via points along the route", **common)
    if fallback is not None:
        check = check_path(world, fallback, start, goal)
        if check.valid:
            terms = cost.terms(SplineBasis.create(chord_knots(fallback)), fallback)
            return Candidate(homotopy_class(fallback, refs), True, fallback, fallback[1:-1],
                             cost=_cost_terms(terms), length=_length(fallback),
                             min_clearance=check.min_clearance, message="the optimised spline was not collision "
                             "free; this is the collision-free polyline it started from", **common)
    return Candidate((), False, _EMPTY.copy(), _EMPTY.copy(), cost=None, length=None, min_clearance=None,
                     message="the optimisation did not reach a collision-free spline", **common)


RETRY_STEPS = (3.0, 1.5)
"""Via-point spacings, in robot radii, of the retries from the route when the optimised spline is not
collision free (long winding corridors): knots along the whole route keep the spline near it."""


def _dense_retry(cost: CostFunction, route: np.ndarray, params: PlannerParams, deadline: float,
                 observe: Observer, t0: float | None) -> tuple:  # (SplineResult, path, PathCheck) | None
    """A smooth, exactly checked spline from via points every ``RETRY_STEPS`` robot radii along ``route``
    (the Voronoi route: the spline starts on the medial axis), two iterations each; None when none is valid."""
    route = np.asarray(route, dtype=float)
    if len(route) < 3 or time.perf_counter() > deadline:
        return None
    world = cost.world
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(route, axis=0).T))])
    for step in RETRY_STEPS:
        h = step * world.robot_radius
        n = int(arc[-1] // h)
        if n < 1:
            continue
        at = np.linspace(0.0, arc[-1], n + 2)[1:-1]
        via = np.column_stack((np.interp(at, arc, route[:, 0]), np.interp(at, arc, route[:, 1])))
        res = optimize_spline(cost, via, optimizer=params.optimizer, max_knots=2,
                              max_nm_iterations=params.max_nm_iterations, deadline=deadline, observer=observe, t0=t0)
        if res.path is not None:
            check = check_path(world, res.path, cost.start, cost.goal)
            if check.valid:
                return res, res.path, check
        if res.timed_out:
            return None
    return None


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
    # Costs within _TIE of the lowest count as equal and the first (the shortest route's) wins: symmetric
    # scenes (two equal ways round) must not choose by the optimiser's rounding, which differs with the scale.
    lowest = min(candidates[i].cost.total for i in best_by_class.values())
    chosen = min(i for i in best_by_class.values() if candidates[i].cost.total <= lowest * (1 + _TIE))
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
