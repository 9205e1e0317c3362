"""The Voronoi graph: every kept edge leaves the robot room, routes are collision free, no route when closed."""

from __future__ import annotations

import numpy as np
import pytest

from planner_core.roadmap.via_points import line_of_sight_via_points
from planner_core.roadmap.voronoi import build_graph
from planner_core.world.obstacles import World
from tests.exact import assert_valid_path, min_segment_circle_clearance


@pytest.mark.parametrize("name", ["paper_fig1_compound", "forest_200", "wall_gap", "trap_u"])
def test_graph_edges_keep_robot_clearance(load, name):
    sc = load(name)
    w = World.from_scenario(sc)
    g = build_graph(w)
    assert len(g.edges) > 10
    seg = g.segments()
    lo = np.array(sc.bounds[:2]) + sc.robot_radius
    hi = np.array(sc.bounds[2:]) - sc.robot_radius
    used = g.vertices[g.used_vertices()]
    assert ((used >= lo) & (used <= hi)).all()
    # Edges that separate different obstacles lie between them: check exactly against every circle.
    sample = seg[:: max(1, len(seg) // 300)]
    for a, b in sample:
        assert min_segment_circle_clearance(np.stack([a, b]), w.circles) >= sc.robot_radius


@pytest.mark.parametrize("name", ["paper_fig1_compound", "paper_fig5_concave", "forest_200", "wall_gap", "trap_u"])
def test_route_and_via_point_polyline_are_valid(load, name):
    sc = load(name)
    w = World.from_scenario(sc)
    route = build_graph(w).route(np.array(sc.start), np.array(sc.goal))
    assert route is not None
    assert_valid_path(route.points, w.circles, sc.bounds, sc.robot_radius, sc.start, sc.goal)
    via = line_of_sight_via_points(w, route.points, route.clearance)
    assert 0 < len(via) < len(route.points)
    poly = np.concatenate([[sc.start], via, [sc.goal]])
    assert_valid_path(poly, w.circles, sc.bounds, sc.robot_radius, sc.start, sc.goal)


def test_closed_ring_gives_no_route_quickly(load):
    sc = load("no_path_ring")
    g = build_graph(World.from_scenario(sc))
    assert g.route(np.array(sc.start), np.array(sc.goal)) is None


def test_narrow_gap_is_not_in_the_graph():
    # Two circles with a gap narrower than the robot: the only edges left go around them.
    circles = np.array([[10.0, 10.0, 2.0], [10.0, 14.6, 2.0]])  # gap 0.6 < 2 * 0.5
    w = World(circles, (0, 0, 20, 24), 0.5)
    g = build_graph(w)
    seg = g.segments()
    mid = seg.mean(axis=1)
    between = (np.abs(mid[:, 0] - 10) < 1.5) & (mid[:, 1] > 11.5) & (mid[:, 1] < 12.5)
    assert not between.any()
    route = g.route(np.array([2.0, 12.3]), np.array([18.0, 12.3]))
    assert route is not None
    assert_valid_path(route.points, circles, (0, 0, 20, 24), 0.5, (2.0, 12.3), (18.0, 12.3))
    assert route.points[:, 1].max() > 16 or route.points[:, 1].min() < 8  # it goes around, not through


def test_graph_build_is_scale_free(load):
    sc = load("paper_fig1_compound")
    sizes, lengths = [], []
    for f in (0.01, 1.0, 1000.0):
        g = build_graph(World.from_scenario(sc.scaled(f)))
        sizes.append((len(g.used_vertices()), len(g.edges)))
        lengths.append(g.route(np.array(sc.start) * f, np.array(sc.goal) * f).length / f)
    assert sizes[0] == sizes[1] == sizes[2]
    assert lengths[0] == pytest.approx(lengths[1], rel=1e-9) and lengths[2] == pytest.approx(lengths[1], rel=1e-9)


def test_point_buckets_find_the_points_within_a_radius_as_a_pass_over_all() -> None:
    """``PointBuckets.within`` against the brute-force filter of every point, over clustered points, radii from
    below a cell to beyond the cloud and query points inside and outside it."""
    from planner_core.world.spatial import PointBuckets

    rng = np.random.default_rng(3)
    for scale in (0.01, 1.0, 1e5):
        pts = np.concatenate([rng.normal(0, 1, (3000, 2)), rng.uniform(-8, 8, (2000, 2)), [[5.0, 5.0]] * 30]) * scale
        xs, ys = np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1])
        buckets = PointBuckets.build(xs, ys)
        for _ in range(60):
            px, py = rng.uniform(-12, 12, 2) * scale
            radius = float(rng.choice([0.05, 0.5, 2.0, 30.0])) * scale
            dx, dy = xs - px, ys - py
            expected = np.flatnonzero(dx * dx + dy * dy <= radius * radius)
            np.testing.assert_array_equal(buckets.within(xs, ys, px, py, radius), expected)


def test_large_graph_joins_take_their_first_batch_among_near_vertices(monkeypatch: pytest.MonkeyPatch) -> None:
    """With the bucket lookup on (``_NEAR_FROM`` lowered to this graph's size), every join's vertices and distances
    are those of the pass over all the vertices, at points in the open, beside circles and in pockets whose
    nearest vertices are hidden (where the lookup hands over to the pass over all); and a plan is the same."""
    from planner_core import kernels
    from planner_core.planner import plan
    from planner_core.roadmap import voronoi
    from schemas import PlannerParams

    kernels.warm_up()
    rng = np.random.default_rng(8)
    c = np.column_stack((rng.uniform(0, 120, 900), rng.uniform(0, 120, 900), rng.uniform(0.3, 2.5, 900)))
    world = World(c, np.array([0.0, 0.0, 120.0, 120.0]), 0.4)
    graph = build_graph(world)
    assert len(graph._used()[0]) > 2000
    monkeypatch.setattr(voronoi, "_NEAR_FROM", 1000)
    ang, k = rng.uniform(0, 2 * np.pi, 1500), rng.integers(0, len(c), 1500)
    hugging = c[k, :2] + (c[k, 2] + 1.02 * world.robot_radius)[:, None] * np.column_stack((np.cos(ang), np.sin(ang)))
    points = np.concatenate([rng.uniform(1, 119, (300, 2)), hugging])
    points = points[(world.clearance(points) > world.robot_radius) & (points > 1).all(1) & (points < 119).all(1)]
    handed_over = []
    whole_pass = voronoi.VoronoiGraph.visible_vertices

    def spy(self, point, pool=None, first=16, near=True):  # noqa: ANN001, ANN202
        handed_over.append(not near)
        return whole_pass(self, point, pool, first, near)

    looked_up = 0
    for p in points:
        looked_up += graph._used_near(p, 16) is not None
        monkeypatch.setattr(voronoi.VoronoiGraph, "visible_vertices", spy)
        idx, d = graph.visible_vertices(p)
        monkeypatch.setattr(voronoi.VoronoiGraph, "visible_vertices", whole_pass)
        idx0, d0 = graph.visible_vertices(p, near=False)
        np.testing.assert_array_equal(idx, idx0)
        np.testing.assert_array_equal(d, d0)
    assert looked_up == len(points)
    assert any(handed_over)  # some pocket's first batch was hidden: the lookup handed over to the pass over all
    start, goal = np.array([1.0, 1.0]), np.array([119.0, 119.0])
    params = PlannerParams(homotopies=3)
    near = plan(world, start, goal, params, graph=graph)
    monkeypatch.setattr(voronoi, "_NEAR_FROM", 1 << 62)
    whole = plan(world, start, goal, params, graph=graph)
    assert near.status == whole.status
    np.testing.assert_array_equal(near.path, whole.path)
