"""The living world: incremental graph == rebuilt graph, repairs after updates, class switches, hysteresis."""

from __future__ import annotations

import numpy as np
import pytest

from planner_core.living import LivingWorld
from planner_core.roadmap.homotopy import same_class
from planner_core.roadmap.voronoi import VoronoiGraph, build_graph
from planner_core.world.obstacles import World
from planner_core.world.safety import check_path
from schemas import AddCircle, MoveCircle, PlannerParams, PlanStatus, RemoveCircle
from tests.exact import assert_valid_path

FAST = PlannerParams(homotopies=3)


def _edge_keys(graph: VoronoiGraph, scale: float) -> set[tuple[int, ...]]:
    seg = np.sort(graph.segments(), axis=1).reshape(-1, 4)
    return set(map(tuple, np.round(seg / (scale * 1e-9)).astype(np.int64)))


def _assert_world_as_rebuilt(world: World) -> None:
    """The living world's snapshot (edited from the one before) against one built from scratch."""
    fresh = World(world.circles.copy(), world.bounds, world.robot_radius, world.ids)
    assert world.index == fresh.index
    np.testing.assert_array_equal(world.labels, fresh.labels)
    np.testing.assert_array_equal(world.redundant, fresh.redundant)
    probe = np.random.default_rng(world.n_circles).uniform(world.bounds[:2], world.bounds[2:], (64, 2))
    tol = 1e-12 * world.extent  # the same circles, distances summed in another order: rounding of the scene
    np.testing.assert_allclose(world.clearance(probe), fresh.clearance(probe), rtol=0, atol=tol)
    np.testing.assert_allclose(world.segment_clearance(probe[:32], probe[32:]),
                               fresh.segment_clearance(probe[:32], probe[32:]), rtol=0, atol=tol)


def _random_ops(rng: np.random.Generator, circles: dict, bounds, step: int) -> list:
    ids = list(circles)
    kind = rng.choice(["add", "move", "remove"]) if ids else "add"
    if kind == "add":
        return [AddCircle(op="add", id=f"new{step}", circle=(*rng.uniform(bounds[:2], bounds[2:]),
                                                            rng.uniform(0.4, 2.5)))]
    cid = ids[rng.integers(len(ids))]
    if kind == "move":
        x, y, r = circles[cid]
        return [MoveCircle(op="move", id=cid, circle=(x + rng.normal(0, 2), y + rng.normal(0, 2), r))]
    return [RemoveCircle(op="remove", id=cid)]


@pytest.mark.parametrize("name,steps", [("forest_200", 40), ("wall_gap", 25), ("paper_fig1_compound", 25),
                                        ("dynamic_block", 25)])
def test_incremental_graph_equals_a_rebuilt_one(load, name, steps, compiled):
    sc = load(name)
    lw = LivingWorld(World.from_scenario(sc))
    rng = np.random.default_rng(7)
    circles = {cid: tuple(c) for cid, c in zip(lw.world.ids, lw.world.circles, strict=True)}
    starts = rng.uniform(sc.bounds[:2], sc.bounds[2:], (4, 2))
    goals = rng.uniform(sc.bounds[:2], sc.bounds[2:], (4, 2))
    for step in range(steps):
        ops = _random_ops(rng, circles, np.array(sc.bounds), step)
        report = lw.apply(ops)
        assert not report.rebuilt
        for op in ops:
            if op.op == "remove":
                del circles[op.id]
            else:
                circles[op.id] = op.circle
        fresh = build_graph(lw.world, spacing=lw.graph.spacing)
        assert _edge_keys(lw.graph, lw.world.extent) == _edge_keys(fresh, lw.world.extent)
        _assert_world_as_rebuilt(lw.world)
        if step % 8 == 7:
            for s, g in zip(starts, goals, strict=True):
                a, b = lw.graph.route(s, g), fresh.route(s, g)
                assert (a is None) == (b is None)
                if a is not None:
                    assert a.length == pytest.approx(b.length, rel=1e-9)
                    plan_a = lw.plan(s, g, PlannerParams(homotopies=1))
                    from planner_core.planner import plan
                    plan_b = plan(lw.world, s, g, PlannerParams(homotopies=1), graph=fresh)
                    assert plan_a.status == plan_b.status
                    if plan_a.ok:
                        assert plan_a.cost.total == pytest.approx(plan_b.cost.total, rel=1e-3)


def test_dynamic_block_every_step_valid_and_blocked_steps_switch(load):
    sc = load("dynamic_block")
    lw = LivingWorld(World.from_scenario(sc))
    first = lw.set_goal("r1", sc.start, sc.goal, sc.robot_radius, FAST)
    assert first.status is PlanStatus.OK
    path = first.path
    switches = 0
    for event in sc.events:
        before = lw.world
        report = lw.apply([event])
        (repair,) = report.repairs
        assert repair.status is PlanStatus.OK, repair.message
        assert_valid_path(repair.path, lw.world.circles, sc.bounds, sc.robot_radius, sc.start, sc.goal)
        blocked = not check_path(lw.world, path, sc.start, sc.goal).valid
        assert check_path(before, path, sc.start, sc.goal).valid
        if blocked:
            assert repair.switched, f"{event} blocked the path but the class did not change"
            assert repair.switch_ms is not None and repair.switch_ms <= repair.refine_ms
            switches += 1
        else:
            assert not repair.switched
        path = repair.path
    assert switches >= 1


def test_closed_gate_gives_no_path_and_the_plan_comes_back_when_it_opens():
    # A wall across the field with one gap; a gate circle closes the gap, then is removed.
    ys = np.arange(0.0, 40.01, 1.2)
    ys = ys[np.abs(ys - 20) > 2.5]
    wall = np.column_stack((np.full(len(ys), 20.0), ys, np.full(len(ys), 0.8)))
    lw = LivingWorld(World(wall, (0, 0, 40, 40), 0.4))
    ok = lw.set_goal("r", (5, 20), (35, 20), 0.4, FAST)
    assert ok.status is PlanStatus.OK
    closed = lw.apply([AddCircle(op="add", id="gate", circle=(20.0, 20.0, 2.5))]).repairs[0]
    assert closed.status is PlanStatus.NO_VALID_PATH and len(closed.path) == 0
    still = lw.apply([AddCircle(op="add", id="far", circle=(5.0, 35.0, 1.0))]).repairs[0]
    assert still.status is PlanStatus.NO_VALID_PATH
    back = lw.apply([RemoveCircle(op="remove", id="gate")]).repairs[0]
    assert back.status is PlanStatus.OK
    assert_valid_path(back.path, lw.world.circles, lw.world.bounds, 0.4, (5, 20), (35, 20))


def _two_sides(offset: float) -> np.ndarray:
    return np.array([[20.0, offset, 3.0]])


def test_hysteresis_keeps_the_class_of_a_valid_path():
    # One obstacle slightly above the straight line: passing below is a little cheaper.
    lw = LivingWorld(World(_two_sides(0.3), (0, -15, 40, 15), 0.3))
    params = PlannerParams(homotopies=2, hysteresis=0.5)
    first = lw.set_goal("r", (2, 0), (38, 0), 0.3, params)
    assert first.status is PlanStatus.OK
    # Move it so the other side becomes the cheaper one, by less than the margin: the robot keeps its class.
    side = 1 if first.path[:, 1].mean() > 0 else -1
    kept = lw.apply([MoveCircle(op="move", id="0", circle=(20.0, side * 0.6, 3.0))]).repairs[0]
    assert kept.status is PlanStatus.OK and not kept.switched and not kept.changed
    assert np.array_equal(kept.path, first.path)
    # The replan did find the other class cheaper, but by less than the margin.
    assert kept.outcome.homotopy != kept.homotopy
    same = [c.cost.total for c in kept.outcome.candidates if c.valid and c.homotopy == kept.homotopy]
    assert kept.outcome.cost.total < min(same) < kept.outcome.cost.total / (1 - 0.5)
    # Without hysteresis the same move makes it switch.
    lw2 = LivingWorld(World(_two_sides(0.3), (0, -15, 40, 15), 0.3))
    first2 = lw2.set_goal("r", (2, 0), (38, 0), 0.3, PlannerParams(homotopies=2, hysteresis=0.0))
    side2 = 1 if first2.path[:, 1].mean() > 0 else -1
    moved = lw2.apply([MoveCircle(op="move", id="0", circle=(20.0, side2 * 0.6, 3.0))]).repairs[0]
    assert moved.status is PlanStatus.OK and moved.switched


def test_pose_update_drops_the_driven_part(load):
    sc = load("paper_fig1_compound")
    lw = LivingWorld(World.from_scenario(sc))
    first = lw.set_goal("r", sc.start, sc.goal, sc.robot_radius, FAST)
    pose = first.path[len(first.path) // 3] + 1e-3 * sc.robot_radius
    moved = lw.update_pose("r", pose)
    assert moved.status is PlanStatus.OK
    assert np.allclose(moved.path[0], pose)
    assert len(moved.path) < len(first.path)
    assert_valid_path(moved.path, sc.circles, sc.bounds, sc.robot_radius, pose, sc.goal)


def test_invalid_batch_changes_nothing(load):
    sc = load("paper_fig1_compound")
    lw = LivingWorld(World.from_scenario(sc))
    before = lw.world
    with pytest.raises(ValueError, match="unknown id 'nope'"):
        lw.apply([MoveCircle(op="move", id="0", circle=(1, 1, 1)), RemoveCircle(op="remove", id="nope")])
    with pytest.raises(ValueError, match="already exists"):
        lw.apply([AddCircle(op="add", id="3", circle=(1, 1, 1))])
    assert lw.revision == 0 and lw.world is before
    with pytest.raises(KeyError):
        lw.update_pose("ghost", (1, 1))


def test_warm_plan_does_not_rebuild_the_graph(load, monkeypatch):
    sc = load("forest_200")
    lw = LivingWorld(World.from_scenario(sc))
    import planner_core.planner as planner_module

    def no_build(*args, **kwargs):
        raise AssertionError("a warm query must not build a graph")

    monkeypatch.setattr(planner_module, "build_graph", no_build)
    out = lw.plan(sc.start, sc.goal, PlannerParams(homotopies=1))
    assert out.status is PlanStatus.OK


def test_a_blocker_that_merges_and_becomes_the_reference_still_counts_as_a_switch():
    # The path passes below one circle; a larger circle dropped on it merges with that circle (and becomes
    # its compound obstacle's reference point). The repaired path goes over the top: another class.
    lw = LivingWorld(World(np.array([[10.0, 5.0, 1.5]]), (0, 0, 20, 12), 0.3))
    first = lw.set_goal("r", (1.0, 2.5), (19.0, 2.5), 0.3, PlannerParams(homotopies=2))
    assert first.status is PlanStatus.OK and first.path[:, 1].min() < 5.0 - 1.5
    below = first.path[np.argmin(np.abs(first.path[:, 0] - 10.0)), 1] < 5.0
    assert below
    repair = lw.apply([AddCircle(op="add", id="blocker", circle=(10.0, 1.75, 1.9))]).repairs[0]
    assert lw.world.n_compound == 1
    assert repair.status is PlanStatus.OK
    assert repair.path[np.argmin(np.abs(repair.path[:, 0] - 10.0)), 1] > 5.0  # over the top now
    assert repair.switched
    assert_valid_path(repair.path, lw.world.circles, lw.world.bounds, 0.3, (1.0, 2.5), (19.0, 2.5))


def test_deferred_update_switches_at_once_and_its_pending_replan_refines_the_same_class(load):
    """defer=True: a blocked robot gets a valid path of another class in the batch, the optimiser later."""
    sc = load("dynamic_block")
    lw = LivingWorld(World.from_scenario(sc))
    path = lw.set_goal("r1", sc.start, sc.goal, sc.robot_radius, FAST).path
    blocked_steps = 0
    for event in sc.events:
        report = lw.apply([event], defer=True)
        (repair,) = report.repairs
        assert repair.status is PlanStatus.OK, repair.message
        assert_valid_path(repair.path, lw.world.circles, sc.bounds, sc.robot_radius, sc.start, sc.goal)
        blocked = not check_path(lw.world, path, sc.start, sc.goal).valid
        assert repair.refining == blocked and repair.switched == blocked and repair.changed == blocked
        if blocked or event.op != "add":  # a block leaves a refine, a move or removal a reconsider
            assert report.pending == ["r1"]
        else:
            assert report.pending == []
            assert lw.run_pending("r1") is None
            continue
        refined = lw.run_pending("r1")
        assert refined is not None and refined.status is PlanStatus.OK
        assert_valid_path(refined.path, lw.world.circles, sc.bounds, sc.robot_radius, sc.start, sc.goal)
        if blocked:
            blocked_steps += 1
            assert refined.reason == "refine" and refined.switched  # the switch of its update, refined
            assert same_class(refined.path, repair.path, lw.world.circles[:, :2])
            assert refined.outcome is not None and refined.outcome.iterations > 0
        assert lw.run_pending("r1") is None  # one replan, then nothing is left
        path = lw.robots["r1"].path
    assert blocked_steps >= 1


def _two_robots_across_forest_200(load, start: tuple, goal: tuple) -> tuple:
    """forest_200 with two robots planned (K = 2): the scene's own start and goal, and one across the other
    diagonal, from ``start`` to ``goal`` (fractions of the bounds)."""
    sc = load("forest_200")
    lw = LivingWorld(World.from_scenario(sc))
    b = np.asarray(sc.bounds)
    lo, span = b[:2], b[2:] - b[:2]
    ends = [(np.array(sc.start), np.array(sc.goal)),
            (lo + span * start, lo + span * goal)]
    for k, (s, g) in enumerate(ends):
        assert lw.set_goal(f"r{k}", s, g, sc.robot_radius, PlannerParams(homotopies=2)).status is PlanStatus.OK
    return sc, lw


def test_a_burst_of_deferred_updates_leaves_one_replan_per_robot(load):
    """Twelve moves in a row cost one optimisation per robot, run on the newest world."""
    sc, lw = _two_robots_across_forest_200(load, (0.05, 0.9), (0.9, 0.1))
    rng = np.random.default_rng(3)
    circles = dict(zip(lw.world.ids, lw.world.circles.tolist(), strict=True))
    for _ in range(12):
        cid = list(circles)[rng.integers(len(circles))]
        x, y, r = circles[cid]
        circles[cid] = [x + rng.normal(0, 1), y + rng.normal(0, 1), r]
        report = lw.apply([MoveCircle(op="move", id=cid, circle=tuple(circles[cid]))], defer=True)
        assert sorted(report.pending) == ["r0", "r1"]  # a move may open a better class: reconsider, once
        for repair in report.repairs:
            assert repair.status is PlanStatus.OK
            assert check_path(lw.world, repair.path, repair.path[0], repair.path[-1]).valid
    for rid in ("r0", "r1"):
        done = lw.run_pending(rid)
        assert done is not None and done.revision == 12 and done.status is PlanStatus.OK
        assert lw.run_pending(rid) is None
        robot = lw.robots[rid]
        assert_valid_path(robot.path, lw.world.circles, sc.bounds, sc.robot_radius, robot.start, robot.goal)


def test_deferred_checks_against_the_changed_circles_agree_with_the_full_exact_check(load):
    """Blocks on purpose (circles dropped on paths and on kept candidates), random moves and removals, pending
    replans now and then, poses off the path: the test keeps the world itself (from the ops it sent) and each
    robot's pose and goal, and after every batch checks *every* robot's path in force (the last one a repair
    handed it, whichever call made it) with the brute-force check of ``tests.exact``: OK and valid from the
    robot's own pose to its own goal, and the path the keeper tracks; or no path at all."""
    sc, lw = _two_robots_across_forest_200(load, (0.05, 0.95), (0.95, 0.05))
    rng = np.random.default_rng(11)
    b = np.asarray(sc.bounds)
    circles = {str(i): tuple(c) for i, c in enumerate(sc.circles)}  # the client's world, by id
    ends = {rid: [robot.start.copy(), robot.goal.copy()] for rid, robot in lw.robots.items()}  # pose, goal
    sent = {rid: robot.last for rid, robot in lw.robots.items()}

    def take(repair) -> None:
        if repair is not None and (repair.changed or repair.reason != "update"):
            sent[repair.robot_id] = repair

    def check_every_robot() -> None:
        world = np.asarray(list(circles.values()), float).reshape(-1, 3)
        for rid, (pose, goal) in ends.items():
            got, robot = sent[rid], lw.robots[rid]
            assert np.array_equal(got.path, robot.path), f"{rid}: the keeper tracks another path than it handed"
            if got.status is PlanStatus.OK:
                assert_valid_path(got.path, world, sc.bounds, sc.robot_radius, pose, goal)
            else:
                assert len(got.path) == 0

    blocked = 0
    for step in range(30):
        robot = lw.robots[f"r{step % 2}"]
        ids = list(circles)
        if step % 3 == 0 and len(robot.path) > 2:  # on the path: it must be noticed
            p = robot.path[rng.integers(1, len(robot.path) - 1)]
            ops = [AddCircle(op="add", id=f"drop{step}", circle=(*p, sc.robot_radius * 1.5))]
        elif step % 3 == 1 and (others := [c for c in robot.candidates if c.valid and c.homotopy != robot.homotopy]):
            p = others[0].path[len(others[0].path) // 2]  # on a kept candidate: the next block must not use it
            ops = [AddCircle(op="add", id=f"spare{step}", circle=(*p, sc.robot_radius * 1.5))]
        else:
            cid = ids[rng.integers(len(ids))]
            ops = [MoveCircle(op="move", id=cid, circle=(*rng.uniform(b[:2], b[2:]), 1.0)),
                   RemoveCircle(op="remove", id=ids[rng.integers(len(ids))])]
            if ops[0].id == ops[1].id:
                ops = ops[:1]
        report = lw.apply(ops, defer=True)
        for op in ops:
            if op.op == "remove":
                del circles[op.id]
            else:
                circles[op.id] = tuple(op.circle)
        for repair in report.repairs:
            blocked += repair.refining
            take(repair)
        check_every_robot()
        if step % 4 == 3:
            for rid in report.pending:
                take(lw.run_pending(rid))
            check_every_robot()
        for rid, rb in lw.robots.items():  # drive a little, off the path (the new first segment must be checked)
            if len(rb.path) > 2:
                ahead = rb.path[1] + (rb.path[2] - rb.path[1]) * rng.uniform(0, 0.5)
                pose = ahead + rng.normal(0, sc.robot_radius, 2)
                if lw.world.clearance(pose[None])[0] > sc.robot_radius:
                    take(lw.update_pose(rid, pose, defer=True))
                    ends[rid][0] = pose
        check_every_robot()
    assert blocked >= 8


def test_a_pose_off_the_path_whose_way_back_crosses_an_obstacle_is_replanned():
    """The rejoined path keeps the valid tail and checks the one new segment: here that segment crosses
    the circle (the robot is above it, its path below), so the robot gets a new valid path."""
    lw = LivingWorld(World(np.array([[10.0, 5.0, 1.5]]), (0, 0, 20, 12), 0.3))
    first = lw.set_goal("r", (1.0, 2.5), (19.0, 2.5), 0.3, PlannerParams(homotopies=1))
    assert first.status is PlanStatus.OK
    assert first.path[np.argmin(np.abs(first.path[:, 0] - 10.0)), 1] < 5.0  # below the circle
    pose = np.array([10.0, 7.2])  # above it, free
    rest_first = first.path[np.argmin(np.hypot(*(first.path - pose).T)) + 1]
    assert not check_path(lw.world, np.array([pose, rest_first])).valid  # the way back crosses the circle
    moved = lw.update_pose("r", pose)
    assert moved.status is PlanStatus.OK and moved.reason == "pose"
    assert_valid_path(moved.path, lw.world.circles, lw.world.bounds, 0.3, pose, (19.0, 2.5))


def test_a_deferred_goal_drives_a_first_path_at_once_and_optimises_and_compares_all_classes_later(load):
    """forest_200: the best of three classes is not the shortest route's; a deferred goal gets the shortest
    route's via-point polyline at once (no optimiser in the goal: it shares a lane with world updates), its
    pending replan refines that class, and the reconsideration that follows switches to the best class (cheaper
    by > 10 %)."""
    sc = load("forest_200")
    full = LivingWorld(World.from_scenario(sc))
    best = full.set_goal("r", sc.start, sc.goal, sc.robot_radius, FAST)
    lw = LivingWorld(World.from_scenario(sc))
    first = lw.set_goal("r", sc.start, sc.goal, sc.robot_radius, FAST, defer=True)
    assert first.status is PlanStatus.OK and first.refining and first.outcome.iterations == 0
    assert_valid_path(first.path, sc.circles, sc.bounds, sc.robot_radius, sc.start, sc.goal)
    assert lw.robots["r"].pending is not None and lw.robots["r"].pending.kind == "goal"
    assert not same_class(first.path, best.path, lw.world.circles[:, :2])
    refined = lw.run_pending("r")
    assert refined.status is PlanStatus.OK and refined.reason == "refine" and refined.outcome.iterations > 0
    assert same_class(refined.path, first.path, lw.world.circles[:, :2])
    assert lw.robots["r"].pending.kind == "reconsider"
    later = lw.run_pending("r")
    assert later.status is PlanStatus.OK and later.switched and len(later.outcome.candidates) == 3
    assert same_class(later.path, best.path, lw.world.circles[:, :2])
    assert later.outcome.cost.total < refined.outcome.cost.total * (1 - FAST.hysteresis)
    assert_valid_path(later.path, sc.circles, sc.bounds, sc.robot_radius, sc.start, sc.goal)
    assert lw.run_pending("r") is None


def _wall_ops(rng: np.random.Generator, circles: dict, bounds, step: int) -> list:
    """Changes that matter in a building: a door closed by a circle touching both jambs, a wall circle moved
    a little (its neighbours' intersection points move), one removed (a gap opens), or a random circle."""
    ids = list(circles)
    kind = rng.choice(["add_on_wall", "nudge", "remove", "add"])
    cid = ids[rng.integers(len(ids))]
    x, y, r = circles[cid]
    if kind == "add_on_wall":
        return [AddCircle(op="add", id=f"w{step}", circle=(x + rng.normal(0, 0.6), y + rng.normal(0, 0.6),
                                                           rng.uniform(0.4, 1.5)))]
    if kind == "nudge":
        return [MoveCircle(op="move", id=cid, circle=(x + rng.normal(0, 0.2), y + rng.normal(0, 0.2), r))]
    if kind == "remove":
        return [RemoveCircle(op="remove", id=cid)]
    return _random_ops(rng, circles, bounds, step)


@pytest.mark.parametrize("family,seed", [("building", 3), ("serpentine", 4), ("spiral", 5), ("mixed", 6)])
def test_incremental_graph_equals_a_rebuilt_one_in_buildings(family, seed, compiled):
    """The same edge equality in worlds of walls of touching circles, where edges between samples of one
    compound obstacle are kept by their distance along its boundary, and changes move intersection points."""
    from service.bench.worlds import generate

    sc = generate(family, seed)
    lw = LivingWorld(World(np.array(sc["circles"]), sc["bounds"], sc["robot_radius"]))
    rng = np.random.default_rng(seed)
    circles = {cid: tuple(c) for cid, c in zip(lw.world.ids, lw.world.circles, strict=True)}
    bounds = np.array(sc["bounds"])
    for step in range(20):
        ops = _wall_ops(rng, circles, bounds, step)
        lw.apply(ops)
        for op in ops:
            if op.op == "remove":
                del circles[op.id]
            else:
                circles[op.id] = op.circle
        fresh = build_graph(lw.world, spacing=lw.graph.spacing)
        assert _edge_keys(lw.graph, lw.world.extent) == _edge_keys(fresh, lw.world.extent), f"step {step}: {ops}"
        _assert_world_as_rebuilt(lw.world)
        s, g = np.array(sc["start"]), np.array(sc["goal"])
        if lw.world.clearance(np.stack([s, g])).min() >= lw.world.robot_radius:
            a, b = lw.graph.route(s, g), fresh.route(s, g)
            assert (a is None) == (b is None)
            if a is not None:
                assert a.length == pytest.approx(b.length, rel=1e-9)


def test_a_room_with_two_doors_switches_class_when_the_used_door_closes():
    """Start inside a room, goal outside: the two doors are two classes (K = 2 finds both). A circle that
    closes the door in use makes the robot switch to the other door; closing that one too leaves no path,
    and opening the first again brings the plan back."""
    from service.bench.worlds import room_two_doors

    sc = room_two_doors(0)
    world = World(np.array(sc["circles"]), sc["bounds"], sc["robot_radius"])
    lw = LivingWorld(world)
    first = lw.set_goal("r", sc["start"], sc["goal"], sc["robot_radius"], PlannerParams(homotopies=2))
    assert first.status is PlanStatus.OK
    classes = {c.homotopy for c in first.outcome.candidates if c.valid}
    assert len(classes) == 2  # one class per door
    room_y = (5.0, 15.0)  # bottom and top walls of the room

    def door_used(path: np.ndarray) -> int:
        """0 if the path leaves the room through the bottom wall, 1 through the top."""
        inside = (path[:, 0] > 5.0) & (path[:, 0] < 15.0)
        return int(path[inside, 1].max() > room_y[1] - 0.5)

    used = door_used(first.path)
    # The door centres (from the generator's seeded positions): close the one in use with a big circle.
    doors = {0: _door_centre(world, room_y[0]), 1: _door_centre(world, room_y[1])}
    close = AddCircle(op="add", id="gate", circle=(*doors[used], 1.9))
    repair = lw.apply([close]).repairs[0]
    assert repair.status is PlanStatus.OK and repair.switched
    assert door_used(repair.path) == 1 - used
    assert_valid_path(repair.path, lw.world.circles, sc["bounds"], sc["robot_radius"], sc["start"], sc["goal"])
    both = lw.apply([AddCircle(op="add", id="gate2", circle=(*doors[1 - used], 1.9))]).repairs[0]
    assert both.status is PlanStatus.NO_VALID_PATH
    back = lw.apply([RemoveCircle(op="remove", id="gate")]).repairs[0]
    assert back.status is PlanStatus.OK and door_used(back.path) == used
    assert_valid_path(back.path, lw.world.circles, sc["bounds"], sc["robot_radius"], sc["start"], sc["goal"])


def _door_centre(world: World, y: float) -> np.ndarray:
    """The middle of the widest gap between the circles of the wall at height ``y``."""
    row = world.circles[np.abs(world.circles[:, 1] - y) < 1e-9]
    xs = np.sort(row[:, 0])
    k = int(np.argmax(np.diff(xs)))
    return np.array([0.5 * (xs[k] + xs[k + 1]), y])
