"""A uniform grid of candidate circles: the cost function's nearest-obstacle lookup in pure numpy.

``cKDTree.query`` costs about a microsecond per point and neighbour; the optimiser evaluates hundreds of
samples thousands of times, so the world is hashed once into cells, each holding every circle whose centre
is within ``reach`` of any point of the cell. A lookup is then one gather: (samples, K) candidate indices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

_MAX_CELLS = 1 << 20


@dataclass(frozen=True)
class NeighborGrid:
    """Candidates per cell; row ``N`` of ``circles`` is a dummy circle that is never near anything."""

    origin: np.ndarray
    cell: float
    shape: tuple[int, int]
    table: np.ndarray  # (cells, K) circle indices, padded with N
    circles: np.ndarray  # (N + 1, 3)
    reach: float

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
    def build(cls, circles: np.ndarray, bounds: np.ndarray, reach: float) -> NeighborGrid:
        n = len(circles)
        lo, hi = bounds[:2], bounds[2:]
        cell = max(reach, float(np.sqrt((hi - lo).prod() / _MAX_CELLS)))
        shape = (int(np.ceil((hi[0] - lo[0]) / cell)) + 1, int(np.ceil((hi[1] - lo[1]) / cell)) + 1)
        gx, gy = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
        centres = lo + (np.column_stack((gx.ravel(), gy.ravel())) + 0.5) * cell
        far = np.abs(circles[:, :2]).max() * 4 + 4 * reach + np.abs(bounds).max() * 4 + 1.0 if n else 1.0
        padded = np.vstack([circles, [[far, far, 1e-300]]]) if n else np.array([[far, far, 1e-300]])
        padded = np.asfortranarray(padded)  # contiguous columns for the gathers
        if n == 0:
            return cls(lo, cell, shape, np.zeros((len(centres), 1), dtype=np.int64), padded, reach)
        near = cKDTree(circles[:, :2]).query_ball_point(centres, reach + cell * np.sqrt(0.5), return_sorted=False)
        counts = np.fromiter(map(len, near), dtype=np.int64, count=len(near))
        width = max(1, int(counts.max()))
        table = np.full((len(centres), width), n, dtype=np.int64)
        rows = np.repeat(np.arange(len(centres)), counts)
        cols = np.arange(len(rows)) - np.repeat(np.cumsum(counts) - counts, counts)
        table[rows, cols] = np.fromiter((c for lst in near for c in lst), dtype=np.int64, count=len(rows))
        return cls(lo, cell, shape, table, padded, reach)

    def candidates(self, points: np.ndarray) -> np.ndarray:
        """(M, K) indices into ``circles`` that include every circle with centre within ``reach`` of a point."""
        ij = np.floor((points - self.origin) / self.cell).astype(np.int64)
        ij[:, 0] = np.clip(ij[:, 0], 0, self.shape[0] - 1)
        ij[:, 1] = np.clip(ij[:, 1], 0, self.shape[1] - 1)
        return self.table[ij[:, 0] * self.shape[1] + ij[:, 1]]
