"""``splinenav demo`` end to end: the robot arrives, the recording replays, the .rrd loads in rerun's reader."""

from __future__ import annotations

import collections
import os
import subprocess
import sys
from pathlib import Path

import pytest

from service.recording.recorder import read_recording
from tests.service_support import REPO

ENTITIES = ["demo/obstacles", "demo/voronoi", "demo/robots/r1/path", "demo/robots/r1/via_points",
            "demo/robots/r1/candidates", "demo/robots/r1/pose", "demo/optimizer/spline",
            "demo/optimizer/via_points", "demo/cost/T", "demo/cost/R", "demo/cost/L", "demo/cost/A",
            "demo/cost/total"]


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> tuple[subprocess.CompletedProcess, Path]:
    out = tmp_path_factory.mktemp("demo")
    proc = subprocess.run([sys.executable, "-m", "service.cli", "demo", "--out-dir", str(out), "--no-figures"],
                          cwd=REPO, capture_output=True, text=True, timeout=240,
                          env={**os.environ, "PYTHONUNBUFFERED": "1"})
    return proc, out


def test_demo_drives_to_the_goal_through_replans(demo: tuple[subprocess.CompletedProcess, Path]) -> None:
    proc, out = demo
    assert proc.returncode == 0, proc.stdout + proc.stderr
    text = proc.stdout
    assert "arrived" in text and "replay identical" in text
    replans = int(text.split("replans ")[1].split(",")[0])
    assert replans >= 3  # two gaps closed in front of the robot, one boulder on its way
    assert "now through the gap" in text
    (mcap,) = out.glob("demo-*.mcap")
    recording = read_recording(mcap)
    assert not recording.truncated
    assert sum(m.schema == "PathUpdate" and m.data["reason"] == "update" for m in recording.messages) >= 3


def test_demo_rrd_verifies_and_holds_the_entities_on_both_timelines(
        demo: tuple[subprocess.CompletedProcess, Path]) -> None:
    from rerun.chunk import RrdReader

    _, out = demo
    (rrd,) = out.glob("demo-*.rrd")
    rerun = Path(sys.executable).with_name("rerun")
    verify = subprocess.run([str(rerun), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60)
    assert verify.returncode == 0, verify.stdout + verify.stderr
    timelines: dict[str, set[str]] = collections.defaultdict(set)
    for chunk in RrdReader(rrd).stream():
        timelines[str(chunk.entity_path).lstrip("/")].update(chunk.timeline_names)
    for entity in ENTITIES:
        assert {"iteration", "log_time"} <= timelines.get(entity, set()), (entity, sorted(timelines))
