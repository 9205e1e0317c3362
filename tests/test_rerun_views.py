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
from service.cli.main import main
from service.recording.recorder import read_recording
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


def cost_rows(path: Path, entity: str) -> list[tuple[int, float, float]]:
    rows = []
    for chunk in chunks_by_entity(path).get(entity, []):
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        rows += zip(batch.column("iteration").to_pylist(), batch.column("log_time").cast("int64").to_pylist(),
                    [v[0] for v in batch.column("Scalars:scalars").to_pylist()], strict=True)
    return sorted(rows)


def test_series_sent_as_columns_are_the_logged_iterations(tmp_path: Path) -> None:
    """Views in column mode (the replay's): every iteration's terms at its sequence and time, once."""
    import numpy as np

    from schemas import CostTerms, IterationMessage
    from service.views.rerun_log import open_views

    rrd = tmp_path / "columns.rrd"
    views = open_views(f"save:{rrd}", maps=["m"], columns=True)
    rng = np.random.default_rng(7)
    logged = []
    for seq in rng.permutation(40) + 1:  # out of order on purpose: the columns keep each row's own index
        terms = rng.uniform(0, 10, 4)
        cost = CostTerms(T=terms[0], R=terms[1], L=terms[2], A=terms[3], total=float(terms.sum()))
        t = 1000.0 + float(seq)
        views.iteration(IterationMessage(map="m", context="robot:a", seq=int(seq), iteration=int(seq),
                                         via_points=[], path=[[0, 0], [1, 1]], cost=cost, evaluations=1,
                                         elapsed_s=0.0, feasible=True, min_clearance=None), t)
        logged.append((int(seq), t, cost))
    views.close()
    for term in ("T", "R", "L", "A", "total"):
        rows = cost_rows(rrd, f"m/cost/{term}")
        want = sorted((seq, t, getattr(cost, term)) for seq, t, cost in logged)
        assert [r[0] for r in rows] == [w[0] for w in want]
        assert [r[2] for r in rows] == pytest.approx([w[2] for w in want], rel=1e-12)
        # rerun's timestamp column: nanoseconds since the epoch
        assert [r[1] for r in rows] == pytest.approx([w[1] * 1e9 for w in want], rel=1e-12)


def test_replay_writes_the_blueprint_and_one_row_per_iteration(tmp_path: Path) -> None:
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
    recorded = sum(m.schema == "IterationMessage" for m in read_recording(daemon.recording).messages)
    per_term = {term: cost_rows(rrd, f"t/cost/{term}") for term in ("T", "R", "L", "A", "total")}
    counts = {len(rows) for rows in per_term.values()}
    assert len(counts) == 1 and 5 <= counts.pop() <= recorded  # a replan cut short live is not re-run
    seqs = [r[0] for r in per_term["total"]]
    assert seqs == sorted(set(seqs))
    views, timeline = blueprint_of(rrd)
    assert views["t: cost terms"] == "t/cost" and timeline == ["iteration"]
