"""Scheduling in a live daemon (real zenoh sessions on 127.0.0.1, multicast scouting off): no client's plan query
stalls another's, and a goal's first path never holds up a world update, and is valid in the world it is taken in.

The daemon runs in this process (``Daemon(...).start()`` with a session of its own on a free loopback port) so
that a test can hold a planning job at a known point; clients are ordinary ``Client`` sessions. Every path is
checked with ``tests.exact`` (brute force, no code shared with the planner) against the world the test sent.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from schemas import AddCircle, PlannerParams, PlanStatus, Scenario
from service.bench.worlds import forest, free_points
from service.client import Client, ClientError
from service.server.daemon import Daemon, DaemonConfig, MapSpec
from service.server.engine import MapEngine
from service.wire.zconfig import free_port
from tests.exact import assert_valid_path
from tests.service_support import TWO_WAYS

EXPENSIVE = PlannerParams(homotopies=8, max_knots=32, max_nm_iterations=5000, optimizer="nelder-mead",
                          time_budget_s=30)
CHEAP = PlannerParams(homotopies=1, max_knots=2, max_nm_iterations=40)


def serve(tmp_path: Path, scenario: Scenario) -> Daemon:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    return Daemon(DaemonConfig(maps=[MapSpec("s", scenario)], listen=[endpoint], record=tmp_path / "run.mcap",
                               scouting=False)).start()


def endpoint(daemon: Daemon) -> str:
    return daemon.config.listen[0]


@pytest.fixture
def forest_daemon(tmp_path: Path) -> Iterator[Daemon]:
    d = serve(tmp_path, forest())
    yield d
    d.close()


def test_a_cheap_plan_query_is_answered_while_another_clients_expensive_one_runs(forest_daemon: Daemon) -> None:
    svc = forest_daemon.maps["s"]
    points = free_points(forest(), 4, 3)
    events: list[str] = []
    expensive_done = threading.Event()

    def hostile() -> None:
        with Client("s", [endpoint(forest_daemon)], timeout=120) as c:
            try:
                c.plan(points[0], points[1], params=EXPENSIVE, request_id="expensive", timeout=120)
                events.append("expensive answered")
            except ClientError as exc:  # the daemon closing under it (the end of this test) answers BUSY
                events.append(f"expensive {exc.code}")
            expensive_done.set()

    thread = threading.Thread(target=hostile, daemon=True)
    thread.start()
    # the expensive query is computing: its pool job has passed pause points (cost evaluations)
    wait = threading.Event()
    for _ in range(6000):
        if svc.queries.stats()["pauses"] > 10 or expensive_done.is_set():
            break
        wait.wait(0.01)
    assert svc.queries.stats()["pauses"] > 10 and not expensive_done.is_set(), "the expensive query did not start"
    with Client("s", [endpoint(forest_daemon)], timeout=120) as polite:
        reply = polite.plan(points[2], points[3], params=CHEAP, request_id="cheap", timeout=120)
        events.append("cheap answered")
    assert reply.status is PlanStatus.OK and reply.request_id == "cheap"
    circles = np.asarray(forest().circles, float)
    assert_valid_path(np.asarray(reply.path), circles, forest().bounds, forest().robot_radius, points[2], points[3])
    assert events == ["cheap answered"], events  # the expensive one is still running: it did not stall this one
    stats = svc.queries.stats()
    assert stats["preempted"] >= 1 and stats["admitted"] == 1  # it handed its turn over, and waits to go on
    forest_daemon.close()  # stops the expensive query at its next pause point: answered BUSY, not left hanging
    assert expensive_done.wait(60) and events[-1] == "expensive BUSY"


@pytest.mark.parametrize("blocking", [True, False], ids=["update-blocks-it", "update-elsewhere"])
def test_a_world_update_is_applied_while_a_goals_first_path_is_computed(tmp_path: Path, blocking: bool,
                                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    """The first path is held in the planning pool (computed on the world before the update) until the update
    is applied: the update does not wait for it; the path the robot then gets is valid in the newer world."""
    daemon = serve(tmp_path, Scenario.model_validate(TWO_WAYS))
    computed, release = threading.Event(), threading.Event()
    held: dict[str, Any] = {}
    real = MapEngine.first_path_on

    def first_path_on(snap: Any, message: Any, interrupt: Any = None) -> Any:
        outcome = real(snap, message, interrupt)
        held.update(outcome=outcome, revision=snap.revision)
        computed.set()
        assert release.wait(60)  # the pool job holds here while the test sends and applies an update
        return outcome

    monkeypatch.setattr(MapEngine, "first_path_on", staticmethod(first_path_on))
    start, goal = TWO_WAYS["start"], TWO_WAYS["goal"]
    try:
        with Client("s", [endpoint(daemon)], timeout=30) as c:
            paths = c.follow_paths("r")
            c.set_goal("r", start, goal, params=CHEAP)
            assert computed.wait(60)
            first = held["outcome"]
            assert first.status is PlanStatus.OK and held["revision"] == 0
            mid = first.path[len(first.path) // 2]
            rock = (float(mid[0]), float(mid[1]), 0.4) if blocking else (3.0, 8.5, 0.3)
            c.send_obstacles([AddCircle(op="add", id="rock", circle=rock)])
            for _ in range(3000):  # the update is applied while the first path waits in the pool
                if c.status().revision == 1:
                    break
                computed.wait(0.01)
            assert c.status().revision == 1 and not c.status().robots  # applied; the robot has no path yet
            release.set()
            update = paths.get(timeout=30)
    finally:
        release.set()
        daemon.close()
    assert update.reason == "goal" and update.status is PlanStatus.OK and update.revision == 1
    circles = np.asarray([*TWO_WAYS["circles"], rock], float)
    assert_valid_path(np.asarray(update.path), circles, TWO_WAYS["bounds"], TWO_WAYS["robot_radius"], start, goal)
    taken = np.array_equal(np.asarray(update.path), first.path)
    assert taken is not blocking  # a blocked first path is computed again in the newer world; a valid one is taken
    from service.replay import replay_file

    report = replay_file(tmp_path / "run.mcap")  # a replay plans the first path on revision 0 too, and agrees
    assert report.equal, report.summary()
