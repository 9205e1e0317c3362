"""The path cost F = g1*T + g2*R + g3*L + g4*A (paper eq. 4), made independent of units and sampling.

Every term is an integral over the curve divided by the start-goal distance ``L0`` (or a squared length),
so a scene scaled by any factor has the same costs, and the sample count only sets the accuracy:
- T, obstacle potential: integral of ``sum_j beta * (1 + tanh(k * (r_j + rr - |q - c_j|) / (r_j + rr)))``
  over arc length; the steepness is relative to the inflated circle, so it is the same at every scale.
- R, smoothness: ``sqrt(integral |q''(t)|^2 dt) / L0`` with t in [0, 1].
- L, length: ``0.5 * arc length / L0``.
- A, safety distance: mean over arc length of ``((alpha - q(t)) / alpha)^2`` with ``q`` the clearance
  (paper eq. 3); alpha is never taken below the robot radius, so A cannot pull the path into a collision.
The optimiser also adds a barrier for samples closer than the robot radius (not part of F: infeasible
paths are failures, not trade-offs).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from planner_core.spatial import NeighborGrid
from planner_core.spline import SplineBasis
from planner_core.world import World

STEEPNESS = 4.0
BETA = 1.0
BARRIER_WEIGHT = 1e4
BARRIER_MARGIN = 0.05  # keep samples this fraction of the robot radius clear of the inflated obstacles


@dataclass(frozen=True)
class Terms:
    """The cost terms of one curve, plus what the optimiser needs beside them."""

    T: float
    R: float
    L: float
    A: float
    total: float
    barrier: float
    length: float
    min_clearance: float  # sampled clearance minus the robot radius (the exact check decides safety)


@dataclass(frozen=True)
class CostFunction:
    """F for one world, start and goal; call ``terms`` with the knot values of a spline basis."""

    world: World
    start: np.ndarray
    goal: np.ndarray
    weights: tuple[float, float, float, float]
    alpha: float | None = None

    @property
    def l0(self) -> float:
        return max(float(np.hypot(*(self.goal - self.start))), self.world.robot_radius)

    @property
    def reach(self) -> float:
        """How far from a circle's centre it still matters: its potential's tail, or the safety distance."""
        w = self.world
        tail = 2.0 * (w.r_max + w.robot_radius)
        alpha = 0.0 if self.alpha is None else 2.0 * self.alpha
        return max(tail, w.r_max + alpha, w.r_max + 4 * w.robot_radius)

    def potential(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Obstacle potential and clearance at points (M, 2).

        The clearance is exact up to ``reach - r_max``; beyond, that bound is returned (nothing closer exists).
        """
        w = self.world
        if w.n_circles == 0:
            return np.zeros(len(points)), np.full(len(points), np.inf)
        grid, inv_inflated = self._lookup
        cand = grid.candidates(points)
        dx = points[:, 0, None] - grid.cx[cand]
        dy = points[:, 1, None] - grid.cy[cand]
        dist = np.sqrt(dx * dx + dy * dy)
        # beta * (1 + tanh(k * (1 - d / (r + rr)))) written with one exp: 2 * beta / (1 + exp(2k (d / (r + rr) - 1)))
        phi = (2.0 * BETA) / (1.0 + np.exp(np.minimum(2.0 * STEEPNESS * (dist * inv_inflated[cand] - 1.0), 700.0)))
        clear = np.minimum((dist - grid.r[cand]).min(axis=1), grid.reach - w.r_max)
        return phi.sum(axis=1), clear

    @cached_property
    def _lookup(self) -> tuple[NeighborGrid, np.ndarray]:
        grid = self.world.neighbor_grid(self.reach)
        return grid, 1.0 / (grid.r + self.world.robot_radius)

    def terms(self, basis: SplineBasis, knot_values: np.ndarray) -> Terms:
        g1, g2, g3, g4 = self.weights
        w = self.world
        rr = w.robot_radius
        q = basis.b0 @ knot_values
        dq = basis.b1 @ knot_values
        ddq = basis.b2 @ knot_values
        ds = np.hypot(dq[:, 0], dq[:, 1]) * basis.weights  # arc length carried by each sample
        length = float(ds.sum())
        l0 = self.l0
        phi, clear = self.potential(q)
        xmin, ymin, xmax, ymax = w.bounds
        wall = np.minimum(np.minimum(q[:, 0] - xmin, xmax - q[:, 0]), np.minimum(q[:, 1] - ymin, ymax - q[:, 1]))
        T = float(phi @ ds) / l0
        R = float(np.sqrt((ddq**2).sum(axis=1) @ basis.weights)) / l0
        L = 0.5 * length / l0
        A = 0.0
        if self.alpha is not None and length > 0:
            alpha = max(self.alpha, rr)
            A = float((((alpha - clear) / alpha) ** 2) @ ds) / length
        need = rr * (1 + BARRIER_MARGIN)
        short = np.maximum(need - np.minimum(clear, wall + rr * BARRIER_MARGIN), 0.0) / rr
        barrier = BARRIER_WEIGHT * float((short**2) @ ds) / l0
        total = g1 * T + g2 * R + g3 * L + g4 * A
        return Terms(T, R, L, A, total, barrier, length, float(min(clear.min(), wall.min()) - rr))


def potential_field(world: World, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """The obstacle potential T's integrand on a grid (ny, nx), for heat maps."""
    gx, gy = np.meshgrid(xs, ys)
    pts = np.column_stack((gx.ravel(), gy.ravel()))
    cost = CostFunction(world, np.zeros(2), np.ones(2), (1, 0, 0, 0))
    phi, _ = cost.potential(pts)
    return phi.reshape(gy.shape)
