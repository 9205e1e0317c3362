"""An independent answer to "is there a path?": a fine grid search with a proof in both directions.

The clearance c(p) = min(distance to the nearest circle's surface, distance to the workspace edges) is
1-Lipschitz. Cells have side h with h / sqrt(2) <= margin * robot_radius, so every point of a cell is within
m * rr of its centre, and so is every point of a segment between the centres of two 8-neighbours:

- a chain of 8-connected cells whose centres have c >= rr * (1 + m), from the start's cell to the goal's, is
  a polyline of clearance >= rr (start and goal themselves need c >= rr * (1 + m) for their short first and
  last segments): a path exists, the planner must find one;
- any path of clearance >= rr passes through 4-connected cells whose centres have c >= rr * (1 - m): when
  those cells do not connect the start's cell to the goal's, no path exists, the planner must say so.

Between the two, the grid cannot tell: such a world is ambiguous and left out (and counted). Nothing here
uses the planner's code: the clearance is brute force over the circles (per circle, over the cells of its
bounding box), components come from ``scipy.ndimage.label``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import ndimage

EIGHT = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True)
class GridAnswer:
    """``path``: a path with clearance >= rr provably exists; ``no_path``: provably none; else ``ambiguous``."""

    verdict: Literal["path", "no_path", "ambiguous"]
    cells: int
    polyline: np.ndarray  # a cell-centre path at the high threshold (start and goal included), when "path"


def clearance_grid(circles: np.ndarray, bounds, h: float, cap: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cell centres (xs, ys) and min(cap, clearance) at every centre, brute force."""
    xmin, ymin, xmax, ymax = (float(v) for v in bounds)
    xs = xmin + h * (np.arange(int(np.ceil((xmax - xmin) / h))) + 0.5)
    ys = ymin + h * (np.arange(int(np.ceil((ymax - ymin) / h))) + 0.5)
    wall = np.minimum.outer(np.minimum(xs - xmin, xmax - xs), np.minimum(ys - ymin, ymax - ys))
    clear = np.minimum(wall, cap)
    for x, y, r in np.asarray(circles, float).reshape(-1, 3):
        reach = r + cap
        i0, i1 = np.searchsorted(xs, [x - reach, x + reach])
        j0, j1 = np.searchsorted(ys, [y - reach, y + reach])
        if i0 >= i1 or j0 >= j1:
            continue
        d = np.hypot(xs[i0:i1, None] - x, ys[None, j0:j1] - y) - r
        np.minimum(clear[i0:i1, j0:j1], d, out=clear[i0:i1, j0:j1])
    return xs, ys, clear


def _point_clearance(circles: np.ndarray, bounds, p: np.ndarray) -> float:
    xmin, ymin, xmax, ymax = (float(v) for v in bounds)
    wall = min(p[0] - xmin, xmax - p[0], p[1] - ymin, ymax - p[1])
    c = np.asarray(circles, float).reshape(-1, 3)
    return min(wall, float((np.hypot(*(c[:, :2] - p).T) - c[:, 2]).min()) if len(c) else np.inf)


def grid_answer(circles, bounds, robot_radius: float, start, goal, margin: float = 0.2) -> GridAnswer:
    """The grid's verdict for a disk of ``robot_radius`` from ``start`` to ``goal`` (see the module doc)."""
    rr = float(robot_radius)
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    h = margin * rr * np.sqrt(2.0)
    hi_t, lo_t = rr * (1 + margin), rr * (1 - margin)
    xs, ys, clear = clearance_grid(circles, bounds, h, 2 * hi_t)

    def nearest_cell(p: np.ndarray) -> tuple[int, int]:
        i = int(np.clip(np.round((p[0] - xs[0]) / h), 0, len(xs) - 1))
        j = int(np.clip(np.round((p[1] - ys[0]) / h), 0, len(ys) - 1))
        return i, j

    si, gi = nearest_cell(start), nearest_cell(goal)  # centres within h / sqrt(2) of the points
    ends_ok = min(_point_clearance(circles, bounds, start), _point_clearance(circles, bounds, goal)) >= hi_t
    free_hi = clear >= hi_t
    lab_hi, _ = ndimage.label(free_hi, structure=EIGHT)
    if ends_ok and lab_hi[si] > 0 and lab_hi[si] == lab_hi[gi]:
        return GridAnswer("path", clear.size, _grid_path(lab_hi == lab_hi[si], xs, ys, si, gi, start, goal))
    lab_lo, _ = ndimage.label(clear >= lo_t, structure=EIGHT)
    # Any path of clearance >= rr visits the cells of start and goal (their centres are within m * rr).
    if lab_lo[si] == 0 or lab_lo[gi] == 0 or lab_lo[si] != lab_lo[gi]:
        return GridAnswer("no_path", clear.size, np.zeros((0, 2)))
    return GridAnswer("ambiguous", clear.size, np.zeros((0, 2)))


def _grid_path(free: np.ndarray, xs: np.ndarray, ys: np.ndarray, si: tuple[int, int], gi: tuple[int, int],
               start: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """A breadth-first 8-connected cell path (for figures and a sanity check of the proof)."""
    from collections import deque

    prev = -np.ones(free.shape + (2,), dtype=np.int64)
    seen = np.zeros(free.shape, dtype=bool)
    seen[si] = True
    queue = deque([si])
    moves = [(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj]
    while queue:
        i, j = queue.popleft()
        if (i, j) == gi:
            break
        for di, dj in moves:
            a, b = i + di, j + dj
            if 0 <= a < free.shape[0] and 0 <= b < free.shape[1] and free[a, b] and not seen[a, b]:
                seen[a, b] = True
                prev[a, b] = (i, j)
                queue.append((a, b))
    chain = [gi]
    while chain[-1] != si:
        chain.append(tuple(prev[chain[-1]]))
    pts = np.array([(xs[i], ys[j]) for i, j in chain[::-1]])
    return np.concatenate([start[None], pts, goal[None]])
