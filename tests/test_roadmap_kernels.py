"""The graph build's compiled kernels against their references: Qhull's triangulation, the KD-tree clearance
of ``World``, the numpy burial test, and the whole graph built with the kernels off (Qhull and numpy)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import Delaunay

from planner_core import kernels
from planner_core.roadmap import compiled
from planner_core.roadmap.sampling import _buried, on_outer_boundary
from planner_core.roadmap.triangulation import QHULL_OPTIONS
from planner_core.roadmap.voronoi import build_graph, stride3_adjacency
from planner_core.world.obstacles import World
from schemas import load_scenario
from service.bench.worlds import forest, suite

SCENARIOS = sorted((Path(__file__).resolve().parents[2] / "shared" / "scenarios").glob("*.json"))


pytestmark = pytest.mark.usefixtures("kernels_on")  # every test here runs with the compiled kernels on


def _worlds() -> list[tuple[str, World]]:
    out = [(p.stem, World.from_scenario(load_scenario(p))) for p in SCENARIOS]
    for scene in suite(5, seed=11):
        out.append((scene["name"], World(np.asarray(scene["circles"], float).reshape(-1, 3),
                                         np.asarray(scene["bounds"], float), scene["robot_radius"])))
    out.append(("forest_300", World.from_scenario(forest(300, 120.0, seed=5))))
    return out


WORLDS = _worlds()


def _flat(pts: np.ndarray, simplices: np.ndarray) -> np.ndarray:
    """Triangles flatter than ``compiled.FLAT_HULL`` times the extent (three nearly collinear points)."""
    a, b, c = (pts[simplices[:, k]] for k in range(3))
    area2 = np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    longest = np.max([np.hypot(*(b - a).T), np.hypot(*(c - b).T), np.hypot(*(a - c).T)], axis=0)
    return area2 < compiled.FLAT_HULL * np.ptp(pts, axis=0).max() * longest


def _sides(pts: np.ndarray, simplices: np.ndarray, nbr: np.ndarray) -> set[tuple]:
    """(triangle, the side opposite vertex k, the triangle across it or None) for every side of every triangle
    that is not flat, by vertex sets; a flat neighbour counts as none."""
    flat = _flat(pts, simplices)
    out = set()
    for t in np.flatnonzero(~flat):
        row = simplices[t]
        for k in range(3):
            o = nbr[t, k]
            other = tuple(sorted(simplices[o])) if o >= 0 and not flat[o] else None
            out.add((tuple(sorted(row)), tuple(sorted(np.delete(row, k))), other))
    return out


def _assert_same_as_qhull(pts: np.ndarray) -> None:
    """The same triangles with the same neighbours; the only freedom is where three hull points are collinear
    to rounding: Qhull keeps some such slivers and drops others, the kernel drops all (their Voronoi vertex is
    outside the workspace or at infinity, so no graph edge depends on them)."""
    tri, nbr = compiled.delaunay(pts)
    ref = Delaunay(pts, qhull_options=QHULL_OPTIONS)
    assert not _flat(pts, tri).any()
    assert _sides(pts, tri, nbr) == _sides(pts, ref.simplices, ref.neighbors)
    mine = set(map(tuple, np.sort(tri, axis=1).tolist()))
    extra = np.array([t for t in ref.simplices if tuple(sorted(t)) not in mine], dtype=np.int64).reshape(-1, 3)
    assert _flat(pts, extra).all()


@pytest.mark.parametrize(("name", "world"), WORLDS, ids=[n for n, _ in WORLDS])
def test_delaunay_equals_qhull_on_the_samples(name: str, world: World) -> None:
    """The samples of every given scene and of generated worlds (jittered, so in general position): the same
    triangles and the same neighbours across every side as Qhull."""
    kernels.disable()
    pts = build_graph(world)._mesh.pts.view.copy()
    kernels.enable()
    _assert_same_as_qhull(pts)


@pytest.mark.parametrize("scale", [0.01, 1.0, 1e5])
def test_delaunay_equals_qhull_on_random_points(scale: float) -> None:
    rng = np.random.default_rng(int(scale * 100) % 1000)
    for n in (3, 4, 10, 57, 400, 3000):
        _assert_same_as_qhull(rng.random((n, 2)) * scale + scale * 3)


def test_delaunay_refuses_collinear_points() -> None:
    """All points on one line: no triangle (the caller then lets Qhull raise its own error)."""
    assert compiled.delaunay(np.column_stack((np.arange(5.0), 2 * np.arange(5.0)))) is None


@pytest.mark.parametrize(("name", "world"), WORLDS[::3], ids=[n for n, _ in WORLDS[::3]])
def test_point_clearance_equals_the_tree(name: str, world: World) -> None:
    """At the Voronoi vertices and at random points in and around the workspace (inside circles too)."""
    graph = build_graph(world)
    cc = graph.vertices[np.isfinite(graph.vertices).all(axis=1)]
    lo, hi = world.bounds[:2], world.bounds[2:]
    rng = np.random.default_rng(3)
    pts = np.concatenate([cc[np.hypot(*cc.T) < 10 * world.extent], lo - 0.2 * (hi - lo) + rng.random((2000, 2)) * 1.4
                          * (hi - lo)])
    got, want = compiled.point_clearance(world, pts), world.clearance(pts)
    assert np.allclose(got, want, rtol=0, atol=1e-12 * world.extent + 1e-15 * np.abs(pts).max(axis=1))


@pytest.mark.parametrize(("name", "world"), WORLDS[::2], ids=[n for n, _ in WORLDS[::2]])
def test_buried_samples_equal_the_numpy_reference(name: str, world: World) -> None:
    """Every circle's raw samples (before burial is applied), some outside the workspace."""
    from planner_core.roadmap.sampling import circle_samples, sample_spacing

    pts, which = circle_samples(world.circles, world.ids, sample_spacing(world))
    assert np.array_equal(on_outer_boundary(world, pts, which), ~_buried(world, pts, which))


def _edge_set(world: World) -> set[tuple]:
    graph = build_graph(world)
    seg = np.round(graph.segments() / world.extent, 9)
    return {tuple(sorted(map(tuple, s.tolist()))) for s in seg}


@pytest.mark.parametrize(("name", "world"), WORLDS, ids=[n for n, _ in WORLDS])
def test_graph_built_with_kernels_equals_the_reference_build(name: str, world: World) -> None:
    """The oracle of the whole build: the same kept edges (by their end points) as the graph built with the
    kernels off (Qhull, the KD-tree clearances, ``World.segment_clearance``)."""
    fast = _edge_set(world)
    kernels.disable()
    ref = _edge_set(world)
    kernels.enable()
    assert fast == ref
    assert len(ref) > 0


@pytest.mark.parametrize(("name", "world"), WORLDS[::2], ids=[n for n, _ in WORLDS[::2]])
def test_candidate_grid_equals_the_ball_query(name: str, world: World) -> None:
    """``NeighborGrid``'s lists (enumerated per circle box) hold exactly the circles a KD-tree ball query of the
    cell centres finds (how the grid was built before), in the same order."""
    from scipy.spatial import cKDTree

    from planner_core.world.spatial import NeighborGrid

    for margin in (4 * world.robot_radius, 10 * world.robot_radius):
        grid = NeighborGrid.build(world.circles, world.bounds, world.robot_radius, margin)
        c, n = world.circles, world.n_circles
        if n == 0:
            continue
        gx, gy = np.meshgrid(np.arange(grid.shape[0]), np.arange(grid.shape[1]), indexing="ij")
        centres = grid.origin + (np.column_stack((gx.ravel(), gy.ravel())) + 0.5) * grid.cell
        reach = c[:, 2] + np.maximum(c[:, 2] + 2 * world.robot_radius, margin)
        near = cKDTree(centres).query_ball_point(c[:, :2], reach + grid.cell * np.sqrt(0.5))
        want = [[] for _ in range(len(centres))]
        for i, cells in enumerate(near):
            for j in cells:
                want[j].append(i)
        got = [[int(v) for v in row if v != n] for row in grid.table]
        assert got == want


@pytest.mark.parametrize(("name", "world"), WORLDS, ids=[n for n, _ in WORLDS])
def test_line_of_sight_walk_equals_the_numpy_walk(name: str, world: World) -> None:
    """The compiled greedy walk keeps the same via points as the batched numpy walk, on the graph routes of
    random queries (long routes past many circles)."""
    from planner_core.roadmap.homotopy import distinct_routes
    from planner_core.roadmap.via_points import line_of_sight_via_points

    graph = build_graph(world)
    free = graph.vertices[graph.used_vertices()]
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(4):
        s, g = free[rng.integers(len(free), size=2)]
        for r in distinct_routes(graph, s, g, 3):
            fast = line_of_sight_via_points(world, r.route.points, r.route.clearance)
            kernels.disable()
            ref = line_of_sight_via_points(world, r.route.points, r.route.clearance)
            kernels.enable()
            assert np.array_equal(fast, ref)
            checked += len(r.route.points) > 2
    assert checked > 0


@pytest.mark.parametrize(("name", "world"), WORLDS, ids=[n for n, _ in WORLDS])
def test_build_flags_equal_the_refresh_on_the_same_triangles(name: str, world: World) -> None:
    """The compiled build passes against ``_update_sides`` and ``_refresh_slots`` (numpy, exact segment checks
    by ``World.segment_clearance``) run again over every triangle of the same graph: the same longest sides and
    the same kept edges from both sides."""
    graph = build_graph(world)
    keep, side = graph._keep.view.copy(), graph._side.view.copy()
    seg_ok = graph._seg_clear.view >= world.robot_radius
    kernels.disable()
    every = np.arange(len(keep))
    graph._update_sides(every)
    graph._refresh_slots(every, recheck_segments=True)
    kernels.enable()
    assert np.array_equal(graph._side.view, side)
    assert np.array_equal(graph._keep.view, keep)
    assert np.array_equal(graph._seg_clear.view >= world.robot_radius, seg_ok)
    assert keep.any()


@pytest.mark.parametrize(("name", "world"), WORLDS, ids=[n for n, _ in WORLDS])
def test_loop_classes_equal_the_python_reference(name: str, world: World) -> None:
    """The compiled loop signature of every ranked edge's route against the shortest one equals
    ``homotopy._loop_class`` (prefix and suffix matching on lists, then the winding numbers)."""
    from planner_core.roadmap.homotopy import References, _loop_class, _LoopClass, _ranked_edges, _RouteNodes

    graph = build_graph(world)
    free = graph.vertices[graph.used_vertices()]
    refs = References.of(world)
    rng = np.random.default_rng(5)
    nonzero = 0
    corners = free[np.argmin(free.sum(axis=1))], free[np.argmax(free.sum(axis=1))]
    for s, g in [corners, *(free[rng.integers(len(free), size=2)] for _ in range(3))]:
        search = graph.shortest_paths(s, g)
        if search is None or not np.isfinite(search.length):
            continue
        best = search.nodes_through(None)
        fast, through = _LoopClass(search, best, refs), _RouteNodes(search)
        for edge in _ranked_edges(graph, search, 3.0)[:400]:
            nodes = through(edge)
            want = _loop_class(search, nodes, best, refs)
            assert fast(nodes) == want
            nonzero += bool(want)
        assert fast(best) == ()
    if name.startswith("forest"):  # some ranked routes pass trees on the other side: the test compares loops
        assert nonzero > 0


@pytest.mark.parametrize(("name", "world"), WORLDS, ids=[n for n, _ in WORLDS])
def test_ranked_edges_with_a_limit_are_the_full_ranking_cut(name: str, world: World) -> None:
    """The partial sort gives the first ``limit`` edges of the full stable ranking."""
    from planner_core.roadmap.homotopy import _ranked_edges

    graph = build_graph(world)
    free = graph.vertices[graph.used_vertices()]
    rng = np.random.default_rng(9)
    for _ in range(3):
        s, g = free[rng.integers(len(free), size=2)]
        search = graph.shortest_paths(s, g)
        if search is None or not np.isfinite(search.length):
            continue
        full = _ranked_edges(graph, search, 3.0)
        for limit in (1, 7, 50, 400):
            assert _ranked_edges(graph, search, 3.0, limit) == full[:limit]


@pytest.mark.parametrize(("name", "world"), WORLDS[::2], ids=[n for n, _ in WORLDS[::2]])
def test_routes_equal_those_on_the_qhull_triangulation(name: str, world: World, monkeypatch) -> None:  # noqa: ANN001
    """The same routes, to the last bit, whether the compiled sweep or Qhull triangulated the samples (the
    Voronoi vertices do not depend on the order a triangulation lists a triangle's corners)."""
    from planner_core.roadmap.homotopy import distinct_routes

    def routes() -> list[tuple]:
        graph = build_graph(world)
        used = graph.used_vertices()
        pts = graph.vertices[used]
        s = pts[np.lexsort((pts[:, 1], pts[:, 0]))[0]]  # by coordinates: the two graphs number vertices apart
        reach = graph.shortest_paths(s, s).dist_s[used]  # to the farthest vertex it reaches
        g = graph.vertices[used[np.argmax(np.where(np.isfinite(reach), reach, -1.0))]]
        return [(r.homotopy, r.route.points.tobytes(), r.route.clearance.tobytes())
                for r in distinct_routes(graph, s, g, 3)]

    fast = routes()
    monkeypatch.setattr(compiled, "delaunay", lambda pts: None)
    assert routes() == fast
    assert fast


@pytest.mark.parametrize(("name", "world"), WORLDS, ids=[n for n, _ in WORLDS])
def test_bounded_search_gives_the_routes_of_the_full_search(name: str, world: World, monkeypatch) -> None:  # noqa: ANN001
    """Dijkstra stopped at the stretch the routes may have: the same K routes (bitwise) and the same shortest
    route as from trees over the whole graph, for queries across the world and short ones inside it."""
    from planner_core.roadmap.homotopy import distinct_routes
    from planner_core.roadmap.voronoi import VoronoiGraph

    graph = build_graph(world)
    pts = graph.vertices[graph.used_vertices()]
    rng = np.random.default_rng(13)
    far = (pts[np.argmin(pts.sum(axis=1))], pts[np.argmax(pts.sum(axis=1))])
    near = [(p, pts[np.argsort(np.hypot(*(pts - p).T))[40]]) for p in pts[rng.integers(len(pts), size=3)]]
    queries = [far, *near, *(pts[rng.integers(len(pts), size=2)] for _ in range(2))]

    def answers() -> list:
        out = []
        for s, g in queries:
            out.append([(r.homotopy, r.route.points.tobytes()) for r in distinct_routes(graph, s, g, 3)])
            r = graph.route(s, g)
            out.append(None if r is None else r.points.tobytes())
        return out

    bounded = answers()
    full = VoronoiGraph.shortest_paths
    monkeypatch.setattr(VoronoiGraph, "shortest_paths",
                        lambda self, s, g, stretch=None, best_only=False: full(self, s, g))
    assert answers() == bounded
    assert any(bounded[::2])


def _visible_reference(graph, point: np.ndarray, first: int = 16) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
    """``VoronoiGraph.visible_vertices`` as it was: every used vertex sorted by distance, batches of 16, 64, ..."""
    used = np.flatnonzero(graph._keep.view.any(axis=1))
    dist = np.hypot(*(graph.vertices[used] - point).T)
    order = np.argsort(dist)
    k, tried = first, 0
    while tried < len(order):
        batch = order[tried:k]
        clear = graph.world.segment_clearance(np.repeat(point[None], len(batch), 0), graph.vertices[used[batch]])
        ok = clear >= graph.world.robot_radius
        if ok.any():
            return used[batch[ok]], dist[batch[ok]]
        tried, k = k, min(k * 4, len(order))
        if tried >= 1024:
            break
    return np.zeros(0, dtype=np.int64), np.zeros(0)


@pytest.mark.parametrize(("name", "world"), WORLDS, ids=[n for n, _ in WORLDS])
def test_visible_vertices_equal_the_full_sort(name: str, world: World) -> None:
    """The joins' partial sort and grid checks find the same vertices at the same distances as sorting the
    whole graph and checking with ``World.segment_clearance``, at random free points of the workspace."""
    graph = build_graph(world)
    lo, hi = world.bounds[:2], world.bounds[2:]
    rng = np.random.default_rng(17)
    pts = lo + rng.random((400, 2)) * (hi - lo)
    pts = pts[world.clearance(pts) > world.robot_radius][:40]
    found = 0
    for p in pts:
        got, want = graph.visible_vertices(p), _visible_reference(graph, p)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
        found += len(want[0]) > 0
    assert found > 0


@pytest.mark.parametrize("kernels_on", [True, False])
def test_cached_edges_follow_incremental_updates(kernels_on: bool) -> None:
    """The graph's cached edges, lengths and used vertices (filled by a query before each update) are those of
    its flags after every update, and a query after it gives the routes of a graph rebuilt from scratch."""
    from planner_core.living import LivingWorld
    from planner_core.roadmap.homotopy import distinct_routes
    from schemas.scenario import AddCircle, MoveCircle, RemoveCircle

    if not kernels_on:
        kernels.disable()
    world = World.from_scenario(forest(120, 60.0, seed=8))
    living = LivingWorld(world)
    s, g = np.array([2.0, 2.0]), np.array([58.0, 58.0])
    rng = np.random.default_rng(21)
    for step in range(12):
        (layer,) = living._layers.values()
        graph = layer.graph
        distinct_routes(graph, s, g, 3)  # fills the caches
        i = int(rng.integers(world.n_circles - 5))
        cid = layer.world.ids[i]
        x, y, r = layer.world.circles[i]
        op = [MoveCircle(op="move", id=cid, circle=(x + rng.normal(0, 1.0), y + rng.normal(0, 1.0), r)),
              RemoveCircle(op="remove", id=cid),
              AddCircle(op="add", id=f"new-{step}", circle=(float(rng.uniform(5, 55)), float(rng.uniform(5, 55)),
                                                               1.5))][step % 3]
        living.apply([op])
        keep, nbr = graph._keep.view, graph._mesh.nbr.view
        t, k = np.nonzero(keep)
        once = t < nbr[t, k]
        assert np.array_equal(graph.edges, np.column_stack((t[once], nbr[t, k][once])))
        assert np.array_equal(graph.used_vertices(), np.flatnonzero(keep.any(axis=1)))
        fresh = build_graph(layer.world)
        got = [(r.homotopy, round(r.route.length, 9)) for r in distinct_routes(graph, s, g, 3)]
        want = [(r.homotopy, round(r.route.length, 9)) for r in distinct_routes(fresh, s, g, 3)]
        assert got == want


@pytest.mark.parametrize(("name", "world"), WORLDS, ids=[n for n, _ in WORLDS])
def test_stride3_adjacency_equals_the_numpy_reference(name: str, world: World) -> None:
    """The compiled adjacency the route search takes after every update: the same neighbours and the same
    edge lengths bit for bit as the numpy reference (a tie between two routes must break the same way), and
    every edge's length the distance between its two vertices."""
    graph = build_graph(world)
    keep, nbr, cc = graph._keep.view, graph._mesh.nbr.view, graph._mesh.cc.view
    want_idx, want_w = stride3_adjacency(keep, nbr, cc)
    idx, w = np.empty(3 * len(keep), dtype=np.int32), np.empty(3 * len(keep))
    compiled.active().stride3_adjacency(keep, nbr, cc, idx, w)
    assert np.array_equal(idx, want_idx) and np.array_equal(w, want_w)
    t, k = np.nonzero(keep)
    assert keep.any() and np.array_equal(idx.reshape(-1, 3)[t, k], nbr[t, k])
    length = np.sqrt(((cc[nbr[t, k]] - cc[t]) ** 2).sum(axis=1))
    assert np.allclose(w.reshape(-1, 3)[t, k], length, rtol=1e-14, atol=0)
    assert (idx.reshape(-1, 3)[~keep] == np.nonzero(~keep)[0]).all()
