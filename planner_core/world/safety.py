"""The exact validity check that gates every OK: segment-to-circle distance, not samples."""

from __future__ import annotations

import weakref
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
    grid = grid_path_check(world, path)
    if grid is not None:  # the grid pass and the bounds in one compiled call; the same decisions
        all_inside, best, _, in_bounds, out, inside, margin = grid
        if best >= margin:
            best = float(world.segment_clearance(path[:-1], path[1:]).min())
        elif not all_inside:
            outside = ~inside
            best = min(best, float(world.segment_clearance(path[:-1][outside], path[1:][outside]).min()))
        clearance = best - world.robot_radius
        if not in_bounds:
            return PathCheck(False, clearance, "the robot leaves the workspace bounds")
        if clearance < 0:
            return PathCheck(False, clearance, "the path comes closer to an obstacle than the robot radius")
        return PathCheck(True, clearance)
    clearance = min_segment_clearance(world, path[:-1], path[1:]) - world.robot_radius
    if not world.inside_bounds(path).all():
        return PathCheck(False, clearance, "the robot leaves the workspace bounds")
    if clearance < 0:
        return PathCheck(False, clearance, "the path comes closer to an obstacle than the robot radius")
    return PathCheck(True, clearance)


def grid_path_check(world: World, path: np.ndarray) -> tuple | None:
    """The grid pass over the segments of ``path`` (n >= 2 finite points) and its bounds check in one compiled
    call (``kernels_plan.path_grid_check``): (every segment in the grid, smallest clearance inside it, smallest
    below the margin, inside the bounds, clearances, in-grid flags, margin), or None with the kernels off or
    without circles. Clearances are exact below the margin, as ``spatial.grid_clearance``'s."""
    if kernels.active() is None or world.n_circles == 0:
        return None
    jit = _plan_kernels()
    grid = world.neighbor_grid(4 * world.robot_radius)  # the cost function's grid without alpha: shared
    m = len(path) - 1
    out, inside = np.empty(m), np.empty(m, dtype=np.bool_)
    all_inside, best_in, best_near, in_bounds = jit.path_grid_check(
        kernels.arg(path), *_grid_arguments(grid), _bounds(world), float(world.robot_radius), out, inside)
    return bool(all_inside), float(best_in), float(best_near), bool(in_bounds), out, inside, float(grid.margin)


_grid_args: dict[int, tuple] = {}


def _grid_arguments(g) -> tuple:  # noqa: ANN001 - spatial.NeighborGrid
    """The grid as the kernels take it (contiguous columns), laid out once per grid."""
    got = _grid_args.get(id(g))
    if got is None or got[0]() is not g:
        if len(_grid_args) > 64:
            _grid_args.clear()
        f = kernels.arg
        got = (weakref.ref(g), (f(g.origin), float(g.cell), int(g.shape[0]), int(g.shape[1]), f(g.table, np.int64),
                                f(g.cx), f(g.cy), f(g.r), float(g.margin)))
        _grid_args[id(g)] = got
    return got[1]


def _bounds(world: World) -> np.ndarray:
    return kernels.arg(world.bounds)


_plan: list = []


def _plan_kernels():  # noqa: ANN202 - kernels_plan
    if not _plan:
        from planner_core import kernels_plan

        _plan.append(kernels_plan)
    return _plan[0]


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


def paths_clear_of(paths: list[np.ndarray], robot_radii: np.ndarray, circles: np.ndarray) -> np.ndarray:
    """Whether each path keeps its robot's disk off every one of ``circles`` (K, 3), exactly.

    A path valid in a world stays valid after an update exactly when it is clear of the circles the update
    added or moved: the others did not change, and a removal cannot block. One pass over the segments of all
    paths (compiled where the kernels are on): an obstacle batch learns which robots it blocked before it spends
    anything on any one robot, so the blocked ones are switched first.
    """
    radii = np.asarray(robot_radii, dtype=float).reshape(-1)
    circles = np.asarray(circles, dtype=float).reshape(-1, 3)
    out = np.ones(len(paths), dtype=bool)
    if len(circles) == 0 or len(paths) == 0:
        return out
    pts = [np.asarray(p, dtype=float).reshape(-1, 2) for p in paths]
    count = np.array([max(len(p) - 1, 0) for p in pts], dtype=np.int64)
    if count.sum() == 0:
        return out
    a = np.concatenate([p[:-1] for p in pts if len(p) > 1])
    b = np.concatenate([p[1:] for p in pts if len(p) > 1])
    owner = np.repeat(np.arange(len(pts)), count)
    jit = kernels.active()
    if jit is not None:
        clearance = np.empty(len(a))  # min over circles of distance - radius, per segment
        jit.brute_segment_clearance(a, b, circles[:, 0].copy(), circles[:, 1].copy(), circles[:, 2].copy(), clearance)
    else:
        k, m = len(circles), len(a)
        dist = point_segment_distance(np.repeat(circles[:, :2], m, 0), np.tile(a, (k, 1)), np.tile(b, (k, 1)))
        clearance = (dist - np.repeat(circles[:, 2], m)).reshape(k, m).min(axis=0)
    ok = clearance - radii[owner] >= 0
    blocked = np.unique(owner[~ok])
    out[blocked] = False
    return out


@kernels.on_warm_up
def _warm_up() -> None:
    """Load the compiled path check with the types ``grid_path_check`` passes."""
    table = np.zeros((1, 1), dtype=np.int64)
    c = np.array([5.0, 1.0])
    path = np.array([[0.0, 0.0], [1.0, 1.0]])
    bounds = np.array([-1.0, -1.0, 2.0, 2.0])
    _plan_kernels().path_grid_check(path, np.zeros(2), 10.0, 1, 1, table, c, c, c, 1.0, bounds, 0.1, np.empty(1),
                                    np.empty(1, dtype=np.bool_))
