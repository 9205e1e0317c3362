"""The Newton optimiser (``optimizer="newton"``): its exact Hessian and its Levenberg-Marquardt loop.

Oracles: central differences of the analytic gradient (the Hessian is exact, so every part must match); the
numpy reference against the compiled kernel; second-order optimality at the optimum it reaches (positive
semi-definite Hessian); scipy's L-BFGS-B with tight tolerances and many iterations from the same start (the F
Newton reaches may not be higher); the brute-force exact path check (tests/exact.py).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from planner_core import kernels
from planner_core.optimisation import newton, optimizer
from planner_core.optimisation.cost import CostFunction
from planner_core.optimisation.spline import SplineBasis, chord_knots, samples_per_piece
from planner_core.planner import plan
from planner_core.roadmap.homotopy import distinct_routes
from planner_core.roadmap.via_points import line_of_sight_via_points
from planner_core.roadmap.voronoi import build_graph
from planner_core.world.obstacles import World
from tests.exact import assert_valid_path
from tests.test_kernels import _forest, _spline

SCALES = (0.01, 1.0, 1e5)
WEIGHTS = (5.0, 0.1, 0.1, 1.0)


def _fd_hessian(cost: CostFunction, basis: SplineBasis, y: np.ndarray, step: float) -> np.ndarray:
    """Central differences of the numpy reference's analytic gradient, column by column."""
    m = len(y)
    out = np.empty((2 * m, 2 * m))
    for i in range(2 * m):
        e = np.zeros(2 * m)
        e[i] = step
        gp = cost._evaluate_numpy(basis, y + e.reshape(m, 2), True)[1].ravel()
        gm = cost._evaluate_numpy(basis, y - e.reshape(m, 2), True)[1].ravel()
        out[:, i] = (gp - gm) / (2 * step)
    return out


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


@pytest.mark.parametrize("scale", SCALES)
@pytest.mark.parametrize(("alpha", "safety"), [(None, "at-least"), (3.0, "at-least"), (3.0, "paper")])
def test_reference_hessian_is_the_derivative_of_the_gradient(scale, alpha, safety):
    """Random wiggly splines through a forest (barrier, potential and safety term all active): the Hessian
    equals central differences of the analytic gradient (step 1e-6 of the scene) to 1e-6 of its size."""
    for seed in range(3):
        world = _forest(scale, seed)
        basis, pts, start, goal = _spline(world, seed, 3 + 2 * seed)
        cost = CostFunction(world, start, goal, WEIGHTS, None if alpha is None else alpha * scale, safety)
        assert cost.terms(basis, pts).barrier > 0  # the barrier's part is tested too
        hess = newton.hessian_numpy(cost, basis, pts)
        assert _rel(hess, _fd_hessian(cost, basis, pts, 1e-6 * scale)) < 1e-6
        assert _rel(hess, hess.T) < 1e-14


def _open_scene(scale: float) -> tuple[CostFunction, SplineBasis, np.ndarray]:
    """A spline that keeps clear of three circles (no barrier) but passes within the safety distance."""
    circles = np.array([[10.0, 23.5, 1.5], [20.0, 16.0, 2.0], [30.0, 24.5, 1.5]]) * scale
    world = World(circles, np.array([0.0, 0.0, 40.0, 40.0]) * scale, 0.5 * scale, ("a", "b", "c"))
    rng = np.random.default_rng(3)
    pts = np.linspace([2.0, 20.0], [38.0, 20.0], 7)
    pts[1:-1] += rng.normal(0, 0.5, (5, 2))
    pts *= scale
    basis = SplineBasis.create(chord_knots(pts), samples_per_piece(pts, world.robot_radius))
    return CostFunction(world, pts[0], pts[-1], WEIGHTS, 8.0 * scale), basis, pts


@pytest.mark.parametrize("scale", SCALES)
@pytest.mark.parametrize("term", range(4))
def test_each_term_hessian_is_exact_on_its_own(scale, term):
    """Without the barrier, each of T, R, L, A alone (one weight on, the others off): its Hessian, including
    R's rank-one and A's rank-two parts, equals central differences of its gradient. The barrier-dominated
    test above would not see an error in these small parts."""
    cost, basis, pts = _open_scene(scale)
    assert cost.terms(basis, pts).barrier == 0.0
    assert cost.terms(basis, pts).A > 0.0
    weights = tuple(1.0 if i == term else 0.0 for i in range(4))
    cost = CostFunction(cost.world, cost.start, cost.goal, weights, cost.alpha, cost.safety)
    hess = newton.hessian_numpy(cost, basis, pts)
    assert np.abs(hess).max() > 0
    assert _rel(hess, _fd_hessian(cost, basis, pts, 1e-6 * scale)) < 1e-6


@pytest.mark.usefixtures("kernels_on")
@pytest.mark.parametrize("scale", SCALES)
@pytest.mark.parametrize(("alpha", "safety"), [(None, "at-least"), (3.0, "at-least"), (3.0, "paper")])
def test_kernel_hessian_equals_the_reference(scale, alpha, safety):
    """``kernels_newton.cost_hessian`` (local form) against ``hessian_numpy`` (dense rows) to rounding; its F
    terms and gradient against ``cost_kernel``'s."""
    nk, jit = kernels.newton(), kernels.active()
    cases = [_open_scene(scale)]
    for seed in range(4):
        world = _forest(scale, seed)
        basis, pts, start, goal = _spline(world, seed, 3 + 2 * seed)
        cases.append((CostFunction(world, start, goal, WEIGHTS, None if alpha is None else alpha * scale, safety),
                      basis, pts))
    for cost, basis, pts in cases:
        head, tail = cost.kernel_arguments(basis)
        y = kernels.arg(pts)
        m = len(y)
        out, grad, hess = np.empty(8), np.empty((m, 2)), np.empty((2 * m, 2 * m))
        nk.cost_hessian(*head, y, *tail, out, grad, hess)
        out_k, grad_k = np.empty(8), np.empty((m, 2))
        jit.cost_kernel(*head, y, *tail, True, out_k, grad_k)
        assert _rel(hess, newton.hessian_numpy(cost, basis, pts)) < 1e-11
        np.testing.assert_allclose(out, out_k, rtol=1e-12, atol=0)
        assert _rel(grad, grad_k) < 1e-12


def _class_problems(world: World, start: np.ndarray, goal: np.ndarray, k: int = 3) -> list:
    """The first optimisation problem of each of the first ``k`` classes, as the planner sets it up."""
    graph = build_graph(world)
    rr = world.robot_radius
    out = []
    for r in distinct_routes(graph, start, goal, k):
        via = line_of_sight_via_points(world, r.route.points, r.route.clearance)
        points = np.concatenate([start[None], via, goal[None]])
        basis = SplineBasis.create(chord_knots(points), samples_per_piece(points, optimizer.SAMPLE_SPACING * rr))
        sigma = max(rr, 0.25 * float(np.hypot(*np.diff(points, axis=0).T).mean()))
        out.append((basis, points, sigma))
    return out


def _scaled(sc, s: float) -> World:  # noqa: ANN001 - schemas.Scenario
    w = World.from_scenario(sc)
    return World(w.circles * s, w.bounds * s, w.robot_radius * s, w.ids)


def _lbfgsb_oracle(cost: CostFunction, basis: SplineBasis, points: np.ndarray, sigma: float) -> float:
    """scipy's L-BFGS-B on the numpy cost, tight tolerances and thousands of iterations: an independent
    estimate of the local minimum from the same start."""
    n = len(points) - 2
    obj = optimizer._Objective(cost, basis, points, np.arange(1, n + 1), sigma, np.inf)
    res = minimize(obj.with_gradient, np.zeros(2 * n), jac=True, method="L-BFGS-B",
                   options={"maxiter": 5000, "maxfun": 20000, "ftol": 1e-15, "gtol": 1e-10, "maxcor": 30})
    return float(res.fun)


NEWTON_MARGIN = 1e-6
"""How far above the tight L-BFGS-B oracle Newton's F may end (relative): its ftol stop is 1e-6 of F."""


@pytest.mark.parametrize("scale", [1.0, 1e-2, 1e3])
def test_newton_reaches_l_bfgs_b_s_tight_minimum_on_forest_200(load, scale):
    """Every class's first problem on forest_200 (and a copy scaled by 0.01 and 1000): the Newton optimiser,
    compiled and numpy, ends with an F no higher than the tight L-BFGS-B oracle's (within ``NEWTON_MARGIN``),
    below the production L-BFGS's (60 iterations), with a positive semi-definite Hessian (second-order
    optimality), and the compiled loop takes the numpy loop's steps (same F to rounding, same count)."""
    sc = load("forest_200")
    world = _scaled(sc, scale)
    start, goal = np.asarray(sc.start, float) * scale, np.asarray(sc.goal, float) * scale
    cost = CostFunction(world, start, goal, sc.params.weights.as_tuple(), sc.params.alpha, sc.params.safety)
    problems = _class_problems(world, start, goal)
    assert len(problems) == 3
    for basis, points, sigma in problems:
        oracle = _lbfgsb_oracle(cost, basis, points, sigma)
        y_np, evals_np = optimizer._numpy_newton(cost, basis, points, sigma, np.inf, None)
        f_np = cost.objective(basis, y_np, False)[0]
        assert f_np <= oracle * (1 + NEWTON_MARGIN)
        assert evals_np < 60  # far fewer than L-BFGS-B's 60-iteration cap
        assert kernels.warm_up()
        y_c, evals_c = optimizer._compiled_newton(cost, basis, points, sigma, np.inf, None)
        f_c = cost.objective(basis, y_c, False)[0]
        y_lb, _, _ = optimizer._compiled_lbfgs(cost, basis, points, sigma, 60, np.inf, None)
        kernels.disable()
        assert f_c <= oracle * (1 + NEWTON_MARGIN)
        assert f_c == pytest.approx(f_np, rel=1e-9)
        assert evals_c == evals_np
        assert f_c <= cost.objective(basis, y_lb, False)[0]
        free = np.arange(2, 2 * len(points) - 2)
        eig = np.linalg.eigvalsh(newton.hessian_numpy(cost, basis, y_c)[np.ix_(free, free)])
        assert eig.min() >= -1e-8 * eig.max()


def _newton_problem(seed: int):  # noqa: ANN202
    world = _forest(1.0, seed)
    basis, pts, start, goal = _spline(world, seed, 6)
    return CostFunction(world, start, goal, WEIGHTS, 2.0), basis, pts


@pytest.mark.usefixtures("kernels_on")
def test_chunked_newton_equals_one_uninterrupted_call(monkeypatch):
    """The state lives in arrays: a run cut into one-evaluation chunks (the deadline and ``interrupt`` asked
    between each) ends on the same point, bit for bit, as a run in one call."""
    cost, basis, pts = _newton_problem(4)
    monkeypatch.setattr(optimizer, "CHUNK_SAMPLES", 10**9)
    whole, evals = optimizer._compiled_newton(cost, basis, pts, 1.0, np.inf, None)
    monkeypatch.setattr(optimizer, "CHUNK_SAMPLES", 1)
    asked = []
    chunked, evals_chunked = optimizer._compiled_newton(cost, basis, pts, 1.0, np.inf,
                                                        lambda: asked.append(1) and False)
    np.testing.assert_array_equal(chunked, whole)
    assert evals_chunked == evals > 3
    assert len(asked) == evals  # once before every evaluation with chunks of one
    calls = []
    with pytest.raises(optimizer.Interrupted):
        optimizer._compiled_newton(cost, basis, pts, 1.0, np.inf, lambda: calls.append(1) or len(calls) > 1)
    assert len(calls) == 2


@pytest.mark.parametrize("compiled", [False, True])
@pytest.mark.parametrize("scale", SCALES)
def test_plan_with_newton_is_exactly_valid(load, compiled, scale):
    """optimizer="newton" through the planner, kernels on and off, on forest_200 at three scales: OK and
    collision free by the brute-force check, in fewer evaluations than the gradient optimiser and with an F
    within 2 % of its plan's. (Not lower: each knot iteration ends lower, but the outer loop keeps the
    iteration of best R + L and stops when that improves by less than 1 %; from L-BFGS-B's unconverged first
    iteration the second one can reach a lower basin, 0.6999 against Newton's 0.7074 on the second class.)"""
    if compiled:
        assert kernels.warm_up()
    sc = load("forest_200")
    world = _scaled(sc, scale)
    start, goal = np.asarray(sc.start, float) * scale, np.asarray(sc.goal, float) * scale
    graph = build_graph(world)
    params = sc.params.model_copy(update={"optimizer": "newton", "homotopies": 2})
    out = plan(world, start, goal, params, graph=graph)
    assert out.status.value == "OK"
    assert_valid_path(out.path, world.circles, world.bounds, world.robot_radius, start, goal)
    ref = plan(world, start, goal, params.model_copy(update={"optimizer": "gradient"}), graph=graph)
    assert out.cost.total <= ref.cost.total * 1.02
    assert out.evaluations < ref.evaluations


def test_a_stuck_newton_run_is_rescued_by_the_gradient_optimiser():
    """The serpentine's first spline runs through walls of overlapping circles: Newton alone ends held by the
    barrier far from any minimum, and ``_newton``'s second run (a few L-BFGS iterations, then Newton again)
    ends within ``NEWTON_MARGIN`` of the tight L-BFGS-B oracle, kernels off and on alike."""
    from pathlib import Path

    from schemas import load_scenario

    sc = load_scenario(Path(__file__).resolve().parents[1] / "scenes" / "serpentine.json")
    world = World.from_scenario(sc)
    start, goal = np.asarray(sc.start, float), np.asarray(sc.goal, float)
    cost = CostFunction(world, start, goal, sc.params.weights.as_tuple(), sc.params.alpha, sc.params.safety)
    basis, points, sigma = _class_problems(world, start, goal, 1)[0]
    oracle = _lbfgsb_oracle(cost, basis, points, sigma)
    for compiled in (False, True):
        if compiled:
            assert kernels.warm_up()
        run = optimizer._compiled_newton if compiled else optimizer._numpy_newton
        y, _ = run(cost, basis, points, sigma, np.inf, None)
        terms = cost.terms(basis, y)
        assert terms.barrier > optimizer.newton.STUCK_BARRIER * terms.total
        assert terms.total + terms.barrier > 10 * oracle
        y, evals = optimizer._newton(cost, basis, points, sigma, 250, np.inf, None)
        assert cost.objective(basis, y, False)[0] <= oracle * (1 + NEWTON_MARGIN)


@pytest.mark.parametrize("compiled", [False, True])
def test_the_deadline_returns_the_best_knots_so_far(compiled):
    """A spent budget raises ``_Deadline`` with knot values (the start or a better point) and the evaluations
    spent, kernels on and off, whichever stage of ``_newton`` it hits."""
    import time

    if compiled:
        assert kernels.warm_up()
    cost, basis, pts = _newton_problem(2)
    f0 = cost.objective(basis, pts, False)[0]
    for delay in (-1.0, 0.002):
        with pytest.raises(optimizer._Deadline) as stop:
            optimizer._newton(cost, basis, pts, 1.0, 250, time.perf_counter() + delay,
                              lambda: time.sleep(0.001) or False)
        y, evals = stop.value.args
        assert y.shape == pts.shape and evals >= 0
        np.testing.assert_array_equal(y[[0, -1]], pts[[0, -1]])
        assert cost.objective(basis, y, False)[0] <= f0
