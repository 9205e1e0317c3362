"""The daemon in its own process, spoken to over zenoh on 127.0.0.1: plans, goals, repairs, refusals, shutdown."""

from __future__ import annotations

import json
import queue
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from planner_core.world.obstacles import World
from planner_core.world.safety import check_path
from schemas import AddCircle, ErrorCode, PlannerParams, PlanStatus
from service.cli.main import main
from service.client import Client, ClientError
from service.wire.zconfig import free_port
from tests.service_support import SCALE, TWO_WAYS, DaemonProcess

FAST = PlannerParams(max_knots=3, max_nm_iterations=80)
START, GOAL = TWO_WAYS["start"], TWO_WAYS["goal"]
CLI_ROCK = [3.0, 8.5, 0.4]  # what test_cli_query_status_and_send_obstacles adds to the module's daemon


def world_of(circles: list) -> World:
    return World(np.asarray(circles, float).reshape(-1, 3), np.asarray(TWO_WAYS["bounds"], float),
                 TWO_WAYS["robot_radius"])


def near(a: object, b: object) -> bool:
    return float(np.hypot(*np.subtract(a, b))) <= 1e-9 * SCALE


@pytest.fixture(scope="module")
def daemon(tmp_path_factory: pytest.TempPathFactory) -> Iterator[DaemonProcess]:
    d = DaemonProcess(tmp_path_factory.mktemp("daemon")).start()
    yield d
    d.terminate()


@pytest.fixture
def client(daemon: DaemonProcess) -> Iterator[Client]:
    with daemon.client() as c:
        yield c


def test_plan_query_gets_a_checked_path(client: Client) -> None:
    reply = client.plan(START, GOAL, params=FAST, request_id="q-1")
    assert reply.status is PlanStatus.OK and reply.request_id == "q-1" and reply.map == "t"
    assert near(reply.path[0], START) and near(reply.path[-1], GOAL)
    check = check_path(world_of(TWO_WAYS["circles"]), np.asarray(reply.path), START, GOAL)
    assert check.valid and reply.min_clearance == pytest.approx(check.min_clearance, rel=1e-9)
    assert reply.cost is not None and reply.iterations >= 1 and reply.time_ms > 0


def test_plan_query_statuses_are_replies_not_errors(client: Client) -> None:
    assert client.plan((10.0, 5.0), GOAL, params=FAST).status is PlanStatus.START_OCCUPIED
    assert client.plan(START, (25.0, 5.0), params=FAST).status is PlanStatus.GOAL_OUTSIDE_BOUNDS


def side_of_centre(path: list) -> float:
    """+1 when the path passes above the central circle (at x = 10), -1 below."""
    p = np.asarray(path)
    i = int(np.argmin(abs(p[:, 0] - 10.0)))
    return float(np.sign(p[i, 1] - 5.0))


def test_goal_publishes_a_path_and_a_blocking_update_replans_it(client: Client) -> None:
    paths = client.follow_paths("rb")
    client.set_goal("rb", START, GOAL, params=FAST)
    first = paths.get(timeout=20)
    assert first.robot_id == "rb" and first.reason == "goal" and first.status is PlanStatus.OK
    assert near(first.path[0], START) and near(first.path[-1], GOAL)
    side = side_of_centre(first.path)
    # close the gap between the central circle and the wall on the side the path takes (a circle of its own,
    # 0.05 off the central one: the robot's 0.6 does not pass on either side of it)
    blocker = [10.0, 5.0 + side * 3.0, 1.45]
    revision, circles = client.status().revision, client.status().circles  # the module's daemon: any order
    client.send_obstacles([AddCircle(op="add", id="gate-rb", circle=tuple(blocker))])
    blocked_world = world_of([*TWO_WAYS["circles"], blocker, CLI_ROCK])  # valid here: valid whatever ran before
    # (the goal's own deferred refinement, at the old revision, may come first: a fast planner finishes it
    # before the update arrives; the repair is the first path of the new revision)
    repaired = paths.wait_for(lambda u: u.reason in ("update", "refine") and u.revision > revision, timeout=20)
    updates = [repaired]
    if repaired.refining:  # the quick class switch came first; the refined path follows
        updates.append(paths.wait_for(lambda u: u.reason == "refine" and u.revision > revision, timeout=20))
    for u in updates:
        assert u.status is PlanStatus.OK and u.revision == revision + 1
        assert side_of_centre(u.path) == -side
        assert check_path(blocked_world, np.asarray(u.path), START, GOAL).valid
        assert u.switched and u.homotopy != first.homotopy and first.homotopy
    status = client.status()
    robot = next(r for r in status.robots if r.robot_id == "rb")
    assert robot.status is PlanStatus.OK and robot.revision == revision + 1 and status.circles == circles + 1


def test_invalid_messages_get_clear_errors_and_the_daemon_keeps_serving(client: Client) -> None:
    errors = client.follow_errors()
    k = client.keys
    before = client.status()

    client.put_raw(k.obstacles, b'{"seq": 1, "ops": [')
    err = errors.get(timeout=10)
    assert err.code is ErrorCode.MALFORMED_JSON and err.key == k.obstacles

    client.put_raw(k.goal("rx"), json.dumps({"start": [float("nan"), 5.0], "goal": GOAL}).encode())
    err = errors.get(timeout=10)
    assert err.code is ErrorCode.INVALID_MESSAGE and err.key == k.goal("rx")
    assert any(d.startswith("start.0") and "finite" in d for d in err.details)

    client.put_raw(k.obstacles, json.dumps({"seq": 9, "ops": [{"op": "remove", "id": "no-such"}]}).encode())
    err = errors.get(timeout=10)
    assert err.code is ErrorCode.UNKNOWN_ID and err.seq == 9 and "no-such" in err.message

    client.put_raw(k.pose("ghost"), json.dumps({"pose": [1.0, 5.0]}).encode())
    assert errors.get(timeout=10).code is ErrorCode.UNKNOWN_ROBOT

    with pytest.raises(ClientError) as info:
        client.query_raw(k.plan, json.dumps({"start": "left", "goal": [1, 2]}).encode())
    assert info.value.code == ErrorCode.INVALID_MESSAGE and any(d.startswith("start") for d in info.value.details)
    with pytest.raises(ClientError) as info:
        client.query_raw(k.plan, b"\xff\xfe not json")
    assert info.value.code == ErrorCode.MALFORMED_JSON

    after = client.status()  # nothing reached the world, and the daemon still plans
    assert after.revision == before.revision and after.circles == before.circles
    assert after.timings.errors >= before.timings.errors + 6
    assert client.plan(START, GOAL, params=FAST).status is PlanStatus.OK


def test_cli_query_status_and_send_obstacles(daemon: DaemonProcess, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    common = ["--map", daemon.map, "--connect", daemon.endpoint, "--json"]
    assert main(["query", *common, "--start", "1,5", "--goal", "19,5.5"]) == 0
    reply = json.loads(capsys.readouterr().out)
    assert reply["status"] == "OK" and near(reply["path"][-1], GOAL)
    assert main(["query", *common, "--start", "10,5", "--goal", "19,5.5"]) == 1
    assert json.loads(capsys.readouterr().out)["status"] == "START_OCCUPIED"
    assert main(["query", *common, "--start", "1;5", "--goal", "19,5.5"]) == 2
    assert "--start" in capsys.readouterr().err

    ops = tmp_path / "ops.json"
    ops.write_text(json.dumps([{"op": "add", "id": "cli-rock", "circle": CLI_ROCK}]))
    assert main(["send-obstacles", *common, str(ops)]) == 0
    assert json.loads(capsys.readouterr().out)["sent"] == 1
    ops.write_text(json.dumps({"seq": 5, "ops": [{"op": "remove", "id": "never-added"}]}))
    assert main(["send-obstacles", *common, str(ops)]) == 1
    assert json.loads(capsys.readouterr().out)["code"] == "UNKNOWN_ID"

    assert main(["status", *common]) == 0
    status = json.loads(capsys.readouterr().out)
    assert status["map"] == daemon.map and status["schema_version"] == 1 and status["circles"] >= 4


def test_cli_query_without_a_daemon_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["query", "--map", "t", "--connect", f"tcp/127.0.0.1:{free_port()}", "--timeout", "2",
                 "--start", "1,5", "--goal", "19,5"])
    assert code == 2 and "NO_REPLY" in capsys.readouterr().err


def test_unknown_map_gets_no_reply(daemon: DaemonProcess) -> None:
    with Client("elsewhere", [daemon.endpoint], timeout=2) as other, pytest.raises(ClientError) as info:
        other.plan(START, GOAL)
    assert info.value.code == "NO_REPLY"


def test_follower_times_out_without_messages(client: Client) -> None:
    with pytest.raises(queue.Empty):
        client.follow_paths("silent").get(timeout=0.2)


def test_a_daemon_behind_a_zenoh_router_is_reached_through_it(tmp_path: Path) -> None:
    """The README's router setup: a router (here a router-mode daemon), a client-mode daemon behind it."""
    router = DaemonProcess(tmp_path, map_name="hub", record=False, extra=("--mode", "router")).start()
    behind = DaemonProcess(tmp_path, map_name="far", record=False,
                           extra=("--mode", "client", "--connect", router.endpoint))
    behind.argv.remove("--listen")
    behind.argv.remove(behind.endpoint)
    behind.start()
    try:
        with Client("far", [router.endpoint], timeout=10) as c:
            assert c.plan(START, GOAL, params=FAST).status is PlanStatus.OK
            assert c.status().map == "far"
    finally:
        behind.terminate()
        router.terminate()


def test_sigint_stops_the_daemon_cleanly(tmp_path: Path) -> None:
    import signal

    daemon = DaemonProcess(tmp_path, map_name="int", record=False).start()
    daemon.proc.send_signal(signal.SIGINT)
    assert daemon.proc.wait(20) == 0
    assert "stopped" in "".join(daemon.output)


def test_every_robots_path_in_force_is_valid_after_every_revision(tmp_path: Path) -> None:
    """The independent oracle: the client keeps the world from what it sent and, after every revision, checks
    every robot's path then in force (the newest one it was sent, whether or not that revision touched it) with
    the brute-force check of ``tests.exact``, from the robot's own pose to its own goal."""
    import threading
    import time

    from schemas import MoveCircle, RemoveCircle
    from tests.exact import assert_valid_path

    d = DaemonProcess(tmp_path, map_name="oracle").start()
    received: dict[str, object] = {}
    lock = threading.Lock()

    def on_path(u) -> None:  # noqa: ANN001 - PathUpdate
        with lock:
            if u.robot_id not in received or received[u.robot_id].seq < u.seq:
                received[u.robot_id] = u

    circles = {str(i): tuple(c) for i, c in enumerate(TWO_WAYS["circles"])}
    robots = {"a": [tuple(START), tuple(GOAL)], "b": [(1.0, 1.0), (19.0, 9.0)], "c": [(1.0, 9.0), (19.0, 1.0)]}
    try:
        with d.client() as c:
            c.follow_paths("*", callback=on_path)

            def settle(revision: int) -> None:
                deadline = time.monotonic() + 60
                while True:
                    s = c.status()
                    t = s.timings
                    if s.revision >= revision and not t.queue_depth and not t.worker_busy and not t.replans_pending:
                        c.status()  # paths published before this reply are in (same link)
                        return
                    assert time.monotonic() < deadline, f"the daemon did not settle at revision {revision}"
                    time.sleep(0.05)

            def check_every_robot(revision: int) -> None:
                world = np.asarray(list(circles.values()), float)
                with lock:
                    got = dict(received)
                for rid, (pose, goal) in robots.items():
                    u = got[rid]
                    assert u.revision <= revision
                    if u.status is PlanStatus.OK:
                        assert_valid_path(u.path, world, TWO_WAYS["bounds"], TWO_WAYS["robot_radius"], pose, goal)
                    else:
                        assert u.path == []

            for rid, (s, g) in robots.items():
                c.set_goal(rid, s, g, params=FAST)
            deadline = time.monotonic() + 60
            while set(received) != set(robots):  # every goal answered (the goals may still be on their way)
                assert time.monotonic() < deadline, "a goal was not answered"
                time.sleep(0.02)
            settle(0)
            check_every_robot(0)
            rng = np.random.default_rng(5)
            for rev in range(1, 9):
                with lock:
                    target = received["abc"[rev % 3]]
                if rev % 4 == 0:
                    cid = sorted(circles)[rng.integers(len(circles))]
                    op = MoveCircle(op="move", id=cid, circle=(*rng.uniform((2, 2), (18, 8)), 0.5)) \
                        if rev % 8 else RemoveCircle(op="remove", id=cid)
                else:  # onto a robot's path in force
                    p = target.path[len(target.path) // 2] if target.path else rng.uniform((2, 2), (18, 8))
                    op = AddCircle(op="add", id=f"drop{rev}", circle=(float(p[0]), float(p[1]), 0.35))
                c.send_obstacles([op])
                if op.op == "remove":
                    del circles[op.id]
                else:
                    circles[op.id] = tuple(op.circle)
                settle(rev)
                check_every_robot(rev)
                if rev % 3 == 0:  # every robot drives a little along its path: its pose comes from here
                    with lock:
                        got = dict(received)
                    moved = {}
                    for rid, u in got.items():
                        if u.status is PlanStatus.OK and len(u.path) > 2:
                            robots[rid][0] = tuple(u.path[1])
                            moved[rid] = u.seq
                            c.send_pose(rid, u.path[1])
                    deadline = time.monotonic() + 60
                    while any(received[rid].seq == seq for rid, seq in moved.items()):  # each pose answered
                        assert time.monotonic() < deadline, "a pose was not answered"
                        time.sleep(0.02)
                    settle(rev)
                    check_every_robot(rev)
    finally:
        d.terminate()


def test_an_integer_too_long_to_read_gets_a_clean_error_published_and_as_a_query_reply(client: Client) -> None:
    """Issue 12, hole 5: more than 4300 digits escaped the decoder; a plan query holding one got no reply."""
    errors = client.follow_errors()
    big = "9" * 5000
    client.put_raw(client.keys.obstacles, f'{{"seq": {big}, "ops": [{{"op": "remove", "id": "0"}}]}}'.encode())
    err = errors.get(timeout=10)
    assert err.code is ErrorCode.MALFORMED_JSON and err.key == client.keys.obstacles
    with pytest.raises(ClientError) as info:
        client.query_raw(client.keys.plan, f'{{"start": [{big}, 1], "goal": [2, 2]}}'.encode(), timeout=10)
    assert info.value.code == ErrorCode.MALFORMED_JSON
    assert client.plan(START, GOAL, params=FAST).status is PlanStatus.OK


def test_settle_heap_takes_the_start_up_objects_out_of_every_later_full_collection() -> None:
    """``serve`` freezes what is alive when it is ready: an object made before is no longer among those the
    collector scans (``gc.get_objects``), one made after still is; unfrozen again, the first is back."""
    import gc

    from service.server.daemon import settle_heap

    before = [["start-up"]]
    try:
        frozen = settle_heap()
        after = [["later"]]
        assert frozen >= 1 and gc.get_freeze_count() == frozen
        scanned = {id(o) for o in gc.get_objects()}
        assert id(before) not in scanned and id(after) in scanned
    finally:
        gc.unfreeze()
    assert id(before) in {id(o) for o in gc.get_objects()}
