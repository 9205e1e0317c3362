"""Issue 12's holes in the live service, each reproduced in-process (engine, worker, codec; no network).

Every path a robot is handed is checked here with ``tests.exact`` (brute force, no code shared with
``planner_core.world.safety``) against the world the test itself built from what it sent.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest

from planner_core.world.obstacles import World
from schemas import (
    AddCircle,
    DeferredReplan,
    ErrorCode,
    Goal,
    MoveCircle,
    ObstacleUpdate,
    PathUpdate,
    PlannerParams,
    PlanRequest,
    PlanStatus,
    PoseUpdate,
    ServiceLimits,
)
from service.server.engine import Emitted, MapEngine
from service.wire.codec import WireError, decode
from tests.exact import assert_valid_path
from tests.service_support import TWO_WAYS

LIMITS = ServiceLimits()


def refused(model: type, payload: bytes, limits: ServiceLimits = LIMITS) -> WireError:
    with pytest.raises(WireError) as info:
        decode(model, payload, limits)
    return info.value


# --- hole 5: the decoder ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("model,body", [
    (ObstacleUpdate, '{"seq": %s, "ops": [{"op": "remove", "id": "0"}]}'),
    (PlanRequest, '{"request_id": "big", "start": [%s, 1], "goal": [2, 2]}'),
    (Goal, '{"start": [1, 1], "goal": [2, 2], "params": {"max_knots": %s}}'),
    (PoseUpdate, '{"pose": [1, 1], "stamp": %s}'),
])
def test_an_integer_of_more_than_4300_digits_is_a_clean_decode_error(model: type, body: str) -> None:
    err = refused(model, (body % ("7" * 5000)).encode())
    assert err.code is ErrorCode.MALFORMED_JSON and "digits" in err.message


@pytest.mark.parametrize("version", ["true", "false", "1.0", '"1"'])
def test_schema_version_must_be_the_integer_1(version: str) -> None:
    err = refused(PoseUpdate, f'{{"schema_version": {version}, "pose": [1, 2]}}'.encode())
    assert err.code is ErrorCode.UNSUPPORTED_VERSION


def test_schema_version_1_and_absent_are_accepted() -> None:
    assert decode(PoseUpdate, b'{"schema_version": 1, "pose": [1, 2]}', LIMITS).pose == (1.0, 2.0)
    assert decode(PoseUpdate, b'{"pose": [1, 2]}', LIMITS).schema_version == 1


# --- the oracle: every robot's path in force, checked in the world the test built ------------------------------

FAST = PlannerParams(max_knots=2, max_nm_iterations=60)
START, GOAL = tuple(TWO_WAYS["start"]), tuple(TWO_WAYS["goal"])
BOUNDS, RR = TWO_WAYS["bounds"], TWO_WAYS["robot_radius"]


class ClientSide:
    """What a client knows: the circles it sent (by id), each robot's pose and goal, the paths it was sent."""

    def __init__(self, engine: MapEngine) -> None:
        self.engine = engine
        self.circles: dict[str, tuple[float, float, float]] = {
            str(i): tuple(c) for i, c in enumerate(TWO_WAYS["circles"])}
        self.robots: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {}
        self.received: dict[str, PathUpdate] = {}

    def take(self, updates: list[PathUpdate]) -> None:
        for u in updates:
            self.received[u.robot_id] = u

    def run(self, kind: str, message: Any, robot: str | None = None) -> Emitted | WireError:
        """One input as the daemon's worker runs it: what it publishes (paths of the result, or of a refusal)."""
        early: list[PathUpdate] = []
        try:
            emitted = self.engine.run(kind, message, robot, lambda u, _o: early.append(u))
        except WireError as exc:
            self.take(early + [u for u, _ in getattr(exc, "paths", [])])
            return exc
        self.take(early + [u for u, _ in emitted.paths])
        if kind == "goal":
            self.robots[robot] = (tuple(message.start), tuple(message.goal))
        elif kind == "pose":
            self.robots[robot] = (tuple(message.pose), self.robots[robot][1])
        elif kind == "obstacles":
            for op in message.ops:
                if op.op == "remove":
                    del self.circles[op.id]
                else:
                    self.circles[op.id] = tuple(op.circle)
        return emitted

    def check_every_robot(self) -> int:
        """Every robot's path in force (the last one it was sent) is valid in the world now, from its own pose to
        its own goal, and is the path the engine tracks; returns how many robots drive one."""
        circles = np.asarray(list(self.circles.values()), float).reshape(-1, 3)
        driving = 0
        for rid, (pose, goal) in self.robots.items():
            got = self.received.get(rid)
            assert got is not None, f"robot {rid} was never sent a path"
            tracked = self.engine.last_path(rid)
            assert tracked is not None and tracked.seq == got.seq, \
                f"robot {rid} drives path seq {got.seq}, the engine tracks seq {tracked and tracked.seq}"
            keeper = self.engine.keeper.robots[rid]
            if got.status is PlanStatus.OK:
                driving += 1
                path = np.asarray(got.path, float)
                assert_valid_path(path, circles, BOUNDS, RR, pose, goal)
                assert np.array_equal(keeper.path, path), f"robot {rid}: the keeper's path is not the one sent"
            else:
                assert len(got.path) == 0 and len(keeper.path) == 0
        return driving


def defer_engine(limits: ServiceLimits = LIMITS) -> MapEngine:
    world = World(np.asarray(TWO_WAYS["circles"], float), np.asarray(BOUNDS, float), RR)
    return MapEngine("m", world, limits, defer_replans=True)


def on_path(update: PathUpdate, radius: float = 0.4) -> tuple[float, float, float]:
    p = update.path[len(update.path) // 2]
    return (float(p[0]), float(p[1]), radius)


# --- hole 1: a restored path is checked against the restored world --------------------------------------------


def test_a_restored_path_is_rechecked_exactly_against_the_restored_world() -> None:
    engine = defer_engine()
    side = ClientSide(engine)
    side.run("goal", Goal(start=START, goal=GOAL, params=FAST), "a")
    side.run("goal", Goal(start=(1.0, 1.0), goal=(19.0, 9.0), params=FAST), "b")
    side.check_every_robot()
    cp = engine.checkpoint()
    rock = on_path(engine.last_path("a"))
    cp = cp.model_copy(update={"circles": [*cp.circles, rock], "ids": [*cp.ids, "rock"]})
    restored = MapEngine.from_checkpoint(cp, LIMITS)
    side.engine = restored
    side.circles["rock"] = rock
    side.take(restored.paths_in_force())  # what a restarted daemon republishes
    side.check_every_robot()
    assert restored.last_path("a").seq > cp.robots[0].last.seq  # a new path for a (a quick switch or none)
    assert "a" in restored.pending()
    side.run("obstacles", ObstacleUpdate(seq=1, ops=[AddCircle(op="add", id="far", circle=(18.0, 1.0, 0.3))]))
    side.check_every_robot()
    for rid in restored.pending():
        side.run("replan", DeferredReplan(robot_id=rid, revision=restored.revision), rid)
    assert side.check_every_robot() == 2



# --- hole 2: a world-keeper failure publishes what it re-planned ------------------------------------------------


def test_a_keeper_failure_publishes_every_replanned_path(monkeypatch: pytest.MonkeyPatch) -> None:
    from planner_core.roadmap.voronoi import VoronoiGraph

    engine = defer_engine()
    side = ClientSide(engine)
    side.run("goal", Goal(start=START, goal=GOAL, params=FAST), "a")
    side.run("goal", Goal(start=(1.0, 1.0), goal=(19.0, 9.0), params=FAST), "b")
    real = VoronoiGraph.update

    def broken(self: VoronoiGraph, *args: Any, **kw: Any) -> Any:
        monkeypatch.setattr(VoronoiGraph, "update", real)  # fails once
        raise IndexError("made by the test")

    monkeypatch.setattr(VoronoiGraph, "update", broken)
    got = side.run("obstacles", ObstacleUpdate(seq=1, ops=[AddCircle(op="add", id="z", circle=(5.0, 8.0, 0.5))]))
    assert isinstance(got, WireError) and got.code is ErrorCode.INTERNAL_ERROR
    side.check_every_robot()  # the robots drive what the engine tracks, valid in the world as it stayed
    assert side.run("obstacles", ObstacleUpdate(seq=1, ops=[AddCircle(op="add", id="z", circle=on_path(
        engine.last_path("a")))])) is not None
    side.check_every_robot()


# --- hole 3: TIMEOUT keeps the best valid path and a retry; still valid updates the status -------------------


def test_a_timeout_goal_keeps_its_best_valid_path_and_leaves_a_replan() -> None:
    world = World(np.asarray(TWO_WAYS["circles"], float), np.asarray(BOUNDS, float), RR)
    for engine in (MapEngine("m", world, LIMITS, defer_replans=False), defer_engine()):
        side = ClientSide(engine)
        side.run("goal", Goal(start=START, goal=GOAL, params=PlannerParams(time_budget_s=1e-6)), "a")
        assert side.received["a"].status is PlanStatus.OK and len(side.received["a"].path) >= 2
        assert side.received["a"].refining  # a better path may follow
        assert engine.pending() == ["a"]
        side.check_every_robot()


def test_a_still_valid_path_updates_the_robots_status_to_the_revision_it_was_checked_on() -> None:
    engine = defer_engine()
    side = ClientSide(engine)
    side.run("goal", Goal(start=START, goal=GOAL, params=FAST), "a")
    side.run("obstacles", ObstacleUpdate(seq=1, ops=[AddCircle(op="add", id="far", circle=(18.0, 1.0, 0.3))]))
    (robot,) = engine.status().robots
    assert robot.status is PlanStatus.OK and robot.revision == engine.revision == 1
    side.check_every_robot()


def test_a_replan_that_raises_is_retried_not_dropped(monkeypatch: pytest.MonkeyPatch) -> None:
    from planner_core.living import LivingWorld
    from schemas import Scenario
    from service.server.daemon import Daemon, DaemonConfig, MapService, MapSpec
    from service.server.worker import Job

    scenario = Scenario.model_validate(TWO_WAYS)
    spec = MapSpec("m", scenario)
    daemon = Daemon(DaemonConfig(maps=[spec], record=None, limits=ServiceLimits(reconsider_period_s=0.0)))
    svc = MapService(daemon, spec)  # no session: nothing is published, the worker runs as in the daemon
    try:
        def submit(kind: str, message: Any, robot: str | None = None) -> None:
            key = svc.keys.goal(robot) if kind == "goal" else svc.keys.obstacles
            svc._enqueue(Job(kind, message, key=key, robot=robot, urgent=kind == "obstacles"))

        submit("goal", Goal(start=START, goal=GOAL, params=FAST), "a")
        assert svc.wait_idle(30)
        real = LivingWorld._run
        calls = []

        def failing(self: LivingWorld, *args: Any, **kw: Any) -> Any:
            calls.append(1)
            if len(calls) == 1:
                raise RuntimeError("made by the test")
            return real(self, *args, **kw)

        monkeypatch.setattr(LivingWorld, "_run", failing)
        submit("obstacles", ObstacleUpdate(seq=1, ops=[MoveCircle(op="move", id="1", circle=(4.0, 2.5, 0.6))]))
        assert svc.wait_idle(30)
        assert len(calls) == 2 and svc.engine.pending() == []
    finally:
        svc.worker.stop()


# --- hole 9: a goal can be cancelled, its slot is freed ---------------------------------------------------------


def test_a_cancelled_goal_frees_its_slot_and_its_robot_is_forgotten() -> None:
    from schemas import CancelGoal

    engine = defer_engine(ServiceLimits(max_robots=2))
    side = ClientSide(engine)
    for rid in ("a", "b"):
        side.run("goal", Goal(start=START, goal=GOAL, params=FAST), rid)
    full = side.run("goal", Goal(start=START, goal=GOAL, params=FAST), "c")
    assert isinstance(full, WireError) and full.code is ErrorCode.LIMIT_EXCEEDED
    mismatch = side.run("cancel", CancelGoal(robot_id="b"), "a")
    assert isinstance(mismatch, WireError) and mismatch.code is ErrorCode.ROBOT_ID_MISMATCH
    done = side.run("cancel", CancelGoal(), "a")
    assert isinstance(done, Emitted) and side.received["a"].reason == "cancel"
    assert side.received["a"].status is not PlanStatus.OK and side.received["a"].path == []
    del side.robots["a"]
    assert [r.robot_id for r in engine.status().robots] == ["b"] and "a" not in engine.keeper.robots
    again = side.run("cancel", CancelGoal(), "a")
    assert isinstance(again, WireError) and again.code is ErrorCode.UNKNOWN_ROBOT
    pose = side.run("pose", PoseUpdate(pose=START), "a")
    assert isinstance(pose, WireError) and pose.code is ErrorCode.UNKNOWN_ROBOT
    assert isinstance(side.run("goal", Goal(start=START, goal=GOAL, params=FAST), "c"), Emitted)  # the freed slot
    side.run("obstacles", ObstacleUpdate(seq=1, ops=[AddCircle(op="add", id="x", circle=on_path(
        engine.last_path("b")))]))
    side.check_every_robot()
    assert {r.robot_id for r in engine.checkpoint().robots} == {"b", "c"}


def test_a_cancel_is_recorded_replayed_and_restored(tmp_path: Any) -> None:
    from schemas import CancelGoal, Scenario
    from service.recording.recorder import Recorder
    from service.recording.restore import history_of
    from service.replay import replay_file
    from service.server.daemon import Daemon, DaemonConfig, MapService, MapSpec
    from service.server.worker import Job

    spec = MapSpec("m", Scenario.model_validate(TWO_WAYS))
    # no checkpoint (it would depend on how long the worker takes): the history is every input from the start
    daemon = Daemon(DaemonConfig(maps=[spec], record=None, checkpoint_after_s=0))
    daemon.recorder = Recorder(tmp_path / "run.mcap")
    svc = MapService(daemon, spec)
    daemon.record(svc.keys.world, svc.engine.snapshot())
    try:
        for kind, message, robot in [("goal", Goal(start=START, goal=GOAL, params=FAST), "a"),
                                     ("goal", Goal(start=(1.0, 1.0), goal=(19.0, 9.0), params=FAST), "b"),
                                     ("cancel", CancelGoal(), "a")]:
            key = svc.keys.cancel(robot) if kind == "cancel" else svc.keys.goal(robot)
            svc._enqueue(Job(kind, message, key=key, robot=robot))
            assert svc.wait_idle(30)
    finally:
        svc.queries.stop()
        svc.worker.stop()
        daemon.recorder.close()
    report = replay_file(tmp_path / "run.mcap")
    assert report.equal and report.inputs >= 3, report.summary()
    history = history_of(tmp_path / "run.mcap", svc.engine.snapshot())
    assert [a.kind for a, _ in history.inputs if a.kind != "replan"] == ["goal", "goal", "cancel"]
    restored = MapEngine("m", World(np.asarray(TWO_WAYS["circles"], float), np.asarray(BOUNDS, float), RR),
                         LIMITS, defer_replans=True)
    for applied, message in history.inputs:
        restored.run(applied.kind, message, applied.robot_id)
    assert [r.robot_id for r in restored.status().robots] == ["b"]


# --- hole 4: robots' work yields to world updates; parameters that multiply work have limits -------------------

HOSTILE = PlannerParams(homotopies=16, max_knots=64, max_nm_iterations=5000, optimizer="nelder-mead",
                        time_budget_s=30)


def counting_engine() -> tuple[MapEngine, list]:
    seen: list = []
    world = World(np.asarray(TWO_WAYS["circles"], float), np.asarray(BOUNDS, float), RR)
    return MapEngine("m", world, LIMITS, defer_replans=True, on_iteration=seen.append), seen


def test_a_goal_does_no_optimisation_in_the_lane_world_updates_share() -> None:
    """Whatever its parameters: the robot gets an exactly checked first path, the optimiser runs later."""
    engine, iterations = counting_engine()
    side = ClientSide(engine)
    side.run("goal", Goal(start=START, goal=GOAL, params=HOSTILE), "a")
    assert iterations == [] and side.received["a"].status is PlanStatus.OK and side.received["a"].refining
    assert engine.pending() == ["a"]
    side.check_every_robot()
    # an off-path pose whose way back is blocked: a first path again, no optimiser
    side.run("pose", PoseUpdate(pose=(10.0, 9.0)), "a")
    assert iterations == [] and side.received["a"].reason == "pose"
    side.check_every_robot()


def test_a_replan_stops_before_its_next_cost_evaluation_when_a_world_update_waits() -> None:
    from service.server.engine import Preempted

    engine, iterations = counting_engine()
    side = ClientSide(engine)
    side.run("goal", Goal(start=START, goal=GOAL, params=HOSTILE), "a")
    asked = []

    def world_update_waits() -> bool:
        asked.append(1)
        return len(asked) >= 3  # a world update arrives during the third cost evaluation's predecessor

    with pytest.raises(Preempted):
        engine.replan(DeferredReplan(robot_id="a", revision=0), yield_to=world_update_waits)
    assert len(asked) == 3 and iterations == []  # stopped inside the first optimiser iteration
    assert engine.pending() == ["a"] and engine.keeper.robots["a"].pending.kind == "goal"
    side.check_every_robot()  # nothing changed: the first path is still the one in force


def test_a_first_path_in_the_world_lane_stops_for_a_world_update_and_changes_nothing() -> None:
    """An off-path pose (or a goal whose first path came back blocked) computes a first path in the world lane;
    it stops between its steps when a world update waits (the daemon runs it again after the update)."""
    from service.server.engine import Preempted

    engine, _ = counting_engine()
    side = ClientSide(engine)
    side.run("goal", Goal(start=START, goal=GOAL, params=FAST), "a")
    robot = engine.keeper.robots["a"]
    start, path, seq = robot.start.copy(), robot.path.copy(), engine.last_path("a").seq
    side_of_path = np.sign(path[np.argmin(abs(path[:, 0] - 10.0)), 1] - 5.0)
    across = (10.0, float(5.0 - 2.6 * side_of_path))  # beyond the big circle: the way back to the path is blocked
    asked: list[int] = []

    def update_waits() -> bool:
        asked.append(1)
        return True

    with pytest.raises(Preempted):  # a first path from there, stopped
        engine.pose("a", PoseUpdate(pose=across), interrupt=update_waits)
    robot = engine.keeper.robots["a"]
    assert asked and np.array_equal(robot.start, start) and np.array_equal(robot.path, path)
    with pytest.raises(Preempted):  # a new goal of robot a, stopped: a keeps its goal and path
        engine.goal("a", Goal(start=(1.0, 1.0), goal=(19.0, 9.0), params=FAST), interrupt=update_waits)
    assert np.array_equal(engine.keeper.robots["a"].goal, GOAL) and engine.last_path("a").seq == seq
    with pytest.raises(Preempted):  # a new robot's goal, stopped: no robot b
        engine.goal("b", Goal(start=(1.0, 1.0), goal=(19.0, 9.0), params=FAST), interrupt=update_waits)
    assert "b" not in engine.keeper.robots and engine.last_path("b") is None
    side.check_every_robot()
    side.run("pose", PoseUpdate(pose=across), "a")  # run again (no update waits): the first path is taken
    assert side.received["a"].reason == "pose" and side.received["a"].seq > seq
    side.check_every_robot()


@pytest.mark.parametrize("field,value,limit", [("homotopies", 9, "max_homotopies"), ("max_knots", 33, "max_knots"),
                                               ("max_nm_iterations", 5001, "max_nm_iterations"),
                                               ("time_budget_s", 31.0, "max_time_budget_s")])
def test_parameters_that_multiply_work_have_per_request_limits(field: str, value: float, limit: str) -> None:
    limits = ServiceLimits(**{limit: value - 1})
    body = {"start": [1, 1], "goal": [2, 2], "params": {field: value}}
    for model in (PlanRequest, Goal):
        err = refused(model, json.dumps({**body, "request_id": "q"} if model is PlanRequest else body).encode(),
                      limits)
        assert err.code is ErrorCode.LIMIT_EXCEEDED and any(d.startswith(f"params.{field}") for d in err.details)
        assert f"--{limit.removesuffix('_s').replace('_', '-')}" in err.message
    ok = {"start": [1, 1], "goal": [2, 2], "params": {field: value - 1}}
    assert decode(Goal, json.dumps(ok).encode(), limits).params.model_dump()[field] == value - 1


# --- hole 4: plan queries run beside the world lane; item 7: the slots they take are recorded -------------------


class FakeQuery:
    """What the daemon's query callback gets from zenoh: reply, reply_err, drop."""

    def __init__(self) -> None:
        import threading

        self.replies: list[bytes] = []
        self.errors: list[bytes] = []
        self.done = threading.Event()

    def reply(self, key: str, payload: bytes, **kw: Any) -> None:
        self.replies.append(payload)

    def reply_err(self, payload: bytes, **kw: Any) -> None:
        self.errors.append(payload)

    def drop(self) -> None:
        self.done.set()


def service_on(tmp_path: Any, limits: ServiceLimits = LIMITS) -> tuple[Any, Any]:
    """A MapService on a Daemon that never opens a session (nothing is published), recording to a file."""
    from schemas import Scenario
    from service.recording.recorder import Recorder
    from service.server.daemon import Daemon, DaemonConfig, MapService, MapSpec

    spec = MapSpec("m", Scenario.model_validate(TWO_WAYS))
    daemon = Daemon(DaemonConfig(maps=[spec], record=None, limits=limits))
    daemon.recorder = Recorder(tmp_path / "run.mcap")
    svc = MapService(daemon, spec)
    daemon.record(svc.keys.world, svc.engine.snapshot())
    return daemon, svc


def submit(svc: Any, kind: str, message: Any, robot: str | None = None, query: FakeQuery | None = None) -> None:
    from service.server.worker import Job

    keys = svc.keys
    key = {"goal": keys.goal, "pose": keys.pose, "cancel": keys.cancel}[kind](robot) if robot else \
        keys.obstacles if kind == "obstacles" else keys.plan
    job = Job(kind, message, key=key, robot=robot, query=query,
              urgent=kind == "obstacles")
    svc._enqueue(job, svc.queries if kind == "plan" else None)


def test_a_plan_query_in_flight_does_not_hold_up_world_updates(tmp_path: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    import threading

    import service.server.engine as engine_module
    from schemas import PlanReply
    from service.replay import replay_file

    daemon, svc = service_on(tmp_path)
    release, planning = threading.Event(), threading.Event()
    real = engine_module.plan_on

    def held(*args: Any, **kw: Any) -> Any:
        planning.set()
        assert release.wait(30)  # the planning pool is busy with this plan until the test lets it go
        return real(*args, **kw)

    monkeypatch.setattr(engine_module, "plan_on", held)
    try:
        slow = FakeQuery()
        submit(svc, "plan", PlanRequest(request_id="slow", start=START, goal=GOAL, params=FAST), query=slow)
        assert planning.wait(30)
        submit(svc, "obstacles", ObstacleUpdate(seq=1, ops=[AddCircle(op="add", id="x", circle=(3.0, 8.5, 0.3))]))
        assert svc.worker.wait_idle(30), "the world update waited for the plan query"
        assert svc.engine.revision == 1 and not slow.done.is_set()
        release.set()
        assert slow.done.wait(30)
        monkeypatch.undo()
        reply = PlanReply.model_validate_json(slow.replies[0])
        assert reply.status is PlanStatus.OK and reply.revision == 0  # planned on the world it started on
        later = FakeQuery()
        submit(svc, "plan", PlanRequest(request_id="later", start=START, goal=GOAL, params=FAST), query=later)
        assert later.done.wait(30)
        again = PlanReply.model_validate_json(later.replies[0])
        assert again.revision == 1
        circles = np.asarray([*TWO_WAYS["circles"], (3.0, 8.5, 0.3)], float)
        assert_valid_path(np.asarray(again.path), circles, BOUNDS, RR, START, GOAL)
    finally:
        release.set()
        svc.queries.stop()
        svc.worker.stop()
        daemon.recorder.close()
    report = replay_file(tmp_path / "run.mcap")
    assert report.equal and report.inputs == 3, report.summary()


def test_a_robot_radius_first_used_by_a_plan_query_is_recorded_and_taken_again_on_restart(tmp_path: Any) -> None:
    from service.recording.restore import history_of
    from service.replay import replay_file

    limits = ServiceLimits(max_robot_radii=2)
    daemon, svc = service_on(tmp_path, limits)
    try:
        q = FakeQuery()
        submit(svc, "plan", PlanRequest(start=START, goal=GOAL, robot_radius=0.2, params=FAST), query=q)
        assert q.done.wait(30) and q.replies
        q = FakeQuery()
        submit(svc, "plan", PlanRequest(start=START, goal=GOAL, robot_radius=0.25, params=FAST), query=q)
        assert q.done.wait(30) and q.errors  # the map's 0.3 and 0.2 take both slots
    finally:
        svc.queries.stop()
        svc.worker.stop()
        daemon.recorder.close()
    assert replay_file(tmp_path / "run.mcap").equal
    history = history_of(tmp_path / "run.mcap", svc.engine.snapshot())
    restored = MapEngine("m", World(np.asarray(TWO_WAYS["circles"], float), np.asarray(BOUNDS, float), RR),
                         limits, defer_replans=True)
    for applied, message in history.inputs:
        restored.run(applied.kind, message, applied.robot_id)
    side = ClientSide(restored)
    third = side.run("goal", Goal(start=START, goal=GOAL, robot_radius=0.25, params=FAST), "a")
    assert isinstance(third, WireError) and third.code is ErrorCode.LIMIT_EXCEEDED  # as before the restart
    assert isinstance(side.run("goal", Goal(start=START, goal=GOAL, robot_radius=0.2, params=FAST), "b"), Emitted)


def test_a_plans_keeper_that_fails_starts_again_on_the_newest_world(monkeypatch: pytest.MonkeyPatch) -> None:
    """A failure inside the plan queries' keeper must not leave every later query on a half-updated world."""
    engine = defer_engine()
    for k in range(3):
        engine.obstacles(ObstacleUpdate(seq=k, ops=[AddCircle(op="add", id=f"c{k}", circle=(3.0 + k, 8.5, 0.3))]))
    keeper = engine._plans

    def broken(*args: Any, **kw: Any) -> Any:
        raise IndexError("made by the test")

    monkeypatch.setattr(keeper, "apply", broken)
    reply, _ = engine.plan(PlanRequest(start=START, goal=GOAL, params=FAST)).reply
    assert reply.revision == 3 and reply.status is PlanStatus.OK
    circles = np.asarray([*TWO_WAYS["circles"], *[(3.0 + k, 8.5, 0.3) for k in range(3)]], float)
    assert_valid_path(np.asarray(reply.path), circles, BOUNDS, RR, START, GOAL)
    assert engine.backlog() == 0


def test_after_a_keeper_failure_the_replanned_robots_get_their_optimisation_scheduled(
        tmp_path: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    from planner_core.roadmap.voronoi import VoronoiGraph

    daemon, svc = service_on(tmp_path, ServiceLimits(reconsider_period_s=0.0))
    try:
        submit(svc, "goal", Goal(start=START, goal=GOAL, params=FAST), "a")
        assert svc.wait_idle(30) and svc.engine.pending() == []
        real = VoronoiGraph.update

        def broken(self: VoronoiGraph, *args: Any, **kw: Any) -> Any:
            monkeypatch.setattr(VoronoiGraph, "update", real)
            raise IndexError("made by the test")

        monkeypatch.setattr(VoronoiGraph, "update", broken)
        submit(svc, "obstacles", ObstacleUpdate(seq=1, ops=[AddCircle(op="add", id="z", circle=(5.0, 8.0, 0.5))]))
        assert svc.wait_idle(30)
        assert svc.engine.pending() == []  # the re-planned first path was refined, not left pending
        last = svc.engine.last_path("a")
        assert last.status is PlanStatus.OK and not last.refining and last.reason in ("refine", "update")
    finally:
        svc.queries.stop()
        svc.worker.stop()
        daemon.recorder.close()


def test_a_pose_sent_after_a_goal_still_being_planned_waits_for_that_goal(tmp_path: Any,
                                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    """A goal's first path is computed in the planning pool; the robot's pose sent after the goal must not reach
    the world lane first (it would be refused: no goal yet), it is applied after the goal is taken."""
    import threading

    from service.replay import replay_file

    daemon, svc = service_on(tmp_path)
    computed, release = threading.Event(), threading.Event()
    real = MapEngine.first_path_on

    def held(snap: Any, message: Any, interrupt: Any = None) -> Any:
        computed.set()
        assert release.wait(30)
        return real(snap, message, interrupt)

    monkeypatch.setattr(MapEngine, "first_path_on", staticmethod(held))
    try:
        svc.accept("goal", "a", Goal(start=START, goal=GOAL, params=FAST))
        assert computed.wait(30)
        svc.accept("pose", "a", PoseUpdate(pose=(1.2, 5.0)))
        assert svc.worker.wait_idle(30)  # the world lane is idle: the pose waits for the goal, it was not refused
        assert svc.engine.status().robots == [] and svc.engine.status().timings.errors == 0
        release.set()
        assert svc.wait_idle(30)
        status = svc.engine.status()
        assert status.timings.errors == 0 and [r.robot_id for r in status.robots] == ["a"]
        assert tuple(status.robots[0].pose) == (1.2, 5.0)
    finally:
        release.set()
        svc.queries.stop()
        svc.worker.stop()
        daemon.recorder.close()
    report = replay_file(tmp_path / "run.mcap")
    assert report.equal, report.summary()
