"""Boundary samples: points on the compound obstacles' outer boundaries and on the workspace edges.

The Voronoi graph is the Voronoi diagram of these points, pruned by their labels (which obstacle a point
belongs to). One circle always gets the same samples, so a graph updated circle by circle equals one built
from scratch.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable

import numpy as np

from planner_core.roadmap import compiled
from planner_core.world.obstacles import World

WALL = -1  # owner of the workspace-edge samples
MIN_PER_CIRCLE = 8
MAX_PER_CIRCLE = 96
_MAX_SAMPLES = 80_000
JITTER = 1e-4  # relative radial jitter of the samples: breaks exact co-circularity and collinearity


def sample_spacing(world: World) -> float:
    """Boundary sample spacing: twice the robot radius, finer for small obstacles, coarser past a budget."""
    radii = world.circles[:, 2]
    h = 2.0 * world.robot_radius
    if len(radii):
        h = min(h, float(np.median(radii)))
        total = np.clip(np.ceil(2 * np.pi * radii / h), MIN_PER_CIRCLE, MAX_PER_CIRCLE).sum()
        if total > _MAX_SAMPLES:
            h *= total / _MAX_SAMPLES
    return h


def samples_per_circle(radius: np.ndarray, spacing: float) -> np.ndarray:
    """How many samples a circle of ``radius`` gets: its ordinals count them around it."""
    return np.clip(np.ceil(2 * np.pi * np.asarray(radius, float) / spacing), MIN_PER_CIRCLE, MAX_PER_CIRCLE)


def circle_samples(circles: np.ndarray, ids: Iterable[str], spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points on each circle about ``spacing`` apart, and the row of the circle each point belongs to.

    The angular phase and a tiny outward jitter depend on the circle's id only, so one circle always gets
    the same samples (an updated graph equals a rebuilt one), tangent circles do not share samples, and the
    samples of one circle are not co-circular (which makes the triangulation ambiguous and Qhull slow).
    """
    counts = samples_per_circle(circles[:, 2], spacing).astype(int)
    which = np.repeat(np.arange(len(circles)), counts)
    first = np.cumsum(counts) - counts
    k = np.arange(len(which)) - first[which]
    phase = circle_phases(ids)
    angle = 2 * np.pi * (k + phase[which]) / counts[which]
    radius = circles[which, 2] * (1.0 + JITTER * ((k * 0.6180339887) % 1.0))
    pts = circles[which, :2] + radius[:, None] * np.column_stack((np.cos(angle), np.sin(angle)))
    return pts, which


def circle_phases(ids: Iterable[str]) -> np.ndarray:
    """The angular phase of each circle's samples, in [0, 1) of a sample step: from its id only."""
    return np.array([(zlib.crc32(i.encode()) % 997) / 997.0 for i in ids], dtype=float).reshape(-1)


def wall_samples(world: World, spacing: float) -> np.ndarray:
    """Points along the workspace edges (they never change), pushed outwards by a tiny varying amount so that
    they are not collinear (which makes Qhull slow); clearance to the walls is computed exactly anyway."""
    xmin, ymin, xmax, ymax = world.bounds
    step = max(spacing, world.extent / 600.0)
    nx = max(2, int(np.ceil((xmax - xmin) / step)))
    ny = max(2, int(np.ceil((ymax - ymin) / step)))
    xs = np.linspace(xmin, xmax, nx + 1)
    ys = np.linspace(ymin, ymax, ny + 1)[1:-1]

    def out(n: int) -> np.ndarray:
        return step * JITTER * ((np.arange(n) * 0.6180339887) % 1.0)

    return np.concatenate([
        np.column_stack((xs, ymin - out(len(xs)))), np.column_stack((xs, ymax + out(len(xs)))),
        np.column_stack((xmin - out(len(ys)), ys)), np.column_stack((xmax + out(len(ys)), ys)),
    ])


def inside_workspace(world: World, pts: np.ndarray) -> np.ndarray:
    """Samples strictly inside the workspace rectangle."""
    xmin, ymin, xmax, ymax = world.bounds
    return (pts[:, 0] > xmin) & (pts[:, 0] < xmax) & (pts[:, 1] > ymin) & (pts[:, 1] < ymax)


def on_outer_boundary(world: World, pts: np.ndarray, owner_rows: np.ndarray) -> np.ndarray:
    """Samples not strictly inside another circle ("remove inner boundaries": intersecting circles are
    one compound obstacle, so a sample inside any other circle is on an inner boundary)."""
    if len(pts) == 0 or world.n_circles < 2:
        return np.ones(len(pts), dtype=bool)
    fast = compiled.buried(world, pts, owner_rows)
    if fast is None:
        return ~_buried(world, pts, owner_rows)
    out, sure = fast
    unsure = np.flatnonzero(~sure)
    if len(unsure):
        out[unsure] = _buried(world, pts[unsure], owner_rows[unsure])
    return ~out


def _buried(world: World, pts: np.ndarray, owner_rows: np.ndarray) -> np.ndarray:
    """The numpy reference of the test above (``compiled.buried`` is compared with it)."""
    s_idx, c_idx = world.near_circles(pts, 0.0)  # by radius bucket: one huge circle does not widen the search
    d = np.hypot(*(pts[s_idx] - world.circles[c_idx, :2]).T)
    covered = (c_idx != owner_rows[s_idx]) & (d < world.circles[c_idx, 2] * (1 - 1e-9))
    buried = np.zeros(len(pts), dtype=bool)
    buried[s_idx[covered]] = True
    return buried
