"""The roadmap's exact geometric queries, through its compiled kernels once the process turned them on.

``kernels_roadmap`` imports numba, so it is loaded only when ``planner_core.kernels`` is active (the daemon, the
benchmarks); a one-shot CLI keeps the numpy references (``World.clearance``, ``World.segment_clearance``,
Qhull), which give the same answers. Each function here is exact either way: where the candidate grid
cannot decide (beyond its margin, outside the workspace) it falls back to the reference for those items.
"""

from __future__ import annotations

import weakref
from types import ModuleType

import numpy as np

from planner_core import kernels
from planner_core.world.obstacles import World
from planner_core.world.safety import _grid_arguments
from planner_core.world.spatial import NeighborGrid

FLAT_HULL = 1e-9
"""Hull triangles flatter than this fraction of the samples' extent are dropped (Qhull drops them too)."""


_loaded: ModuleType | None = None


def active() -> ModuleType | None:
    """``kernels_roadmap`` when the process has turned the kernels on, else None."""
    global _loaded
    if kernels.active() is None:
        return None
    if _loaded is None:
        from planner_core.roadmap import kernels_roadmap

        _loaded = kernels_roadmap
    return _loaded


_routes: ModuleType | None = None


def routes() -> ModuleType | None:
    """``kernels_routes`` (the warm query's route search) when the process has turned the kernels on, else None."""
    global _routes
    if kernels.active() is None:
        return None
    if _routes is None:
        from planner_core.roadmap import kernels_routes

        _routes = kernels_routes
    return _routes


def _grid(world: World, count: int) -> NeighborGrid | None:
    """The cost function's candidate grid without alpha (shared with it), or None where it is not built yet and
    ``count`` queries would not repay building it (about 3 us per circle): an incremental update asks about a
    few dozen points of a fresh world snapshot, the tree answers those."""
    margin = 4 * world.robot_radius
    if count < world.n_circles and margin not in world.__dict__.get("_grids", {}):  # World.neighbor_grid's cache
        return None
    return world.neighbor_grid(margin)


def point_clearance(world: World, pts: np.ndarray) -> np.ndarray:
    """``world.clearance(pts)``: exact ``min_c |p - c| - r_c``."""
    jit = active()
    pts = np.asarray(pts, dtype=float).reshape(-1, 2)
    g = _grid(world, len(pts)) if jit is not None and world.n_circles and len(pts) else None
    if g is None:
        return world.clearance(pts)
    f = kernels.arg
    out, sure = np.empty(len(pts)), np.empty(len(pts), dtype=np.bool_)
    jit.grid_point_clearance(f(pts), *_grid_arguments(g), out, sure)
    unsure = np.flatnonzero(~sure)
    if len(unsure):  # beyond the grid's margin: rings of centre cells, exact; the tree for what they leave
        x0, y0, cell, nx, ny, start, items, cx, cy, cr = _centres(world)
        part, done = np.empty(len(unsure)), np.empty(len(unsure), dtype=np.bool_)
        jit.ring_clearance(f(pts[unsure]), cx, cy, cr, float(world.r_max), x0, y0, cell, nx, ny,
                           start, items, _MAX_RINGS, part, done)
        out[unsure] = part
        left = unsure[~done]
        if len(left):
            out[left] = world.clearance(pts[left])
    return out


_MAX_RINGS = 24
_centre_cells: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _centres(world: World) -> tuple:
    """The world's circles bucketed by centre cell (about one per cell), cached per world snapshot."""
    got = _centre_cells.get(world)
    if got is None:
        c = world.circles
        lo, hi = c[:, :2].min(axis=0), c[:, :2].max(axis=0)
        span = np.maximum(hi - lo, 1e-12 * max(world.extent, 1e-300))
        cell = float(max(np.sqrt(span.prod() / len(c)), span.max() / 1024))
        nx, ny = (int(v) for v in np.minimum(np.floor(span / cell) + 1, 1024))
        start, items = kernels.mesh().centre_cells(kernels.arg(c[:, 0]), kernels.arg(c[:, 1]), float(lo[0]),
                                                   float(lo[1]), cell, nx, ny)
        f = kernels.arg
        got = (float(lo[0]), float(lo[1]), cell, nx, ny, start, items, f(c[:, 0]), f(c[:, 1]), f(c[:, 2]))
        _centre_cells[world] = got
    return got


def segment_clearance(world: World, a: np.ndarray, b: np.ndarray, need: float) -> np.ndarray:
    """Segment clearances, exact wherever they decide ``clearance < need`` (``need`` below the grid's margin:
    above it a value is only known to be at least the margin); ``world.segment_clearance`` with kernels off."""
    jit = active()
    if jit is None or world.n_circles == 0 or len(a) == 0 or _grid(world, 4 * len(a)) is None:
        return world.segment_clearance(a, b)
    from planner_core.world.spatial import grid_clearance

    out, inside, margin = grid_clearance(world, a, b)
    unsure = np.flatnonzero(~inside | ((out >= margin) & (need >= margin)))
    if len(unsure):
        out[unsure] = world.segment_clearance(a[unsure], b[unsure])
    return out


def segment_free(world: World, a: np.ndarray, b: np.ndarray, need: float) -> bool:
    """``segment_clearance(world, a[None], b[None], need)[0] >= need`` for one segment: the grid pass stopped at the
    first circle closer than ``need`` (``kernels_routes.segment_below``: the same cells and gaps, so the same
    decision), the full steps where that pass cannot tell (beyond the grid, ``need`` not below its margin)."""
    jit = routes()
    if jit is not None and world.n_circles and _grid(world, 4) is not None:
        g = world.neighbor_grid(4 * world.robot_radius)
        got = jit.segment_below(float(a[0]), float(a[1]), float(b[0]), float(b[1]), float(need), *_grid_arguments(g))
        if got >= 0:
            return got == 0
    return bool(segment_clearance(world, a[None], b[None], need)[0] >= need)


def buried(world: World, pts: np.ndarray, owner_rows: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Whether each sample is strictly inside a circle other than its own, and whether the grid could tell
    (not outside it); None with kernels off (the caller's numpy reference answers)."""
    jit = active()
    g = _grid(world, len(pts)) if jit is not None and world.n_circles >= 2 and len(pts) else None
    if g is None:
        return None
    f = kernels.arg
    out, sure = np.empty(len(pts), dtype=np.bool_), np.empty(len(pts), dtype=np.bool_)
    jit.grid_buried(f(pts), f(owner_rows, np.int64), f(g.origin), float(g.cell), int(g.shape[0]), int(g.shape[1]),
                    f(g.table, np.int64), f(g.cx), f(g.cy), f(g.r), out, sure)
    return out, sure


def delaunay(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Triangles and neighbours of ``pts`` (Qhull's layout), or None with kernels off or degenerate input."""
    jit = active()
    if jit is None or len(pts) < 3:
        return None
    tri, nbr = jit.delaunay(kernels.arg(pts), FLAT_HULL)
    return (tri, nbr) if len(tri) else None


def sight_walk(world: World, route: np.ndarray, clearance: np.ndarray, sight_margin: float) -> np.ndarray | None:
    """``via_points.line_of_sight_via_points``'s greedy walk in one compiled call (the same kept points); None
    with kernels off or without circles (the numpy walk answers)."""
    jit = active()
    # The numpy walk's sight_clearance builds the grid too: always worth it here.
    g = _grid(world, world.n_circles) if jit is not None and world.n_circles and len(route) >= 3 else None
    if g is None:
        return None
    f = kernels.arg
    kept = np.empty(len(route), dtype=np.int64)
    x0, y0, cell, nx, ny, start, items, cx, cy, cr = _centres(world)
    count = routes().sight_walk(f(route), f(clearance), float(world.robot_radius), float(sight_margin),
                                *_grid_arguments(g), cx, cy, cr, float(world.r_max), x0, y0, cell, nx, ny, start, items,
                                kept)
    return route[kept[:count]].copy()


def warm_up() -> None:
    """Load (the first time on a machine: compile) the roadmap kernels with the planner's argument types."""
    jit = active()
    if jit is None:
        return
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.1]])
    jit.delaunay(pts, FLAT_HULL)
    table = np.zeros((1, 1), dtype=np.int64)
    c = np.array([5.0, 1.0])
    origin = np.zeros(2)
    jit.grid_point_clearance(pts, origin, 10.0, 1, 1, table, c, c, c, 1.0, np.empty(4), np.empty(4, dtype=np.bool_))
    jit.grid_buried(pts, np.zeros(4, dtype=np.int64), origin, 10.0, 1, 1, table, c, c, c,
                    np.empty(4, dtype=np.bool_), np.empty(4, dtype=np.bool_))
    buf = np.empty((12, 2))
    jit.loop_turns(np.array([0, 1], dtype=np.int64), np.array([1], dtype=np.int64), pts, 0.0, 0.0, 1.0, 1.0, pts,
                   buf, np.empty(4, dtype=np.int64))
    _warm_routes(routes(), pts)
    order, clear, inside = np.empty(2, dtype=np.int64), np.empty(2), np.empty(2, dtype=np.bool_)
    routes().nearest_sight(pts[:, 0].copy(), pts[:, 1].copy(), 0.5, 0.5, 2, order, origin, 10.0, 1, 1, table, c, c, c,
                           clear, inside)
    routes().segment_below(0.0, 0.0, 1.0, 1.0, 0.1, origin, 10.0, 1, 1, table, c, c, c, 1.0)
    used = np.arange(4, dtype=np.int64)
    for writable in (False, True):  # all the vertices as ``VoronoiGraph._used`` hands them, or a cut of them
        used.setflags(write=writable)
        routes().nearest_visible(pts[:, 0].copy(), pts[:, 1].copy(), used, 0.5, 0.5, 2, 0.1, origin, 10.0, 1, 1, table,
                                 c, c, c, 1.0, order, np.empty((2, 2)))
    jit.stride3_adjacency(np.ones((1, 3), dtype=np.bool_), np.zeros((1, 3), dtype=np.int64), np.zeros((1, 2)),
                          np.empty(3, dtype=np.int32), np.empty(3))
    start, items = kernels.mesh().centre_cells(c, c, 0.0, 0.0, 10.0, 1, 1)
    jit.ring_clearance(pts, c, c, c, 1.0, 0.0, 0.0, 10.0, 1, 1, start, items, _MAX_RINGS, np.empty(4),
                       np.empty(4, dtype=np.bool_))


def _warm_routes(jit: ModuleType, cc: np.ndarray) -> None:
    """Load the route search's kernels with the types ``VoronoiGraph`` and ``distinct_routes`` pass: a path of
    four vertices (stride-3 adjacency, self-loops where no edge) searched from both ends."""
    i8 = np.int64
    idx = np.array([1, 0, 0, 0, 2, 1, 1, 3, 2, 2, 3, 3], dtype=np.int32)
    w = np.ones(12)
    one, zero = np.array([0], dtype=i8), np.zeros(1)
    dist, pred = np.empty((2, 6)), np.empty((2, 6), dtype=i8)
    settled = np.empty(4, dtype=i8)
    for t, guided, bound in ((0, True, np.inf), (1, False, 10.0)):
        jit.search_tree(idx, w, 4, 4 + t, one if t == 0 else one + 3, zero, one + 3 if t == 0 else one, zero, cc,
                        0.0, 0.0, guided, dist[0] if t else np.zeros(0), 3.0, bound, dist[t], pred[t], settled)
        cap = jit.heap_capacity(4, 1)
        jit.search_tree_in(idx, w, 4, 4 + t, one if t == 0 else one + 3, zero, one + 3 if t == 0 else one, zero, cc,
                           0.0, 0.0, guided, dist[0] if t else np.zeros(0), 3.0, bound, dist[t], pred[t], settled,
                           np.empty(4, dtype=np.bool_), np.empty(4, dtype=np.bool_), np.empty(4), np.empty(cap),
                           np.empty(cap), np.empty(cap, dtype=i8))
    eu, ev = jit.rank_edges(idx, w, settled, dist[1], dist[0], dist[1], 3.0, 3.0, 400)
    refs = np.array([[0.5, 0.5]])
    lead = np.zeros((0, 2))
    ys, order = np.ascontiguousarray(refs[:, 1]), np.zeros(1, dtype=i8)
    table, c, start = np.zeros((1, 1), dtype=i8), np.array([5.0, 1.0]), np.array([0, 2], dtype=i8)
    jit.sight_walk(cc[:3].copy(), np.ones(3), 0.1, 0.5, np.zeros(2), 10.0, 1, 1, table, c, c, c, 1.0, c, c, c, 1.0,
                   0.0, 0.0, 10.0, 1, 1, start, np.array([0, 1], dtype=i8), np.empty(3, dtype=i8))
    jit.select_routes(eu, ev, pred[0], pred[1], 4, np.arange(4, dtype=i8), cc, cc[0].copy(), lead, lead,
                      cc[3].copy(), refs, ys, order, np.zeros((1, 1), dtype=i8), 2, np.zeros((2, 1), dtype=i8))
    jit.walk_up(pred[0], 3, 4, np.empty(4, dtype=i8))
    xs = np.ascontiguousarray(cc[:, 0])
    jit.nearest_first(xs, xs.copy(), 0.0, 0.0, 1, np.empty(1, dtype=i8))
    jit.loop_winding_banded(cc, refs, ys, order, np.empty(1, dtype=i8))


kernels.on_warm_up(warm_up)
