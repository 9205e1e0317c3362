"""Key expressions of a map, in one place: ``splinenav/<map>/...`` for zenoh and for the recording's topics."""

from __future__ import annotations

import re

ROOT = "splinenav"
DEFAULT_PORT = 7447
DEFAULT_ENDPOINT = f"tcp/127.0.0.1:{DEFAULT_PORT}"
_SEGMENT = re.compile(r"^[A-Za-z0-9_.\-]+$")


def check_segment(name: str, what: str = "map name") -> str:
    """A map or robot name must be one plain key segment (no '/', '*', '$', '?', '#')."""
    if not _SEGMENT.match(name) or len(name) > 64:
        raise ValueError(f"{what} {name!r}: use 1-64 letters, digits, '_', '.', '-'")
    return name


class MapKeys:
    """The keys of one map."""

    def __init__(self, map_name: str) -> None:
        self.map = check_segment(map_name)
        self.prefix = f"{ROOT}/{map_name}"
        self.obstacles = f"{self.prefix}/obstacles"
        self.plan = f"{self.prefix}/plan"
        self.status = f"{self.prefix}/status"
        self.errors = f"{self.prefix}/errors"
        self.goals = self.goal("*")
        self.poses = self.pose("*")
        self.cancels = self.cancel("*")
        self.paths = self.path("*")
        # recording-only topics
        self.plan_reply = f"{self.plan}/reply"
        self.iterations = f"{self.prefix}/iterations"
        self.world = f"{self.prefix}/world"
        self.applied = f"{self.prefix}/applied"
        self.checkpoint = f"{self.prefix}/checkpoint"
        self.radius = f"{self.prefix}/radius"  # robot radii first used by plan queries

    def goal(self, robot: str) -> str:
        return f"{self.prefix}/robots/{robot}/goal"

    def pose(self, robot: str) -> str:
        return f"{self.prefix}/robots/{robot}/pose"

    def cancel(self, robot: str) -> str:
        return f"{self.prefix}/robots/{robot}/cancel"

    def path(self, robot: str) -> str:
        return f"{self.prefix}/robots/{robot}/path"

    def input(self, kind: str) -> str:
        """Recording only: where inputs of a kind are logged when received (one channel per kind, not per robot
        key: a flood of robot ids must not open a channel each; the key is in the input's ``AppliedInput``)."""
        return f"{self.prefix}/inputs/{kind}"

    def replan(self, robot: str) -> str:
        """Recording only: where a robot's deferred replans are logged as inputs."""
        return f"{self.prefix}/robots/{robot}/replan"

    def gone(self, robot: str) -> str:
        """Recording only: where robots dropped by liveliness (``RobotGone``) are logged as inputs; one topic for
        every robot (a flood of robot ids opens no channels)."""
        return f"{self.prefix}/dropped"

    def alive(self, robot: str) -> str:
        """Recording only: robots' liveliness tokens coming and going (``RobotAlive``), one topic per map."""
        return f"{self.prefix}/liveliness"

    def robot_of(self, key: str) -> str:
        """The robot id in ``.../robots/<id>/<leaf>`` (ValueError when the key is not a robot key)."""
        parts = key.split("/")
        if len(parts) != 5 or parts[2] != "robots" or f"{parts[0]}/{parts[1]}" != self.prefix:
            raise ValueError(f"not a robot key of map {self.map!r}: {key!r}")
        return check_segment(parts[3], "robot id")
