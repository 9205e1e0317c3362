"""Recording, clean shutdown, crash safety and replay: a daemon run is recorded and replays without differences."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from schemas import AddCircle, MoveCircle, PlannerParams, PlanStatus, RemoveCircle
from service.cli.main import main
from service.recording.recorder import read_recording
from service.replay import replay_file
from tests.service_support import TWO_WAYS, DaemonProcess

FAST = PlannerParams(homotopies=2, max_knots=2, max_nm_iterations=60)
START, GOAL = TWO_WAYS["start"], TWO_WAYS["goal"]


def rrd_timelines(path: Path) -> dict[str, set[str]]:
    """Entity path -> timelines, read with rerun's own reader (after ``rerun rrd verify``)."""
    import subprocess
    import sys

    from rerun.chunk import RrdReader

    rerun = Path(sys.executable).with_name("rerun")
    verify = subprocess.run([str(rerun), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=60)
    assert verify.returncode == 0, verify.stdout + verify.stderr
    out: dict[str, set[str]] = {}
    for chunk in RrdReader(path).stream():
        out.setdefault(str(chunk.entity_path).lstrip("/"), set()).update(chunk.timeline_names)
    return out


def drive_a_session(daemon: DaemonProcess) -> int:
    """Goals, poses, updates (one refused), queries; returns the number of path updates seen."""
    with daemon.client() as c:
        paths = c.follow_paths()
        c.set_goal("a", START, GOAL, params=FAST)
        first = paths.wait_for(lambda u: u.robot_id == "a", timeout=20)
        c.set_goal("b", (1.0, 1.0), (19.0, 9.0), params=FAST)
        c.send_obstacles([AddCircle(op="add", id="rock", circle=(10.0, 8.3, 1.9))])
        c.send_pose("a", first.path[len(first.path) // 3])
        c.send_obstacles([MoveCircle(op="move", id="rock", circle=(10.0, 1.7, 1.9))])
        c.send_obstacles([RemoveCircle(op="remove", id="not-there")])
        assert c.plan(START, GOAL, params=FAST).status is PlanStatus.OK
        c.send_obstacles([RemoveCircle(op="remove", id="rock")])
        assert c.plan((2.0, 8.0), (18.0, 2.0), params=FAST).status is PlanStatus.OK
        c.status()
        time.sleep(0.3)
        return 1 + len(paths.drain())


def test_sigterm_exits_cleanly_and_the_recording_replays_identically(tmp_path: Path,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    daemon = DaemonProcess(tmp_path).start()
    try:
        seen = drive_a_session(daemon)
    finally:
        code = daemon.terminate()
    assert code == 0, "".join(daemon.output)
    assert "stopped" in "".join(daemon.output)
    recording = read_recording(daemon.recording)
    assert not recording.truncated, recording.error  # the footer was written: closed cleanly
    topics = {m.topic for m in recording.messages}
    prefix = "splinenav/t"
    assert {f"{prefix}/world", f"{prefix}/inputs/obstacles", f"{prefix}/inputs/goal", f"{prefix}/inputs/pose",
            f"{prefix}/robots/a/path", f"{prefix}/inputs/plan", f"{prefix}/plan/reply", f"{prefix}/status",
            f"{prefix}/iterations", f"{prefix}/errors", f"{prefix}/applied",
            f"{prefix}/inputs/replan"} <= topics  # the deferred replans, recorded as the inputs they are
    # inputs are on one channel per kind: a robot key gets a channel only for the paths the daemon sends it
    assert not {t for t in topics if t.startswith(f"{prefix}/robots/") and not t.endswith("/path")}
    keys = {m.data["topic"] for m in recording.messages if m.schema == "AppliedInput"}
    assert {f"{prefix}/robots/a/goal", f"{prefix}/robots/b/goal", f"{prefix}/robots/a/replan"} <= keys
    schemas = {m.topic: m.schema for m in recording.messages}
    assert schemas[f"{prefix}/robots/a/path"] == "PathUpdate" and schemas[f"{prefix}/plan/reply"] == "PlanReply"
    published = [m for m in recording.messages if m.schema == "PathUpdate"]
    assert len(published) >= seen >= 3
    report = replay_file(daemon.recording)
    assert report.equal, report.summary()
    assert report.inputs >= 8 and report.outputs >= len(published) + 2  # paths, 2 replies, the refusal
    rrd = tmp_path / "replay.rrd"
    assert main(["replay", str(daemon.recording), "--rrd", str(rrd)]) == 0
    assert "no differences" in capsys.readouterr().out
    timelines = rrd_timelines(rrd)
    for entity in ("t/obstacles", "t/voronoi", "t/robots/a/path", "t/robots/b/candidates", "t/robots/a/pose",
                   "t/queries/path", "t/optimizer/spline", "t/cost/total"):
        assert {"iteration", "log_time"} <= timelines.get(entity, set()), (entity, sorted(timelines))


def test_replay_reports_a_difference(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A recording whose world was tampered with replays differently, and replay says where."""
    from mcap.writer import Writer  # rewrite the file with a shifted initial obstacle

    daemon = DaemonProcess(tmp_path).start()
    try:
        with daemon.client() as c:
            assert c.plan(START, GOAL, params=FAST).status is PlanStatus.OK
    finally:
        daemon.terminate()
    recording = read_recording(daemon.recording)
    tampered = tmp_path / "tampered.mcap"
    import json

    with open(tampered, "wb") as f:
        w = Writer(f)
        w.start()
        ids: dict[str, int] = {}
        for m in recording.messages:
            if m.schema not in ids:
                ids[m.schema] = w.register_schema(m.schema, "jsonschema", b"{}")
            channel = w.register_channel(m.topic, "json", ids[m.schema])
            data = dict(m.data)
            if m.schema == "MapSnapshot":
                data["circles"] = [[10.0, 5.0, 2.5], *data["circles"][1:]]
            w.add_message(channel, m.log_time_ns, json.dumps(data).encode(), m.log_time_ns, m.sequence)
        w.finish()
    assert main(["replay", str(tampered)]) == 1
    out = capsys.readouterr().out
    assert "difference" in out and "splinenav/t/plan" in out


def test_sigkill_leaves_a_recording_that_replays_up_to_its_end(tmp_path: Path) -> None:
    daemon = DaemonProcess(tmp_path).start()
    try:
        drive_a_session(daemon)
        time.sleep(1.2)  # the recorder flushes at least every 0.5 s
    finally:
        daemon.kill()  # SIGKILL: no footer, no goodbye
    assert daemon.proc.returncode == -9
    recording = read_recording(daemon.recording)
    assert recording.truncated
    assert sum(m.schema == "AppliedInput" for m in recording.messages) >= 8
    assert any(m.schema == "PlanReply" for m in recording.messages)
    report = replay_file(daemon.recording)
    assert report.truncated and report.equal, report.summary()
    assert report.inputs >= 8
    # cut it again in the middle of a chunk: still read and replayed up to where it ends
    data = daemon.recording.read_bytes()
    half = tmp_path / "half.mcap"
    half.write_bytes(data[: int(len(data) * 0.6)])
    partial = replay_file(half)
    assert partial.truncated and partial.equal, partial.summary()
    assert 0 < partial.inputs <= report.inputs
