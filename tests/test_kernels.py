"""The compiled kernels against their references: the numpy cost, finite differences, brute-force geometry."""

from __future__ import annotations

import numpy as np
import pytest

from planner_core import kernels
from planner_core.optimisation.cost import CostFunction
from planner_core.optimisation.spline import SplineBasis, chord_knots, dense_polyline, samples_per_piece
from planner_core.roadmap.homotopy import _loop_winding, _loop_winding_numpy
from planner_core.roadmap.via_points import sight_clearance
from planner_core.world.geometry import point_segment_distance
from planner_core.world.obstacles import World

SCALES = (0.01, 1.0, 1e5)


pytestmark = pytest.mark.usefixtures("kernels_on")  # every test here runs with the compiled kernels on


def test_kernels_are_used_when_on_and_not_when_off():
    """The switch is real: with the kernels off the numpy reference answers (same numbers to rounding)."""
    world = _forest(1.0, 2)
    basis, pts, start, goal = _spline(world, 2, 4)
    cost = CostFunction(world, start, goal, (5.0, 0.1, 0.1, 1.0))
    calls = []
    jit = kernels.active()
    original = jit.cost_kernel
    try:
        jit.cost_kernel = lambda *a: (calls.append(1), original(*a))[1]
        on = cost.terms(basis, pts)
        kernels.disable()
        off = cost.terms(basis, pts)
    finally:
        jit.cost_kernel = original
        kernels.enable()
    assert calls == [1]
    assert on.total == pytest.approx(off.total, rel=1e-12)


def _forest(scale: float, seed: int, n: int = 60) -> World:
    rng = np.random.default_rng(seed)
    xy = rng.random((n, 2)) * 40
    r = 0.4 + rng.random(n) * 1.6
    return World(np.column_stack((xy, r)) * scale, np.array([0, 0, 40, 40]) * scale, 0.5 * scale,
                 tuple(str(i) for i in range(n)))


def _spline(world: World, seed: int, n_via: int) -> tuple[SplineBasis, np.ndarray, np.ndarray, np.ndarray]:
    """A random wiggly spline across the world: it runs through circles and along the walls (barrier on)."""
    rng = np.random.default_rng(seed)
    lo, hi = world.bounds[:2], world.bounds[2:]
    span = hi - lo
    start, goal = lo + 0.02 * span, hi - 0.03 * span
    line = np.linspace(start, goal, n_via + 2)
    pts = line.copy()
    pts[1:-1] += rng.normal(0, 0.15, (n_via, 2)) * span
    pts[1:-1] = np.clip(pts[1:-1], lo + 0.005 * span, hi - 0.005 * span)
    basis = SplineBasis.create(chord_knots(pts), samples_per_piece(pts, world.robot_radius))
    return basis, pts, start, goal


@pytest.mark.parametrize("scale", SCALES)
@pytest.mark.parametrize(("alpha", "safety"), [(None, "at-least"), (3.0, "at-least"), (3.0, "paper")])
def test_cost_kernel_equals_numpy_reference(scale, alpha, safety):
    for seed in range(4):
        world = _forest(scale, seed)
        basis, pts, start, goal = _spline(world, seed, 3 + 2 * seed)
        cost = CostFunction(world, start, goal, (5.0, 0.1, 0.1, 1.0), None if alpha is None else alpha * scale, safety)
        ref, g_ref = cost._evaluate_numpy(basis, pts, True)
        got, g_got = cost._evaluate_kernel(basis, pts, True)
        for name in ("T", "R", "L", "A", "total", "barrier", "length"):
            assert getattr(got, name) == pytest.approx(getattr(ref, name), rel=1e-9, abs=0), name
        assert got.min_clearance == pytest.approx(ref.min_clearance, rel=1e-9, abs=1e-12 * scale)
        np.testing.assert_allclose(g_got, g_ref, rtol=0, atol=1e-9 * np.abs(g_ref).max())
        value_only, none = cost._evaluate_kernel(basis, pts, False)
        assert none is None and value_only == got


def test_cost_kernel_with_the_library_exp_equals_numpy_reference(monkeypatch: pytest.MonkeyPatch) -> None:
    """The circle pass's other branch: a potential so steep (2 x steepness >= ``EXP_FAST_BELOW``) that its sigmoid
    leaves ``fast_exp``'s range takes ``np.exp`` pair by pair, as every evaluation does on a processor without
    FMA; its terms and gradient against the numpy reference with the same steepness."""
    from planner_core.optimisation import cost as cost_module

    jit = kernels.active()
    steep = 0.5 * jit.EXP_FAST_BELOW + 44.0
    monkeypatch.setattr(cost_module, "STEEPNESS", steep)
    for seed in range(3):
        world = _forest(1.0, seed)
        basis, pts, start, goal = _spline(world, seed, 3 + 2 * seed)
        cost = CostFunction(world, start, goal, (5.0, 0.1, 0.1, 1.0), 3.0, "at-least")
        assert cost.kernel_arguments(basis)[1][19] == steep  # (tail: the kernel's steepness)
        ref, g_ref = cost._evaluate_numpy(basis, pts, True)
        got, g_got = cost._evaluate_kernel(basis, pts, True)
        assert got.T > 0  # samples inside the potential: the pairs' sums were exercised
        for name in ("T", "R", "L", "A", "total", "barrier", "length"):
            assert getattr(got, name) == pytest.approx(getattr(ref, name), rel=1e-9, abs=0), name
        np.testing.assert_allclose(g_got, g_ref, rtol=0, atol=1e-9 * np.abs(g_ref).max())


def test_cost_kernel_gradient_matches_finite_differences():
    """An oracle independent of both implementations: central differences of F + barrier."""
    world = _forest(1.0, 7)
    basis, pts, start, goal = _spline(world, 7, 5)
    cost = CostFunction(world, start, goal, (5.0, 0.1, 0.1, 1.0), 3.0, "at-least")
    _, grad = cost._evaluate_kernel(basis, pts, True)
    h = 1e-6 * world.extent

    def f(y: np.ndarray) -> float:
        t, _ = cost._evaluate_kernel(basis, y, False)
        return t.total + t.barrier

    for i in range(1, len(pts) - 1):
        for d in range(2):
            e = np.zeros_like(pts)
            e[i, d] = h
            fd = (f(pts + e) - f(pts - e)) / (2 * h)
            assert fd == pytest.approx(grad[i, d], rel=1e-4, abs=1e-6 * np.abs(grad).max())


def test_loop_winding_kernel_equals_reference_and_closed_form():
    rng = np.random.default_rng(3)
    theta = np.linspace(0, 2 * np.pi, 90)
    circle = np.column_stack((np.cos(theta), np.sin(theta)))
    circle[-1] = circle[0]
    pts = rng.uniform(-1.5, 1.5, (500, 2))
    inside = np.hypot(*pts.T) < 0.99
    outside = np.hypot(*pts.T) > 1.01
    for loop, sign in ((circle, 1), (circle[::-1], -1)):
        w = _loop_winding(loop, pts)
        assert (w[inside] == sign).all() and (w[outside] == 0).all()
    twice = np.concatenate([circle, circle[1:]])
    assert (_loop_winding(twice, pts)[inside] == 2).all()
    for seed in range(5):  # random self-crossing loops, points on vertices' rows included
        r = np.random.default_rng(seed)
        loop = r.uniform(-1, 1, (40, 2))
        loop = np.concatenate([loop, loop[:1]])
        q = np.concatenate([r.uniform(-1.2, 1.2, (300, 2)), loop[:10] + [0.01, 0.0]])
        np.testing.assert_array_equal(_loop_winding(loop, q), _loop_winding_numpy(loop, q))


@pytest.mark.parametrize("scale", SCALES)
def test_sight_clearance_decides_as_brute_force(scale):
    world = _forest(scale, 11, n=120)
    rng = np.random.default_rng(5)
    lo, hi = world.bounds[:2], world.bounds[2:]
    a = lo + rng.random((600, 2)) * (hi - lo)
    b = np.clip(a + rng.normal(0, 0.25, (600, 2)) * (hi - lo), lo, hi)
    b[:20] = a[:20]  # points
    b[20:40, 0] = a[20:40, 0]  # vertical
    b[40:60, 1] = a[40:60, 1]  # horizontal
    c = world.circles
    brute = np.array([(point_segment_distance(c[:, :2], np.repeat(p[None], len(c), 0), np.repeat(q[None], len(c), 0))
                       - c[:, 2]).min() for p, q in zip(a, b, strict=True)])
    rr = world.robot_radius
    for need_rr in (1.0, 2.5, 12.0):  # below and above the grid's margin (4 rr)
        need = np.full(len(a), need_rr * rr)
        got = sight_clearance(world, a, b, need)
        np.testing.assert_array_equal(got < need, brute < need)
        small = brute < 4 * rr
        np.testing.assert_allclose(got[small], brute[small], rtol=1e-9, atol=1e-12 * scale)


def test_route_nodes_kernel_equals_nodes_through():
    from planner_core.roadmap.homotopy import _ranked_edges, _RouteNodes
    from planner_core.roadmap.voronoi import build_graph

    for seed in (0, 1, 3):
        world = _forest(1.0, seed, n=80)
        graph = build_graph(world)
        free = np.array([[x, y] for x in np.linspace(1, 39, 20) for y in np.linspace(1, 39, 20)])
        free = free[world.clearance(free) > 2 * world.robot_radius]
        search = graph.shortest_paths(free[0], free[-1])
        assert search is not None and np.isfinite(search.length)
        through = _RouteNodes(search)
        edges = _ranked_edges(graph, search, 3.0)
        assert len(edges) > 20
        for edge in edges:
            assert through(edge) == search.nodes_through(edge)


def test_lean_lbfgsb_takes_scipys_iterates():
    """optimize.lbfgsb is scipy's L-BFGS-B loop without its wrappers: same point, same value, same calls."""
    from scipy.optimize import minimize, rosen, rosen_der

    from planner_core.optimisation.optimizer import lbfgsb

    for x0 in (np.zeros(6), np.array([-1.2, 1.0, 0.5, -0.3]), np.full(10, 2.0)):
        calls = {"lean": 0, "scipy": 0}

        def fg(x: np.ndarray, key: str, calls: dict[str, int] = calls) -> tuple[float, np.ndarray]:
            calls[key] += 1
            return float(rosen(x)), rosen_der(x)

        x, f = lbfgsb(lambda x: fg(x, "lean"), x0, maxiter=60, ftol=1e-6, gtol=1e-6)
        res = minimize(lambda x: fg(x, "scipy"), x0, jac=True, method="L-BFGS-B",
                       options={"maxiter": 60, "ftol": 1e-6, "gtol": 1e-6})
        np.testing.assert_array_equal(x, res.x)
        assert f == res.fun and calls["lean"] == calls["scipy"]


@pytest.mark.parametrize("scale", SCALES)
def test_iteration_check_equals_check_path(scale):
    """The optimiser's per-iteration check (grid pass) decides and measures as safety.check_path does."""
    from planner_core.optimisation.optimizer import _check_iteration
    from planner_core.world.safety import check_path

    verdicts = set()
    for seed in range(12):
        world = _forest(scale, seed, n=40 + 10 * seed)
        _, pts, start, goal = _spline(world, seed, 2 + seed % 5)
        path = dense_polyline(pts, chord_knots(pts), world.robot_radius)
        if seed % 2:  # clear the way: drop every circle the path's disk would touch (valid paths too)
            c = world.circles
            d = np.array([point_segment_distance(np.repeat(p[None], len(path) - 1, 0), path[:-1], path[1:]).min()
                          for p in c[:, :2]])
            keep = d - c[:, 2] > 1.5 * world.robot_radius
            world = World(c[keep], world.bounds, world.robot_radius, tuple(np.array(world.ids)[keep]))
        got, ref = _check_iteration(world, path, start, goal), check_path(world, path, start, goal)
        assert got.valid == ref.valid and got.reason == ref.reason
        assert got.min_clearance == pytest.approx(ref.min_clearance, rel=1e-9, abs=1e-12 * scale)
        verdicts.add(got.valid)
    line = np.linspace([0.01, 0.01], [0.02, 0.02], 5) * scale * 40  # far from every circle: check_path decides
    world = World(np.array([[30.0, 30.0, 1.0]]) * scale, np.array([0, 0, 40, 40]) * scale, 0.005 * scale, ("a",))
    assert _check_iteration(world, line, line[0], line[-1]) == check_path(world, line, line[0], line[-1])
    assert verdicts == {True, False}


def test_a_map_snapshot_says_whether_the_kernels_planned() -> None:
    """Kernels and numpy round differently: a recording says which one planned, so replay can do the same."""
    from service.server.engine import MapEngine

    world = World(np.array([[5.0, 5.0, 1.0]]), np.array([0.0, 0.0, 10.0, 10.0]), 0.3)
    kernels.disable()
    assert MapEngine("m", world).snapshot().kernels is False
    if kernels.enable():
        assert MapEngine("m", world).snapshot().kernels is True


@pytest.mark.parametrize("scale", SCALES)
def test_dense_polyline_kernel_equals_numpy(scale):
    """``kernels_jit.dense_spline`` against ``spline.dense_polyline``'s numpy construction: same point count,
    same points to rounding relative to the curve's extent, ends exact."""
    rng = np.random.default_rng(11)
    for m in (3, 4, 7, 20):
        pts = rng.normal(size=(m, 2)).cumsum(axis=0) * 10 * scale
        knots = chord_knots(pts)
        got = dense_polyline(pts, knots, 0.3 * scale)
        kernels.disable()
        try:
            want = dense_polyline(pts, knots, 0.3 * scale)
        finally:
            kernels.enable()
        assert got.shape == want.shape
        assert np.abs(got - want).max() <= 1e-9 * np.ptp(pts, axis=0).max()
        np.testing.assert_array_equal(got[[0, -1]], pts[[0, -1]])


@pytest.mark.parametrize("scale", SCALES)
def test_spline_basis_kernel_equals_numpy(scale):
    """``kernels_jit.spline_basis`` against ``SplineBasis.create``'s numpy construction (itself tested against
    scipy's CubicSpline): the same samples, weights and pieces, coefficients and slopes to rounding."""
    rng = np.random.default_rng(12)
    for m in (3, 4, 5, 12, 30):
        pts = rng.normal(size=(m, 2)).cumsum(axis=0) * scale
        knots = chord_knots(pts)
        per = rng.integers(4, 15, size=m - 1)
        got = SplineBasis.create(knots, per)
        kernels.disable()
        try:
            want = SplineBasis.create(knots, per)
        finally:
            kernels.enable()
        np.testing.assert_array_equal(got.piece, want.piece)
        for name in ("t", "weights", "coef", "slopes", "b0", "b1", "b2"):
            a, b = getattr(got, name), getattr(want, name)
            assert a.shape == b.shape, name
            assert np.abs(a - b).max() <= 1e-10 * np.abs(b).max(), (m, name)


def test_every_compiled_kernel_releases_the_gil():
    """Planning threads of one daemon run on several cores only if the compiled code releases the GIL: every
    kernel is compiled ``nogil`` (and none calls back into Python)."""
    from numba.core.registry import CPUDispatcher

    jit = kernels.active()
    compiled = {name: f for name, f in vars(jit).items() if isinstance(f, CPUDispatcher)}
    assert {"cost_kernel", "spline_lbfgs", "lbfgs_tell", "spline_basis", "dense_spline"} <= set(compiled)
    assert [name for name, f in compiled.items() if not f.targetoptions.get("nogil")] == []


@pytest.mark.parametrize("m", [128, 301, 700])
def test_banded_slope_map_equals_scipys_cubic_spline(m):
    """From ``BANDED_FROM`` knots the slopes' map is the tridiagonal solve cut to its band: the knot slopes it
    gives equal scipy's not-a-knot CubicSpline (an independent oracle) to rounding, on knots whose spacing
    varies twentyfold, and the band holds every non-zero entry."""
    from scipy.interpolate import CubicSpline

    from planner_core.optimisation.spline import BANDED_FROM, slope_matrix

    assert m >= BANDED_FROM
    rng = np.random.default_rng(m)
    x = np.concatenate([[0.0], np.cumsum(rng.uniform(0.05, 1.0, m - 1))])
    x /= x[-1]
    y = rng.normal(0.0, 1e3, (m, 2))
    d = slope_matrix(x)
    want = CubicSpline(x, y, bc_type="not-a-knot")(x, 1)
    np.testing.assert_allclose(d @ y, want, rtol=0, atol=1e-9 * np.abs(want).max())
    assert np.count_nonzero(d) < 0.5 * m * m  # cut to a band, not dense
    basis = SplineBasis.create(x, 4)
    lo, hi = basis.band[:, 0], basis.band[:, 1]
    cols = np.arange(m)
    outside = (cols[None, :] < lo[:, None]) | (cols[None, :] >= hi[:, None])
    assert not basis.slopes[outside].any()


@pytest.mark.parametrize("scale", SCALES)
def test_cost_kernel_equals_numpy_reference_on_a_long_route(scale):
    """A spline of 200 via points (a long route's dense retry): the banded slope products give the numpy
    reference's F, barrier and gradient (which multiply by the whole matrix) to rounding."""
    world = _forest(scale, 11)
    basis, pts, start, goal = _spline(world, 11, 200)
    assert basis.band[:, 1].max() - basis.band[:, 0].min() == len(pts)  # the band is per row, not the whole
    assert (basis.band[:, 1] - basis.band[:, 0]).max() < len(pts)
    cost = CostFunction(world, start, goal, (5.0, 0.1, 0.1, 1.0), 3.0 * scale)
    ref, g_ref = cost._evaluate_numpy(basis, pts, True)
    got, g_got = cost._evaluate_kernel(basis, pts, True)
    for name in ("T", "R", "L", "A", "total", "barrier", "length"):
        assert getattr(got, name) == pytest.approx(getattr(ref, name), rel=1e-9, abs=0), name
    np.testing.assert_allclose(g_got, g_ref, rtol=0, atol=1e-9 * np.abs(g_ref).max())


@pytest.mark.parametrize(("alpha", "safety"), [(None, "at-least"), (3.0, "paper")])
def test_cost_eval_in_a_reused_workspace_equals_a_fresh_evaluation(alpha, safety):
    """The optimiser keeps one workspace for hundreds of evaluations (``spline_lbfgs``): filled with NaN, then
    reused across knot values and the gradient flag, it gives ``cost_kernel``'s own-workspace answer bit
    for bit (a cell read before it is written would carry the NaN or an earlier evaluation's value)."""
    jit = kernels.active()
    world = _forest(1.0, 5)
    basis, pts, start, goal = _spline(world, 5, 6)
    cost = CostFunction(world, start, goal, (5.0, 0.1, 0.1, 1.0), alpha, safety)
    head, tail = cost.kernel_arguments(basis)
    workspace = jit.cost_workspace(len(basis.piece), len(pts), tail[4].shape[1])  # tail[4]: the candidate table
    layout = jit.cost_layout(head[0], head[1], len(pts))  # (head: piece, coef)
    for a in workspace:
        a.fill(np.nan)
    rng = np.random.default_rng(5)
    barriers = 0
    for trial in range(12):
        y = pts.copy()
        y[1:-1] += rng.normal(0, 0.02 * trial, y[1:-1].shape) * world.extent
        for gradient in (True, False):
            out_ref, grad_ref = np.empty(8), np.zeros_like(y)
            jit.cost_kernel(*head, y, *tail, gradient, out_ref, grad_ref)
            out, grad = np.empty(8), np.zeros_like(y)
            jit.cost_eval(*head, y, *tail, gradient, out, grad, *workspace, *layout)
            assert out.tobytes() == out_ref.tobytes()
            assert grad.tobytes() == grad_ref.tobytes()
        barriers += out_ref[kernels.BARRIER_] > 0
    assert barriers > 0  # the barrier's gradient (nearest surface and wall directions) was exercised


def test_fast_exp_is_the_c_library_exp_bit_for_bit() -> None:
    """The cost kernel's vectorised ``exp`` (``kernels_jit.fast_exp``) against ``np.exp`` (the C library's): on
    glibc with fused multiply-add (the variant ``fast_exp`` follows) the same bits on random arguments over the
    kernel's range and beyond, on multiples of ln2 / 128 and their neighbours (where its table index changes) and
    at the small end; elsewhere within one unit in the last place. The scalar reference loop is compiled too,
    so both call the same ``exp``."""
    import platform

    from numba import njit

    jit = kernels.active()

    @njit
    def fast(z, out, tab):  # noqa: ANN001, ANN202
        for i in range(len(z)):
            out[i] = jit.fast_exp(z[i], tab)

    @njit
    def library(z, out):  # noqa: ANN001, ANN202
        for i in range(len(z)):
            out[i] = np.exp(z[i])

    rng = np.random.default_rng(11)
    grid = np.arange(-60000, 60000) / 128.0 * np.log(2.0)
    grid = grid[(np.abs(grid) >= 2.0 ** -54) & (np.abs(grid) < jit.EXP_FAST_BELOW)]
    z = np.concatenate([rng.uniform(-8, 37, 400_000), rng.uniform(-511.9, 511.9, 400_000),
                        rng.uniform(-1e-3, 1e-3, 100_000), grid, np.nextafter(grid, np.inf),
                        np.nextafter(grid, -np.inf),
                        [2.0 ** -54, -(2.0 ** -54), 1e-10, -1e-10, 511.99, -511.99, 37.0, -8.0]])
    a, b = np.empty_like(z), np.empty_like(z)
    fast(z, a, jit.EXP_TABLE)
    library(z, b)
    ulps = np.abs(a.view(np.int64) - b.view(np.int64))
    assert ulps.max() <= 1
    if jit.EXP_FMA and platform.libc_ver()[0] == "glibc":
        assert ulps.max() == 0
