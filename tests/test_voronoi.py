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
