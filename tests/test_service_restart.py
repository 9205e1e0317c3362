"""Crashes and restarts: a daemon killed with SIGKILL and started again on its recording directory continues
with the same world (every obstacle update it had applied) and the robots' active goals."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from planner_core.world.obstacles import World
from planner_core.world.safety import check_path
from schemas import (
    AddCircle,
    AppliedInput,
    MoveCircle,
    ObstacleUpdate,
    PlannerParams,
    PlanStatus,
    RemoveCircle,
    StatusReply,
)
from service.client import Client
from service.recording.recorder import Recorder
from service.recording.restore import find_history
from service.replay import replay_file
from service.server.engine import MapEngine
from service.wire.keys import MapKeys
from tests.service_support import SCALE, TWO_WAYS, DaemonProcess

FAST = PlannerParams(homotopies=2, max_knots=2, max_nm_iterations=60)
START, GOAL = TWO_WAYS["start"], TWO_WAYS["goal"]


def on_dir_with(tmp: Path, directory: Path, *extra: str) -> DaemonProcess:
    """A daemon recording into ``directory`` (one file per run): the restart setup of the README."""
    return DaemonProcess(tmp, record=False, extra=("--record", str(directory), *extra)).start()


def wait_status(c: Client, ready, timeout: float = 20.0) -> StatusReply:  # noqa: ANN001 - predicate
    deadline = time.monotonic() + timeout
    while True:
        status = c.status()
        if ready(status) or time.monotonic() > deadline:
            return status
        time.sleep(0.02)


def idle(status: StatusReply) -> bool:
    """Nothing waits and nothing runs: the state can no longer change by itself."""
    t = status.timings
    return t.queue_depth == 0 and t.replans_pending == 0 and not t.worker_busy


def world_after(updates: list) -> World:
    """TWO_WAYS after the batches ``updates`` (the ones that apply)."""
    circles = {str(k): c for k, c in enumerate(TWO_WAYS["circles"])}
    for ops in updates:
        if all(op.op == "add" or op.id in circles for op in ops):
            for op in ops:
                if op.op == "remove":
                    del circles[op.id]
                else:
                    circles[op.id] = list(op.circle)
    return World(np.asarray(list(circles.values()), float), np.asarray(TWO_WAYS["bounds"], float),
                 TWO_WAYS["robot_radius"], tuple(circles))


def world_and_goals(status: StatusReply) -> tuple:
    """What must survive: revision, circle count, and per robot its goal, position, status and class."""
    return status.revision, status.circles, [(r.robot_id, r.goal, r.pose, r.status, [tuple(h) for h in r.homotopy])
                                             for r in status.robots]


def same_path(a: list, b: list) -> bool:
    pa, pb = np.asarray(a, float), np.asarray(b, float)
    return pa.shape == pb.shape and float(np.abs(pa - pb).max()) <= 1e-6 * SCALE


@pytest.mark.timeout(150)
@pytest.mark.parametrize("every", ["0", "0.02"])
def test_sigkill_then_restart_on_the_same_directory_keeps_every_applied_update_and_goal(tmp_path: Path,
                                                                                       every: str) -> None:
    """every = 0: the restart re-runs the whole history; 0.02: it starts from the newest checkpoint (one after
    every 20 ms of worker time) and re-runs the inputs after it."""
    rec = tmp_path / "rec"

    def on_dir(tmp: Path, directory: Path, *extra: str) -> DaemonProcess:
        return on_dir_with(tmp, directory, "--checkpoint-after", every, *extra)

    updates = [[AddCircle(op="add", id=f"rock{i}", circle=(3.0 + 2.5 * i, 8.6, 0.4))] for i in range(5)]
    updates += [[MoveCircle(op="move", id="rock0", circle=(3.0, 1.4, 0.4))], [RemoveCircle(op="remove", id="2")],
                [RemoveCircle(op="remove", id="never-there")]]  # refused: not part of the world
    applied = len(updates) - 1

    first = on_dir(tmp_path, rec)
    try:
        with first.client() as c:
            paths = c.follow_paths("r1")
            c.set_goal("r1", START, GOAL, params=FAST)
            path = paths.wait_for(lambda u: u.reason == "goal", timeout=20).path
            for ops in updates:
                c.send_obstacles(ops)
            c.send_pose("r1", path[len(path) // 4])
            c.set_goal("r2", (1.0, 1.0), (19.0, 9.0), params=FAST)
            before = wait_status(c, lambda s: s.revision == applied and len(s.robots) == 2
                                 and idle(s) and s.robots[0].pose == tuple(path[len(path) // 4]))
            query = c.plan((2.0, 8.0), (18.0, 2.0), params=FAST)
    finally:
        first.kill()  # SIGKILL right after the status showed it all: no footer, no final flush
    assert first.proc.returncode == -9
    assert before.revision == applied and before.circles == 3 + 5 - 1
    assert [r.robot_id for r in before.robots] == ["r1", "r2"] and query.status is PlanStatus.OK

    second = on_dir(tmp_path, rec)
    try:
        restored = "".join(second.output)
        assert "map t restored from" in restored
        assert ("a checkpoint at revision" in restored) == (every != "0")
        with second.client() as c:
            after = c.status()
            assert world_and_goals(after) == world_and_goals(before)
            again = c.plan((2.0, 8.0), (18.0, 2.0), params=FAST)
            assert again.revision == query.revision and again.status is PlanStatus.OK
            if every == "0":  # the same graph, grown by the same updates: the same plan
                assert same_path(again.path, query.path)
            else:  # the graph is built anew on the checkpoint's world: the same class, a valid path
                assert again.homotopy == query.homotopy
                assert check_path(world_after(updates), np.asarray(again.path), (2.0, 8.0), (18.0, 2.0)).valid
            # the restored goal is live: an update across r1's way (whichever class it drives) is published
            paths = c.follow_paths("r1")
            r1 = next(r for r in after.robots if r.robot_id == "r1")
            assert r1.status is PlanStatus.OK and r1.path_points > 0
            c.send_obstacles([AddCircle(op="add", id="late", circle=(12.0, 5.0, 5.1))])  # floor to ceiling
            repaired = paths.wait_for(lambda u: u.revision == applied + 1, timeout=20)
            assert repaired.robot_id == "r1" and repaired.reason == "update"
            assert repaired.status is PlanStatus.NO_VALID_PATH
            later = wait_status(c, lambda s: s.revision == applied + 1 and idle(s))
    finally:
        second.kill()

    # both runs' files replay identically: the first one's checkpoints equal the replayed state, the second
    # one continues from the state it was restored to
    for run in sorted(rec.glob("*.mcap")):
        report = replay_file(run)
        assert report.equal, report.summary()
        assert report.inputs > 0

    third = on_dir(tmp_path, rec)  # a restart of a restart: the second run's file holds the whole history
    try:
        with third.client() as c:
            assert world_and_goals(c.status()) == world_and_goals(later)
    finally:
        third.terminate()

    fresh = on_dir(tmp_path, rec, "--fresh")
    try:
        with fresh.client() as c:
            status = c.status()
            assert (status.revision, status.circles, status.robots) == (0, 3, [])
    finally:
        fresh.terminate()


def test_a_file_cut_before_the_checkpoint_it_started_from_is_passed_over_for_the_one_before(tmp_path: Path) -> None:
    """A restarted daemon killed before its starting checkpoint reached the file: that file is unusable, and
    the history comes from the file before it (which still holds everything)."""
    keys = MapKeys("t")
    engine = MapEngine("t", world_after([]), defer_replans=True)
    initial = engine.snapshot()
    update = ObstacleUpdate(seq=1, ops=[AddCircle(op="add", id="rock", circle=(5.0, 8.0, 0.5))])
    older = Recorder(tmp_path / "splinenav-20260101-000000-000000.mcap")
    older.write(keys.world, initial)
    older.write(keys.obstacles, update, sequence=1)
    older.write(keys.applied, AppliedInput(map="t", rx=1, topic=keys.obstacles, kind="obstacles"))
    older.close()
    newer = Recorder(tmp_path / "splinenav-20260101-000001-000000.mcap")
    newer.write(keys.world, initial.model_copy(update={"from_checkpoint": True}))  # and then the kill
    newer.close()
    history = find_history(tmp_path, initial)
    assert history is not None and history.file.name.startswith("splinenav-20260101-000000")
    assert [a.rx for a, _ in history.inputs] == [1] and history.checkpoint is None
