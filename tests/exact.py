"""An exact path check written independently of the planner's (brute force over every circle and segment)."""

from __future__ import annotations

import numpy as np


def min_segment_circle_clearance(path: np.ndarray, circles: np.ndarray) -> float:
    """min over segments and circles of (distance from the circle's centre to the segment) - radius."""
    path = np.asarray(path, dtype=float)
    circles = np.asarray(circles, dtype=float).reshape(-1, 3)
    if len(circles) == 0:
        return np.inf
    p0 = path[:-1][:, None, :]  # (S, 1, 2)
    v = (path[1:] - path[:-1])[:, None, :]
    c = circles[None, :, :2]  # (1, C, 2)
    vv = (v**2).sum(-1)
    u = np.where(vv > 0, ((c - p0) * v).sum(-1) / np.where(vv > 0, vv, 1.0), 0.0)
    u = np.clip(u, 0.0, 1.0)
    foot = p0 + u[..., None] * v
    d = np.sqrt(((c - foot) ** 2).sum(-1)) - circles[None, :, 2]
    return float(d.min())


def assert_valid_path(path, circles, bounds, robot_radius, start, goal) -> float:
    """Raise AssertionError unless ``path`` is a valid path for the scene; return its clearance above the radius."""
    path = np.asarray(path, dtype=float)
    assert path.ndim == 2 and path.shape[1] == 2 and len(path) >= 2, "path must be a polyline"
    scale = max(bounds[2] - bounds[0], bounds[3] - bounds[1])
    assert np.allclose(path[0], start, rtol=0, atol=1e-9 * scale), "path does not begin at the start"
    assert np.allclose(path[-1], goal, rtol=0, atol=1e-9 * scale), "path does not end at the goal"
    xmin, ymin, xmax, ymax = bounds
    r = robot_radius
    assert (path[:, 0] >= xmin + r).all() and (path[:, 0] <= xmax - r).all(), "robot leaves the bounds in x"
    assert (path[:, 1] >= ymin + r).all() and (path[:, 1] <= ymax - r).all(), "robot leaves the bounds in y"
    margin = min_segment_circle_clearance(path, circles) - r
    assert margin >= 0, f"path comes {-margin} closer than the robot radius to an obstacle"
    return margin
