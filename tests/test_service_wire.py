"""Wire schemas, decoding with limits, the engine's refusals, the worker's coalescing, the recorder (no network)."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import schemas
from planner_core.world.obstacles import World
from schemas import (
    DeferredReplan,
    ErrorCode,
    Goal,
    MapSnapshot,
    MoveCircle,
    ObstacleUpdate,
    PathUpdate,
    PlannerParams,
    PlanReply,
    PlanRequest,
    PoseUpdate,
    ServiceLimits,
    StatusReply,
)
from service.cli.main import main
from service.recording.recorder import Recorder, read_recording
from service.server.engine import MapEngine
from service.server.worker import Job, Worker
from service.wire.codec import WireError, decode, encode
from tests.service_support import SCALE, TWO_WAYS

LIMITS = ServiceLimits()
FAST = PlannerParams(max_knots=2, max_nm_iterations=60)


def refused(model: type, payload: bytes, limits: ServiceLimits = LIMITS) -> WireError:
    with pytest.raises(WireError) as info:
        decode(model, payload, limits)
    return info.value


def test_every_wire_message_has_a_schema_version_and_is_exported(tmp_path: Path) -> None:
    wire = ["ObstacleUpdate", "Goal", "PoseUpdate", "PlanRequest", "PlanReply", "PathUpdate", "IterationMessage",
            "StatusReply", "ErrorMessage", "MapSnapshot", "AppliedInput"]
    assert main(["schemas", "--out", str(tmp_path)]) == 0
    for name in wire:
        assert name in schemas.__all__
        schema = json.loads((tmp_path / f"{name}.json").read_text())
        assert "schema_version" in schema["properties"], name
    reply = json.loads((tmp_path / "PlanReply.json").read_text())["properties"]
    assert {"status", "path", "cost", "min_clearance", "homotopy", "candidates", "revision"} <= set(reply)


def test_plan_reply_carries_every_field_of_the_cli_result(engine: MapEngine) -> None:
    from schemas import PlanResult

    per_event = {"replans"}  # the CLI's repairs of a scene's events: a plan query has no events
    assert set(PlanResult.model_fields) - per_event <= set(PlanReply.model_fields)
    outcome = engine.keeper.plan(TWO_WAYS["start"], TWO_WAYS["goal"], FAST)
    reply = json.loads(engine.reply_of(outcome, "r").model_dump_json())
    result = json.loads(outcome.to_result().model_dump_json(exclude=per_event))
    assert len(result["candidates"]) >= 1
    assert {k: reply[k] for k in result} == result


def test_a_valid_update_round_trips() -> None:
    update = ObstacleUpdate(seq=3, ops=[{"op": "add", "id": "a", "circle": [1, 2, 0.5]},
                                        {"op": "remove", "id": "0"}])
    back = decode(ObstacleUpdate, encode(update), LIMITS)
    assert back == update and back.ops[0].circle == (1.0, 2.0, 0.5)


def test_oversized_payload_is_refused_before_parsing() -> None:
    small = ServiceLimits(max_payload_bytes=1000)
    err = refused(ObstacleUpdate, b"{" * 2000, small)  # not even JSON: the size is checked first
    assert err.code is ErrorCode.PAYLOAD_TOO_LARGE and "1000" in err.message


def test_malformed_json_is_named() -> None:
    err = refused(Goal, b'{"start": [1, 2], "goal": ')
    assert err.code is ErrorCode.MALFORMED_JSON and "not valid JSON" in err.message


def test_non_object_json_is_refused() -> None:
    assert refused(Goal, b"[1, 2]").code is ErrorCode.INVALID_MESSAGE


def test_nan_is_refused_by_field() -> None:
    err = refused(Goal, b'{"start": [NaN, 2], "goal": [3, 4]}')
    assert err.code is ErrorCode.INVALID_MESSAGE
    assert any(d.startswith("start.0:") and "finite" in d for d in err.details), err.details


def test_wrong_types_and_unknown_fields_are_refused_by_field() -> None:
    err = refused(PlanRequest, json.dumps({"start": "here", "goal": [1, 2], "colour": "red"}).encode())
    assert err.code is ErrorCode.INVALID_MESSAGE
    where = {d.split(":")[0] for d in err.details}
    assert {"start", "colour"} <= where


def test_unsupported_version_is_refused() -> None:
    err = refused(PoseUpdate, b'{"schema_version": 2, "pose": [1, 2]}')
    assert err.code is ErrorCode.UNSUPPORTED_VERSION and "2" in err.message


def test_too_many_ops_is_a_limit() -> None:
    ops = [{"op": "remove", "id": str(i)} for i in range(11)]
    err = refused(ObstacleUpdate, json.dumps({"seq": 7, "ops": ops}).encode(), ServiceLimits(max_ops_per_update=10))
    assert err.code is ErrorCode.LIMIT_EXCEEDED and err.seq == 7


def test_time_budget_above_the_cap_is_a_limit() -> None:
    payload = json.dumps({"start": [1, 1], "goal": [2, 2], "params": {"time_budget_s": 100}}).encode()
    assert refused(PlanRequest, payload, ServiceLimits(max_time_budget_s=5)).code is ErrorCode.LIMIT_EXCEEDED


@pytest.fixture(scope="module")
def engine() -> MapEngine:
    world = World(np.asarray(TWO_WAYS["circles"], float), np.asarray(TWO_WAYS["bounds"], float),
                  TWO_WAYS["robot_radius"])
    return MapEngine("m", world, LIMITS, defer_replans=False)


def test_unknown_and_duplicate_ids_leave_the_world_unchanged(engine: MapEngine) -> None:
    before = (engine.revision, engine.world.circles.copy(), engine.world.ids)
    cases = [([{"op": "move", "id": "nope", "circle": [1, 1, 1]}], ErrorCode.UNKNOWN_ID),
             ([{"op": "add", "id": "x", "circle": [1, 1, 0.1]}, {"op": "add", "id": "x", "circle": [2, 2, 0.1]}],
              ErrorCode.DUPLICATE_ID),
             ([{"op": "add", "id": "y", "circle": [1, 1, 0.1]}, {"op": "remove", "id": "nope"}], ErrorCode.UNKNOWN_ID)]
    for ops, code in cases:
        with pytest.raises(WireError) as info:
            engine.obstacles(ObstacleUpdate(seq=1, ops=ops))
        assert info.value.code is code
    assert engine.revision == before[0] and engine.world.ids == before[2]
    np.testing.assert_array_equal(engine.world.circles, before[1])


def test_pose_of_an_unknown_robot_is_refused(engine: MapEngine) -> None:
    with pytest.raises(WireError) as info:
        engine.pose("ghost", PoseUpdate(pose=(1.0, 5.0)))
    assert info.value.code is ErrorCode.UNKNOWN_ROBOT


def test_goal_on_another_robots_key_is_refused(engine: MapEngine) -> None:
    with pytest.raises(WireError) as info:
        engine.goal("a", Goal(robot_id="b", start=(1.0, 5.0), goal=(19.0, 5.5)))
    assert info.value.code is ErrorCode.ROBOT_ID_MISMATCH


def test_engine_plan_reply_and_status(engine: MapEngine) -> None:
    emitted = engine.plan(PlanRequest(request_id="q1", start=TWO_WAYS["start"], goal=TWO_WAYS["goal"], params=FAST))
    reply, _ = emitted.reply
    assert isinstance(reply, PlanReply) and reply.status == "OK" and reply.request_id == "q1"
    assert reply.map == "m" and reply.revision == engine.revision
    status = engine.status(queue_depth=3)
    assert isinstance(status, StatusReply) and status.timings.queue_depth == 3 and status.timings.plans >= 1
    assert status.circles == 3 and isinstance(engine.snapshot(), MapSnapshot)


def test_goal_then_pose_drops_the_driven_part(engine: MapEngine) -> None:
    first, _ = engine.goal("r", Goal(start=TWO_WAYS["start"], goal=TWO_WAYS["goal"], params=FAST)).paths[0]
    assert isinstance(first, PathUpdate) and first.status == "OK" and first.reason == "goal"
    pose = first.path[len(first.path) // 2]
    emitted = engine.pose("r", PoseUpdate(pose=pose))
    moved, _ = emitted.paths[0]
    assert moved.reason == "pose" and np.allclose(moved.path[0], pose)
    assert len(moved.path) < len(first.path) and np.allclose(moved.path[-1], TWO_WAYS["goal"])
    assert moved.seq == first.seq + 1


def _collecting_worker(maxsize: int = 10) -> tuple[Worker, list, list, threading.Event]:
    done, dropped, gate = [], [], threading.Event()

    def handle(job: Job) -> None:
        gate.wait(10)
        done.append(job.payload)

    return Worker("w", handle, lambda job, why: dropped.append((job.payload, why)), maxsize), done, dropped, gate


def test_worker_coalesces_poses_in_place_a_goal_clears_them_and_world_updates_go_first() -> None:
    worker, done, dropped, gate = _collecting_worker()
    worker.submit(Job("obstacles", "blocker", urgent=True))  # occupies the thread until the gate opens
    for job in [Job("pose", "p1", coalesce=("pose", "r")), Job("plan", "query"),
                Job("obstacles", "u1", urgent=True),
                Job("pose", "p2", coalesce=("pose", "r")),  # takes p1's turn, ahead of the query
                Job("pose", "q1", coalesce=("pose", "other")),
                Job("goal", "g", coalesce=("goal", "other"), clears=(("pose", "other"),))]:
        assert worker.submit(job)
    gate.set()
    assert worker.wait_idle(10)
    worker.stop()
    assert done == ["blocker", "u1", "p2", "query", "g"]
    assert sorted(dropped) == [("p1", "superseded"), ("q1", "superseded")]
    assert worker.stats()["superseded"] == 2


def test_worker_refuses_when_full() -> None:
    worker, done, dropped, gate = _collecting_worker(maxsize=2)
    assert worker.submit(Job("obstacles", 0))
    accepted = [worker.submit(Job("obstacles", i)) for i in range(1, 5)]
    gate.set()
    worker.wait_idle(10)
    worker.stop()
    assert accepted.count(False) >= 1 and len(done) == 1 + accepted.count(True)


def test_recorder_reads_back_and_survives_a_cut(tmp_path: Path) -> None:
    path = tmp_path / "r.mcap"
    rec = Recorder(path, chunk_size=512)
    for i in range(200):
        rec.write("splinenav/m/robots/r/pose", PoseUpdate(pose=(float(i), 1.0)), sequence=i + 1)
    rec.flush()
    data = path.read_bytes()  # what a crash right now would leave: no footer
    rec.close()
    full = read_recording(path)
    assert not full.truncated and len(full.messages) == 200
    assert full.messages[0].schema == "PoseUpdate" and full.messages[0].topic == "splinenav/m/robots/r/pose"
    assert full.messages[-1].data["pose"] == [199.0, 1.0] and full.messages[-1].sequence == 200
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data)
    assert read_recording(cut).truncated and len(read_recording(cut).messages) == 200
    cut.write_bytes(data[: len(data) // 2])
    half = read_recording(cut)
    assert half.truncated and 0 < len(half.messages) < 200
    assert [m.data["pose"][0] for m in half.messages] == list(range(len(half.messages)))


def test_worker_runs_replans_only_when_no_input_waits_and_coalesces_them_per_robot() -> None:
    worker, done, dropped, gate = _collecting_worker(maxsize=4)
    worker.submit(Job("obstacles", "blocker"))  # occupies the thread until the gate opens
    deadline = time.monotonic() + 10
    while worker.depth and time.monotonic() < deadline:  # until the thread has taken it
        time.sleep(0.001)
    worker.submit_replan(Job("replan", "ra", coalesce=("replan", "a")))
    worker.submit_replan(Job("replan", "rb", coalesce=("replan", "b")))
    worker.submit_replan(Job("replan", "ra-again", coalesce=("replan", "a")))  # a is already waiting
    for k in range(3):
        assert worker.submit(Job("obstacles", f"u{k}"))
    stats = worker.stats()
    assert stats["replans_pending"] == 2 and stats["replans_coalesced"] == 1 and stats["queue_depth_max"] == 3
    gate.set()
    assert worker.wait_idle(10)
    worker.stop()
    assert done == ["blocker", "u0", "u1", "u2", "ra", "rb"] and dropped == []
    assert worker.stats()["replans_pending"] == 0


def test_a_replan_waits_for_its_ready_time_unless_an_urgent_one_is_coalesced_into_it() -> None:
    ran: list[tuple[str, float]] = []
    worker = Worker("w", lambda job: ran.append((job.payload, time.monotonic())), lambda job, why: None, 4)
    t0 = time.monotonic()
    worker.submit_replan(Job("replan", "later", coalesce=("replan", "a"), ready=t0 + 0.3))
    worker.submit_replan(Job("replan", "now", coalesce=("replan", "b"), ready=t0))
    assert worker.wait_idle(5)
    worker.submit_replan(Job("replan", "c-late", coalesce=("replan", "c"), ready=time.monotonic() + 30))
    worker.submit_replan(Job("replan", "c-urgent", coalesce=("replan", "c"), ready=0.0))  # pulls it forward
    assert worker.wait_idle(5)
    worker.stop()
    assert [name for name, _ in ran] == ["now", "later", "c-late"]
    assert ran[1][1] - t0 >= 0.3 and ran[2][1] - t0 < 5


def test_a_checkpoint_round_trips_exactly_and_the_engine_made_from_it_goes_on_alike() -> None:
    """Goals, a deferred update (robots left with pending replans), then checkpoint -> engine -> checkpoint:
    the same JSON; and the next inputs publish the same paths from both engines."""
    engine = MapEngine("m", World(np.asarray(TWO_WAYS["circles"], float), np.asarray(TWO_WAYS["bounds"], float),
                                  TWO_WAYS["robot_radius"]), LIMITS, defer_replans=True)
    engine.goal("a", Goal(start=TWO_WAYS["start"], goal=TWO_WAYS["goal"], params=FAST))
    engine.goal("b", Goal(start=(1.0, 1.0), goal=(19.0, 9.0), params=FAST))
    moved = engine.obstacles(ObstacleUpdate(seq=1, ops=[MoveCircle(op="move", id="1", circle=(4.0, 2.5, 0.6))]))
    assert sorted(moved.pending) == ["a", "b"]
    cp = engine.checkpoint()
    assert {r.robot_id: r.pending for r in cp.robots} == {"a": "goal", "b": "goal"}  # first paths, not optimised yet
    copy = MapEngine.from_checkpoint(cp, LIMITS)
    assert copy.checkpoint().model_dump_json() == cp.model_dump_json()
    assert copy.status().model_dump(exclude={"timings", "uptime_s"}) == \
        engine.status().model_dump(exclude={"timings", "uptime_s"})
    pose = engine.last_path("a").path[2]
    for kind, message, robot in [("pose", PoseUpdate(pose=pose), "a"),
                                 ("replan", DeferredReplan(robot_id="b", revision=1), "b")]:
        mine = [u for u, _ in engine.run(kind, message, robot).paths]
        theirs = [u for u, _ in copy.run(kind, message, robot).paths]
        assert [(u.robot_id, u.status, u.homotopy, u.reason) for u in mine] == \
            [(u.robot_id, u.status, u.homotopy, u.reason) for u in theirs]
        for u, v in zip(mine, theirs, strict=True):
            assert np.allclose(np.asarray(u.path), np.asarray(v.path), atol=1e-6 * SCALE)
