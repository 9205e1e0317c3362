"""zenoh liveliness and encodings, with real sessions on 127.0.0.1 (no scouting): daemons and robots are seen
alive, a robot whose token goes away is dropped after the grace period (through a recorded input, so replay
and restart agree), a token back in time keeps it, payloads say application/json, and a late follower gets
a robot's current path at once."""

from __future__ import annotations

import queue
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import zenoh

from schemas import ErrorCode, PlannerParams, PlanStatus, StatusReply
from service.client import Client
from service.recording.recorder import read_recording
from service.replay import replay_file
from service.wire.keys import MapKeys
from service.wire.zconfig import make_config
from tests.service_support import TWO_WAYS, DaemonProcess

FAST = PlannerParams(homotopies=2, max_knots=2, max_nm_iterations=60)
START, GOAL = TWO_WAYS["start"], TWO_WAYS["goal"]


def wait_until(check: Callable[[], bool], timeout: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if check():
            return True
        time.sleep(0.05)
    return check()


def robots(c: Client) -> set[str]:
    return {r.robot_id for r in c.status().robots}


def goal(c: Client, robot: str, start: tuple = START) -> None:
    paths = c.follow_paths(robot)
    c.set_goal(robot, start, GOAL, params=FAST)
    assert paths.get(timeout=20).status is PlanStatus.OK
    paths.close()


def test_daemons_and_robots_are_seen_alive(tmp_path: Path) -> None:
    daemon = DaemonProcess(tmp_path, record=False).start()
    try:
        with daemon.client() as watcher, daemon.client() as robot:
            live = watcher.live()
            assert live["map"] == "t" and len(live["daemons"]) == 1 and live["robots"] == []
            robot.declare_robot("r1")
            assert wait_until(lambda: watcher.live()["robots"] == ["r1"])
            robot.release_robot("r1")
            assert wait_until(lambda: watcher.live()["robots"] == [])
            with Client("other", [daemon.endpoint], timeout=20) as elsewhere:
                assert elsewhere.live()["daemons"] == []  # the daemon serves t only
    finally:
        daemon.terminate()


def test_a_robot_whose_token_goes_is_dropped_and_replay_agrees(tmp_path: Path) -> None:
    daemon = DaemonProcess(tmp_path, extra=("--liveliness-grace", "0.3", "--max-robots", "1")).start()
    try:
        with daemon.client() as watcher:
            errors = watcher.follow_errors()
            with daemon.client() as robot:
                robot.declare_robot("r1")
                goal(robot, "r1")
                watcher.set_goal("r2", START, GOAL, params=FAST)  # the map is full
                refusal = errors.wait_for(lambda e: "r2" in e.key, timeout=20)
                assert refusal.code == ErrorCode.LIMIT_EXCEEDED
            # the robot's session closed: its token went with it
            assert wait_until(lambda: "r1" not in robots(watcher)), "r1 was never dropped"
            goal(watcher, "r2")  # its place is free again
            assert robots(watcher) == {"r2"}
    finally:
        assert daemon.terminate() == 0
    recording = read_recording(daemon.recording)
    gone = [m for m in recording.messages if m.schema == "RobotGone"]
    assert len(gone) == 1 and gone[0].topic == MapKeys("t").input("drop")
    assert gone[0].data["grace_s"] == 0.3 and gone[0].sequence > 0
    applied = [m for m in recording.messages if m.schema == "AppliedInput" and m.data["kind"] == "drop"]
    assert [a.data["rx"] for a in applied] == [gone[0].sequence]
    report = replay_file(daemon.recording)
    assert report.equal, report.summary()


def test_a_token_back_within_the_grace_period_keeps_the_robot(tmp_path: Path) -> None:
    grace = 1.5
    daemon = DaemonProcess(tmp_path, record=False, extra=("--liveliness-grace", str(grace))).start()
    try:
        with daemon.client() as watcher, daemon.client() as robot:
            robot.declare_robot("r1")
            goal(robot, "r1")
            goal(watcher, "quiet")  # never declared a token: never dropped
            robot.release_robot("r1")
            robot.declare_robot("r1")  # back at once (a reconnect)
            assert wait_until(lambda: watcher.live()["robots"] == ["r1"])
            time.sleep(grace + 1.0)
            assert robots(watcher) == {"r1", "quiet"}
            robot.release_robot("r1")
            assert wait_until(lambda: robots(watcher) == {"quiet"})
    finally:
        daemon.terminate()


def test_a_restart_after_the_drop_does_not_bring_the_robot_back(tmp_path: Path) -> None:
    directory = tmp_path / "rec"
    extra = ("--record", str(directory), "--liveliness-grace", "0.2")
    first = DaemonProcess(tmp_path, record=False, extra=extra).start()
    try:
        with first.client() as watcher:
            goal(watcher, "stays")
            with first.client() as robot:
                robot.declare_robot("leaves")
                goal(robot, "leaves", start=(1.0, 1.0))
            assert wait_until(lambda: robots(watcher) == {"stays"})
            time.sleep(0.8)  # the recorder flushes at least every 0.5 s
    finally:
        first.kill()  # a crash: the restart re-runs the recorded inputs, the drop among them
    second = DaemonProcess(tmp_path, record=False, extra=extra).start()
    try:
        assert "restored" in "".join(second.output)
        with second.client() as watcher:
            assert robots(watcher) == {"stays"}
    finally:
        second.terminate()


def test_a_robot_that_died_while_no_daemon_ran_is_dropped_after_the_restart(tmp_path: Path) -> None:
    """The token's disappearance happened while no daemon watched: the restarted daemon knows from the recording
    that the robot held one, expects it again, and drops the robot when it does not come within the grace;
    a robot that never held a token is kept, one whose token is still there is kept."""
    directory = tmp_path / "rec"
    # time for the survivor to reconnect, also on a loaded 2-core machine (the zenoh client retries its endpoint)
    extra = ("--record", str(directory), "--liveliness-grace", "8")
    first = DaemonProcess(tmp_path, record=False, extra=extra).start()
    survivor = None
    try:
        with first.client() as watcher:
            goal(watcher, "no-token")
            ghost = first.client()
            ghost.declare_robot("ghost")
            goal(ghost, "ghost", start=(1.0, 1.0))
            survivor = first.client()
            survivor.declare_robot("survivor")
            goal(survivor, "survivor", start=(1.0, 9.0))
            time.sleep(0.8)  # the recorder flushes at least every 0.5 s
        first.kill()
        ghost.close()  # its robot dies during the outage: no daemon sees the token go
        second = DaemonProcess(tmp_path, record=False, extra=extra)
        at = second.argv.index("--listen") + 1
        second.argv[at], second.endpoint = first.endpoint, first.endpoint  # where the survivor reconnects to
        second.start()
        try:
            with Client("t", [second.endpoint], timeout=20) as watcher:
                assert wait_until(lambda: robots(watcher) == {"no-token", "survivor"}, timeout=40), robots(watcher)
        finally:
            assert second.terminate() == 0
    finally:
        first.kill()
        if survivor is not None:
            survivor.close()
    newest = sorted(directory.glob("*.mcap"))[-1]
    assert replay_file(newest).equal  # the drop is an input of the second run, replayed as such


def test_payloads_say_json_and_a_late_follower_gets_the_current_path(tmp_path: Path) -> None:
    daemon = DaemonProcess(tmp_path, record=False).start()
    samples: queue.Queue[zenoh.Sample] = queue.Queue()
    try:
        with zenoh.open(make_config(mode="client", connect=[daemon.endpoint])) as session, daemon.client() as c:
            sub = session.declare_subscriber("splinenav/t/robots/*/path", samples.put)
            c.status()  # the subscription is known before the goal
            goal(c, "r1")
            sample = samples.get(timeout=20)
            assert sample.encoding == zenoh.Encoding.APPLICATION_JSON
            replies = list(session.get("splinenav/t/status", timeout=10))
            assert replies[0].ok.encoding == zenoh.Encoding.APPLICATION_JSON
            StatusReply.model_validate_json(replies[0].ok.payload.to_bytes())
            sub.undeclare()
            # the goal's first path is refined in the background: wait until the robot's path is settled
            assert wait_until(lambda: (lambda s: s.timings.replans_pending == 0 and not s.timings.worker_busy)(
                c.status())), "the goal's replans never finished"
            with daemon.client() as late:
                published = c.status().robots[0]
                current = late.current_path("r1")
                assert current is not None and current.robot_id == "r1"
                assert current.revision == published.revision and len(current.path) == published.path_points
                assert late.current_path("nobody") is None
                follower = late.follow_paths("r1", current=True)
                assert follower.get(timeout=1).seq == current.seq  # at once, not at the next change
                assert [u.robot_id for u in late.current_paths()] == ["r1"]
    finally:
        daemon.terminate()


@pytest.mark.parametrize("grace", ["-1", "nan", "inf"])
def test_a_bad_grace_period_is_refused(grace: str, capsys: pytest.CaptureFixture[str]) -> None:
    from service.cli.main import main

    assert main(["serve", "--record", "off", "--liveliness-grace", grace]) == 2
    assert "--liveliness-grace" in capsys.readouterr().err
