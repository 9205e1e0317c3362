"""The scenario and parameter models: the shared scenes load as they are, bad data is rejected by name."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from pydantic import ValidationError

from schemas import AddCircle, CostWeights, MoveCircle, PlannerParams, RemoveCircle, Scenario, load_scenario

SCENARIOS_DIR = Path(__file__).parents[1].parent / "shared" / "scenarios"
SCENARIO_FILES = sorted(SCENARIOS_DIR.glob("*.json"))

BASE = {
    "name": "tiny",
    "bounds": [0.0, 0.0, 20.0, 10.0],
    "robot_radius": 0.5,
    "circles": [[10.0, 5.0, 2.0], [14.0, 2.0, 1.0]],
    "start": [1.0, 5.0],
    "goal": [19.0, 5.0],
}


def scene(**changes: object) -> dict:
    return {**json.loads(json.dumps(BASE)), **changes}


def write(tmp_path: Path, data: object, name: str = "scene.json") -> Path:
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else json.dumps(data), encoding="utf-8")
    return path


def rejection(data: dict) -> str:
    """The validation message for ``data``, which must be rejected."""
    with pytest.raises(ValidationError) as info:
        Scenario.model_validate(data)
    return str(info.value)


def test_shared_scenarios_are_present() -> None:
    assert len(SCENARIO_FILES) >= 10, f"expected the shared scenes in {SCENARIOS_DIR}"


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=lambda p: p.stem)
def test_every_shared_scenario_loads(path: Path) -> None:
    raw = json.loads(path.read_text())
    sc = load_scenario(path)
    assert sc.name == path.stem
    assert len(sc.circles) == len(raw["circles"])
    assert sc.robot_radius == raw["robot_radius"]
    assert list(sc.start) == raw["start"] and list(sc.goal) == raw["goal"]
    assert sc.expect == raw["expect"]
    assert len(sc.events) == len(raw.get("events", []))
    if "alpha" in raw.get("params", {}):
        assert sc.params.alpha == raw["params"]["alpha"]


def test_scene_params_are_read() -> None:
    sc = load_scenario(SCENARIOS_DIR / "corridor_safety.json")
    assert sc.params.alpha == 5.0
    assert sc.params.method == "smart"  # everything not given keeps its default


def test_events_are_typed() -> None:
    sc = load_scenario(SCENARIOS_DIR / "dynamic_block.json")
    assert sc.events, "dynamic_block has events"
    assert {type(e) for e in sc.events} <= {AddCircle, MoveCircle, RemoveCircle}


@pytest.mark.parametrize(
    ("field", "value", "where"),
    [
        ("robot_radius", float("nan"), "robot_radius"),
        ("robot_radius", float("inf"), "robot_radius"),
        ("circles", [[10.0, float("nan"), 2.0]], "circles.0.1"),
        ("start", [float("-inf"), 5.0], "start.0"),
        ("bounds", [0.0, 0.0, float("inf"), 10.0], "bounds.2"),
    ],
)
def test_non_finite_numbers_are_rejected(field: str, value: object, where: str) -> None:
    message = rejection(scene(**{field: value}))
    assert where in message
    assert "finite" in message


def test_nan_in_a_json_file_is_rejected(tmp_path: Path) -> None:
    text = json.dumps(BASE).replace('"robot_radius": 0.5', '"robot_radius": NaN')
    assert "NaN" in text
    with pytest.raises(ValueError, match=r"robot_radius[\s\S]*finite"):
        load_scenario(write(tmp_path, text))


@pytest.mark.parametrize("radius", [0.0, -1.0])
def test_circle_radius_must_be_positive(radius: float) -> None:
    message = rejection(scene(circles=[[1.0, 1.0, 1.0], [5.0, 5.0, radius]]))
    assert "circles.1" in message
    assert "radius must be > 0" in message


def test_robot_radius_must_be_positive() -> None:
    message = rejection(scene(robot_radius=0.0))
    assert "robot_radius" in message and "greater than 0" in message


@pytest.mark.parametrize("bounds", [[10.0, 0.0, 5.0, 10.0], [0.0, 0.0, 0.0, 10.0], [0.0, 10.0, 20.0, 10.0]])
def test_bounds_must_be_ordered(bounds: list[float]) -> None:
    message = rejection(scene(bounds=bounds))
    assert "bounds" in message
    assert "xmin < xmax" in message


def test_bounds_need_four_numbers() -> None:
    assert "bounds" in rejection(scene(bounds=[0.0, 0.0, 1.0]))


@pytest.mark.parametrize("field", ["start", "goal"])
@pytest.mark.parametrize("value", [[1.0, 2.0, 3.0], [1.0], 5.0, ["a", 1.0], None])
def test_start_and_goal_must_be_2_vectors(field: str, value: object) -> None:
    message = rejection(scene(**{field: value}))
    assert message.splitlines()[1].startswith(field)


def test_unknown_event_op_is_rejected() -> None:
    message = rejection(scene(events=[{"op": "teleport", "id": "0", "circle": [1.0, 1.0, 1.0]}]))
    assert "events.0" in message
    assert "'teleport'" in message and "'add', 'move', 'remove'" in message


@pytest.mark.parametrize("op", ["move", "remove"])
def test_event_on_unknown_id_is_rejected(op: str) -> None:
    event = {"op": op, "id": "99"} | ({"circle": [1.0, 1.0, 1.0]} if op == "move" else {})
    message = rejection(scene(events=[event]))
    assert f"op 0: {op} of unknown id '99'" in message


def test_event_on_a_removed_id_is_rejected() -> None:
    message = rejection(scene(events=[{"op": "remove", "id": "1"}, {"op": "move", "id": "1", "circle": [1, 1, 1]}]))
    assert "op 1: move of unknown id '1'" in message


def test_events_on_known_and_added_ids_are_accepted() -> None:
    events = [
        {"op": "add", "id": "gate", "circle": [5.0, 5.0, 1.0]},
        {"op": "move", "id": "gate", "circle": [6.0, 5.0, 1.0]},
        {"op": "remove", "id": "0"},
    ]
    assert [e.op for e in Scenario.model_validate(scene(events=events)).events] == ["add", "move", "remove"]


def test_adding_an_existing_id_is_rejected() -> None:
    message = rejection(scene(events=[{"op": "add", "id": "0", "circle": [1, 1, 1]}]))
    assert "add of id '0', which already exists" in message


def test_malformed_json_is_rejected(tmp_path: Path) -> None:
    path = write(tmp_path, '{"bounds": [0, 0, 1, 1], ')
    with pytest.raises(ValueError, match="not valid JSON") as info:
        load_scenario(path)
    assert str(path) in str(info.value)


def test_missing_required_field_is_named() -> None:
    data = scene()
    del data["goal"]
    message = rejection(data)
    assert "goal" in message and "Field required" in message


def test_weights_parse() -> None:
    assert CostWeights.parse("1,2,3,4").as_tuple() == (1.0, 2.0, 3.0, 4.0)
    assert CostWeights.parse(" 5, 0.1 ,0.1,0 ").as_tuple() == (5.0, 0.1, 0.1, 0.0)
    assert CostWeights.model_validate([1, 2, 3, 4]) == CostWeights(g1=1, g2=2, g3=3, g4=4)


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("1,2,3", "four numbers"),
        ("1,2,3,4,5", "four numbers"),
        ("1,2,x,4", "could not convert"),
        ("1,2,-1,4", r"g3[\s\S]*greater than or equal to 0"),
        ("1,nan,1,1", r"\ng2\n"),
        ("1,1,1,inf", r"\ng4\n  Input should be a finite number"),
    ],
)
def test_bad_weights_are_rejected(text: str, pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        CostWeights.parse(text)


def test_params_reject_unknown_keys_and_bad_alpha() -> None:
    with pytest.raises(ValidationError, match="mehtod"):
        PlannerParams.model_validate({"mehtod": "smart"})
    with pytest.raises(ValidationError, match="alpha"):
        PlannerParams(alpha=-1.0)


@pytest.mark.parametrize("factor", [1000.0, 0.01])
def test_scaled_multiplies_every_length(factor: float) -> None:
    events = [
        {"op": "add", "id": "g", "circle": [5.0, 5.0, 1.0]},
        {"op": "remove", "id": "0"},
    ]
    sc = Scenario.model_validate(scene(params={"alpha": 2.0, "weights": [5, 0.1, 0.1, 1]}, events=events))
    big = sc.scaled(factor)

    def close(a: object, b: object) -> bool:
        return all(math.isclose(x, y, rel_tol=1e-12) for x, y in zip(a, b, strict=True))

    assert close(big.bounds, [v * factor for v in sc.bounds])
    assert math.isclose(big.robot_radius, sc.robot_radius * factor, rel_tol=1e-12)
    assert all(close(c2, [v * factor for v in c1]) for c1, c2 in zip(sc.circles, big.circles, strict=True))
    assert close(big.start, [v * factor for v in sc.start]) and close(big.goal, [v * factor for v in sc.goal])
    assert math.isclose(big.params.alpha, 2.0 * factor, rel_tol=1e-12)
    assert close(big.events[0].circle, [v * factor for v in sc.events[0].circle])
    # what is not a length stays as it was
    assert big.params.weights == sc.params.weights
    assert [e.id for e in big.events] == ["g", "0"]
    assert big.name == sc.name and big.circle_ids == sc.circle_ids
    # and the original is untouched
    assert sc.bounds == (0.0, 0.0, 20.0, 10.0)


def test_scaled_without_alpha_keeps_it_off() -> None:
    assert Scenario.model_validate(scene()).scaled(10.0).params.alpha is None
