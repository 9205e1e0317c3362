"""rerun: every .rrd carries the default blueprint (a 2D view per map, the optimiser, the cost terms, the
``iteration`` timeline), what never changes is static, and a replay's cost series (sent as columns) are the
recorded iterations' costs, in order."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from rerun.chunk import RrdReader

from schemas import PlannerParams
from service.cli import main
from service.recorder import iter_recording
from tests.service_support import TWO_WAYS, DaemonProcess

FAST = PlannerParams(homotopies=2, max_knots=2, max_nm_iterations=60)


def blueprint_of(path: Path) -> tuple[dict[str, str], list[str]]:
    """View name -> origin, and the time panel's timeline, read from the file's blueprint store."""
    reader = RrdReader(path)
    stores = list(reader.blueprints())
    assert len(stores) == 1, "no default blueprint in the file"
    views: dict[str, str] = {}
    timeline: list[str] = []
    for chunk in reader.stream(store=stores[0]):
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if "ViewBlueprint:display_name" in names:
            for name, origin in zip(batch.column("ViewBlueprint:display_name").to_pylist(),
                                    batch.column("ViewBlueprint:space_origin").to_pylist(), strict=True):
                views[name[0]] = origin[0]
        if "TimePanelBlueprint:timeline" in names:
            timeline += [t[0] for t in batch.column("TimePanelBlueprint:timeline").to_pylist()]
    return views, timeline


def chunks_by_entity(path: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    for chunk in RrdReader(path).stream():
        out.setdefault(str(chunk.entity_path).lstrip("/"), []).append(chunk)
    return out


def test_live_views_have_the_blueprint_and_static_styles(tmp_path: Path) -> None:
    rrd = tmp_path / "live.rrd"
    other = tmp_path / "other-scene.json"
    other.write_text(json.dumps(TWO_WAYS), encoding="utf-8")
    daemon = DaemonProcess(tmp_path, extra=("--rerun", f"save:{rrd}", "--map", f"u={other}")).start()
    try:
        with daemon.client() as c:
            paths = c.follow_paths()
            c.set_goal("a", TWO_WAYS["start"], TWO_WAYS["goal"], params=FAST)
            paths.wait_for(lambda u: u.robot_id == "a", timeout=20)
            time.sleep(0.2)
    finally:
        assert daemon.terminate() == 0, "".join(daemon.output)
    views, timeline = blueprint_of(rrd)
    for m in ("t", "u"):
        assert views[f"{m}: world and robots"] == m and views[f"{m}: optimiser"] == m
        assert views[f"{m}: cost terms"] == f"{m}/cost"
    assert timeline == ["iteration"]
    chunks = chunks_by_entity(rrd)
    for entity in ("t/bounds", "u/bounds"):
        assert chunks[entity] and all(c.is_static for c in chunks[entity]), entity  # logged once, static
    for term in ("T", "R", "L", "A", "total"):
        styles = [c for c in chunks[f"t/cost/{term}"] if "SeriesLines:names" in c.to_record_batch().schema.names]
        assert len(styles) == 1 and styles[0].is_static
        values = [c for c in chunks[f"t/cost/{term}"] if not c.is_static]
        assert values and all({"iteration", "log_time"} <= set(c.timeline_names) for c in values)
    assert not any(c.is_static for c in chunks["t/obstacles"])  # obstacles move: not static


def test_replay_sends_the_cost_series_as_the_recorded_columns(tmp_path: Path) -> None:
    daemon = DaemonProcess(tmp_path).start()
    try:
        with daemon.client() as c:
            paths = c.follow_paths()
            c.set_goal("a", TWO_WAYS["start"], TWO_WAYS["goal"], params=FAST)
            paths.wait_for(lambda u: u.robot_id == "a", timeout=20)
            c.plan((2.0, 8.0), (18.0, 2.0), params=FAST)
            time.sleep(0.2)
    finally:
        assert daemon.terminate() == 0
    rrd = tmp_path / "replay.rrd"
    assert main(["replay", str(daemon.recording), "--rrd", str(rrd)]) == 0
    recorded = [(m.data["seq"], m.data["cost"]["total"]) for m in iter_recording(daemon.recording)
                if m.schema == "IterationMessage"]
    assert len(recorded) >= 5
    rows = []
    for chunk in chunks_by_entity(rrd)["t/cost/total"]:
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        rows += zip(batch.column("iteration").to_pylist(),
                    [v[0] for v in batch.column("Scalars:scalars").to_pylist()], strict=True)
    rows.sort()
    recorded.sort()
    assert [seq for seq, _ in rows] == [seq for seq, _ in recorded]  # one row per recorded iteration
    assert [v for _, v in rows] == pytest.approx([v for _, v in recorded], rel=1e-9)
    views, timeline = blueprint_of(rrd)
    assert views["t: cost terms"] == "t/cost" and timeline == ["iteration"]
