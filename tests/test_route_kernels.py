"""The warm query's compiled route search (``roadmap.kernels_routes``) against independent references: scipy's
Dijkstra on the assembled matrix and networkx's shortest paths for the trees, the numpy ranking for the edges,
the Python loop of ``distinct_routes`` (kernels off) for the routes, the existing winding kernel and the numpy
winding for the banded count; and the spline's compiled slope system against its numpy construction."""

from __future__ import annotations

from pathlib import Path

import networkx as nx
import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from planner_core import kernels
from planner_core.optimisation import spline
from planner_core.roadmap import compiled, homotopy
from planner_core.roadmap.voronoi import build_graph
from planner_core.world.obstacles import World
from schemas import load_scenario
from service.bench.worlds import forest, suite

pytestmark = pytest.mark.usefixtures("kernels_on")


SCENARIOS = sorted((Path(__file__).resolve().parents[2] / "shared" / "scenarios").glob("*.json"))


def _worlds() -> list[tuple[str, World]]:
    out = [(p.stem, World.from_scenario(load_scenario(p))) for p in SCENARIOS]
    for scene in suite(4, seed=23):
        out.append((scene["name"], World(np.asarray(scene["circles"], float).reshape(-1, 3),
                                         np.asarray(scene["bounds"], float), scene["robot_radius"])))
    out.append(("forest_300", World.from_scenario(forest(300, 120.0, seed=7))))
    return out


WORLDS = _worlds()


def _queries(graph, count: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:  # noqa: ANN001
    pts = graph.vertices[graph.used_vertices()]
    rng = np.random.default_rng(seed)
    far = (pts[np.argmin(pts.sum(axis=1))], pts[np.argmax(pts.sum(axis=1))])
    return [far, *(tuple(pts[rng.integers(len(pts), size=2)]) for _ in range(count))]


def _joined(graph, s: np.ndarray, g: np.ndarray):  # noqa: ANN001, ANN202
    s_idx, s_d, _ = graph.join(s)
    g_idx, g_d, _ = graph.join(g)
    return s_idx, s_d, g_idx, g_d


@pytest.mark.parametrize(("name", "world"), WORLDS, ids=[n for n, _ in WORLDS])
def test_unbounded_trees_equal_scipy_dijkstra(name: str, world: World) -> None:
    """Both trees over the whole graph: the same reached vertices, distances bit for bit, the same predecessors
    (a route walks them) as scipy's Dijkstra on the matrix the graph assembled before."""
    graph = build_graph(world)
    if len(graph.used_vertices()) < 2:
        pytest.skip("no graph")
    for s, g in _queries(graph, 3, 1):
        s_idx, s_d, g_idx, g_d = _joined(graph, s, g)
        if len(s_idx) == 0 or len(g_idx) == 0:
            continue
        n = len(graph._keep.view)
        want_d, want_p = dijkstra(graph._augmented([(s_idx, s_d), (g_idx, g_d)]), directed=True, indices=[n, n + 1],
                                  return_predecessors=True)
        dist, pred, settled = graph._trees_jit(compiled.routes(), s, g, (s_idx, s_d), (g_idx, g_d), None)
        assert np.array_equal(dist, want_d)
        reached = np.isfinite(want_d)
        assert np.array_equal(pred[reached], want_p[reached])
        assert (pred[~reached] < 0).all()
        assert sorted(settled.tolist()) == np.flatnonzero(reached[1][:n]).tolist()  # the goal's tree


@pytest.mark.parametrize(("name", "world"), WORLDS[::2], ids=[n for n, _ in WORLDS[::2]])
@pytest.mark.parametrize("stretch", [1.0, 1.05, 3.0])
def test_bounded_trees_are_exact_where_routes_up_to_the_stretch_pass(name: str, world: World, stretch: float) -> None:
    """The A* trees cut at ``stretch``: every vertex v with d_s(v) + d_g(v) <= stretch * L (L the shortest route,
    d from networkx on the graph's edges) is reached in both trees with networkx's distances (to rounding) and
    scipy's bit for bit, and the goal's tree searches far fewer vertices than the whole graph on the forests."""
    graph = build_graph(world)
    if len(graph.used_vertices()) < 2:
        pytest.skip("no graph")
    idx, w = graph.adjacency()
    n = len(graph._keep.view)
    g_nx = nx.DiGraph()  # the graph's edges both ways; the start and the goal only lead into it
    for v, u, wt in zip(np.repeat(np.arange(n), 3).tolist(), idx.tolist(), w.tolist(), strict=True):
        if u != v:
            g_nx.add_edge(v, u, weight=wt)
            g_nx.add_edge(u, v, weight=wt)
    for s, g in _queries(graph, 2, 2):
        s_idx, s_d, g_idx, g_d = _joined(graph, s, g)
        if len(s_idx) == 0 or len(g_idx) == 0:
            continue
        h = g_nx.copy()
        h.add_weighted_edges_from([("s", int(v), float(d)) for v, d in zip(s_idx, s_d, strict=True)])
        h.add_weighted_edges_from([("g", int(v), float(d)) for v, d in zip(g_idx, g_d, strict=True)])
        ds, dg = nx.single_source_dijkstra_path_length(h, "s"), nx.single_source_dijkstra_path_length(h, "g")
        if "g" not in ds:
            continue
        big = ds["g"]
        want_d = dijkstra(graph._augmented([(s_idx, s_d), (g_idx, g_d)]), directed=True, indices=[n, n + 1])
        dist, _, settled = graph._trees_jit(compiled.routes(), s, g, (s_idx, s_d), (g_idx, g_d), stretch)
        length = float(np.min(dist[0][g_idx] + g_d))
        assert length == pytest.approx(big, rel=1e-12)
        inside = [v for v in range(n) if v in ds and v in dg and ds[v] + dg[v] <= stretch * big * (1 + 1e-12)]
        assert inside
        for tree, ref in ((0, ds), (1, dg)):
            got = dist[tree][inside]
            assert np.allclose(got, [ref[v] for v in inside], rtol=1e-12, atol=0)
            assert np.array_equal(got, want_d[tree][inside])
        if name.startswith("forest") and stretch < 3:
            assert len(settled) < 0.5 * np.isfinite(want_d[1][:n]).sum()


@pytest.mark.parametrize(("name", "world"), WORLDS, ids=[n for n, _ in WORLDS])
def test_ranked_edges_equal_the_numpy_ranking(name: str, world: World) -> None:
    """``rank_edges`` over the searched vertices' edges is ``_ranked_edges`` over every edge (scipy's trees)."""
    graph = build_graph(world)
    if len(graph.used_vertices()) < 2:
        pytest.skip("no graph")
    jit = compiled.routes()
    for s, g in _queries(graph, 3, 3):
        search = graph.shortest_paths(s, g, stretch=3.0)
        if search is None or not np.isfinite(search.length) or search.settled is None:
            continue
        idx, w = graph.adjacency()
        for limit in (1, 7, 400, -1):
            eu, ev = jit.rank_edges(idx, w, search.settled, search.dist_g, search.dist_s, search.dist_g,
                                    search.length, 3.0, limit)
            want = homotopy._ranked_edges(graph, search, 3.0, None if limit < 0 else limit)
            assert list(zip(eu.tolist(), ev.tolist(), strict=True)) == want


def _routes(graph, s: np.ndarray, g: np.ndarray, k: int) -> list[tuple]:  # noqa: ANN001
    return [(r.homotopy, r.route.points.tobytes(), r.route.clearance.tobytes())
            for r in homotopy.distinct_routes(graph, s, g, k)]


@pytest.mark.parametrize(("name", "world"), WORLDS, ids=[n for n, _ in WORLDS])
def test_distinct_routes_equal_the_python_search(name: str, world: World) -> None:
    """The compiled search (staged stretch, ranking and class loop in compiled calls) gives the same routes, bit
    for bit, as the Python loop over scipy's trees (the kernels off for the route search only), for K = 1..5."""
    graph = build_graph(world)
    if len(graph.used_vertices()) < 2:
        pytest.skip("no graph")
    queries = _queries(graph, 4, 4)
    fast = [_routes(graph, s, g, k) for s, g in queries for k in (1, 2, 3, 5)]
    saved = compiled._routes, compiled.routes
    compiled.routes = lambda: None
    try:
        slow = [_routes(graph, s, g, k) for s, g in queries for k in (1, 2, 3, 5)]
    finally:
        compiled._routes, compiled.routes = saved
    assert fast == slow
    assert any(len(r) > 1 for r in fast) or not name.startswith("forest")


def test_banded_winding_equals_the_kernel_and_numpy() -> None:
    """The banded count against ``loop_winding_kernel`` and ``_loop_winding_numpy``: self-crossing random loops,
    points on loop vertices' rows (half-open bands), at scales 0.01 to 1e5."""
    jit, routes = kernels.active(), compiled.routes()
    rng = np.random.default_rng(8)
    for scale in (0.01, 1.0, 1e5):
        for size in (3, 10, 200):
            loop = rng.normal(size=(size, 2)) * scale
            loop = np.concatenate([loop, loop[:1]])
            pts = np.concatenate([rng.normal(size=(300, 2)) * scale, loop[:5] + [[0.1 * scale, 0.0]]])
            want = np.empty(len(pts), dtype=np.int64)
            jit.loop_winding_kernel(loop, pts, want)
            assert np.array_equal(want, homotopy._loop_winding_numpy(loop, pts))
            order = np.argsort(pts[:, 1], kind="stable").astype(np.int64)
            got = np.empty(len(pts), dtype=np.int64)
            routes.loop_winding_banded(loop, pts, np.ascontiguousarray(pts[order, 1]), order, got)
            assert np.array_equal(got, want)
            assert want.any()


def test_slope_system_equals_the_numpy_construction() -> None:
    """The compiled slopes' system is the numpy one bit for bit (so their solves are too), 3-40 knots, scales
    1e-3 to 1e5, and the slope map still equals ``np.linalg.solve`` of the reference system."""
    jit = spline._compiled()
    rng = np.random.default_rng(3)
    for m in range(3, 41):
        for _ in range(30):
            x = np.sort(rng.random(m))
            x = (x - x[0]) / (x[-1] - x[0]) * 10 ** rng.uniform(-3, 5)
            a, b = spline._slope_system(x)
            ja, jb = jit.slope_system(x, 2.0)
            assert np.array_equal(a, ja) and np.array_equal(b, jb)
            assert np.array_equal(spline.slope_matrix(x), np.linalg.solve(a, b))


def test_first_basis_is_taken_only_where_it_fits() -> None:
    """The optimiser takes the planner's first basis only when its knots and samples per piece are the first
    iteration's: the same basis as one built anew, and not for other samples."""
    from planner_core.optimisation.optimizer import _made_for

    knots, per = np.array([0.0, 0.2, 0.55, 1.0]), np.array([5, 6, 7])
    basis = spline.SplineBasis.create(knots, per)
    fresh = spline.SplineBasis._create(knots, per)
    for field in ("knots", "t", "weights", "piece", "coef", "slopes"):
        assert np.array_equal(getattr(basis, field), getattr(fresh, field))
    assert _made_for(basis, knots.copy(), per.copy())
    assert not _made_for(basis, knots, np.array([5, 7, 6]))
    assert not _made_for(basis, knots * 0.99, per)
    assert not _made_for(basis, knots[:3] / knots[2], per[:2])


@pytest.mark.parametrize(("name", "world"), WORLDS, ids=[n for n, _ in WORLDS])
def test_sight_walk_keeps_the_vertices_of_the_numpy_walk(name: str, world: World) -> None:
    """The compiled walk, measuring undecided segments against nearby circles, keeps the same vertices as the numpy
    walk (kernels off: ``sight_clearance`` per batch over every circle), on routes of the graph."""
    from planner_core.roadmap import via_points

    graph = build_graph(world)
    if len(graph.used_vertices()) < 2 or world.n_circles == 0:
        pytest.skip("no graph")
    routes_seen = 0
    for s, g in _queries(graph, 3, 6):
        for r in homotopy.distinct_routes(graph, s, g, 3):
            route, clear = r.route.points, r.route.clearance
            if len(route) < 3:
                continue
            routes_seen += 1
            got = compiled.sight_walk(world, route, clear, via_points.SIGHT_MARGIN)
            assert got is not None
            saved = compiled.sight_walk
            compiled.sight_walk = lambda *a: None
            try:
                assert np.array_equal(got, via_points.line_of_sight_via_points(world, route, clear))
            finally:
                compiled.sight_walk = saved
    assert routes_seen or not name.startswith("forest")


@pytest.mark.parametrize(("name", "world"), WORLDS[::3], ids=[n for n, _ in WORLDS[::3]])
def test_compiled_path_check_equals_the_tree_check(name: str, world: World) -> None:
    """``check_path`` and the optimiser's iteration check through the compiled grid pass decide as ``check_path``
    with the kernels off (KD-trees), with the same clearance to rounding, on polylines near the graph's routes,
    jittered so that some collide or leave the bounds."""
    from planner_core.optimisation.optimizer import _check_iteration
    from planner_core.world.safety import check_path

    graph = build_graph(world)
    if len(graph.used_vertices()) < 2:
        pytest.skip("no graph")
    rng = np.random.default_rng(12)
    scale = max(world.extent, world.robot_radius)
    cases = []
    for s, g in _queries(graph, 3, 7):
        for r in homotopy.distinct_routes(graph, s, g, 2):
            for jitter in (0.0, 0.3, 1.5):
                path = r.route.points + rng.normal(size=r.route.points.shape) * jitter * world.robot_radius
                path[0], path[-1] = r.route.points[0], r.route.points[-1]
                cases.append((path, path[0], path[-1]))
    assert cases
    fast = [(check_path(world, *c), _check_iteration(world, *c)) for c in cases]
    kernels.disable()
    try:
        slow = [check_path(world, *c) for c in cases]
    finally:
        kernels.enable()
    for (a, b), want in zip(fast, slow, strict=True):
        for got in (a, b):
            assert got.valid == want.valid and got.reason == want.reason
            assert got.min_clearance == pytest.approx(want.min_clearance, rel=1e-12, abs=1e-12 * scale)
    assert any(w.valid for w in slow) and any(not w.valid for w in slow) or not name.startswith("forest")


def test_seed_kernels_equal_numpy_bit_for_bit() -> None:
    """The optimiser loop's compiled knots, samples per piece, mean spacing and equal-arc reseeding against the
    numpy functions (kernels off), bit for bit, on random polylines at scales 0.01 to 1e5, with repeated points
    (zero-length steps, the degenerate knots), and more samples than the cap."""
    rng = np.random.default_rng(21)
    cases = []
    for scale in (0.01, 1.0, 1e5):
        for m in (2, 3, 5, 9, 17, 40, 300):
            pts = np.cumsum(rng.normal(size=(m, 2)), axis=0) * scale
            cases.append(pts)
            dup = pts.copy()
            dup[m // 2] = dup[m // 2 - 1]
            cases.append(dup)
    def run() -> list:  # noqa: E306
        out = []
        for pts in cases:
            rr = float(np.abs(pts).max()) * 0.01 + 1e-300
            out.append((spline.chord_knots(pts), spline.samples_per_piece(pts, rr),
                        spline.samples_per_piece(pts, rr * 1e-3, total_cap=500), spline.mean_step(pts),
                        *(spline.reseed_equal_arc(pts, n) for n in (1, 4, 13))))
        return out
    fast = run()
    kernels.disable()
    try:
        slow = run()
    finally:
        kernels.enable()
    for a, b in zip(fast, slow, strict=True):
        for x, y in zip(a, b, strict=True):
            assert np.array_equal(np.asarray(x), np.asarray(y)) and np.asarray(x).dtype == np.asarray(y).dtype
