"""Completeness: in rooms, corridors and spirals (walls of touching circles, one compound obstacle) the planner
finds a path wherever an independent grid search proves one, and says NO_VALID_PATH wherever it proves none.

The oracle is ``tests/grid_reference.py`` (brute-force clearance on a fine grid, both directions proved by the
1-Lipschitz argument); every path is checked by ``tests/exact.py``, not by the planner's own check. Worlds
come from ``service.bench.worlds`` at the scales 0.01, 1 and 1000. ``SPLINENAV_LONG=1`` runs ten times
as many worlds.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from planner_core.planner import plan
from planner_core.roadmap.homotopy import distinct_routes
from planner_core.roadmap.voronoi import build_graph, retract
from planner_core.world.obstacles import World
from schemas import PlannerParams, PlanStatus
from service.bench.worlds import building, generate, suite, wall_line, wall_with_doors
from tests.exact import assert_valid_path, min_segment_circle_clearance
from tests.grid_reference import grid_answer

LONG = os.environ.get("SPLINENAV_LONG", "") not in ("", "0")
WORLDS = 300 if LONG else 30
PAIRS = 4  # extra random start-goal pairs per world, checked on the graph's routes
ONE = PlannerParams(homotopies=1)


def _world(sc: dict) -> World:
    return World(np.array(sc["circles"]), sc["bounds"], sc["robot_radius"])


def _agree(sc: dict, start, goal, outcome_ok: bool, path: np.ndarray | None) -> str:
    """The grid's verdict, after asserting that the planner's answer agrees with it where it is proved."""
    ans = grid_answer(sc["circles"], sc["bounds"], sc["robot_radius"], start, goal)
    if ans.verdict == "path":
        # The oracle's own path is valid (a check of the proof, by the independent exact check).
        assert_valid_path(ans.polyline, sc["circles"], sc["bounds"], sc["robot_radius"], start, goal)
        assert outcome_ok, f"{sc['name']}: the grid proves a path from {start} to {goal}; the planner found none"
        assert_valid_path(path, sc["circles"], sc["bounds"], sc["robot_radius"], start, goal)
    elif ans.verdict == "no_path":
        assert not outcome_ok, f"{sc['name']}: the grid proves there is no path from {start} to {goal}"
    return ans.verdict


def test_planner_agrees_with_the_grid_on_generated_worlds():
    """Every generated world's own start and goal, through ``plan``: OK with an exactly valid path where the
    grid proves a path, NO_VALID_PATH where it proves none; the ambiguous band is left out and counted."""
    verdicts = {"path": 0, "no_path": 0, "ambiguous": 0}
    for sc in suite(WORLDS, seed=0):
        out = plan(_world(sc), sc["start"], sc["goal"], ONE)
        assert out.status in (PlanStatus.OK, PlanStatus.NO_VALID_PATH), (sc["name"], out.status, out.message)
        verdicts[_agree(sc, sc["start"], sc["goal"], out.ok, out.path)] += 1
    print(f"plan vs grid over {WORLDS} worlds: {verdicts}")
    # The family must exercise both answers, and the margin must leave most worlds decided.
    assert verdicts["path"] >= WORLDS // 3 and verdicts["no_path"] >= WORLDS // 10, verdicts
    assert verdicts["ambiguous"] <= WORLDS // 5, verdicts


def test_graph_routes_agree_with_the_grid_for_random_starts_and_goals():
    """Random free start-goal pairs (anywhere: corners, pockets, closed rooms) in the same worlds: the graph
    has a route exactly when the grid says so (a route is what ``plan`` optimises; none means NO_VALID_PATH)."""
    rng = np.random.default_rng(1)
    decided = 0
    verdicts = {"path": 0, "no_path": 0, "ambiguous": 0}
    for sc in suite(WORLDS // 2, seed=500):
        w = _world(sc)
        g = build_graph(w)
        lo, hi = np.array(sc["bounds"][:2]) + w.robot_radius, np.array(sc["bounds"][2:]) - w.robot_radius
        pts = []
        while len(pts) < 2 * PAIRS:
            p = rng.uniform(lo, hi)
            if min_segment_circle_clearance(np.stack([p, p]), w.circles) >= 1.25 * w.robot_radius:
                pts.append(p)
        for s, t in zip(pts[::2], pts[1::2], strict=True):
            routes = distinct_routes(g, s, t, 1)
            verdict = _agree(sc, s, t, bool(routes), routes[0].route.points if routes else None)
            verdicts[verdict] += 1
            decided += verdict != "ambiguous"
    print(f"graph routes vs grid, {PAIRS} random pairs in each of {WORLDS // 2} worlds: {verdicts}")
    assert decided >= 0.8 * PAIRS * (WORLDS // 2)


@pytest.mark.parametrize("scale", [0.01, 1.0, 1000.0])
def test_the_issue_room_with_a_door_and_an_inner_wall(scale):
    """Issue 10's example: a square room of circles r 0.5 spaced 0.5, a door 3.5 wide, an inner wall on the
    top wall, robot 0.4, start inside, goal outside. It used to be NO_VALID_PATH in 21 ms."""
    o, size = 3.0, 12.0
    circles = np.concatenate([
        wall_with_doors((o, o), (o + size, o), [(6.0, 3.5)]), wall_line((o, o + size), (o + size, o + size)),
        wall_line((o, o), (o, o + size)), wall_line((o + size, o), (o + size, o + size)),
        wall_line((o + 6.0, o + size), (o + 6.0, o + 4.0))]) * scale
    bounds = np.array([0.0, 0.0, 2 * o + size, 2 * o + size]) * scale
    w = World(circles, bounds, 0.4 * scale)
    assert w.n_compound == 1
    start, goal = np.array([o + 3.0, o + 9.0]) * scale, np.array([o + 9.0, 1.0]) * scale
    out = plan(w, start, goal, PlannerParams())
    assert out.status is PlanStatus.OK, out.message
    assert_valid_path(out.path, circles, bounds, 0.4 * scale, start, goal)


def _ring(centre, radius: float, r: float = 0.5, step: float = 0.5) -> np.ndarray:
    n = int(np.ceil(2 * np.pi * radius / step))
    a = 2 * np.pi * np.arange(n) / n
    return np.column_stack((centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a), np.full(n, r)))


def test_a_ring_keeps_its_hole_apart_from_the_outside():
    """A closed ring of touching circles: start outside and goal in the hole is NO_VALID_PATH (the grid
    agrees); start and goal both in the big hole is OK, with a path inside it."""
    circles = _ring((20.0, 20.0), 8.0)
    w = World(circles, (0, 0, 40, 40), 0.4)
    sc = {"name": "ring", "circles": circles.tolist(), "bounds": [0, 0, 40, 40], "robot_radius": 0.4}
    assert w.n_compound == 1
    outside, hole_a, hole_b = np.array([3.0, 3.0]), np.array([16.0, 21.0]), np.array([24.0, 17.0])
    out = plan(w, outside, hole_a, ONE)
    assert out.status is PlanStatus.NO_VALID_PATH
    assert _agree(sc, outside, hole_a, out.ok, out.path) == "no_path"
    inside = plan(w, hole_a, hole_b + np.array([0.0, 5.0]), ONE)  # not in line of sight: around nothing
    assert inside.status is PlanStatus.OK
    assert np.hypot(*(inside.path - (20.0, 20.0)).T).max() < 8.0 - 0.5  # it stays in the hole
    assert_valid_path(inside.path, circles, (0, 0, 40, 40), 0.4, hole_a, hole_b + np.array([0.0, 5.0]))
    # The graph's part in the hole is not joined to the part outside.
    g = build_graph(w)
    assert g.route(outside, hole_b) is None and g.route(hole_a, hole_b) is not None


def test_retraction_lands_on_the_medial_axis_and_is_collision_free():
    """From a point near one wall of a corridor, the retraction moves straight away from it until the other
    wall is as near: the corridor's centre line (closed form checked against the geometry)."""
    lower, upper = wall_line((0.0, 5.0), (30.0, 5.0)), wall_line((0.0, 9.0), (30.0, 9.0))
    w = World(np.concatenate([lower, upper]), (-5, 0, 35, 14), 0.4)
    p = np.array([15.0, 6.05])
    m = retract(w, p)
    assert m is not None
    near = np.hypot(*(w.circles[:, :2] - m).T) - w.circles[:, 2]
    below, above = near[: len(lower)].min(), near[len(lower):].min()
    assert below == pytest.approx(above, rel=1e-9)  # equidistant: on the medial axis
    assert m[1] == pytest.approx(7.0, abs=0.05 * 0.4)
    assert min_segment_circle_clearance(np.stack([p, m]), w.circles) >= 0.4
    # Near a workspace edge and no circle, it moves away from the edge until a circle is as near.
    q = np.array([15.0, 0.5])
    mq = retract(w, q)
    assert mq is not None and mq[1] > q[1]
    assert mq[1] - 0.0 == pytest.approx(float((np.hypot(*(w.circles[:, :2] - mq).T) - w.circles[:, 2]).min()),
                                         rel=1e-9)


def _slot_world(slot_w: float) -> tuple[World, np.ndarray, np.ndarray]:
    """A corridor along y = 10 and, off its lower wall, a dead-end slot ``slot_w`` wide that goes down and
    turns right; the start deep in the slot's horizontal leg, the goal in the corridor."""
    r, x0 = 0.5, 20.0
    left, right = x0 - slot_w / 2 - r, x0 + slot_w / 2 + r
    top = 3 + slot_w + 2 * r
    circles = np.concatenate([
        wall_line((0, 13), (40, 13)), wall_line((0, 7), (left, 7)), wall_line((right, 7), (40, 7)),
        wall_line((left, 7), (left, 3)), wall_line((right, 7), (right, top)), wall_line((left, 3), (right + 6, 3)),
        wall_line((right, top), (right + 6, top)), wall_line((right + 6, 3), (right + 6, top))])
    return World(circles, (0, 0, 40, 16), 0.4), np.array([right + 4.0, 3 + r + slot_w / 2]), np.array([35.0, 10.0])


def test_a_slot_barely_wider_than_the_robot_is_joined_by_bridges():
    """In a slot 6 % wider than the robot the Voronoi edges swerve too close to the walls and the graph
    falls apart at the bends; the bridged search (free vertices joined by exactly checked segments) still
    finds the way out, and the path is exactly valid."""
    w, start, goal = _slot_world(0.85)
    g = build_graph(w)
    assert not np.isfinite(g._search(start, goal, bridged=False).length)  # the plain graph is cut
    route = g.route(start, goal)
    assert route is not None
    assert_valid_path(route.points, w.circles, w.bounds, 0.4, start, goal)
    out = plan(w, start, goal, ONE)
    assert out.status is PlanStatus.OK
    assert_valid_path(out.path, w.circles, w.bounds, 0.4, start, goal)
    # Closed at its mouth, the same slot has no way out, bridges or not.
    closed = w.with_circles(np.concatenate([w.circles, [[20.0, 7.0, 0.6]]]), [str(i) for i in range(w.n_circles + 1)])
    assert plan(closed, start, goal, ONE).status is PlanStatus.NO_VALID_PATH


def test_generated_worlds_are_seeded_and_scale_free():
    a, b = building(3, 1.0), building(3, 1000.0)
    assert a == building(3, 1.0)
    np.testing.assert_allclose(np.array(b["circles"]) / 1000.0, a["circles"], rtol=1e-12)
    for fam in ("serpentine", "l_corridor", "spiral", "mixed", "room_two_doors"):
        sc = generate(fam, 4, 0.01)
        w = _world(sc)
        assert w.robot_radius == pytest.approx(0.004)
        assert w.inside_bounds(np.array([sc["start"], sc["goal"]])).all()
    with pytest.raises(ValueError, match="unknown world family"):
        generate("castle", 0)


SCENES = __import__("pathlib").Path(__file__).resolve().parents[1] / "scenes"


def test_the_shipped_example_scenes_are_the_generators_and_plan_as_expected(tmp_path):
    """scenes/*.json are what ``splinenav scenes`` writes (the files stay in sync with the generator), load
    with the scenario schema, and plan as expected with an exactly valid path; the two-door room's events
    switch class when the door in use closes and give NO_VALID_PATH when both are closed; close-door.json is
    a valid obstacle batch that closes the building's door on its way (the robot switches)."""
    import json

    from planner_core.living import LivingWorld
    from schemas import AddCircle, ObstacleUpdate, load_scenario
    from service.cli.main import main
    from service.scenes import solve_with_events

    assert main(["scenes", "--out", str(tmp_path)]) == 0
    written = sorted(p.name for p in tmp_path.glob("*.json"))
    assert written == sorted(p.name for p in SCENES.glob("*.json"))
    for name in written:
        assert json.loads((tmp_path / name).read_text()) == json.loads((SCENES / name).read_text()), name
    for f in sorted(SCENES.glob("*.json")):
        if f.stem == "close-door":
            continue
        sc = load_scenario(f)
        assert sc.expect == "path" and sc.name == f.stem
        out = plan(World.from_scenario(sc), sc.start, sc.goal, ONE)
        assert out.status is PlanStatus.OK, (f.stem, out.message)
        assert_valid_path(out.path, sc.circles, sc.bounds, sc.robot_radius, sc.start, sc.goal)
    room = load_scenario(SCENES / "room-two-doors.json")
    _, _, replans = solve_with_events(room, PlannerParams(homotopies=2))
    statuses = [(r.status, r.switched) for r in replans]
    assert statuses == [(PlanStatus.OK, True), (PlanStatus.NO_VALID_PATH, False), (PlanStatus.OK, False)]
    batch = ObstacleUpdate.model_validate(json.loads((SCENES / "close-door.json").read_text()))
    house = load_scenario(SCENES / "building.json")
    lw = LivingWorld(World.from_scenario(house))
    first = lw.set_goal("r", house.start, house.goal, house.robot_radius, PlannerParams())
    assert first.status is PlanStatus.OK
    repair = lw.apply([AddCircle(**op.model_dump()) for op in batch.ops]).repairs[0]
    assert min_segment_circle_clearance(first.path, lw.world.circles) < house.robot_radius  # the door was in use
    assert repair.status is PlanStatus.OK and repair.switched
    assert_valid_path(repair.path, lw.world.circles, house.bounds, house.robot_radius, house.start, house.goal)


def test_a_narrow_l_corridor_is_smooth_thanks_to_the_retry_along_the_route(monkeypatch):
    """A closed L corridor 1.5 wide (robot 0.8): the spline through the line-of-sight via points overshoots the
    corner in every iteration; the retry from via points along the route gives a smooth, exactly valid path,
    where without it the answer is the via-point polyline."""
    import planner_core.planner as planner_module

    sc = generate("l_corridor", 2)
    w = _world(sc)
    smooth = plan(w, sc["start"], sc["goal"], ONE)
    assert smooth.status is PlanStatus.OK and "along the route" in smooth.message
    assert len(smooth.path) > len(smooth.via_points) + 2  # a sampled spline, not the polyline
    assert_valid_path(smooth.path, sc["circles"], sc["bounds"], sc["robot_radius"], sc["start"], sc["goal"])
    monkeypatch.setattr(planner_module, "RETRY_STEPS", ())
    poly = plan(w, sc["start"], sc["goal"], ONE)
    assert poly.status is PlanStatus.OK and len(poly.path) == len(poly.via_points) + 2
