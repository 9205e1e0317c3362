"""Via-point selection: a few points of a route that the first spline passes through (greedy line of sight)."""

from __future__ import annotations

import numpy as np

from planner_core import kernels
from planner_core.roadmap import compiled
from planner_core.world.obstacles import World
from planner_core.world.spatial import grid_clearance

SIGHT_MARGIN = 0.5  # a shortcut may give up this fraction of the route's clearance above the robot radius
_BATCH = 64


def line_of_sight_via_points(world: World, route: np.ndarray, route_clearance: np.ndarray) -> np.ndarray:
    """Interior points of ``route`` kept by greedy line of sight; the polyline through them is collision free.

    From the last kept point P, walk along the route; when the segment from P to the next vertex comes
    closer to an obstacle than ``rr + SIGHT_MARGIN * (clearance of the route between them - rr)``, keep the
    previous vertex. Segments are checked exactly, a batch of candidate vertices at a time.
    """
    rr = world.robot_radius
    m = len(route)
    walk = compiled.sight_walk(world, route, route_clearance, SIGHT_MARGIN)
    if walk is not None:
        return walk
    kept: list[int] = []
    i = 0
    while i < m - 1:
        j_stop = m - 1
        lo = i + 1
        while lo <= m - 1:
            hi = min(lo + _BATCH, m)
            js = np.arange(lo, hi)
            # The smallest route clearance between i and each candidate j.
            running = np.minimum.accumulate(route_clearance[i + 1:hi])[js - i - 1]
            running = np.minimum(running, route_clearance[i])
            need = rr + SIGHT_MARGIN * np.maximum(running - rr, 0.0)
            clear = sight_clearance(world, np.repeat(route[i][None], len(js), 0), route[js], need)
            fail = np.flatnonzero(clear < need)
            if len(fail):
                j_stop = max(js[fail[0]] - 1, i + 1)  # always progress: a route edge itself is safe
                break
            lo = hi
        if j_stop >= m - 1:
            break
        kept.append(j_stop)
        i = j_stop
    return route[kept].copy() if kept else np.zeros((0, 2))


def sight_clearance(world: World, a: np.ndarray, b: np.ndarray, need: np.ndarray) -> np.ndarray:
    """Segment clearances, exact wherever they decide ``clearance < need``.

    The compiled grid pass (``kernels_jit.grid_segment_clearance``) is exact below the grid's margin; a
    segment whose answer is above the margin while ``need`` is too (or that leaves the grid) is measured
    against every circle (``kernels_jit.brute_segment_clearance``). With the kernels off
    ``world.segment_clearance`` measures every segment.
    """
    jit = kernels.active()
    if jit is None or world.n_circles == 0 or len(a) == 0:
        return world.segment_clearance(a, b)
    out, inside, margin = grid_clearance(world, a, b)
    f = kernels.arg
    unsure = np.flatnonzero(~inside | ((out >= margin) & (need > margin)))
    if len(unsure):
        c = world.circles
        exact = np.empty(len(unsure))
        jit.brute_segment_clearance(f(a[unsure]), f(b[unsure]), f(c[:, 0]), f(c[:, 1]), f(c[:, 2]), exact)
        out[unsure] = exact
    return out
