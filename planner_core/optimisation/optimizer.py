"""The iterative spline optimisation of the paper: Nelder-Mead over the via points, one knot more each time.

Iteration k minimises F over the via points of the current spline, then cuts the optimised curve into
equal arc-length pieces to seed iteration k+1 with one more via point. It stops when the path quality
(R + L) stops improving, when the curve becomes infeasible (the last good spline is kept), at ``max_knots``
iterations, or at the deadline. ``optimizer="window"`` is a faster variant beside the paper's: it sweeps a
window of a few via points along the path, each a small Nelder-Mead problem. ``optimizer="gradient"`` is
L-BFGS-B on the analytic gradient: scipy's with the kernels off, the same algorithm compiled around the cost
kernel with them on (``_compiled_lbfgs``). ``optimizer="newton"`` is damped Newton (Levenberg-Marquardt) on the
exact Hessian (``newton``; compiled as ``kernels_newton.spline_newton``, ``_newton``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from planner_core import kernels
from planner_core.optimisation import newton
from planner_core.optimisation.cost import CostFunction, Terms
from planner_core.optimisation.spline import (
    SplineBasis,
    chord_knots,
    dense_polyline,
    iteration_basis,
    mean_step,
    reseed_equal_arc,
    samples_per_piece,
)
from planner_core.world.obstacles import World
from planner_core.world.safety import PathCheck, _bounds, _grid_arguments, _plan_kernels, check_path, grid_path_check

QUALITY_REL_TOL = 1e-2  # "stops improving": less than 1 % better than the best so far
SAMPLE_SPACING = 1.0  # cost samples about one robot radius apart along the curve
WINDOW = 3  # via points per window of the window optimiser


@dataclass(frozen=True)
class IterationRecord:
    """What an observer sees after every optimisation iteration."""

    iteration: int
    via_points: np.ndarray
    path: np.ndarray  # the iteration's spline as a dense polyline
    terms: Terms
    evaluations: int  # cumulative cost evaluations
    elapsed_s: float
    feasible: bool  # the exact check on the iteration's polyline
    min_clearance: float  # exact, minus the robot radius
    candidate: int = 0  # which homotopy candidate of the plan


Observer = Callable[[IterationRecord], None]


@dataclass
class SplineResult:
    """The best feasible spline found (if any) and how the search went."""

    via_points: np.ndarray | None = None
    knots: np.ndarray | None = None
    path: np.ndarray | None = None
    terms: Terms | None = None
    min_clearance: float = -np.inf
    iterations: int = 0
    evaluations: int = 0
    timed_out: bool = False
    history: list[IterationRecord] = field(default_factory=list)
    next_via: np.ndarray | None = None  # the next iteration's seed while the run can go on (``iterations=``)
    best_quality: float = np.inf  # R + L of the kept spline, the stop rule's reference when the run goes on


class _Deadline(Exception):
    """Raised inside the objective when the time budget is spent."""


class Interrupted(Exception):  # noqa: N818 - a signal, not an error
    """Raised out of the optimisation when its ``interrupt`` callback says so (checked before every cost
    evaluation, or with the compiled optimiser before every chunk of ``CHUNK_SAMPLES``), or by an observer
    (after an iteration, as scipy's callbacks raise StopIteration): more urgent work waits. Nothing is returned;
    the caller may run the same work again later."""


Interrupt = Callable[[], bool]


class _Objective:
    """F plus the barrier as a function of the normalised via-point offsets; remembers its best point."""

    def __init__(self, cost: CostFunction, basis: SplineBasis, base: np.ndarray, free: np.ndarray,
                 sigma: float, deadline: float, interrupt: Interrupt | None = None) -> None:
        self.cost, self.basis, self.base, self.free = cost, basis, base, free
        self.sigma, self.deadline, self.interrupt = sigma, deadline, interrupt
        self.calls = 0
        self.best_f = np.inf
        self.best_x: np.ndarray | None = None
        self._objective = cost.bound_objective(basis)

    def knot_values(self, x: np.ndarray) -> np.ndarray:
        y = self.base.copy()
        y[self.free] += self.sigma * x.reshape(-1, 2)
        return y

    def _stop(self) -> None:
        if self.interrupt is not None and self.interrupt():
            raise Interrupted
        if time.perf_counter() > self.deadline:
            raise _Deadline

    def __call__(self, x: np.ndarray) -> float:
        self._stop()
        self.calls += 1
        f, _ = self._objective(self.knot_values(x), False)
        if f < self.best_f:
            self.best_f, self.best_x = f, x.copy()
        return f

    def with_gradient(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        self._stop()
        self.calls += 1
        f, grad = self._objective(self.knot_values(x), True)
        if f < self.best_f:
            self.best_f, self.best_x = f, x.copy()
        return f, self.sigma * grad[self.free].ravel()


def lbfgsb(fun_and_grad: Callable[[np.ndarray], tuple[float, np.ndarray]], x0: np.ndarray, *, maxiter: int,
           ftol: float, gtol: float, maxcor: int = 10, maxls: int = 20) -> tuple[np.ndarray, float]:
    """Unbounded L-BFGS-B: ``scipy.optimize.minimize(method="L-BFGS-B", jac=True)``'s own loop around its
    ``setulb`` routine, the same iterates and result, without the per-evaluation wrapper layers that cost
    more than a compiled evaluation. Falls back to ``minimize`` where scipy's internals differ."""
    if _setulb is None:
        res = minimize(fun_and_grad, x0, jac=True, method="L-BFGS-B",
                       options={"maxiter": maxiter, "ftol": ftol, "gtol": gtol, "maxcor": maxcor, "maxls": maxls})
        return res.x, float(res.fun)
    n, m = len(x0), maxcor
    x = np.array(x0, dtype=np.float64)
    f = np.array(0.0, dtype=np.float64)
    g = np.zeros(n, dtype=np.float64)
    nbd = np.zeros(n, np.int32)
    lo = np.zeros(n, np.float64)
    hi = np.zeros(n, np.float64)
    wa = np.zeros(2 * m * n + 5 * n + 11 * m * m + 8 * m, np.float64)
    iwa = np.zeros(3 * n, dtype=np.int32)
    task = np.zeros(2, dtype=np.int32)
    ln_task = np.zeros(2, dtype=np.int32)
    lsave = np.zeros(4, dtype=np.int32)
    isave = np.zeros(44, dtype=np.int32)
    dsave = np.zeros(29, dtype=np.float64)
    factr = ftol / np.finfo(float).eps
    last: tuple[np.ndarray, float, np.ndarray] | None = None
    iterations = 0
    while True:
        _setulb(m, x, lo, hi, nbd, f, g, factr, gtol, wa, iwa, task, lsave, isave, dsave, maxls, ln_task)
        if task[0] == 3:  # f and g wanted at x (scipy's wrapper re-uses them when x did not move)
            if last is not None and np.array_equal(last[0], x):
                fx, gx = last[1], last[2]
            else:
                fx, gx = fun_and_grad(x)
                last = (x.copy(), fx, gx)
            f[()] = fx
            g[:] = gx
        elif task[0] == 1:  # a new iterate
            iterations += 1
            if iterations >= maxiter:
                task[0], task[1] = 5, 504
        else:
            break
    return x, float(f)


def _find_setulb():  # noqa: ANN202 - the private routine or None
    try:
        from scipy.optimize import _lbfgsb

        return _lbfgsb.setulb
    except (ImportError, AttributeError):  # pragma: no cover - another scipy layout
        return None


_setulb = _find_setulb()


def _nelder_mead(obj: _Objective, dims: int, max_iter: int, xatol: float) -> np.ndarray:
    """scipy's Nelder-Mead from the current via points with a simplex of one ``sigma`` per coordinate."""
    simplex = np.vstack([np.zeros(dims), np.eye(dims)])
    res = minimize(obj, np.zeros(dims), method="Nelder-Mead",
                   options={"maxiter": max_iter, "xatol": xatol, "fatol": 1e-6, "initial_simplex": simplex})
    return res.x if res.fun <= obj.best_f else obj.best_x


def optimize_spline(cost: CostFunction, via0: np.ndarray, *, optimizer: str = "nelder-mead", max_knots: int = 18,
                    max_nm_iterations: int = 250, deadline: float = np.inf, observer: Observer | None = None,
                    t0: float | None = None, interrupt: Interrupt | None = None, first_basis: SplineBasis | None = None,
                    iterations: int | None = None, resume: SplineResult | None = None) -> SplineResult:
    """Run the iterative optimisation from the via points ``via0`` (n, 2); see the module docstring.

    ``iterations``, when given, ends this call after that many knot iterations with the run resumable: the
    result's ``next_via`` is the next iteration's seed (None when the run ended by its own rules), and
    ``resume=`` that result goes on where it stopped (``via0`` is then ignored), to the same end as one
    uninterrupted call (the planner's lazy classes run every class's first iteration before refining any).

    ``interrupt`` is asked before every cost evaluation (the compiled gradient optimiser: before every chunk of
    at most ``CHUNK_SAMPLES`` samples' evaluations, a fraction of a millisecond); True stops the run with
    ``Interrupted``. ``first_basis``: the basis of the spline through ``via0`` when the caller made it already,
    used where its knots and samples are the first iteration's.
    """
    world = cost.world
    rr = world.robot_radius
    t0 = time.perf_counter() if t0 is None else t0
    if resume is not None:
        if resume.next_via is None:
            return resume
        out, via, best_quality, first_k = resume, resume.next_via, resume.best_quality, resume.iterations
        out.next_via = None
    else:
        out, via, best_quality, first_k = SplineResult(), np.asarray(via0, dtype=float).reshape(-1, 2), np.inf, 0
    for k in range(first_k, max_knots):
        if interrupt is not None and interrupt():  # also between iterations (the exact check, the re-seeding)
            raise Interrupted
        points = np.concatenate([cost.start[None], via, cost.goal[None]])
        knots, basis, spacing_mean = _iteration_basis(points, SAMPLE_SPACING * rr, first_basis if k == 0 else None)
        sigma = max(rr, 0.25 * spacing_mean)
        timed_out = False
        try:
            points, evals, end_terms = _optimise_once(cost, basis, points, optimizer, sigma, max_nm_iterations,
                                                      deadline, interrupt)
        except _Deadline as stop:
            timed_out = True
            points, evals = stop.args if stop.args else (points, 0)
            end_terms = None
        out.evaluations += evals
        path, check = _iteration_path(world, points, knots, basis, cost.start, cost.goal)
        terms = end_terms if end_terms is not None else cost.terms(basis, points)
        out.iterations = k + 1
        record = IterationRecord(k + 1, points[1:-1].copy(), path, terms, out.evaluations, time.perf_counter() - t0,
                                 check.valid, check.min_clearance)
        out.history.append(record)
        if observer is not None:
            observer(record)
        if check.valid:
            quality = terms.R + terms.L
            improved = quality < best_quality * (1 - QUALITY_REL_TOL)
            if quality < best_quality:
                best_quality = quality
                out.via_points, out.knots, out.path, out.terms = points[1:-1].copy(), knots, path, terms
                out.min_clearance = check.min_clearance
            if not improved and k > 0:
                break
        elif out.path is not None:
            break  # became infeasible: keep the last good spline
        if timed_out:
            out.timed_out = True
            break
        via = reseed_equal_arc(path, len(via) + 1)
        if iterations is not None and k + 1 - first_k >= iterations and k + 1 < max_knots:
            out.next_via, out.best_quality = via, best_quality
            break
    return out


def _iteration_basis(points: np.ndarray, spacing: float,
                     first_basis: SplineBasis | None) -> tuple[np.ndarray, SplineBasis, float]:
    """An iteration's knots, basis (``first_basis`` where it was made for them) and mean knot spacing: one
    compiled call with the kernels on (``spline.iteration_basis``, the same arrays), the separate steps without."""
    if first_basis is None:
        fast = iteration_basis(points, spacing)
        if fast is not None:
            knots, _, basis, mean = fast
            return knots, basis, mean
    made = first_basis.__dict__.get("made_from") if first_basis is not None else None
    if made is not None and made[0] == spacing and np.array_equal(made[1], points):
        return made[2], first_basis, made[3]  # ``iteration_basis`` of these very points and spacing
    knots = chord_knots(points)
    per = samples_per_piece(points, spacing)
    if first_basis is not None and _made_for(first_basis, knots, per):
        basis = first_basis
    else:
        basis = SplineBasis.create(knots, per)
    return knots, basis, mean_step(points)


def _iteration_path(world: World, points: np.ndarray, knots: np.ndarray, basis: SplineBasis, start: np.ndarray,
                    goal: np.ndarray) -> tuple[np.ndarray, PathCheck]:
    """The iteration's spline as a dense polyline (``dense_polyline``, about a robot radius per step) and its
    check (``_check_iteration``): with the kernels on, both in one compiled call (``kernels_plan.dense_check``,
    the same polyline and decisions)."""
    rr = world.robot_radius
    if kernels.active() is None or world.n_circles == 0 or len(points) < 3:
        path = dense_polyline(points, knots, rr, slope_map=basis.slopes)
        return path, _check_iteration(world, path, start, goal)
    grid = world.neighbor_grid(4 * rr)  # the grid of ``grid_path_check``
    path, finite, all_inside, _, best_near, in_bounds, _, _ = _plan_kernels().dense_check(
        kernels.arg(points), basis.slopes @ points, kernels.arg(knots), 64 * len(points), float(rr), 20000,
        *_grid_arguments(grid), _bounds(world), float(rr))
    if not finite:
        return path, check_path(world, path, start, goal)
    return path, _grid_decision(world, path, start, goal, all_inside, best_near, in_bounds)


def _made_for(basis: SplineBasis, knots: np.ndarray, per: np.ndarray) -> bool:
    """Whether ``basis`` is ``SplineBasis.create(knots, per)``: the same knots and samples on each piece."""
    if len(basis.knots) != len(knots) or len(basis.t) != int(per.sum()) + 1 or not np.array_equal(basis.knots, knots):
        return False
    return bool(np.array_equal(np.bincount(basis.piece[:-1], minlength=len(per)), per))


def _check_iteration(world: World, path: np.ndarray, start: np.ndarray, goal: np.ndarray) -> PathCheck:
    """``check_path`` of an iteration's polyline, with the segment clearances from the compiled grid pass.

    Exact: the pass is exact below the grid's margin, and when some segment is below it the minimum is
    among those; otherwise (or with the kernels off, or a segment leaving the grid) ``check_path`` itself
    decides. The planner still re-checks the path it returns with ``check_path``.
    """
    if kernels.active() is None or world.n_circles == 0 or len(path) < 2 or not np.all(np.isfinite(path)):
        return check_path(world, path, start, goal)
    all_inside, _, best_near, in_bounds, _, _, _ = grid_path_check(world, path)
    return _grid_decision(world, path, start, goal, all_inside, best_near, in_bounds)


def _grid_decision(world: World, path: np.ndarray, start: np.ndarray, goal: np.ndarray, all_inside: bool,
                   best_near: float, in_bounds: bool) -> PathCheck:
    """``_check_iteration``'s verdict from the grid pass of a finite ``path``: ``check_path`` where the pass
    cannot decide (or the ends are not ``start`` and ``goal``)."""
    rr = world.robot_radius
    exact_ends = start[0] == path[0, 0] and start[1] == path[0, 1] and goal[0] == path[-1, 0] and goal[1] == path[-1, 1]
    if not exact_ends:  # (an iteration's polyline ends exactly there: its spline's ends are set to them)
        scale = max(world.extent, rr)
        if np.hypot(*(start - path[0])) > 1e-9 * scale or np.hypot(*(goal - path[-1])) > 1e-9 * scale:
            return check_path(world, path, start, goal)
    if not all_inside or not np.isfinite(best_near):  # some segment left the grid, or none is below its margin
        return check_path(world, path, start, goal)
    clearance = best_near - rr
    if not in_bounds:
        return PathCheck(False, clearance, "the robot leaves the workspace bounds")
    if clearance < 0:
        return PathCheck(False, clearance, "the path comes closer to an obstacle than the robot radius")
    return PathCheck(True, clearance)


def _optimise_once(cost: CostFunction, basis: SplineBasis, points: np.ndarray, optimizer: str, sigma: float,
                   max_iter: int, deadline: float,
                   interrupt: Interrupt | None = None) -> tuple[np.ndarray, int, Terms | None]:
    """One optimisation iteration; returns the optimised knot values, the evaluations spent and, where the
    optimiser evaluated F there last (the compiled L-BFGS), F's terms at those knot values (else None)."""
    n = len(points) - 2
    xatol = 0.1 * cost.world.robot_radius / sigma
    if optimizer == "newton" and n:
        return (*_newton(cost, basis, points, sigma, max_iter, deadline, interrupt), None)
    if optimizer in ("gradient", "newton") and kernels.active() is not None and cost.world.n_circles and n:
        return _compiled_lbfgs(cost, basis, points, sigma, min(max_iter, 60), deadline, interrupt)
    if optimizer in ("gradient", "newton"):  # (newton without via points: nothing to move)
        obj = _Objective(cost, basis, points, np.arange(1, n + 1), sigma, deadline, interrupt)
        try:
            x_end, f_end = lbfgsb(obj.with_gradient, np.zeros(2 * n), maxiter=min(max_iter, 60), ftol=1e-6, gtol=1e-6)
        except _Deadline:
            raise _Deadline(obj.knot_values(obj.best_x) if obj.best_x is not None else points, obj.calls) from None
        x = x_end if f_end <= obj.best_f else obj.best_x
        return obj.knot_values(x), obj.calls, None
    if optimizer == "nelder-mead":
        groups = [np.arange(1, n + 1)]
    elif optimizer == "window":
        starts = range(0, max(n - WINDOW, 0) + 1, max(WINDOW - 1, 1))
        groups = [np.arange(s + 1, min(s + WINDOW, n) + 1) for s in starts]
        if groups and groups[-1][-1] != n:
            groups.append(np.arange(max(n - WINDOW, 0) + 1, n + 1))
    else:
        raise ValueError(f"unknown optimizer {optimizer!r}")
    evals = 0
    current = points.copy()
    for free in groups:
        obj = _Objective(cost, basis, current, free, sigma, deadline, interrupt)
        try:
            x = _nelder_mead(obj, 2 * len(free), max_iter if optimizer == "nelder-mead" else 40 * len(free), xatol)
        except _Deadline:
            if obj.best_x is not None:
                current = obj.knot_values(obj.best_x)
            raise _Deadline(current, evals + obj.calls) from None
        current = obj.knot_values(x)
        evals += obj.calls
    return current, evals, None


CHUNK_SAMPLES = 4000
"""Spline samples' worth of cost evaluations per call of the compiled optimiser (some 0.3-0.6 ms): between
calls the deadline and ``interrupt`` are asked, so a daemon's world update waits for at most one chunk."""
FREE_CHUNK = 4
"""Without an ``interrupt`` the chunks only serve the deadline: the first is this many times ``CHUNK_SAMPLES``'s,
each next one twice the last while that would take at most ``FREE_SHARE`` of the time left (by the last one's
pace). A warm plan then makes two or three calls per iteration instead of five or six (each some microseconds of
argument handling); the run, being the same state machine in the same arrays, is the same to the bit."""
FREE_SHARE = 0.25


def _next_chunk(chunk: int, interrupt: Interrupt | None, began: float, deadline: float) -> int:
    """The chunk after one of ``chunk`` evaluations begun at ``began`` (see ``FREE_CHUNK``)."""
    if interrupt is not None:
        return chunk
    now = time.perf_counter()
    return min(2 * chunk, 1 << 30) if 2.0 * (now - began) <= FREE_SHARE * (deadline - now) else chunk
LBFGS_MEMORY = 10  # correction pairs, as L-BFGS-B's default
LBFGS_MAXLS = 20  # evaluations per line search, as L-BFGS-B's default


def _compiled_lbfgs(cost: CostFunction, basis: SplineBasis, points: np.ndarray, sigma: float, maxiter: int,
                    deadline: float, interrupt: Interrupt | None) -> tuple[np.ndarray, int, Terms | None]:
    """The gradient optimiser's iteration in compiled code (``kernels_jit.spline_lbfgs``: L-BFGS calling the cost
    kernel), run in chunks of ``CHUNK_SAMPLES`` (larger without ``interrupt``: ``FREE_CHUNK``) so the deadline and
    ``interrupt`` are asked between them. Same stops, line search and iterates as the scipy path (L-BFGS-B without
    bounds) to rounding. Also returns F's terms at the result, from the kernel's own evaluation there
    (``spline_lbfgs``'s ``end_out``)."""
    jit = kernels.active()
    head, tail = cost.kernel_arguments(basis)
    base = kernels.arg(points)
    n = 2 * (len(points) - 2)
    vec = np.zeros((5, n))
    s_mem = np.zeros((LBFGS_MEMORY, n))
    y_mem = np.zeros((LBFGS_MEMORY, n))
    rho = np.zeros((2, LBFGS_MEMORY))
    ist = np.zeros(10, dtype=np.int64)
    ist[jit.LBI_MAXITER], ist[jit.LBI_MAXLS] = maxiter, LBFGS_MAXLS
    fst = np.zeros(17)
    fst[jit.LBF_FTOL], fst[jit.LBF_GTOL] = 1e-6, 1e-6
    chunk = max(1, CHUNK_SAMPLES // len(basis.t)) * (1 if interrupt is not None else FREE_CHUNK)
    scratch = jit.lbfgs_scratch(head[0], head[1], len(points), tail[4].shape[1])  # (head: piece, coef; tail[4]: table)

    def knot_values() -> np.ndarray:
        y = base.copy()
        y[1:-1] += sigma * vec[jit.LB_X].reshape(-1, 2)
        return y

    while True:
        if interrupt is not None and interrupt():
            raise Interrupted
        began = time.perf_counter()
        if began > deadline:
            raise _Deadline(knot_values(), int(ist[jit.LBI_EVALS]))
        status = jit.spline_lbfgs(*head, base, sigma, *tail, vec, s_mem, y_mem, rho, ist, fst, chunk, *scratch)
        if status != jit.LB_RUNNING:
            end = scratch[-1]
            return knot_values(), int(ist[jit.LBI_EVALS]), (Terms(*end.tolist()) if np.isfinite(end[0]) else None)
        chunk = _next_chunk(chunk, interrupt, began, deadline)


@kernels.on_warm_up
def _warm_up() -> None:
    """Load the iteration's compiled polyline and check with the types ``_iteration_path`` passes."""
    pts = np.array([[0.0, 0.0], [1.0, 0.5], [2.0, 0.0]])
    table = np.zeros((1, 1), dtype=np.int64)
    c = np.array([5.0, 1.0])
    _plan_kernels().dense_check(pts, pts.copy(), np.array([0.0, 0.5, 1.0]), 8, 0.5, 100, np.zeros(2), 10.0, 1, 1,
                                table, c, c, c, 1.0, np.array([-1.0, -1.0, 3.0, 3.0]), 0.1)


NEWTON_WORK = 3  # an evaluation with the Hessian costs about three of the cost kernel's: the chunk is smaller


def _newton_xtol(cost: CostFunction, sigma: float) -> float:
    """The Newton optimiser's step stop in its variables: ``newton.XTOL`` of the robot radius."""
    return newton.XTOL * cost.world.robot_radius / sigma


def _newton(cost: CostFunction, basis: SplineBasis, points: np.ndarray, sigma: float, max_iter: int,
            deadline: float, interrupt: Interrupt | None) -> tuple[np.ndarray, int]:
    """The Newton optimiser's iteration: Levenberg-Marquardt on the exact Hessian (compiled with the kernels
    on, numpy without). Where it ends held by the barrier (more than ``newton.STUCK_BARRIER`` of F: a spline
    through a wall of overlapping circles, where the barrier's gradient jumps from circle to circle and no
    quadratic model holds; serpentine: F 3752 where L-BFGS-B reaches 7.54; the original method's straight line
    through dynamic_block) it runs again from the start after ``newton.RESCUE_ITER`` iterations of the
    gradient optimiser, whose line search makes the long moves out, and keeps the better end."""
    run = _compiled_newton if kernels.newton() is not None and cost.world.n_circles else _numpy_newton
    spent = 0
    try:
        y, evals = run(cost, basis, points, sigma, deadline, interrupt)
        spent += evals + 1
        terms = cost.terms(basis, y)
        if terms.barrier > newton.STUCK_BARRIER * terms.total:
            y2, evals, _ = _optimise_once(cost, basis, points, "gradient", sigma, min(max_iter, newton.RESCUE_ITER),
                                       deadline, interrupt)
            spent += evals
            y2, evals = run(cost, basis, y2, sigma, deadline, interrupt)
            spent += evals + 1
            second = cost.terms(basis, y2)
            if second.total + second.barrier < terms.total + terms.barrier:
                y = y2
    except _Deadline as stop:
        y, evals = stop.args if stop.args else (points, 0)
        raise _Deadline(y, spent + evals) from None
    return y, spent


def _compiled_newton(cost: CostFunction, basis: SplineBasis, points: np.ndarray, sigma: float, deadline: float,
                     interrupt: Interrupt | None) -> tuple[np.ndarray, int]:
    """The Newton optimiser's iteration compiled (``kernels_newton.spline_newton``: Levenberg-Marquardt on the
    exact Hessian, the cost kernel for F and its gradient), in chunks of ``CHUNK_SAMPLES`` samples' worth of
    work as ``_compiled_lbfgs``: the deadline and ``interrupt`` are asked between them. Every accepted step
    lowers F, so the current point is always the best one."""
    nk = kernels.newton()
    head, tail = cost.kernel_arguments(basis)
    base = kernels.arg(points)
    n = 2 * (len(points) - 2)
    vec = np.zeros((5, n))
    hmat = np.zeros((2, n, n))
    ist = np.zeros(8, dtype=np.int64)
    ist[nk.NI_MAXITER], ist[nk.NI_MAXREJ] = newton.MAX_ITER, newton.MAX_REJECTS
    fst = np.zeros(11)
    fst[nk.NF_FTOL], fst[nk.NF_GTOL], fst[nk.NF_XTOL] = newton.FTOL, newton.GTOL, _newton_xtol(cost, sigma)
    fst[nk.NF_LAMBDA0], fst[nk.NF_MAXSTEP] = newton.LAMBDA0, newton.MAX_STEP
    fst[nk.NF_DOWN], fst[nk.NF_CHOLUP] = newton.LAMBDA_DOWN, newton.CHOL_UP
    chunk = max(1, CHUNK_SAMPLES // (NEWTON_WORK * len(basis.t))) * (1 if interrupt is not None else FREE_CHUNK)

    def knot_values() -> np.ndarray:
        y = base.copy()
        y[1:-1] += sigma * vec[nk.NV_X].reshape(-1, 2)
        return y

    while True:
        if interrupt is not None and interrupt():
            raise Interrupted
        began = time.perf_counter()
        if began > deadline:
            raise _Deadline(knot_values(), int(ist[nk.NI_EVALS]))
        status = nk.spline_newton(*head, base, sigma, *tail, vec, hmat, ist, fst, chunk)
        if status != nk.NT_RUNNING:
            return knot_values(), int(ist[nk.NI_EVALS])
        chunk = _next_chunk(chunk, interrupt, began, deadline)


def _numpy_newton(cost: CostFunction, basis: SplineBasis, points: np.ndarray, sigma: float, deadline: float,
                  interrupt: Interrupt | None) -> tuple[np.ndarray, int]:
    """The Newton optimiser with the kernels off (or a world without circles): ``newton.newton_numpy`` on the
    numpy cost and ``newton.hessian_numpy``, the compiled loop's reference. The deadline and ``interrupt`` are
    asked before every evaluation."""
    n = len(points) - 2
    free = np.arange(1, n + 1)
    obj = _Objective(cost, basis, points, free, sigma, deadline, interrupt)
    cols = (2 * free[:, None] + np.arange(2)).ravel()

    def fun(x: np.ndarray, gradient: bool) -> tuple[float, np.ndarray]:
        return obj.with_gradient(x)

    def hess(x: np.ndarray) -> np.ndarray:
        obj._stop()
        return sigma * sigma * newton.hessian_numpy(cost, basis, obj.knot_values(x))[np.ix_(cols, cols)]

    try:
        x, _, _, _ = newton.newton_numpy(fun, hess, np.zeros(2 * n), xtol=_newton_xtol(cost, sigma),
                                         max_step=newton.MAX_STEP)
    except _Deadline:
        raise _Deadline(obj.knot_values(obj.best_x) if obj.best_x is not None else points, obj.calls) from None
    return obj.knot_values(x), obj.calls
