"""The scenario file: one planning problem (see the project's scenario format)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from schemas.common import Bounds, Circle, Point, PositiveFinite
from schemas.params import PlannerParams

Expectation = Literal["path", "no_path", "start_occupied", "goal_occupied"]


class AddCircle(BaseModel):
    """A new circle with a new id."""

    model_config = ConfigDict(extra="forbid")
    op: Literal["add"]
    id: str = Field(min_length=1, max_length=128)
    circle: Circle


class MoveCircle(BaseModel):
    """An existing circle takes a new centre and radius."""

    model_config = ConfigDict(extra="forbid")
    op: Literal["move"]
    id: str = Field(min_length=1, max_length=128)
    circle: Circle


class RemoveCircle(BaseModel):
    """An existing circle disappears."""

    model_config = ConfigDict(extra="forbid")
    op: Literal["remove"]
    id: str = Field(min_length=1, max_length=128)


ObstacleEvent = Annotated[AddCircle | MoveCircle | RemoveCircle, Field(discriminator="op")]


def check_ids(ids: set[str], ops: Sequence[AddCircle | MoveCircle | RemoveCircle]) -> None:
    """Raise ValueError naming the first op that cannot apply to circles ``ids`` (unknown id, duplicate add)."""
    ids = set(ids)
    for k, op in enumerate(ops):
        if op.op == "add":
            if op.id in ids:
                raise ValueError(f"op {k}: add of id {op.id!r}, which already exists")
            ids.add(op.id)
        elif op.id not in ids:
            raise ValueError(f"op {k}: {op.op} of unknown id {op.id!r}")
        elif op.op == "remove":
            ids.discard(op.id)


class Scenario(BaseModel):
    """A world (bounds, circles, robot radius), a start and goal, and what should happen."""

    model_config = ConfigDict(extra="ignore")

    name: str = ""
    description: str = ""
    bounds: Bounds
    robot_radius: PositiveFinite
    circles: list[Circle] = Field(default_factory=list)
    start: Point
    goal: Point
    expect: Expectation | None = None
    params: PlannerParams = Field(default_factory=PlannerParams)
    events: list[ObstacleEvent] = Field(default_factory=list)

    @model_validator(mode="after")
    def _events_are_consistent(self) -> Scenario:
        check_ids(set(self.circle_ids), self.events)
        return self

    @property
    def circle_ids(self) -> list[str]:
        """A circle's id is its index as a string."""
        return [str(i) for i in range(len(self.circles))]

    def scaled(self, factor: float) -> Scenario:
        """The same scene with every length multiplied by ``factor`` (for scale-invariance checks)."""
        f = float(factor)
        data = self.model_dump()
        data["bounds"] = [v * f for v in data["bounds"]]
        data["robot_radius"] *= f
        data["circles"] = [[x * f, y * f, r * f] for x, y, r in data["circles"]]
        data["start"] = [v * f for v in data["start"]]
        data["goal"] = [v * f for v in data["goal"]]
        if data["params"].get("alpha") is not None:
            data["params"]["alpha"] *= f
        for event in data["events"]:
            if event.get("circle") is not None:
                event["circle"] = [v * f for v in event["circle"]]
        return Scenario.model_validate(data)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; raises ``ValueError`` with the reason."""
    text = Path(path).read_text(encoding="utf-8")
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON: {exc}") from exc
    return Scenario.model_validate(raw)
