"""Bad input, fuzzed: malformed, oversized and adversarial messages through the daemon's decode + engine path.

In-process (``service.wire.codec.decode`` then ``MapEngine.run``, exactly what the worker does), so thousands of
messages take seconds. Every message gets a refusal with one of the codes its case allows, or a correct
reply; nothing else escapes; and the world afterwards equals the world that the valid updates alone make.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner_core.world.obstacles import World
from schemas import DeferredReplan, ErrorCode, Goal, ObstacleUpdate, PlanRequest, PlanStatus, PoseUpdate, ServiceLimits
from service.server.engine import MIN_RADIUS, Emitted, MapEngine
from service.wire.codec import WireError, decode
from tests.adversarial import FREE_B, Case, any_bad, dump, valid_body
from tests.service_support import TWO_WAYS

MODELS = {"obstacles": ObstacleUpdate, "goal": Goal, "pose": PoseUpdate, "plan": PlanRequest}
LIMITS = ServiceLimits(max_circles=12, max_ops_per_update=20, max_robots=3, max_robot_radii=2)
BOUNDS = TWO_WAYS["bounds"]
EXTENT = float(np.hypot(BOUNDS[2] - BOUNDS[0], BOUNDS[3] - BOUNDS[1]))


def new_engine(limits: ServiceLimits = LIMITS) -> MapEngine:
    world = World(np.asarray(TWO_WAYS["circles"], float), np.asarray(BOUNDS, float), TWO_WAYS["robot_radius"])
    return MapEngine("fuzz", world, limits, defer_replans=True)  # as in the daemon


def feed(engine: MapEngine, kind: str, payload: bytes, robot: str = "r") -> Emitted | ErrorCode:
    """What the daemon does with one input: decode with the limits, run it; a refusal is its code.

    Anything but a WireError propagates and fails the test: that would be an INTERNAL_ERROR in the daemon.
    The replans an update leaves are run next, as the idle worker would.
    """
    try:
        emitted = engine.run(kind, decode(MODELS[kind], payload, engine.limits), robot if kind in ("goal", "pose")
                             else None)
    except WireError as exc:
        return exc.code
    for rid in emitted.pending:
        engine.run("replan", DeferredReplan(robot_id=rid, revision=engine.revision), rid)
    return emitted


def state(engine: MapEngine) -> tuple[int, tuple[str, ...], list[list[float]]]:
    return engine.revision, tuple(engine.world.ids), engine.world.circles.tolist()


@pytest.fixture(scope="module")
def shared() -> MapEngine:
    engine = new_engine()
    assert isinstance(feed(engine, "goal", dump(valid_body("goal"))), Emitted)  # a robot: poses reach the keeper
    return engine


@settings(max_examples=2000, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(case=any_bad)
def test_every_bad_message_gets_its_code_and_changes_nothing(shared: MapEngine, case: Case) -> None:
    kind, payload, codes = case
    before = state(shared)
    goal_before = shared.status().robots
    got = feed(shared, kind, payload)
    assert isinstance(got, ErrorCode) and got in codes, (kind, payload[:200], got)
    assert state(shared) == before and shared.status().robots == goal_before


def test_a_hundred_thousand_circles_in_one_update_are_refused_by_size_then_by_count() -> None:
    ops = [{"op": "add", "id": f"c{i}", "circle": [1.0 + i % 18, 1.0 + (i // 18) % 8, 0.01]} for i in range(100_000)]
    payload = dump({"seq": 1, "ops": ops})
    engine = new_engine(ServiceLimits())
    assert feed(engine, "obstacles", payload) is ErrorCode.PAYLOAD_TOO_LARGE  # 5 MB against the 1 MB default
    roomy = new_engine(ServiceLimits(max_payload_bytes=len(payload)))
    assert feed(roomy, "obstacles", payload) is ErrorCode.LIMIT_EXCEEDED  # counted before validation
    within_ops = new_engine(ServiceLimits(max_ops_per_update=50, max_circles=40))
    assert feed(within_ops, "obstacles", dump({"seq": 2, "ops": ops[:50]})) is ErrorCode.LIMIT_EXCEEDED  # 53 > 40
    for e in (engine, roomy, within_ops):
        assert state(e) == (0, ("0", "1", "2"), TWO_WAYS["circles"])


def test_robot_and_radius_limits_are_errors() -> None:
    engine = new_engine()
    for k in range(LIMITS.max_robots):
        assert isinstance(feed(engine, "goal", dump(valid_body("goal")), robot=f"r{k}"), Emitted)
    assert feed(engine, "goal", dump(valid_body("goal")), robot="one-too-many") is ErrorCode.LIMIT_EXCEEDED
    assert isinstance(feed(engine, "goal", dump(valid_body("goal")), robot="r0"), Emitted)  # a new goal of a known one
    radius = {**valid_body("plan"), "robot_radius": 0.2}
    assert isinstance(feed(engine, "plan", dump(radius)), Emitted)  # the map's 0.3 and 0.2: two graphs, the limit
    assert feed(engine, "plan", dump({**radius, "robot_radius": 0.25})) is ErrorCode.LIMIT_EXCEEDED
    assert isinstance(feed(engine, "plan", dump(radius)), Emitted)  # a radius in use is fine
    assert len(engine.status().robots) == LIMITS.max_robots


def test_start_equal_to_goal_is_a_correct_reply_and_does_not_poison_later_updates() -> None:
    engine = new_engine()
    same = {"start": [2.0, 2.0], "goal": [2.0, 2.0]}
    reply = feed(engine, "plan", dump(same))
    assert isinstance(reply, Emitted) and reply.reply[0].status is PlanStatus.OK
    assert reply.reply[0].path == [(2.0, 2.0), (2.0, 2.0)] and reply.reply[0].length == 0.0
    goal = feed(engine, "goal", dump(same), robot="still")
    assert isinstance(goal, Emitted) and goal.paths[0][0].status is PlanStatus.OK
    moved = feed(engine, "goal", dump(valid_body("goal")), robot="arrives")
    assert isinstance(moved, Emitted)
    assert isinstance(feed(engine, "pose", dump({"pose": list(FREE_B)}), robot="arrives"), Emitted)  # at its goal
    # a circle onto both robots' paths: each is repaired (or reported blocked), and the update is applied
    update = feed(engine, "obstacles", dump({"seq": 1, "ops": [{"op": "add", "id": "on", "circle": [19.0, 5.0, 0.2]},
                                                              {"op": "add", "id": "by", "circle": [2.4, 2.0, 0.3]}]}))
    assert isinstance(update, Emitted) and engine.revision == 1
    assert isinstance(feed(engine, "obstacles", dump(valid_body("obstacles", seq=2))), Emitted)
    assert engine.revision == 2 and {r.robot_id for r in engine.status().robots} == {"still", "arrives"}


def test_an_update_that_fails_inside_the_keeper_restores_the_world(monkeypatch: pytest.MonkeyPatch) -> None:
    """A failure in the graph update (after the circle table changed) must not leave the map refusing the rest."""
    from planner_core.roadmap.voronoi import VoronoiGraph

    engine = new_engine()
    assert isinstance(feed(engine, "goal", dump(valid_body("goal")), robot="a"), Emitted)
    assert isinstance(feed(engine, "obstacles", dump(valid_body("obstacles", seq=1))), Emitted)
    before, robot = state(engine), engine.status().robots[0]
    real = VoronoiGraph.update

    def broken(self: VoronoiGraph, *args: Any, **kw: Any) -> Any:
        monkeypatch.setattr(VoronoiGraph, "update", real)  # fails once
        raise IndexError("index 207 is out of bounds")

    monkeypatch.setattr(VoronoiGraph, "update", broken)
    ops = {"seq": 2, "ops": [{"op": "remove", "id": "0"}, {"op": "add", "id": "z", "circle": [5.0, 5.0, 0.5]}]}
    assert feed(engine, "obstacles", dump(ops)) is ErrorCode.INTERNAL_ERROR
    assert state(engine) == before
    after = engine.status().robots[0]
    assert (after.robot_id, after.status, after.goal, after.revision) == ("a", robot.status, robot.goal, 1)
    assert isinstance(feed(engine, "obstacles", dump(ops)), Emitted)  # the same batch applies now
    assert engine.revision == 2 and "z" in engine.world.ids and "0" not in engine.world.ids
    assert [(r.robot_id, r.status) for r in engine.status().robots] == [("a", PlanStatus.OK)]


# --- a stream of valid and bad messages: the world is that of the valid updates alone ----------------------------


@st.composite
def valid_update(draw: st.DrawFn, ids: list[str], seq: int, fresh: int) -> tuple[dict[str, Any], list[str]]:
    """One to three ops that apply to ``ids`` (within the circle limit); returns the body and the ids after."""
    ids = list(ids)
    ops = []
    coords = st.tuples(st.floats(-15.0, 35.0), st.floats(-15.0, 25.0),
                       st.one_of(st.floats(MIN_RADIUS * EXTENT, 3.0), st.just(MIN_RADIUS * EXTENT), st.just(20.0)))
    for k in range(draw(st.integers(1, 3))):
        choices = ["add"] if len(ids) < LIMITS.max_circles else []
        choices += ["move", "remove"] if ids else []
        op = draw(st.sampled_from(choices))
        if op == "add":
            cid = f"n{fresh}-{k}"
            ops.append({"op": "add", "id": cid, "circle": list(draw(coords))})
            ids.append(cid)
        else:
            cid = draw(st.sampled_from(ids))
            ops.append({"op": op, "id": cid} | ({"circle": list(draw(coords))} if op == "move" else {}))
            if op == "remove":
                ids.remove(cid)
    return {"seq": seq, "ops": ops}, ids


@st.composite
def semantic_bad(draw: st.DrawFn, ids: list[str], seq: int) -> Case:
    """Updates that are well formed but cannot apply: duplicate or unknown ids, past the circle limit."""
    how = draw(st.sampled_from(["dup", "unknown", "dup-in-batch", "too-many"] if ids else ["unknown", "too-many"]))
    add = {"op": "add", "id": "fresh-one", "circle": [5.0, 2.0, 0.2]}
    if how == "dup":
        ops = [add, {"op": "add", "id": draw(st.sampled_from(ids)), "circle": [1.0, 1.0, 0.1]}]
        return "obstacles", dump({"seq": seq, "ops": ops}), frozenset({ErrorCode.DUPLICATE_ID})
    if how == "dup-in-batch":
        return "obstacles", dump({"seq": seq, "ops": [add, add]}), frozenset({ErrorCode.DUPLICATE_ID})
    if how == "unknown":
        op = {"op": draw(st.sampled_from(["move", "remove"])), "id": draw(st.sampled_from(["nope", "n0", "-1", "x"])
                                                                          .filter(lambda i: i not in ids))}
        if op["op"] == "move":
            op["circle"] = [5.0, 2.0, 0.2]
        return "obstacles", dump({"seq": seq, "ops": [add, op]}), frozenset({ErrorCode.UNKNOWN_ID})
    n = LIMITS.max_circles - len(ids) + 1
    ops = [{"op": "add", "id": f"over{i}", "circle": [1.0 + i, 9.0, 0.1]} for i in range(n)]
    codes = frozenset({ErrorCode.LIMIT_EXCEEDED})
    return "obstacles", dump({"seq": seq, "ops": ops}), codes


@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_a_stream_of_good_and_bad_messages_leaves_the_world_of_the_good_ones(data: st.DataObject) -> None:
    engine = new_engine()
    ids = list(engine.world.ids)
    valid: list[bytes] = []
    still = {"start": [2.0, 2.0], "goal": [2.0, 2.0]}  # a robot at its goal: repaired on every update, cheaply
    assert isinstance(feed(engine, "goal", dump(still), robot="still"), Emitted)
    for step in range(data.draw(st.integers(4, 16), label="steps")):
        what = data.draw(st.sampled_from(["valid", "bad", "bad", "semantic", "plan-same", "far-pose"]))
        if what == "valid":
            body, after = data.draw(valid_update(ids, step, step))
            got = feed(engine, "obstacles", dump(body))
            assert isinstance(got, Emitted), (body, got)
            ids = after
            valid.append(dump(body))
        elif what in ("bad", "semantic"):
            kind, payload, codes = data.draw(any_bad if what == "bad" else semantic_bad(ids, step))
            got = feed(engine, kind, payload, robot="still")
            assert isinstance(got, ErrorCode) and got in codes, (kind, payload[:200], got)
        elif what == "plan-same":
            p = data.draw(st.tuples(st.floats(0.31, 19.69), st.floats(0.31, 9.69)))  # the disk fits the bounds
            got = feed(engine, "plan", dump({"start": list(p), "goal": list(p)}))
            assert isinstance(got, Emitted) and got.reply[0].status in (PlanStatus.OK, PlanStatus.START_OCCUPIED)
        else:  # a pose of 1e300 is refused; one just outside the bounds is a status, not an error
            assert feed(engine, "pose", dump({"pose": [1e300, -1e300]}), robot="still") is ErrorCode.INVALID_MESSAGE
            got = feed(engine, "pose", dump({"pose": [BOUNDS[2] + 1.0, 2.0]}), robot="still")
            assert isinstance(got, Emitted) and got.paths[0][0].status is PlanStatus.START_OUTSIDE_BOUNDS
            assert isinstance(feed(engine, "pose", dump({"pose": [2.0, 2.0]}), robot="still"), Emitted)
    alone = new_engine()
    for payload in valid:
        assert isinstance(feed(alone, "obstacles", payload), Emitted)
    assert state(engine) == state(alone) and engine.revision == len(valid)
    assert sorted(engine.world.ids) == sorted(ids)  # the model of the test agrees with both
