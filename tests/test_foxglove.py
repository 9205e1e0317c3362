"""Foxglove-ready recordings: every view message is valid against Foxglove's official JSON Schemas (the copy in
../shared/reference/foxglove, not the product's vendored one), the scene they build is the world the inputs
make, the file has a metadata record and a summary, and ``replay --foxglove`` adds the views to an old file."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from schemas import AddCircle, MoveCircle, PlannerParams, PlanStatus, RemoveCircle, ServiceLimits
from service.cli.main import main
from service.recording.recorder import read_recording
from service.views.foxglove import COST_SAMPLE_SCHEMA, FoxgloveViews
from tests.service_support import TWO_WAYS, DaemonProcess

REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "reference" / "foxglove"
FAST = PlannerParams(homotopies=2, max_knots=2, max_nm_iterations=60)
START, GOAL = TWO_WAYS["start"], TWO_WAYS["goal"]


def validators() -> dict[str, jsonschema.protocols.Validator]:
    out = {}
    for name in ("SceneUpdate", "PosesInFrame"):
        schema = json.loads((REFERENCE / f"{name}.json").read_text())
        out[f"foxglove.{name}"] = jsonschema.validators.validator_for(schema)(schema)
    out["splinenav.CostSample"] = jsonschema.Draft202012Validator(COST_SAMPLE_SCHEMA)
    return out


def raw_messages(path: Path) -> list[tuple[str, str, str, int, dict]]:
    """(topic, schema name, schema encoding, log time, decoded JSON) of every message, read independently."""
    out = []
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            out.append((channel.topic, schema.name, schema.encoding, message.log_time, json.loads(message.data)))
    return out


def drive(daemon: DaemonProcess) -> None:
    with daemon.client() as c:
        paths = c.follow_paths()
        c.set_goal("a", START, GOAL, params=FAST)
        first = paths.wait_for(lambda u: u.robot_id == "a", timeout=20)
        c.set_goal("b", (1.0, 1.0), (19.0, 9.0), params=FAST)
        c.send_obstacles([AddCircle(op="add", id="rock", circle=(10.0, 8.3, 1.9))])
        c.send_pose("a", first.path[len(first.path) // 3])
        c.send_obstacles([MoveCircle(op="move", id="rock", circle=(10.0, 1.7, 1.9))])
        c.send_obstacles([RemoveCircle(op="remove", id="not-there")])  # refused: changes nothing
        c.send_obstacles([AddCircle(op="add", id="pebble", circle=(16.0, 3.0, 0.4))])
        c.send_obstacles([RemoveCircle(op="remove", id="rock")])
        assert c.plan(START, GOAL, params=FAST).status is PlanStatus.OK
        c.status()
        time.sleep(0.3)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    daemon = DaemonProcess(tmp_path_factory.mktemp("fox")).start()
    try:
        drive(daemon)
    finally:
        assert daemon.terminate() == 0, "".join(daemon.output)
    return daemon.recording


def expected_world(path: Path) -> dict[str, tuple[float, float, float]]:
    """The final obstacles by brute force: the initial world, then each applied batch all or nothing."""
    messages = read_recording(path).messages
    world = {}
    inputs = {m.sequence: m for m in messages if m.schema == "ObstacleUpdate"}
    for m in messages:
        if m.schema == "MapSnapshot":
            world = {cid: tuple(c) for cid, c in zip(m.data["ids"], m.data["circles"], strict=True)}
        elif m.schema == "AppliedInput" and m.data["kind"] == "obstacles" and m.data["outcome"] == "applied":
            trial, ok = dict(world), True
            for op in inputs[m.data["rx"]].data["ops"]:
                if op["op"] == "add":
                    ok = ok and op["id"] not in trial
                    trial[op["id"]] = tuple(op["circle"])
                elif op["op"] == "move":
                    ok = ok and op["id"] in trial
                    trial[op["id"]] = tuple(op["circle"])
                else:
                    ok = ok and trial.pop(op["id"], None) is not None
            if ok:
                world = trial
    return world


def test_every_view_message_is_valid_against_foxglove_schemas(recorded: Path) -> None:
    checks = validators()
    seen: dict[str, int] = {}
    for topic, schema, encoding, _, data in raw_messages(recorded):
        if schema in checks:
            assert encoding == "jsonschema"
            errors = sorted(checks[schema].iter_errors(data), key=str)
            assert not errors, f"{topic} ({schema}): {errors[0].message} at {list(errors[0].absolute_path)}"
            seen[schema] = seen.get(schema, 0) + 1
    assert set(seen) == set(checks), seen
    topics = {t for t, s, *_ in raw_messages(recorded) if s in checks}
    assert {"splinenav/t/foxglove/world", "splinenav/t/foxglove/robots/a", "splinenav/t/foxglove/robots/a/path",
            "splinenav/t/foxglove/robots/b", "splinenav/t/foxglove/queries", "splinenav/t/foxglove/cost"} <= topics


def test_the_scene_is_the_world_the_inputs_make(recorded: Path) -> None:
    """Applying the SceneUpdates in order (upserts by id, deletions) gives the final obstacles, each drawn at its
    radius and inflated by the map's robot radius, all in the map's one frame."""
    entities: dict[str, dict] = {}
    for topic, _schema, _, _, data in raw_messages(recorded):
        if topic == "splinenav/t/foxglove/world":
            for d in data["deletions"]:
                entities.pop(d["id"], None)
            for e in data["entities"]:
                assert e["frame_id"] == "t"
                entities[e["id"]] = e
    want = expected_world(recorded)
    assert "pebble" in want and "rock" not in want  # the session did what this test believes
    got = {eid.removeprefix("obstacle/"): e for eid, e in entities.items() if eid.startswith("obstacle/")}
    assert set(got) == set(want)
    r = TWO_WAYS["robot_radius"]
    for cid, (x, y, radius) in want.items():
        solid, inflated = got[cid]["cylinders"]
        for cyl, size in ((solid, radius), (inflated, radius + r)):
            p = cyl["pose"]["position"]
            assert math.isclose(p["x"], x) and math.isclose(p["y"], y)
            assert math.isclose(cyl["size"]["x"], 2 * size) and math.isclose(cyl["size"]["y"], 2 * size)
    graph = entities["voronoi"]["lines"][0]
    assert graph["type"] == 2 and len(graph["points"]) % 2 == 0 and graph["points"]  # a LINE_LIST of edges


def test_poses_follow_the_published_path(recorded: Path) -> None:
    """The last PosesInFrame of a robot is its last published path, each pose heading to the next point."""
    last_path = {}
    last_poses = {}
    for topic, schema, _, _, data in raw_messages(recorded):
        if schema == "PathUpdate":
            last_path[data["robot_id"]] = data["path"]
        elif schema == "foxglove.PosesInFrame":
            last_poses[topic.split("/")[-2]] = data
    assert set(last_path) == set(last_poses) == {"a", "b"}
    for robot, path in last_path.items():
        poses = last_poses[robot]["poses"]
        pts = np.array([[p["position"]["x"], p["position"]["y"]] for p in poses])
        assert np.allclose(pts, np.asarray(path, float))
        for k in range(len(pts) - 1):
            q = poses[k]["orientation"]
            yaw = 2 * math.atan2(q["z"], q["w"])
            step = pts[k + 1] - pts[k]
            if np.hypot(*step) > 0:
                assert math.isclose(math.cos(yaw), step[0] / np.hypot(*step), abs_tol=1e-9)
                assert math.isclose(math.sin(yaw), step[1] / np.hypot(*step), abs_tol=1e-9)


def test_metadata_and_summary_of_a_finished_recording(recorded: Path) -> None:
    with open(recorded, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    messages = raw_messages(recorded)
    assert summary is not None and summary.statistics is not None
    stats = summary.statistics
    assert stats.message_count == len(messages)
    per_topic: dict[str, int] = {}
    for topic, *_ in messages:
        per_topic[topic] = per_topic.get(topic, 0) + 1
    counted = {summary.channels[cid].topic: n for cid, n in stats.channel_message_counts.items()}
    assert {t: n for t, n in counted.items() if n} == per_topic
    assert stats.message_start_time == min(m[3] for m in messages)
    assert stats.message_end_time == max(m[3] for m in messages)
    encodings = {(summary.schemas[c.schema_id].encoding, c.message_encoding) for c in summary.channels.values()}
    assert encodings == {("jsonschema", "json")}
    names = {summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert {"foxglove.SceneUpdate", "foxglove.PosesInFrame", "splinenav.CostSample", "PathUpdate"} <= names
    meta = metadata["splinenav"]
    assert meta["splinenav_version"] and "serve" in meta["command_line"] and "--map" in meta["command_line"]
    maps = json.loads(meta["maps"])
    assert maps["t"]["circles"] == len(TWO_WAYS["circles"]) and maps["t"]["bounds"] == TWO_WAYS["bounds"]
    assert ServiceLimits.model_validate_json(meta["limits"]) == ServiceLimits()
    assert json.loads(meta["liveliness_grace_s"]) == 5.0


def test_replay_adds_the_views_to_an_old_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    daemon = DaemonProcess(tmp_path, extra=("--no-foxglove",)).start()
    try:
        with daemon.client() as c:
            paths = c.follow_paths()
            c.set_goal("a", START, GOAL, params=FAST)
            paths.wait_for(lambda u: u.robot_id == "a", timeout=20)
            c.send_obstacles([AddCircle(op="add", id="rock", circle=(10.0, 8.3, 1.9))])
            c.status()
            time.sleep(0.3)
    finally:
        assert daemon.terminate() == 0
    old = raw_messages(daemon.recording)
    assert not [m for m in old if m[1].startswith("foxglove.")]  # the "old" file has no views
    out = tmp_path / "with-views.mcap"
    assert main(["replay", str(daemon.recording), "--foxglove", str(out)]) == 0
    assert "no differences" in capsys.readouterr().out
    new = raw_messages(out)
    kept = [m for m in new if not (m[1].startswith("foxglove.") or m[1] == "splinenav.CostSample")]
    assert sorted(map(repr, kept)) == sorted(map(repr, old))  # every original message, unchanged
    checks = validators()
    views = [m for m in new if m[1] in checks]
    assert {m[1] for m in views} == set(checks)
    for topic, schema, _, _, data in views:
        assert not list(checks[schema].iter_errors(data)), topic
    with open(out, "rb") as f:
        assert "splinenav.replay" in {m.name for m in make_reader(f).iter_metadata()}
    assert main(["replay", str(out)]) == 0  # the converted file replays as the original does
    assert main(["replay", str(out), "--foxglove", str(out)]) == 2  # never over the file it reads


class _World:
    def __init__(self, circles: list, ids: list, bounds: list, r: float) -> None:
        self.circles, self.ids, self.bounds, self.robot_radius = np.array(circles, float), tuple(ids), bounds, r


@pytest.mark.parametrize("scale", [0.01, 1.0, 1e5])
def test_world_updates_are_diffs_and_sizes_follow_the_scene(scale: float) -> None:
    """Only changed obstacles are sent again, a removed one is deleted; thicknesses are relative to the robot."""
    written: list[tuple[str, dict]] = []
    views = FoxgloveViews(lambda topic, name, schema, data, t: written.append((name, json.loads(data))))
    s = scale
    views.world("m", _World([[1 * s, 1 * s, 0.2 * s], [3 * s, 3 * s, 0.3 * s]], ["a", "b"], [0, 0, 5 * s, 5 * s],
                            0.1 * s), None, 1.0)
    first = written[0][1]
    assert {e["id"] for e in first["entities"]} == {"obstacle/a", "obstacle/b", "bounds"}
    assert math.isclose(first["entities"][-1]["lines"][0]["thickness"], 0.01 * s)
    views.world("m", _World([[1 * s, 1 * s, 0.2 * s], [3.5 * s, 3 * s, 0.3 * s]], ["a", "b"], [0, 0, 5 * s, 5 * s],
                            0.1 * s), None, 2.0)
    assert [e["id"] for e in written[1][1]["entities"]] == ["obstacle/b"] and not written[1][1]["deletions"]
    views.world("m", _World([[3.5 * s, 3 * s, 0.3 * s]], ["b"], [0, 0, 5 * s, 5 * s], 0.1 * s), None, 3.0)
    assert written[2][1]["entities"] == [] and [d["id"] for d in written[2][1]["deletions"]] == ["obstacle/a"]
    checks = validators()
    for name, data in written:
        assert not list(checks[name].iter_errors(data))


@pytest.mark.parametrize("points", [[], [[1.0, 2.0]], [[0.0, 0.0], [1.0, 1.0]]])
def test_short_paths_are_valid_poses(points: list) -> None:
    """A dropped robot's empty path and a one-point path are still messages Foxglove takes."""
    from service.views.foxglove import poses_in_frame

    message = poses_in_frame("m", points, 3.5)
    assert len(message["poses"]) == len(points)
    assert not list(validators()["foxglove.PosesInFrame"].iter_errors(message))
