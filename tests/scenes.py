"""Small generated scenes shared by several test modules."""

from __future__ import annotations


def small_scene(name: str = "small") -> dict:
    """Three circles between start and goal in a 20 x 10 field: quick to plan, more than one class."""
    return {
        "name": name,
        "bounds": [0.0, 0.0, 20.0, 10.0],
        "robot_radius": 0.3,
        "circles": [[10.0, 5.2, 1.5], [6.0, 2.0, 1.0], [14.0, 8.0, 1.0]],
        "start": [1.0, 5.0],
        "goal": [19.0, 5.0],
        "expect": "path",
    }
