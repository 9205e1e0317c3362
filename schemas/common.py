"""Shared value types: finite numbers, points, circles and the plan status codes."""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated

from pydantic import AfterValidator, Field, ValidationError

Finite = Annotated[float, Field(allow_inf_nan=False)]
"""A float that is neither NaN nor infinite (checked in pydantic-core: fast for long point lists)."""

PositiveFinite = Annotated[Finite, Field(gt=0)]
Point = tuple[Finite, Finite]
"""A planar point ``[x, y]``."""


def _positive_radius(circle: tuple[float, float, float]) -> tuple[float, float, float]:
    if circle[2] <= 0:
        raise ValueError(f"circle radius must be > 0, got {circle[2]!r}")
    return circle


Circle = Annotated[tuple[Finite, Finite, Finite], AfterValidator(_positive_radius)]
"""A circular obstacle ``[x, y, r]`` with ``r > 0``."""


def _ordered_bounds(b: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    if not (b[0] < b[2] and b[1] < b[3]):
        raise ValueError(f"bounds must be [xmin, ymin, xmax, ymax] with xmin < xmax and ymin < ymax, "
                         f"got {list(b)}")
    return b


Bounds = Annotated[tuple[Finite, Finite, Finite, Finite], AfterValidator(_ordered_bounds)]
"""The workspace rectangle ``[xmin, ymin, xmax, ymax]``."""


class PlanStatus(StrEnum):
    """Explicit outcome of a plan request (after Nav2's planner result codes)."""

    OK = "OK"
    START_OCCUPIED = "START_OCCUPIED"
    GOAL_OCCUPIED = "GOAL_OCCUPIED"
    START_OUTSIDE_BOUNDS = "START_OUTSIDE_BOUNDS"
    GOAL_OUTSIDE_BOUNDS = "GOAL_OUTSIDE_BOUNDS"
    NO_VALID_PATH = "NO_VALID_PATH"
    TIMEOUT = "TIMEOUT"
    INVALID_REQUEST = "INVALID_REQUEST"


def describe_validation(exc: ValidationError) -> str:
    """A refusal as people read it: one line per error, named by the field's path, without pydantic's URLs
    and input dumps."""
    lines = []
    for err in exc.errors():
        where = ".".join(str(part) for part in err["loc"]) or exc.title
        msg = err["msg"].removeprefix("Value error, ")
        lines.append(f"  {where}: {msg}")
    return "\n".join(lines)
