"""An exact path check for the benchmarks, written apart from ``planner_core.world.safety`` (it shares no code with it):
brute force over every segment and every circle, in plain numpy, so that a benchmark's verdict on a daemon's
paths does not rest on the code that made them. ``tests/exact.py`` is the tests' own copy.
"""

from __future__ import annotations

import numpy as np


def clearance(path: np.ndarray, circles: np.ndarray) -> float:
    """min over segments and circles of (distance from the circle's centre to the segment) - its radius."""
    path = np.asarray(path, dtype=float).reshape(-1, 2)
    circles = np.asarray(circles, dtype=float).reshape(-1, 3)
    if len(circles) == 0 or len(path) < 2:
        return np.inf
    a, d = path[:-1][:, None, :], (path[1:] - path[:-1])[:, None, :]
    c = circles[None, :, :2]
    dd = (d * d).sum(-1)
    u = np.clip(np.where(dd > 0, ((c - a) * d).sum(-1) / np.where(dd > 0, dd, 1.0), 0.0), 0.0, 1.0)
    gap = np.sqrt(((a + u[..., None] * d - c) ** 2).sum(-1)) - circles[None, :, 2]
    return float(gap.min())


def path_problem(path: np.ndarray, circles: np.ndarray, bounds: np.ndarray, robot_radius: float,
                 goal: np.ndarray | None = None) -> str | None:
    """Why ``path`` is not safe for a disk of ``robot_radius`` (None: it is): fewer than two points, not ending
    at ``goal`` (to 1e-9 of the workspace), the disk leaving the bounds, or coming closer to a circle than its
    radius."""
    path = np.asarray(path, dtype=float).reshape(-1, 2)
    xmin, ymin, xmax, ymax = np.asarray(bounds, dtype=float)
    scale = max(xmax - xmin, ymax - ymin)
    if len(path) < 2 or not np.isfinite(path).all():
        return "not a polyline of finite points"
    if goal is not None and np.hypot(*(path[-1] - np.asarray(goal, float))) > 1e-9 * scale:
        return "does not end at the goal"
    r = robot_radius
    if (path[:, 0] < xmin + r).any() or (path[:, 0] > xmax - r).any() or (path[:, 1] < ymin + r).any() \
            or (path[:, 1] > ymax - r).any():
        return "leaves the bounds"
    gap = clearance(path, circles) - r
    if gap < 0:
        return f"comes {-gap:.3g} closer to a circle than the robot radius"
    return None


def ahead_of(path: np.ndarray, here: np.ndarray) -> np.ndarray:
    """The part of ``path`` from the point nearest to ``here`` on (what is left to drive for a robot at ``here``)."""
    p = np.asarray(path, dtype=float).reshape(-1, 2)
    here = np.asarray(here, dtype=float)
    d = p[1:] - p[:-1]
    dd = (d * d).sum(-1)
    u = np.clip(np.where(dd > 0, ((here - p[:-1]) * d).sum(-1) / np.where(dd > 0, dd, 1.0), 0.0), 0.0, 1.0)
    foot = p[:-1] + u[:, None] * d
    k = int(np.argmin(np.hypot(*(foot - here).T)))
    return np.concatenate([foot[k][None], p[k + 1:]])
