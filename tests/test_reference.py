"""The benchmark references: exact shortest path (tangent graph) and widest Voronoi route.

The shortest path is checked against closed-form answers, against a brute-force visibility graph of polygons
inscribed in and circumscribing the inflated circles (which bracket the true optimum from below and above),
against every valid path our planner finds, and by the independent exact check of ``tests/exact.py``, with
no tolerance: the reference polyline circumscribes its arcs, so it never cuts inside a circle.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from planner_core.optima import max_clearance, shortest_path
from planner_core.planner import plan
from planner_core.world.geometry import polyline_length
from planner_core.world.obstacles import World
from planner_core.world.safety import check_path
from tests.exact import assert_valid_path

REL = 1e-9  # relative to the quantity compared: rounding only


def world_of(circles, bounds=(0.0, 0.0, 20.0, 10.0), rr=0.5) -> World:
    return World(np.asarray(circles, float).reshape(-1, 3), np.asarray(bounds, float), rr)


def around_one_circle(s: np.ndarray, g: np.ndarray, c: np.ndarray, big_r: float, long_way: bool = False) -> float:
    """Two tangents and the arc between their tangent points (on the short side, or the long way round)."""
    ds, dg = np.hypot(*(s - c)), np.hypot(*(g - c))
    between = math.acos(np.dot(s - c, g - c) / (ds * dg))
    if long_way:
        between = 2 * math.pi - between
    arc = between - math.acos(big_r / ds) - math.acos(big_r / dg)
    return math.sqrt(ds**2 - big_r**2) + math.sqrt(dg**2 - big_r**2) + big_r * arc


def assert_reference_valid(world: World, start, goal, ref) -> None:
    assert_valid_path(ref.path, world.circles, world.bounds, world.robot_radius, start, goal)
    assert check_path(world, ref.path, np.asarray(start), np.asarray(goal)).valid
    drawn = polyline_length(ref.path)
    assert ref.length <= drawn <= ref.length * (1 + 1e-3)  # a circumscribing polygon is a hair longer


def test_no_obstacles_gives_the_straight_line() -> None:
    world = world_of(np.zeros((0, 3)))
    s, g = np.array([1.0, 1.0]), np.array([19.0, 9.0])
    ref = shortest_path(world, s, g)
    assert ref is not None and ref.length == pytest.approx(np.hypot(*(g - s)), rel=REL)
    assert len(ref.path) == 2


@pytest.mark.parametrize(("start", "goal", "circle"), [
    ((1.0, 5.0), (19.0, 5.0), (10.0, 5.0, 2.0)),  # symmetric
    ((1.0, 4.0), (17.0, 6.5), (9.0, 5.2, 1.2)),  # asymmetric
    ((2.0, 2.0), (18.0, 2.0), (10.0, 1.2, 2.0)),  # the lower side leaves the bounds: must go over the top
])
def test_one_circle_is_two_tangents_and_an_arc(start, goal, circle) -> None:
    world = world_of([circle])
    s, g = np.array(start), np.array(goal)
    ref = shortest_path(world, s, g)
    assert ref is not None
    big_r = circle[2] + world.robot_radius
    assert ref.length == pytest.approx(around_one_circle(s, g, np.array(circle[:2]), big_r), rel=REL)
    assert_reference_valid(world, s, g, ref)
    if circle[1] - big_r < world.bounds[1] + world.robot_radius:
        assert ref.path[:, 1].max() > circle[1] + circle[2]  # it went over the top


def test_an_arc_outside_the_bounds_is_blocked() -> None:
    """An arc between two tangent points inside the bounds is blocked where the circle crosses a wall between
    them (white box: with one circle no shortest path needs this, but compound scenes do)."""
    from planner_core.optima import _arc_blockers, _arcs, _Disks

    world = world_of([(10.0, 2.85, 2.0)])  # inflated radius 2.5: its bottom dips below the shrunk wall y = 0.5
    disks = _Disks.of(world)
    angles = np.deg2rad([240.0, 300.0, 90.0])  # two points above the wall on either side of the bottom, one on top
    assert disks.in_box(disks.point(np.zeros(3, int), angles), 0.0).all()
    u, v, w, sweep = _arcs(disks, np.r_[-1, -1, 0, 0, 0], np.r_[0.0, 0.0, angles], 2, _arc_blockers(disks))
    arcs = {(int(a), int(b)) for a, b in zip(u, v, strict=True)}
    assert (2, 3) not in arcs  # 240 -> 300 degrees passes the bottom, outside the bounds
    assert {(3, 4), (4, 2)} <= arcs  # 300 -> 90 and 90 -> 240 stay inside
    assert np.allclose(w, 2.5 * sweep)


def polygon_bound(world: World, s: np.ndarray, g: np.ndarray, sides: int, outer: bool) -> float:
    """Brute-force shortest path among polygons inscribed in (outer=False) or circumscribing the inflated
    circles: a lower / upper bound of the exact optimum."""
    rr = world.robot_radius
    ang = 2 * np.pi * (np.arange(sides) + 0.5) / sides
    scale = 1.0 / math.cos(math.pi / sides) if outer else 1.0
    polys, verts = [], []
    for x, y, r in world.circles:
        ring = np.column_stack((x + (r + rr) * scale * np.cos(ang), y + (r + rr) * scale * np.sin(ang)))
        polys.append(shapely.Polygon(ring))
        verts.append(ring)
    b = world.bounds
    free = shapely.box(b[0] + rr, b[1] + rr, b[2] - rr, b[3] - rr).difference(shapely.union_all(polys))
    nodes = np.vstack([s, g, *verts])
    nodes = nodes[shapely.covered_by(shapely.points(nodes), free)]
    i, j = np.triu_indices(len(nodes), k=1)
    lines = shapely.linestrings(np.stack([nodes[i], nodes[j]], axis=1))
    ok = shapely.covered_by(lines, free)
    w = np.hypot(*(nodes[i[ok]] - nodes[j[ok]]).T)
    a = csr_matrix((np.r_[w, w], (np.r_[i[ok], j[ok]], np.r_[j[ok], i[ok]])), shape=(len(nodes),) * 2)
    return float(dijkstra(a, indices=0)[1])


@pytest.mark.parametrize("seed", range(4))
def test_random_overlapping_circles_are_bracketed_by_polygon_bounds(seed: int) -> None:
    rng = np.random.default_rng(seed)
    # A cluster that makes compound obstacles (intersecting circles) between start and goal.
    centres = np.column_stack((rng.uniform(6, 14, 6), rng.uniform(2.5, 7.5, 6)))
    circles = np.column_stack((centres, rng.uniform(0.6, 1.6, 6)))
    world = world_of(circles)
    s, g = np.array([1.0, 5.0]), np.array([19.0, 5.0 + rng.uniform(-3, 3)])
    ref = shortest_path(world, s, g)
    assert ref is not None
    lower = polygon_bound(world, s, g, 48, outer=False)
    upper = polygon_bound(world, s, g, 48, outer=True)
    assert lower * (1 - REL) <= ref.length <= upper * (1 + REL)
    assert upper / lower - 1 < 5e-3  # the bracket is tight, so the comparison means something
    assert_reference_valid(world, s, g, ref)


def test_an_arc_through_another_circle_is_blocked() -> None:
    """A small circle sits on the big one's top, and the big one closes the way below (it crosses the wall):
    hugging the big circle's arc would cut through the small one (a tangent graph without the arc check
    returns a path 2 % shorter that collides)."""
    world = world_of([(10.0, 3.5, 3.0), (10.0, 6.5, 0.6)])
    s, g = np.array([1.0, 3.0]), np.array([19.0, 3.0])
    ref = shortest_path(world, s, g)
    assert ref is not None
    assert_reference_valid(world, s, g, ref)
    lower = polygon_bound(world, s, g, 64, outer=False)
    upper = polygon_bound(world, s, g, 64, outer=True)
    assert lower * (1 - REL) <= ref.length <= upper * (1 + REL)


@pytest.mark.parametrize("name", ["paper_fig1_compound", "trap_u", "corridor_safety"])
def test_never_longer_than_a_valid_planner_path(load, name: str) -> None:
    sc = load(name)
    world = World.from_scenario(sc)
    ref = shortest_path(world, sc.start, sc.goal)
    assert ref is not None
    assert_reference_valid(world, sc.start, sc.goal, ref)
    for method in ("smart", "original"):
        out = plan(world, sc.start, sc.goal, sc.params.model_copy(update={"method": method}))
        if out.ok:
            assert ref.length <= polyline_length(out.path) * (1 + REL)


@pytest.mark.parametrize("name", ["paper_fig5_concave", "wall_gap", "dynamic_block", "forest_200"])
def test_reference_paths_pass_the_independent_exact_check(load, name: str) -> None:
    sc = load(name)
    world = World.from_scenario(sc)
    ref = shortest_path(world, sc.start, sc.goal)
    assert ref is not None
    assert_reference_valid(world, sc.start, sc.goal, ref)
    # The straight line is a lower bound; the Voronoi route is a valid path, an upper one.
    assert ref.length >= np.hypot(*np.subtract(sc.goal, sc.start)) * (1 - REL)


def test_unreachable_and_occupied_give_no_path(load) -> None:
    for name in ("no_path_ring", "start_occupied"):
        sc = load(name)
        world = World.from_scenario(sc)
        assert shortest_path(world, sc.start, sc.goal) is None
        assert max_clearance(world, sc.start, sc.goal) is None
    # A goal walled in by overlapping circles (a compound obstacle with a hole).
    ang = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    ring = np.column_stack((14 + 2.5 * np.cos(ang), 5 + 2.5 * np.sin(ang), np.full(12, 0.9)))
    world = world_of(ring)
    assert shortest_path(world, [2.0, 5.0], [14.0, 5.0]) is None


def gap_wall(gap: float, rr: float = 0.5) -> World:
    """A wall of circles across the whole box at x = 10 with one gap of ``gap`` between circle edges."""
    low = 8.0 - 1.2 * np.arange(9)  # top edge at y = 9
    ys = np.r_[low, 9.0 + gap + 1.0 + 1.2 * np.arange(9)]  # bottom edge at y = 9 + gap
    return world_of(np.column_stack((np.full(len(ys), 10.0), ys, np.full(len(ys), 1.0))), (0, 0, 20, 20), rr)


def test_widest_route_is_limited_by_the_gap() -> None:
    gap = 3.0
    world = gap_wall(gap)
    s, g = np.array([3.0, 4.0]), np.array([17.0, 15.0])
    widest = max_clearance(world, s, g)
    assert widest is not None
    best = gap / 2 - world.robot_radius  # through the middle of the gap
    assert best * 0.97 <= widest.clearance <= best * (1 + REL)  # the graph samples the boundaries
    check = check_path(world, widest.path, s, g)
    assert check.valid and check.min_clearance == pytest.approx(widest.clearance, rel=REL)
    # The shortest path through the same gap keeps just the robot radius.
    ref = shortest_path(world, s, g)
    assert ref is not None and check_path(world, ref.path).min_clearance < 1e-6 * world.robot_radius
