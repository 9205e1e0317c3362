"""A uniform grid of candidate circles: the cost function's nearest-obstacle lookup in pure numpy.

``cKDTree.query`` costs about a microsecond per point and neighbour; the optimiser evaluates hundreds of
samples thousands of times, so the world is hashed once into cells, each holding every circle that matters
anywhere in the cell. A lookup is then one gather: (samples, K) candidate indices.

A circle matters within ``r + max(r + 2 rr, margin)`` of its centre: out to where its potential has died
away (twice its inflated radius) and, beyond its boundary, at least ``margin`` (the clearance the cost needs
exactly). So a circle that is not a candidate of a point is more than ``margin`` away from it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from planner_core import kernels

if TYPE_CHECKING:  # the world owns its grid: only a type here
    from planner_core.world.obstacles import World

_MAX_CELLS = 1 << 20


@dataclass(frozen=True)
class NeighborGrid:
    """Candidates per cell; row ``N`` of ``circles`` is a dummy circle that is never near anything."""

    origin: np.ndarray
    cell: float
    shape: tuple[int, int]
    table: np.ndarray  # (cells, K) circle indices, padded with N
    circles: np.ndarray  # (N + 1, 3)
    margin: float  # every circle closer than this (boundary to point) is a candidate

    @property
    def cx(self) -> np.ndarray:
        return self.circles[:, 0]

    @property
    def cy(self) -> np.ndarray:
        return self.circles[:, 1]

    @property
    def r(self) -> np.ndarray:
        return self.circles[:, 2]

    @classmethod
    def build(cls, circles: np.ndarray, bounds: np.ndarray, robot_radius: float, margin: float) -> NeighborGrid:
        n = len(circles)
        lo, hi = bounds[:2], bounds[2:]
        reach = circles[:, 2] + np.maximum(circles[:, 2] + 2 * robot_radius, margin) if n else np.array([margin])
        cell = max(0.5 * float(np.median(reach)), float(np.sqrt((hi - lo).prod() / _MAX_CELLS)))
        shape = (int(np.ceil((hi[0] - lo[0]) / cell)) + 1, int(np.ceil((hi[1] - lo[1]) / cell)) + 1)
        n_cells = shape[0] * shape[1]
        far = 4 * (np.abs(bounds).max() + float(reach.max()) + (np.abs(circles[:, :2]).max() if n else 0)) + 1.0
        padded = np.vstack([circles, [[far, far, 1e-300]]]) if n else np.array([[far, far, 1e-300]])
        padded = np.asfortranarray(padded)  # contiguous columns for the gathers
        if n == 0:
            return cls(lo, cell, shape, np.zeros((n_cells, 1), dtype=np.int64), padded, margin)
        half = cell * np.sqrt(0.5)
        circle, cell_of = _cells_near(circles[:, :2], reach + half, lo, cell, shape)
        order = np.lexsort((circle, cell_of))
        circle, cell_of = circle[order], cell_of[order]
        per_cell = np.bincount(cell_of, minlength=n_cells)
        width = max(1, int(per_cell.max()))
        table = np.full((n_cells, width), n, dtype=np.int64)
        cols = np.arange(len(circle)) - np.repeat(np.cumsum(per_cell) - per_cell, per_cell)
        table[cell_of, cols] = circle
        return cls(lo, cell, shape, table, padded, margin)

    def candidates(self, points: np.ndarray) -> np.ndarray:
        """(M, K) indices into ``circles``: every circle that matters at each point (padded with the dummy)."""
        ij = np.floor((points - self.origin) / self.cell).astype(np.int64)
        ij[:, 0] = np.clip(ij[:, 0], 0, self.shape[0] - 1)
        ij[:, 1] = np.clip(ij[:, 1], 0, self.shape[1] - 1)
        return self.table[ij[:, 0] * self.shape[1] + ij[:, 1]]


@dataclass(frozen=True)
class CentreGrid:
    """The circles by the cell of their centre (cells of about one circle each): what the living world's update
    asks of each new snapshot (the nearest circle to a few points, the circles near a changed one, the samples
    another circle buries) is a few cells' circles, where a KD-tree or the candidate grid would cost more to
    build than the questions. One compiled counting sort (``kernels_mesh.centre_cells``) per snapshot."""

    cx: np.ndarray
    cy: np.ndarray
    cr: np.ndarray
    r_max: float
    x0: float
    y0: float
    cell: float
    nx: int
    ny: int
    start: np.ndarray  # (nx * ny + 1): the circles of cell i * ny + j are items[start[c]:start[c + 1]]
    items: np.ndarray
    edits: int = 0  # rows patched in since the cells were chosen (``edit``)

    @classmethod
    def build(cls, circles: np.ndarray) -> CentreGrid:
        """The grid of ``circles`` (at least one); needs the compiled kernels."""
        return cls(*kernels.mesh().centre_grid(circles, 1024))

    def edit(self, circles: np.ndarray, old_dirty: np.ndarray, new_dirty: np.ndarray) -> CentreGrid | None:
        """The grid of ``circles``, whose rows outside ``old_dirty`` (rows of this grid's circles) and ``new_dirty``
        (of ``circles``) are this grid's: on the same cells, patched where rows changed (the same cells and
        circles in them as ``build`` would give with these cells; every question the cells answer is exact
        whatever their size). None where a new centre lies outside the cells or a quarter of the rows have been
        patched in since the cells were chosen (then ``build`` chooses them for the circles now)."""
        edits = self.edits + len(new_dirty)
        if len(circles) == 0 or edits > max(16, len(circles) // 4):
            return None
        ok, cx, cy, cr, r_max, start, items = kernels.mesh().edit_centre_cells(
            self.cx, self.cy, self.start, self.items, self.x0, self.y0, self.cell, self.nx, self.ny, circles,
            old_dirty, new_dirty)
        if not ok:
            return None
        return CentreGrid(cx, cy, cr, r_max, self.x0, self.y0, self.cell, self.nx, self.ny, start, items, edits)

    @property
    def args(self) -> tuple:
        """The grid as the kernels take it: ``cx, cy, cr, r_max, x0, y0, cell, nx, ny, start, items``."""
        return (self.cx, self.cy, self.cr, self.r_max, self.x0, self.y0, self.cell, self.nx, self.ny, self.start,
                self.items)


def _cells_near(centres: np.ndarray, radius: np.ndarray, lo: np.ndarray, cell: float,
                shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (circle, cell) whose cell centre is within ``radius`` of the circle's centre: each circle's box of
    cells enumerated at once (one ``repeat``), then cut to the disk; what a KD-tree ball query of the cell
    centres gives, without a Python list per circle."""
    first = np.clip(np.ceil((centres - radius[:, None] - lo) / cell - 0.5), 0, np.array(shape) - 1).astype(np.int64)
    last = np.clip(np.floor((centres + radius[:, None] - lo) / cell - 0.5), -1, np.array(shape) - 1).astype(np.int64)
    wide = np.maximum(last - first + 1, 0)
    counts = wide[:, 0] * wide[:, 1]
    circle = np.repeat(np.arange(len(centres)), counts)
    k = np.arange(len(circle)) - np.repeat(np.cumsum(counts) - counts, counts)
    gx = first[circle, 0] + k // np.maximum(wide[circle, 1], 1)
    gy = first[circle, 1] + k % np.maximum(wide[circle, 1], 1)
    dx = lo[0] + (gx + 0.5) * cell - centres[circle, 0]
    dy = lo[1] + (gy + 0.5) * cell - centres[circle, 1]
    inside = np.hypot(dx, dy) <= radius[circle]
    return circle[inside], (gx * shape[1] + gy)[inside]


def grid_clearance(world: World, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """The compiled grid pass over segments ``a[i] - b[i]`` (kernels on, circles present): clearances exact
    below the returned margin (above it, at least the margin), and whether each segment stayed in the grid."""
    jit = kernels.active()
    grid = world.neighbor_grid(4 * world.robot_radius)  # the cost function's grid without alpha: shared
    out = np.empty(len(a))
    inside = np.empty(len(a), dtype=np.bool_)
    f = kernels.arg
    jit.grid_segment_clearance(f(a), f(b), f(grid.origin), float(grid.cell), int(grid.shape[0]),
                               int(grid.shape[1]), f(grid.table, np.int64), f(grid.cx), f(grid.cy), f(grid.r), out,
                               inside)
    return out, inside, float(grid.margin)


def edit_grid(grid: NeighborGrid, old: np.ndarray, new: np.ndarray, dirty: np.ndarray, bounds: np.ndarray,
              robot_radius: float) -> NeighborGrid | None:
    """The grid of circles ``new`` from ``grid`` of circles ``old``, where only the rows ``dirty`` may differ
    (in either): those rows leave the cells they were in and join the cells they are in now, each touched
    cell's list sorted again as ``build`` sorts it; the rest of the table is kept as it is (copied once).

    The result is the grid ``build`` makes of ``new`` (the same cells, lists and order; the table may be wider,
    padded with the dummy, which no kernel counts), so a plan does not depend on how its world was reached.
    None where ``build`` would choose another cell size or dummy place (a changed median radius or extent:
    adds and removes mostly; a move keeps them), or without circles: the caller builds."""
    n_old, n_new = len(old), len(new)
    if n_new == 0 or n_old == 0:
        return None
    margin, cell, (nx, ny), lo = grid.margin, grid.cell, grid.shape, grid.origin
    reach_all = new[:, 2] + np.maximum(new[:, 2] + 2 * robot_radius, margin)
    hi = bounds[2:]
    if max(0.5 * float(np.median(reach_all)), float(np.sqrt((hi - lo).prod() / _MAX_CELLS))) != cell:
        return None
    far = 4 * (np.abs(bounds).max() + float(reach_all.max()) + np.abs(new[:, :2]).max()) + 1.0
    if far != float(grid.circles[-1, 0]):
        return None
    gone = dirty[dirty < n_old]
    come = dirty[dirty < n_new]
    half = cell * np.sqrt(0.5)

    def cells_of(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(circle, cell) pairs whose cell centre is within the circle's reach (and half a cell diagonal)."""
        reach = c[:, 2] + np.maximum(c[:, 2] + 2 * robot_radius, margin) + half
        return _cells_near(c[:, :2], reach, lo, cell, (nx, ny))

    _, out_cells = cells_of(old[gone])
    who, in_cells = cells_of(new[come])
    touched = np.unique(np.concatenate([out_cells, in_cells]))
    table = grid.table.copy()
    sub = table[touched]
    sub[np.isin(sub, gone)] = n_old  # leave: the old dummy
    if n_new != n_old:
        table[table == n_old] = n_new  # the dummy's row moved
        sub[sub == n_old] = n_new
    # Join: each cell's new members in extra columns, then every touched list sorted (the dummy, N, last).
    slot = np.searchsorted(touched, in_cells)
    order = np.argsort(slot, kind="stable")
    slot, rows = slot[order], come[who[order]]
    per = np.bincount(slot, minlength=len(touched))
    extra = np.full((len(touched), max(1, int(per.max()) if len(per) else 1)), n_new, dtype=np.int64)
    extra[slot, np.arange(len(slot)) - np.repeat(np.cumsum(per) - per, per)] = rows
    merged = np.sort(np.concatenate([sub, extra], axis=1), axis=1)
    width = max(table.shape[1], int((merged < n_new).sum(axis=1).max()) if len(merged) else 1)
    if width > table.shape[1]:
        table = np.concatenate([table, np.full((len(table), width - table.shape[1]), n_new, dtype=np.int64)], axis=1)
    table[touched] = merged[:, :width]
    padded = np.asfortranarray(np.vstack([new, [[far, far, 1e-300]]]))
    return NeighborGrid(lo, cell, grid.shape, table, padded, margin)


@dataclass(frozen=True)
class PointBuckets:
    """Points hashed into square cells: the points within a radius of a query without a pass over all of them
    (a large graph's join asks for its nearest vertices twice per plan; scanning 10^5 vertices was the part of a
    warm query that grew with the world rather than with the route)."""

    origin: np.ndarray  # (2,)
    cell: float
    shape: tuple[int, int]  # (nx, ny); cell (i, j) is key i * ny + j
    order: np.ndarray  # point indices by key, ascending within a cell
    start: np.ndarray  # (nx * ny + 1,): cell key k's points are order[start[k]:start[k + 1]]

    PER_CELL = 8  # points per cell on average

    @classmethod
    def build(cls, xs: np.ndarray, ys: np.ndarray) -> PointBuckets:
        lo = np.array([xs.min(), ys.min()]) if len(xs) else np.zeros(2)
        span = np.array([xs.max(), ys.max()]) - lo if len(xs) else np.ones(2)
        area = max(float(span[0]) * float(span[1]), float(span.max()) ** 2 / _MAX_CELLS, 1e-300)
        cell = max(float(np.sqrt(area * cls.PER_CELL / max(len(xs), 1))), float(span.max()) / 1024, 1e-300)
        shape = (int(span[0] // cell) + 1, int(span[1] // cell) + 1)
        key = cls._keys(xs, ys, lo, cell, shape)
        order = np.argsort(key, kind="stable")
        start = np.concatenate([[0], np.cumsum(np.bincount(key, minlength=shape[0] * shape[1]))])
        return cls(lo, cell, shape, order, start)

    @staticmethod
    def _keys(xs: np.ndarray, ys: np.ndarray, lo: np.ndarray, cell: float, shape: tuple[int, int]) -> np.ndarray:
        i = np.clip(np.floor((xs - lo[0]) / cell), 0, shape[0] - 1).astype(np.int64)
        j = np.clip(np.floor((ys - lo[1]) / cell), 0, shape[1] - 1).astype(np.int64)
        return i * shape[1] + j

    def within(self, xs: np.ndarray, ys: np.ndarray, px: float, py: float, radius: float) -> np.ndarray:
        """Ascending indices of the points (``xs``, ``ys``: those it was built from) with ``dx * dx + dy * dy <=
        radius ** 2`` from (px, py), in that arithmetic. The cells searched reach a cell beyond the radius on
        each side, so a point's rounding into its cell cannot leave it out."""
        nx, ny = self.shape
        i0, i1, j0, j1 = (int(np.clip(np.floor((v - self.origin[a]) / self.cell) + pad, 0, (nx, ny)[a] - 1))
                          for v, a, pad in ((px - radius, 0, -1), (px + radius, 0, 1), (py - radius, 1, -1),
                                            (py + radius, 1, 1)))
        parts = [self.order[self.start[i * ny + j0]:self.start[i * ny + j1 + 1]] for i in range(i0, i1 + 1)]
        cand = np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)
        dx, dy = xs[cand] - px, ys[cand] - py
        return np.sort(cand[dx * dx + dy * dy <= radius * radius])
