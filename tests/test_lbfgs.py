"""The compiled L-BFGS (``kernels_jit.lbfgs_tell``, the gradient optimiser's inner loop with the kernels on).

Oracles: closed-form minimisers (quadratics, Rosenbrock, a log barrier) and scipy's L-BFGS-B from the same start;
the line search's Wolfe conditions checked on every step; the chunked spline driver against one uninterrupted
call; the planner's answers against the reference path (kernels off: numpy cost and scipy's L-BFGS-B).
"""

from __future__ import annotations

import time
from dataclasses import astuple

import numpy as np
import pytest
from scipy.optimize import minimize

from planner_core import kernels
from planner_core.optimisation import optimizer
from planner_core.optimisation.cost import CostFunction
from planner_core.optimisation.optimizer import optimize_spline
from planner_core.planner import plan
from planner_core.roadmap.homotopy import distinct_routes
from planner_core.roadmap.via_points import line_of_sight_via_points
from planner_core.roadmap.voronoi import build_graph
from planner_core.world.obstacles import World
from tests.test_kernels import _forest, _spline

pytestmark = pytest.mark.usefixtures("kernels_on")  # every test here runs with the compiled kernels on


def _minimise(fun, x0: np.ndarray, *, maxiter: int = 2000, ftol: float = 1e-15, gtol: float = 1e-10):  # noqa: ANN001
    """Drive ``lbfgs_tell`` from Python: its answer, and every accepted step (x, f, g) for the Wolfe checks."""
    jit = kernels.active()
    n = len(x0)
    vec = np.zeros((5, n))
    vec[jit.LB_XT] = x0
    s_mem, y_mem, rho = np.zeros((10, n)), np.zeros((10, n)), np.zeros((2, 10))
    ist = np.zeros(10, dtype=np.int64)
    ist[jit.LBI_MAXITER], ist[jit.LBI_MAXLS] = maxiter, 20
    fst = np.zeros(17)
    fst[jit.LBF_FTOL], fst[jit.LBF_GTOL] = ftol, gtol
    steps = []
    while True:
        f, g = fun(vec[jit.LB_XT].copy())
        vec[jit.LB_GT] = g
        before = int(ist[jit.LBI_ITER])
        status = jit.lbfgs_tell(vec, s_mem, y_mem, rho, ist, fst, float(f))
        if int(ist[jit.LBI_ITER]) != before or not steps:
            steps.append((vec[jit.LB_X].copy(), float(fst[jit.LBF_F]), vec[jit.LB_G].copy()))
        if status != jit.LB_RUNNING:
            return vec[jit.LB_X].copy(), float(fst[jit.LBF_F]), int(status), int(ist[jit.LBI_EVALS]), steps


def _assert_wolfe(steps: list) -> None:
    """Every accepted step lowers f by the Armijo rule and satisfies the strong curvature condition, until f
    is within rounding of its final value (there the line search may end on its best step instead)."""
    jit = kernels.active()
    first, last = steps[0][1], steps[-1][1]
    checked = 0
    for (x0, f0, g0), (x1, f1, g1) in zip(steps, steps[1:], strict=False):
        if f0 - last <= 1e-9 * (first - last):
            break
        checked += 1
        s = x1 - x0
        slope = float(g0 @ s)
        assert slope < 0
        assert f1 <= f0 + jit.WOLFE_C1 * slope + 1e-15 * abs(f0)
        assert abs(float(g1 @ s)) <= jit.WOLFE_C2 * abs(slope) * (1 + 1e-12)
    assert checked >= 1


def _scipy(fun, x0: np.ndarray) -> np.ndarray:  # noqa: ANN001
    return minimize(fun, x0, jac=True, method="L-BFGS-B",
                    options={"maxiter": 2000, "ftol": 1e-15, "gtol": 1e-10, "maxls": 20}).x


def _rosenbrock(x: np.ndarray) -> tuple[float, np.ndarray]:
    f = float(np.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (1 - x[:-1]) ** 2))
    g = np.zeros_like(x)
    g[:-1] = -400.0 * x[:-1] * (x[1:] - x[:-1] ** 2) - 2.0 * (1 - x[:-1])
    g[1:] += 200.0 * (x[1:] - x[:-1] ** 2)
    return f, g


@pytest.mark.parametrize("n", [2, 5, 10])
def test_rosenbrock_reaches_the_closed_form_minimum_as_scipy_does(n):
    x0 = np.tile([-1.2, 1.0], n)[:n]
    x, f, status, evals, steps = _minimise(_rosenbrock, x0)
    assert status != kernels.active().LB_MAXITER
    np.testing.assert_allclose(x, np.ones(n), rtol=1e-5)
    np.testing.assert_allclose(_scipy(_rosenbrock, x0), np.ones(n), rtol=1e-5)  # the oracle agrees on the problem
    assert f <= 1e-10
    _assert_wolfe(steps)


@pytest.mark.parametrize("n", [2, 5, 10])
def test_iterates_are_scipy_l_bfgs_b_to_rounding(n):
    """Without bounds L-BFGS-B is L-BFGS with More-Thuente's line search: after k iterations both are at the same
    point (to a rounding error that grows along a curved valley) with the same number of evaluations."""
    x0 = np.tile([-1.2, 1.0], n)[:n]
    for k in (1, 2, 3, 5, 10, 20):
        x, f, _, evals, _ = _minimise(_rosenbrock, x0, maxiter=k)
        ref = minimize(_rosenbrock, x0, jac=True, method="L-BFGS-B",
                       options={"maxiter": k, "ftol": 1e-15, "gtol": 1e-10, "maxls": 20})
        assert evals == ref.nfev, k
        np.testing.assert_allclose(x, ref.x, rtol=1e-8, atol=1e-8)
        assert f == pytest.approx(ref.fun, rel=1e-8)


@pytest.mark.parametrize("scale", [1e-2, 1.0, 1e5])
@pytest.mark.parametrize("condition", [1.0, 1e2, 1e4])
def test_quadratics_reach_the_solution_of_the_linear_system(scale, condition):
    rng = np.random.default_rng(int(np.log10(condition)) + 7)
    n = 12
    q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    a = q @ np.diag(np.geomspace(1.0, condition, n)) @ q.T / scale**2
    b = rng.normal(size=n) / scale
    want = np.linalg.solve(a, b)

    def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
        return float(0.5 * x @ a @ x - b @ x), a @ x - b

    x, _, status, _, steps = _minimise(fun, np.zeros(n), gtol=1e-13 * np.abs(b).max())
    assert status != kernels.active().LB_MAXITER  # (at rounding level no step lowers f: LB_LINESEARCH is fair)
    np.testing.assert_allclose(x, want, rtol=1e-6, atol=1e-6 * np.abs(want).max())
    np.testing.assert_allclose(_scipy(fun, np.zeros(n)), want, rtol=1e-4, atol=1e-4 * np.abs(want).max())
    _assert_wolfe(steps)


def test_log_barrier_with_an_infinite_outside_is_minimised():
    """f = c.x - log(1 - |x|^2) is infinite outside the unit ball (as an infeasible spline is steep): the line
    search must step back from non-finite values. Minimiser: x = -a c/|c|, a = (sqrt(1 + |c|^2) - 1) / |c|."""
    c = np.array([3.0, -4.0, 12.0])  # |c| = 13: the minimiser lies near the ball's boundary

    def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
        r2 = float(x @ x)
        if r2 >= 1.0:
            return np.inf, np.full_like(x, np.nan)
        return float(c @ x - np.log1p(-r2)), c + 2.0 * x / (1.0 - r2)

    norm = np.linalg.norm(c)
    want = -(np.sqrt(1 + norm**2) - 1) / norm * c / norm
    x, _, status, _, steps = _minimise(fun, np.zeros(3))
    assert status != kernels.active().LB_MAXITER  # (at rounding level no step lowers f: LB_LINESEARCH is fair)
    np.testing.assert_allclose(x, want, rtol=1e-7)
    _assert_wolfe(steps)


def test_the_iteration_cap_and_ftol_stop_as_in_l_bfgs_b():
    def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
        return float(np.sum(np.cosh(x))), np.sinh(x)

    jit = kernels.active()
    *_, status, _, steps = _minimise(fun, np.full(4, 3.0), maxiter=2)
    assert status == jit.LB_MAXITER and len(steps) == 3  # the start and two iterations
    *_, status, _, _ = _minimise(fun, np.full(4, 3.0), ftol=0.5)
    assert status == jit.LB_FTOL


def _spline_problem(seed: int):  # noqa: ANN202
    world = _forest(1.0, seed)
    basis, pts, start, goal = _spline(world, seed, 6)
    return CostFunction(world, start, goal, (5.0, 0.1, 0.1, 1.0), 2.0), basis, pts


def test_chunked_spline_optimiser_equals_one_uninterrupted_call(monkeypatch):
    """The state lives in arrays: a run cut into one-evaluation chunks (the deadline and ``interrupt`` asked
    between each) ends on the same point, bit for bit, as a run in one call."""
    cost, basis, pts = _spline_problem(4)
    monkeypatch.setattr(optimizer, "CHUNK_SAMPLES", 10**9)
    whole, evals, _ = optimizer._compiled_lbfgs(cost, basis, pts, 1.0, 60, np.inf, None)
    monkeypatch.setattr(optimizer, "CHUNK_SAMPLES", 1)
    asked = []
    chunked, evals_chunked, _ = optimizer._compiled_lbfgs(cost, basis, pts, 1.0, 60, np.inf,
                                                          lambda: asked.append(1) and False)
    np.testing.assert_array_equal(chunked, whole)
    assert evals_chunked == evals > 10
    assert len(asked) == evals  # once before every evaluation with chunks of one


def test_chunks_without_interrupt_grow_and_end_on_the_same_point(monkeypatch):
    """Without ``interrupt`` the chunks only serve the deadline and grow (``FREE_CHUNK``, doubling): fewer calls of
    the compiled optimiser, the same end point and evaluations, bit for bit, as one-evaluation chunks."""
    cost, basis, pts = _spline_problem(4)
    jit = kernels.active()
    inner, sizes = jit.spline_lbfgs, []
    at = inner.py_func.__code__.co_varnames.index("max_evals")  # the chunk: evaluations of this call

    def counted(*args):  # noqa: ANN002, ANN202
        sizes.append(args[at])
        return inner(*args)

    monkeypatch.setattr(jit, "spline_lbfgs", counted)
    monkeypatch.setattr(optimizer, "CHUNK_SAMPLES", 2 * len(basis.t))  # two evaluations: several free chunks
    free, evals, _ = optimizer._compiled_lbfgs(cost, basis, pts, 1.0, 60, np.inf, None)
    per_chunk = max(1, optimizer.CHUNK_SAMPLES // len(basis.t))
    assert sizes[0] == optimizer.FREE_CHUNK * per_chunk and sizes[1:] == [2 * s for s in sizes[:-1]]
    assert len(sizes) >= 3  # the growth is tested
    free_calls = len(sizes)
    asked = []
    chunked, evals_chunked, _ = optimizer._compiled_lbfgs(cost, basis, pts, 1.0, 60, np.inf,
                                                          lambda: asked.append(1) and False)
    np.testing.assert_array_equal(chunked, free)
    assert evals_chunked == evals and len(asked) >= evals / per_chunk > free_calls
    now = time.perf_counter()  # a chunk that took a second with at most a second left: no growth
    assert optimizer._next_chunk(8, None, now - 1.0, now + 1.0) == 8
    assert optimizer._next_chunk(8, None, now, np.inf) == 16
    assert optimizer._next_chunk(8, lambda: False, now, np.inf) == 8  # with an interrupt: the fixed chunk


def test_interrupt_is_asked_at_least_once_per_chunk_of_samples():
    """The daemon yields to world updates through ``interrupt``: asked before every chunk of at most
    ``CHUNK_SAMPLES`` samples' evaluations, and True stops the run with ``Interrupted``."""
    cost, basis, pts = _spline_problem(5)
    asked = []
    _, evals, _ = optimizer._compiled_lbfgs(cost, basis, pts, 1.0, 60, np.inf, lambda: asked.append(1) and False)
    per_chunk = max(1, optimizer.CHUNK_SAMPLES // len(basis.t))
    assert evals > per_chunk  # more than one chunk, or the test proves nothing
    assert len(asked) >= evals / per_chunk
    calls = []
    with pytest.raises(optimizer.Interrupted):
        optimizer._compiled_lbfgs(cost, basis, pts, 1.0, 60, np.inf, lambda: calls.append(1) or len(calls) > 1)
    assert len(calls) == 2


@pytest.mark.parametrize("seed", [4, 5, 6])
@pytest.mark.parametrize("maxiter", [1, 7, 60])
def test_terms_handed_out_are_those_of_a_fresh_evaluation_at_the_result(seed, maxiter):
    """The compiled L-BFGS hands out F's terms at the point it returns, from its own evaluation there: they equal
    ``CostFunction.terms`` evaluated anew at that point, field by field and bit for bit, whether the run stopped at
    its iteration cap (after 1, 7 or 60 steps) or by itself, in one call or in chunks of one evaluation."""
    cost, basis, pts = _spline_problem(seed)
    for chunk in (10**9, 1):
        optimizer.CHUNK_SAMPLES, before = chunk, optimizer.CHUNK_SAMPLES
        try:
            y, evals, terms = optimizer._compiled_lbfgs(cost, basis, pts, 1.0, maxiter, np.inf, None)
        finally:
            optimizer.CHUNK_SAMPLES = before
        assert evals >= 1 and terms is not None
        fresh = cost.terms(basis, y)
        assert np.array(astuple(terms)).tobytes() == np.array(astuple(fresh)).tobytes()
        reference, _ = cost._evaluate_numpy(basis, y, False)  # and the numpy reference, to rounding
        np.testing.assert_allclose(astuple(terms)[:7], astuple(reference)[:7], rtol=1e-9, atol=0)


QUALITY_MARGIN = 1e-4
"""How much higher the compiled optimiser's F may end than the reference's. Its iterates are L-BFGS-B's to
rounding, but the compiled cost sums in another order than numpy and 60 iterations on a forest can amplify that
(measured: within 3e-14 on the given scenes but forest_200, which ends 2e-6 lower)."""

SCENES = ("paper_fig1_compound", "paper_fig5_concave", "corridor_safety", "dynamic_block", "trap_u", "wall_gap",
          "forest_200", "forest_1000")


@pytest.mark.parametrize("name", SCENES)
def test_planner_with_the_compiled_optimiser_is_as_good_as_the_reference(load, name):
    """Kernels on (compiled L-BFGS on the compiled cost) against kernels off (scipy's L-BFGS-B on the numpy
    cost, the behaviour before): the same status and class, F no higher than ``QUALITY_MARGIN`` above."""
    sc = load(name)
    world = World.from_scenario(sc)
    graph = build_graph(world)
    ours = plan(world, sc.start, sc.goal, sc.params, graph=graph)
    kernels.disable()
    ref = plan(world, sc.start, sc.goal, sc.params, graph=graph)
    assert ours.status is ref.status
    assert ours.homotopy == ref.homotopy
    assert ours.cost.total <= ref.cost.total * (1 + QUALITY_MARGIN)


@pytest.mark.parametrize("optimizer", ["gradient", "nelder-mead"])
def test_a_resumed_run_ends_as_one_uninterrupted_run(load, optimizer):
    """``optimize_spline(iterations=1)`` then ``resume=``: the same iterations, via points and end as one call;
    a run that ended by its own rules is returned as it is."""
    sc = load("paper_fig5_concave")
    world = World.from_scenario(sc)
    cost = CostFunction(world, np.asarray(sc.start, float), np.asarray(sc.goal, float), sc.params.weights.as_tuple(),
                        sc.params.alpha, sc.params.safety)
    graph = build_graph(world)
    route = distinct_routes(graph, cost.start, cost.goal, 1)[0].route
    via = line_of_sight_via_points(world, route.points, route.clearance)
    kw = {"optimizer": optimizer, "max_knots": 4, "max_nm_iterations": 60}
    whole = optimize_spline(cost, via, **kw)
    part = optimize_spline(cost, via, iterations=1, **kw)
    assert part.iterations == 1 and part.next_via is not None
    assert len(part.next_via) == len(via) + 1
    rest = optimize_spline(cost, np.zeros((0, 2)), resume=part, **kw)
    assert rest.next_via is None
    assert rest.iterations == whole.iterations >= 2 and rest.evaluations == whole.evaluations
    assert [r.terms.total for r in rest.history] == [r.terms.total for r in whole.history]
    assert np.array_equal(rest.via_points, whole.via_points) and np.array_equal(rest.path, whole.path)
    assert optimize_spline(cost, via, resume=rest, **kw) is rest
