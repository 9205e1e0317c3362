"""The warm plan's fused steps (an iteration's basis inputs, its dense polyline and check, the kept kernel
arguments, the compiled polyline length, the BLAS thread context) against the separate steps they replace, the
numpy references with the kernels off, and brute force; and whole plans through them against plans through the
separate steps, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from planner_core import kernels
from planner_core.optimisation import optimizer, spline
from planner_core.optimisation.cost import CostFunction
from planner_core.planner import _length, _one_blas_thread, plan
from planner_core.roadmap import homotopy
from planner_core.roadmap.voronoi import build_graph
from planner_core.world.geometry import polyline_length
from planner_core.world.obstacles import World
from planner_core.world.safety import check_path
from schemas import PlannerParams
from service.bench.worlds import forest, free_points

pytestmark = pytest.mark.usefixtures("kernels_on")

BASIS_FIELDS = ("knots", "t", "weights", "piece", "coef", "slopes")


def _random_points(rng: np.random.Generator, m: int, scale: float) -> np.ndarray:
    """A wandering polyline of ``m`` points at ``scale``, some steps tiny (uneven knots)."""
    steps = rng.normal(size=(m, 2)) * rng.choice([1.0, 1.0, 1e-3], size=(m, 1))
    return np.cumsum(steps, axis=0) * scale


def test_iteration_basis_is_the_separate_steps() -> None:
    """``iteration_basis`` gives the knots, samples, basis (and its band) and mean spacing of the separate
    compiled steps bit for bit, and the numpy references' (kernels off) to rounding: 3 to 140 points (the banded
    slopes' map from 128 knots), scales 1e-3 to 1e5."""
    rng = np.random.default_rng(5)
    cases = []
    for m in [3, 4, 5, 7, 12, 30, 60, 129, 140]:
        for _ in range(6):
            scale = 10 ** rng.uniform(-3, 5)
            cases.append((_random_points(rng, m, scale), scale * rng.uniform(0.05, 2.0)))
    fused = [spline.iteration_basis(p, h) for p, h in cases]
    for (points, h), (knots, per, basis, mean) in zip(cases, fused, strict=True):
        want_knots = spline.chord_knots(points)
        want_per = spline.samples_per_piece(points, h)
        want = spline.SplineBasis.create(want_knots, want_per)
        assert np.array_equal(knots, want_knots) and np.array_equal(per, want_per)
        for name in BASIS_FIELDS:
            assert np.array_equal(getattr(basis, name), getattr(want, name)), name
        assert np.array_equal(basis.band, spline.SplineBasis.band.func(want))
        assert mean == spline.mean_step(points)
    kernels.disable()
    try:
        for (points, h), (knots, per, basis, mean) in zip(cases, fused, strict=True):
            assert spline.iteration_basis(points, h) is None  # kernels off: the caller's separate steps
            ref_knots = spline.chord_knots(points)
            ref = spline.SplineBasis.create(ref_knots, spline.samples_per_piece(points, h))
            assert np.array_equal(per, np.bincount(ref.piece[:-1], minlength=len(points) - 1))
            np.testing.assert_allclose(knots, ref_knots, rtol=1e-13, atol=1e-15)
            for name in BASIS_FIELDS[1:]:
                a, b = getattr(basis, name), getattr(ref, name)
                np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * np.abs(b).max())
            assert mean == pytest.approx(spline.mean_step(points), rel=1e-13)
    finally:
        kernels.enable()


def test_row_band_is_the_numpy_band() -> None:
    """The compiled band of a slopes' map equals ``SplineBasis.band``'s numpy, and a brute-force scan of every
    row, on matrices with zero rows, zero ends, isolated entries and NaN."""
    rng = np.random.default_rng(9)
    jit = spline._compiled()
    for _ in range(200):
        m, n = rng.integers(1, 12), rng.integers(1, 12)
        a = rng.normal(size=(m, n)) * (rng.random((m, n)) < rng.uniform(0.05, 1.0))
        if rng.random() < 0.2:
            a[rng.integers(m), rng.integers(n)] = np.nan
        basis = spline.SplineBasis(np.zeros(n), np.zeros(1), np.zeros(1), np.zeros(1, np.int64), np.zeros((1, 12)), a)
        got = jit.row_band(a)
        assert np.array_equal(got, spline.SplineBasis.band.func(basis))
        for i in range(m):
            nz = np.flatnonzero(a[i] != 0)
            assert tuple(got[i]) == ((nz[0], nz[-1] + 1) if len(nz) else (0, 0))


SCENE = forest(150, 60.0, seed=4)
WORLD = World.from_scenario(SCENE)
GRAPH = build_graph(WORLD)


def _route_points(seed: int, count: int) -> list[np.ndarray]:
    """Knot values near routes of the graph: the line-of-sight via points, jittered so that some splines
    collide or leave the bounds."""
    rng = np.random.default_rng(seed)
    pts = GRAPH.vertices[GRAPH.used_vertices()]
    out = []
    while len(out) < count:
        s, g = pts[rng.integers(len(pts), size=2)]
        for r in homotopy.distinct_routes(GRAPH, s, g, 2):
            via = r.route.points[1:-1]
            if len(via) == 0:
                continue
            jitter = rng.choice([0.0, 0.5, 2.0]) * WORLD.robot_radius
            knots = np.concatenate([s[None], via + rng.normal(size=via.shape) * jitter, g[None]])
            out.append(knots)
    return out


def test_iteration_path_is_the_dense_polyline_and_its_check() -> None:
    """``_iteration_path`` (one compiled call) gives ``dense_polyline`` bit for bit and ``_check_iteration``'s
    verdict, and that verdict is the kernels-off ``check_path``'s (KD-trees), on splines through jittered
    route points; valid and invalid ones both occur."""
    cases = _route_points(3, 24)
    rr = WORLD.robot_radius
    scale = WORLD.extent
    got = []
    for points in cases:
        knots, basis, _ = optimizer._iteration_basis(points, rr, None)
        path, check = optimizer._iteration_path(WORLD, points, knots, basis, points[0], points[-1])
        want_path = spline.dense_polyline(points, knots, rr, slope_map=basis.slopes)
        assert np.array_equal(path, want_path)
        want = optimizer._check_iteration(WORLD, want_path, points[0], points[-1])
        assert (check.valid, check.reason) == (want.valid, want.reason)
        assert check.min_clearance == want.min_clearance
        got.append((path, check))
    kernels.disable()
    try:
        for points, (path, check) in zip(cases, got, strict=True):
            ref = check_path(WORLD, path, points[0], points[-1])
            assert (check.valid, check.reason) == (ref.valid, ref.reason)
            assert check.min_clearance == pytest.approx(ref.min_clearance, rel=1e-12, abs=1e-12 * scale)
    finally:
        kernels.enable()
    assert any(c.valid for _, c in got) and any(not c.valid for _, c in got)


def test_iteration_path_fails_on_non_finite_knots_as_the_separate_steps() -> None:
    """A knot value that is not finite: the fused call raises the error the separate steps raise (the compiled
    dense polyline cannot size itself), rather than passing non-finite coordinates to the grid pass."""
    points = _route_points(4, 1)[0].copy()
    points[1, 0] = np.nan
    rr = WORLD.robot_radius
    knots = np.linspace(0.0, 1.0, len(points))
    basis = spline.SplineBasis.create(knots, 6)
    with pytest.raises(ValueError) as fused:
        optimizer._iteration_path(WORLD, points, knots, basis, points[0], points[-1])
    with pytest.raises(ValueError) as apart:
        spline.dense_polyline(points, knots, rr, slope_map=basis.slopes)
    assert str(fused.value) == str(apart.value)


def test_first_basis_is_handed_on_only_for_its_own_points() -> None:
    """A basis from ``iteration_basis`` is taken for the same points and spacing with its knots and mean spacing,
    not for other points or another spacing (then the iteration's own basis, equal to a fresh one)."""
    points = _route_points(5, 1)[0]
    rr = WORLD.robot_radius
    knots, _, first, mean = spline.iteration_basis(points, rr)
    k2, b2, m2 = optimizer._iteration_basis(points.copy(), rr, first)
    assert b2 is first and k2 is knots and m2 == mean
    moved = points.copy()
    moved[1] += 0.1 * rr
    for pts, h in ((moved, rr), (points, 0.5 * rr)):
        k3, b3, m3 = optimizer._iteration_basis(pts, h, first)
        fk, _, fresh, fm = spline.iteration_basis(pts, h)
        assert b3 is not first and np.array_equal(k3, fk) and m3 == fm
        for name in BASIS_FIELDS:
            assert np.array_equal(getattr(b3, name), getattr(fresh, name))


def test_kernel_arguments_are_kept_per_cost_function() -> None:
    """A basis keeps the kernel arguments of the cost function that asked: the same cost gets the same tuples,
    another cost (other weights, other world) its own, equal to a fresh layout."""
    points = _route_points(6, 1)[0]
    s, g = points[0], points[-1]
    basis = spline.iteration_basis(points, WORLD.robot_radius)[2]
    a = CostFunction(WORLD, s, g, (5.0, 0.1, 0.1, 1.0), 1.0)
    b = CostFunction(WORLD, s, g, (1.0, 0.2, 0.3, 0.5), 2.0)
    first = a.kernel_arguments(basis)
    assert a.kernel_arguments(basis) is first
    other = b.kernel_arguments(basis)
    assert other is not first
    assert first[1][13:18] == (5.0, 0.1, 0.1, 1.0, 1.0) and other[1][13:18] == (1.0, 0.2, 0.3, 0.5, 2.0)
    fresh = spline.SplineBasis(*(getattr(basis, n) for n in BASIS_FIELDS))
    for got, want in ((first, a.kernel_arguments(fresh)), (other, b.kernel_arguments(fresh))):
        for x, y in zip((*got[0], *got[1]), (*want[0], *want[1]), strict=True):
            assert np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y


def test_world_side_is_laid_out_anew_for_an_edited_world() -> None:
    """The cost kernel's world arguments are kept per world snapshot: an edited world (a circle moved) gets those
    of a world built from scratch with its circles, and the first world keeps its own."""
    s, g = np.array([2.0, 2.0]), np.array([58.0, 58.0])
    cost = CostFunction(WORLD, s, g, (5.0, 0.1, 0.1, 1.0))
    before = cost._kernel_args
    circles = WORLD.circles.copy()
    circles[3, :2] += 7.0 * WORLD.robot_radius
    edited = WORLD.edited(circles, WORLD.ids, [3])
    scratch = World(circles, WORLD.bounds, WORLD.robot_radius, WORLD.ids)
    for w in (edited, scratch):
        args = CostFunction(w, s, g, (5.0, 0.1, 0.1, 1.0))._kernel_args
        want = CostFunction(scratch, s, g, (5.0, 0.1, 0.1, 1.0))._kernel_args
        for x, y in zip(args, want, strict=True):
            assert np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y
    assert CostFunction(WORLD, s, g, (5.0, 0.1, 0.1, 1.0))._kernel_args is before
    assert not np.array_equal(before[5], CostFunction(edited, s, g, (5.0, 0.1, 0.1, 1.0))._kernel_args[5])


def test_compiled_polyline_length_is_numpys() -> None:
    """The planner's compiled length is ``polyline_length``'s number bit for bit (numpy's pairwise sum) for 2 to
    700 points at scales 1e-3 to 1e5, and close to a plain sum of math.hypot steps (a second method)."""
    import math

    rng = np.random.default_rng(8)
    for m in [2, 3, 7, 8, 9, 16, 100, 127, 128, 129, 130, 257, 700]:
        path = _random_points(rng, m, 10 ** rng.uniform(-3, 5))
        got = _length(path)
        assert got == polyline_length(path)
        plain = sum(math.hypot(*(b - a)) for a, b in zip(path[:-1], path[1:], strict=True))
        assert got == pytest.approx(plain, rel=1e-12)


def test_one_blas_thread_sets_and_restores_each_library() -> None:
    """Inside the context every BLAS library threadpoolctl finds runs one thread; after it, each is back at its
    count before (also after an error inside)."""
    from threadpoolctl import threadpool_info

    def counts() -> list[int]:
        return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]

    before = counts()
    with _one_blas_thread():
        assert all(c == 1 for c in counts())
    assert counts() == before
    with pytest.raises(RuntimeError), _one_blas_thread():
        raise RuntimeError("inside")
    assert counts() == before


@pytest.mark.parametrize("k", [1, 3])
def test_plans_through_the_fused_steps_equal_the_separate_steps(monkeypatch: pytest.MonkeyPatch, k: int) -> None:
    """Whole warm plans (every candidate's path, via points, costs, counts) are the same bit for bit whether the
    optimiser loop runs the fused compiled steps or the separate ones they replace."""
    scenario = forest(120, 50.0, seed=11)
    world = World.from_scenario(scenario)
    graph = build_graph(world)
    params = PlannerParams(method="smart", optimizer="gradient", homotopies=k)
    ends = [(np.array(scenario.start), np.array(scenario.goal)), tuple(free_points(scenario, 2, seed=2))]
    fused = [plan(world, s, g, params, graph=graph) for s, g in ends]
    monkeypatch.setattr(optimizer, "iteration_basis", lambda *a: None)

    def separate(world, points, knots, basis, start, goal):  # noqa: ANN001, ANN202
        path = spline.dense_polyline(points, knots, world.robot_radius, slope_map=basis.slopes)
        return path, optimizer._check_iteration(world, path, start, goal)

    monkeypatch.setattr(optimizer, "_iteration_path", separate)
    monkeypatch.setattr("planner_core.planner._length", polyline_length)
    apart = [plan(world, s, g, params, graph=graph) for s, g in ends]
    for a, b in zip(fused, apart, strict=True):
        assert a.status == b.status and a.ok and a.chosen == b.chosen and a.homotopy == b.homotopy
        assert np.array_equal(a.path, b.path) and a.length == b.length and a.cost == b.cost
        assert len(a.candidates) == len(b.candidates)
        for x, y in zip(a.candidates, b.candidates, strict=True):
            assert np.array_equal(x.path, y.path) and np.array_equal(x.via_points, y.via_points)
            assert (x.cost, x.length, x.min_clearance, x.iterations, x.evaluations) == \
                (y.cost, y.length, y.min_clearance, y.iterations, y.evaluations)


def test_route_search_workspace_leaves_no_trace() -> None:
    """The compiled A* on the per-thread workspace: a query after queries on a larger and a smaller graph (the
    buffers grown, then used in part, full of their values) gives the trees of the same query run first, and of
    the search with its own fresh arrays (``search_tree``), bit for bit."""
    from planner_core.roadmap import compiled

    jit = compiled.routes()
    big = build_graph(World.from_scenario(forest(400, 140.0, seed=3)))
    queries = [(GRAPH, np.array([2.0, 2.0]), np.array([58.0, 58.0])), (big, np.array([2.0, 2.0]),
               np.array([138.0, 138.0])), (GRAPH, np.array([2.0, 2.0]), np.array([58.0, 58.0]))]
    got = []
    for graph, s, g in queries:
        for stretch, best_only in ((1.0, True), (1.05, False), (3.0, False)):
            got.append(graph.shortest_paths(s, g, stretch=stretch, best_only=best_only))
    first, last = got[:3], got[-3:]
    for a, b in zip(first, last, strict=True):
        for name in ("dist_s", "pred_s", "dist_g", "pred_g", "settled"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
        assert a.length == b.length and a.goal_entry == b.goal_entry
    # the same search with the kernel's own fresh arrays
    g = queries[0][2]
    search = first[1]
    (s_idx, s_d, _), _ = search.joins
    idx, w = GRAPH.adjacency()
    n = search.n
    dist, pred, settled = np.empty(n + 2), np.empty(n + 2, dtype=np.int64), np.empty(n, dtype=np.int64)
    g_idx, g_d, _ = search.joins[1]
    f = kernels.arg
    count, _ = jit.search_tree(idx, w, n, n, f(s_idx, np.int64), f(s_d), f(g_idx, np.int64), f(g_d),
                               f(GRAPH.vertices), float(g[0]), float(g[1]), True, np.zeros(0), 1.05, np.inf, dist,
                               pred, settled)
    assert count > 0 and np.array_equal(dist, search.dist_s) and np.array_equal(pred, search.pred_s)


def test_join_first_batch_in_one_call_is_the_separate_steps(monkeypatch: pytest.MonkeyPatch) -> None:
    """A join's first batch decided in one compiled call (``_visible_jit``), and its nearest vertices and their
    segments' clearances from one call (``_nearest_sight``), give the visible vertices and distances of the
    separate steps (``nearest_first`` then ``segment_clearance``) bit for bit, from free points all over two
    forests (some with no vertex in sight among the first few)."""
    from planner_core.roadmap.voronoi import VoronoiGraph

    cases = []
    for scene in (SCENE, forest(400, 140.0, seed=3)):
        graph = GRAPH if scene is SCENE else build_graph(World.from_scenario(scene))
        graph.world.neighbor_grid(4 * graph.world.robot_radius)  # built, as a warm world's is
        cases += [(graph, p) for p in free_points(scene, 60, seed=5)]
    fused = [graph.visible_vertices(p) for graph, p in cases]  # the whole first batch in one call where it decides
    assert sum(VoronoiGraph._visible_jit(g, *g._used(), p, 16) is not None for g, p in cases) > 100
    from planner_core.roadmap import voronoi

    monkeypatch.setattr(voronoi, "_NEAR_FROM", 200)  # and among the vertices near the point (``_used_near``)
    fused_near = [graph.visible_vertices(p) for graph, p in cases]
    assert sum(g._used_near(p, 16) is not None for g, p in cases) > 100
    monkeypatch.setattr(voronoi, "_NEAR_FROM", 1 << 62)
    monkeypatch.setattr(VoronoiGraph, "_visible_jit", lambda *a: None)
    first = [graph.visible_vertices(p) for graph, p in cases]  # its nearest vertices and clearances in one call
    assert sum(VoronoiGraph._nearest_sight(g, *g._used()[1:], p, 16)[0] is not None for g, p in cases) > 100
    monkeypatch.setattr(VoronoiGraph, "_nearest_sight", lambda *a: (None, None))
    for (graph, p), (idx, d), (idx1, d1), (idx2, d2) in zip(cases, fused, first, fused_near, strict=True):
        want_idx, want_d = graph.visible_vertices(p)
        assert np.array_equal(idx, want_idx) and np.array_equal(d, want_d)
        assert np.array_equal(idx1, want_idx) and np.array_equal(d1, want_d)
        assert np.array_equal(idx2, want_idx) and np.array_equal(d2, want_d)
    assert all(len(i) for i, _ in fused)


def test_routes_with_the_ends_clearance_given_are_the_routes_measured() -> None:
    """``distinct_routes`` handed the endpoints' clearance (the planner's endpoint check) gives the routes, classes
    and route clearances it gives measuring them itself, and those ends are the exact clearance (KD-tree, kernels
    off) to rounding: straight routes and routes through the graph."""
    from planner_core.roadmap import compiled

    pts = free_points(SCENE, 30, seed=9)
    pairs = [(pts[i], pts[i + 1]) for i in range(0, 30, 2)] + [(pts[0], pts[0] + 0.5 * WORLD.robot_radius)]
    seen_straight = 0
    for s, g in pairs:
        ends = compiled.point_clearance(WORLD, np.stack([s, g]))
        for k in (1, 3):
            given = homotopy.distinct_routes(GRAPH, s, g, k, ends_clearance=ends)
            measured = homotopy.distinct_routes(GRAPH, s, g, k)
            assert [r.homotopy for r in given] == [r.homotopy for r in measured]
            for a, b in zip(given, measured, strict=True):
                assert np.array_equal(a.route.points, b.route.points)
                assert np.array_equal(a.route.clearance, b.route.clearance)
            seen_straight += given[0].homotopy == ()
    assert seen_straight
    kernels.disable()
    try:
        exact = [WORLD.clearance(np.stack([s, g])) for s, g in pairs]
    finally:
        kernels.enable()
    for (s, g), want in zip(pairs, exact, strict=True):
        got = homotopy.distinct_routes(GRAPH, s, g, 1, ends_clearance=compiled.point_clearance(WORLD, np.stack([s, g])))
        assert got[0].route.clearance[[0, -1]] == pytest.approx(want, rel=1e-12, abs=1e-12 * WORLD.extent)


def test_route_classes_from_the_route_search_are_the_routes_classes() -> None:
    """The classes ``distinct_routes`` hands out (counted by ``select_routes`` for the routes it keeps, and for a
    single class only when asked) are ``homotopy_class`` of the routes' polylines, and the numpy reference's
    winding count (``_loop_winding_numpy``) of them, from free point pairs all over a forest, K = 1 to 5."""
    refs = homotopy.References.of(WORLD)
    pts = free_points(SCENE, 24, seed=13)
    many = 0
    for s, g in zip(pts[::2], pts[1::2], strict=True):
        for k in (1, 2, 3, 5):
            routes = homotopy.distinct_routes(GRAPH, s, g, k)
            many += len(routes) >= 3
            for r in routes:
                loop = np.concatenate([r.route.points, r.route.points[:1]])
                want = homotopy._class_of(homotopy._loop_winding_numpy(loop, refs.points), refs)
                assert r.homotopy == want == homotopy.homotopy_class(r.route.points, refs)
            if k == 1:
                assert type(routes[0]) is homotopy._LazyClassRoute or routes[0].homotopy == homotopy.STRAIGHT
    assert many >= 6  # routes kept by the compiled loop, not only the shortest


def test_relabelled_iteration_records_keep_every_field() -> None:
    """The planner's observer relabels each iteration record with its candidate by naming every field: the same
    record as ``dataclasses.replace`` (a field added to ``IterationRecord`` and not passed on fails here)."""
    import dataclasses

    from planner_core.planner import _observe_as

    seen: list[optimizer.IterationRecord] = []
    record = optimizer.IterationRecord(3, np.ones((2, 2)), np.zeros((4, 2)), None, 17, 0.25, True, 0.5)
    _observe_as(4, seen.append, None)(record)
    want = dataclasses.replace(record, candidate=4)
    assert [getattr(seen[0], f.name) is getattr(want, f.name) or getattr(seen[0], f.name) == getattr(want, f.name)
            for f in dataclasses.fields(want)] == [True] * len(dataclasses.fields(want))


def test_straight_segment_test_stopping_at_the_first_close_circle_is_the_full_pass() -> None:
    """``compiled.segment_free`` (the grid pass stopped at the first circle closer than ``need``) decides as
    ``compiled.segment_clearance(...) >= need`` and, away from ties, as the exact clearance (KD-tree and every
    circle): segments short and across the forest, leaving the bounds, ``need`` below and above the grid's margin;
    each of the pass's answers (closer, clear, cannot tell) occurs."""
    from planner_core.roadmap import compiled, kernels_routes

    rng = np.random.default_rng(17)
    rr = WORLD.robot_radius
    lo, hi = WORLD.bounds[:2], WORLD.bounds[2:]
    a = rng.uniform(lo - 2.0, hi + 2.0, (400, 2))
    step = rng.normal(size=(400, 2)) * rng.choice([0.5 * rr, 3 * rr, 20 * rr, 200 * rr], size=(400, 1))
    b = a + step
    exact = WORLD.segment_clearance(a, b)
    g = WORLD.neighbor_grid(4 * rr)
    from planner_core.world.safety import _grid_arguments

    answers = set()
    for need in (0.5 * rr, rr, 2 * rr, 4 * rr, 6 * rr):
        for i in range(len(a)):
            got = compiled.segment_free(WORLD, a[i], b[i], need)
            assert got == (compiled.segment_clearance(WORLD, a[i][None], b[i][None], need)[0] >= need)
            if abs(exact[i] - need) > 1e-9 * WORLD.extent:
                assert got == (exact[i] >= need)
            answers.add(int(kernels_routes.segment_below(*a[i], *b[i], need, *_grid_arguments(g))))
    assert answers == {-1, 0, 1}
