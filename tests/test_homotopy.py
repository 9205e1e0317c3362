"""Homotopy classes: winding-number signatures, K distinct routes, and the class a cost prefers."""

from __future__ import annotations

import numpy as np
import pytest

from planner_core.planner import plan
from planner_core.roadmap.homotopy import References, distinct_routes, homotopy_class, winding_numbers
from planner_core.roadmap.voronoi import build_graph
from planner_core.world.obstacles import World
from schemas import CostWeights, PlannerParams, PlanStatus
from tests.exact import assert_valid_path


def _arc(start, goal, via, n=50):
    t = np.linspace(0, 1, n)[:, None]
    a = (1 - t) ** 2 * np.asarray(start) + 2 * t * (1 - t) * np.asarray(via) + t**2 * np.asarray(goal)
    return a


def test_passing_left_and_right_of_an_obstacle_are_different_classes():
    w = World(np.array([[5.0, 0.2, 1.0]]), (0, -10, 10, 10), 0.2)
    refs = References.of(w)
    above = homotopy_class(_arc((0, 0), (10, 0), (5, 6)), refs)
    above_too = homotopy_class(_arc((0, 0), (10, 0), (5, 9)), refs)
    below = homotopy_class(_arc((0, 0), (10, 0), (5, -6)), refs)
    assert above == above_too
    assert above != below
    # The straight segment passes below the centre (5, 0.2): below is the straight line's class.
    assert below == ()
    assert above == (("0", 1),) or above == (("0", -1),)


def test_signature_is_robust_near_the_reference_point_and_with_many_obstacles():
    rng = np.random.default_rng(1)
    circles = np.column_stack((rng.uniform(0, 100, (600, 2)), np.full(600, 0.3)))
    w = World(circles, (0, 0, 100, 100), 0.05)
    refs = References.of(w)
    assert len(refs.ids) > 300
    path = np.column_stack((np.linspace(1, 99, 400), 50 + 20 * np.sin(np.linspace(0, 3 * np.pi, 400))))
    m = winding_numbers(path, refs)
    # The loop path + straight segment back encloses a point iff the winding number is +-1 (a simple loop).
    assert set(np.unique(m)) <= {-1, 0, 1}
    assert np.count_nonzero(m) > 10
    # Two paths with the same ends, one grazing a reference point by 1e-7, one far from it: same class;
    # grazing it on the other side: the other class.
    c = circles[0, :2]
    ref = References(c[None], ("x",))
    start, goal = c + (-5.0, -1.0), c + (5.0, -1.0)
    grazing = np.array([start, c + (0, 1e-7), goal])
    wide = np.array([start, c + (0, 3.0), goal])
    under = np.array([start, c - (0, 1e-7), goal])
    assert winding_numbers(grazing, ref).tolist() == winding_numbers(wide, ref).tolist() != [0]
    assert winding_numbers(under, ref).tolist() == [0]


@pytest.mark.parametrize("name,k", [("forest_200", 5), ("dynamic_block", 3), ("paper_fig1_compound", 3)])
def test_distinct_routes_are_valid_and_pairwise_different(load, name, k):
    sc = load(name)
    w = World.from_scenario(sc)
    routes = distinct_routes(build_graph(w), np.array(sc.start), np.array(sc.goal), k)
    assert len(routes) == k
    classes = [r.homotopy for r in routes]
    assert len(set(classes)) == k
    lengths = [r.route.length for r in routes]
    assert lengths == sorted(lengths)
    refs = References.of(w)
    for r in routes:
        assert_valid_path(r.route.points, sc.circles, sc.bounds, sc.robot_radius, sc.start, sc.goal)
        assert homotopy_class(r.route.points, refs) == r.homotopy


def _narrow_or_wide() -> tuple[World, tuple[float, float], tuple[float, float]]:
    """A wall across the field with a narrow gap on the straight line and a wide gap far to one side."""
    ys_low = np.arange(-20.0, -0.9, 1.0)
    ys_mid = np.arange(0.9, 12.0, 1.0)  # narrow gap between -0.9+0.6 and 0.9-0.6: 0.6 wide
    ys_top = np.arange(18.0, 40.0, 1.0)  # wide gap between 12 and 18
    ys = np.concatenate([ys_low, ys_mid, ys_top])
    circles = np.column_stack((np.full(len(ys), 20.0), ys, np.full(len(ys), 0.6)))
    return World(circles, (0, -20, 40, 40), 0.2), (2.0, 0.0), (38.0, 0.0)


def test_weights_change_the_chosen_class():
    w, s, g = _narrow_or_wide()
    short = plan(w, s, g, PlannerParams(homotopies=3))
    safe = plan(w, s, g, PlannerParams(homotopies=3, alpha=3.0, weights=CostWeights(g1=5, g2=0.1, g3=0.1, g4=50)))
    assert short.status is PlanStatus.OK and safe.status is PlanStatus.OK
    for out in (short, safe):
        assert_valid_path(out.path, w.circles, w.bounds, w.robot_radius, s, g)
    assert len({c.homotopy for c in short.candidates if c.valid}) >= 2
    assert short.homotopy != safe.homotopy
    assert short.path[:, 1].max() < 5  # through the narrow gap
    assert safe.path[:, 1].max() > 12  # round by the wide one
    assert safe.min_clearance > short.min_clearance
