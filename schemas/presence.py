"""Liveliness messages: a robot whose zenoh liveliness token went away, token changes, who is alive on a map.

``RobotGone`` is an *input* (recorded with its receive number and applied by the worker like a goal), so a
replay and a restart drop the robot at the same place among the other inputs, whatever the timing was.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field

from schemas.wire import RobotId, WireMessage


class RobotGone(WireMessage):
    """Drop a robot: its liveliness token disappeared and did not come back within ``grace_s``."""

    robot_id: RobotId
    grace_s: float = Field(ge=0, description="the grace period the daemon waited (its --liveliness-grace)")
    reason: Literal["liveliness"] = "liveliness"


class RobotAlive(WireMessage):
    """Recording only: a robot's liveliness token appeared (``alive``) or went away. A restarted daemon reads
    these to know which restored robots it must see a token of again, or drop after the grace period."""

    robot_id: RobotId
    alive: bool


class LiveSet(BaseModel):
    """Who holds a liveliness token on a map now: daemons (by zenoh id) and robots (by id)."""

    map: str
    daemons: list[str] = Field(default_factory=list)
    robots: list[str] = Field(default_factory=list)
