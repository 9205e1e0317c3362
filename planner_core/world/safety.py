"""The exact validity check that gates every OK: segment-to-circle distance, not samples."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner_core import kernels
from planner_core.world.geometry import point_segment_distance
from planner_core.world.obstacles import World
from planner_core.world.spatial import grid_clearance


@dataclass(frozen=True)
class PathCheck:
    """Whether a polyline is safe for the robot, its exact minimum clearance above the robot radius, and why not."""

    valid: bool
    min_clearance: float
    reason: str = ""


def check_path(world: World, path: np.ndarray, start: np.ndarray | None = None,
               goal: np.ndarray | None = None) -> PathCheck:
    """Every segment keeps the robot's disk off every circle and inside the bounds (exact, no sampling)."""
    path = np.asarray(path, dtype=float)
    if path.ndim != 2 or path.shape[1] != 2 or len(path) < 2:
        return PathCheck(False, -np.inf, "a path needs at least two points")
    if not np.all(np.isfinite(path)):
        return PathCheck(False, -np.inf, "the path has non-finite coordinates")
    scale = max(world.extent, world.robot_radius)
    for name, want, got in (("start", start, path[0]), ("goal", goal, path[-1])):
        if want is not None and np.hypot(*(np.asarray(want) - got)) > 1e-9 * scale:
            return PathCheck(False, -np.inf, f"the path does not end at the {name}")
    clearance = min_segment_clearance(world, path[:-1], path[1:]) - world.robot_radius
    if not world.inside_bounds(path).all():
        return PathCheck(False, clearance, "the robot leaves the workspace bounds")
    if clearance < 0:
        return PathCheck(False, clearance, "the path comes closer to an obstacle than the robot radius")
    return PathCheck(True, clearance)


def min_segment_clearance(world: World, a: np.ndarray, b: np.ndarray) -> float:
    """Exact minimum clearance over the segments ``a[i] - b[i]``: the compiled grid pass where it decides it (its
    smallest value is below the grid's margin, where it is exact and every other segment is at least as far),
    ``world.segment_clearance`` for the segments that leave the grid and wherever the grid cannot tell."""
    jit = kernels.active()
    if jit is None or world.n_circles == 0 or len(a) == 0:
        return float(world.segment_clearance(a, b).min()) if len(a) else np.inf
    out, inside, margin = grid_clearance(world, a, b)
    best = float(out[inside].min()) if inside.any() else np.inf
    if best >= margin:
        return float(world.segment_clearance(a, b).min())
    if not inside.all():
        best = min(best, float(world.segment_clearance(a[~inside], b[~inside]).min()))
    return best


def clear_of(path: np.ndarray, circles: np.ndarray, robot_radius: float) -> bool:
    """Whether every segment of ``path`` keeps the robot's disk off each of ``circles`` (K, 3), exactly.

    A path valid in a world stays valid after an update exactly when it is clear of the circles the update
    added or moved: the others did not change, and a removal cannot block. Segments x changed circles, one
    vectorised distance, instead of a check against the whole world for every robot on every update.
    """
    path = np.asarray(path, dtype=float).reshape(-1, 2)
    circles = np.asarray(circles, dtype=float).reshape(-1, 3)
    if len(circles) == 0 or len(path) < 2:
        return True
    k, m = len(circles), len(path) - 1
    dist = point_segment_distance(np.repeat(circles[:, :2], m, 0), np.tile(path[:-1], (k, 1)),
                                  np.tile(path[1:], (k, 1)))
    return bool((dist - np.repeat(circles[:, 2], m) - robot_radius >= 0).all())
