"""The path cost F = g1*T + g2*R + g3*L + g4*A (paper eq. 4), made independent of units and sampling.

Every term is an integral over the curve divided by the start-goal distance ``L0`` (or a squared length),
so a scene scaled by any factor has the same costs, and the sample count only sets the accuracy:
- T, obstacle potential: integral of ``sum_j beta * (1 + tanh(k * (r_j + rr - |q - c_j|) / (r_j + rr)))``
  over arc length; the steepness is relative to the inflated circle, so it is the same at every scale.
- R, smoothness: ``sqrt(integral |q''(t)|^2 dt) / L0`` with t in [0, 1].
- L, length: ``0.5 * arc length / L0``.
- A, safety distance: mean over arc length of ``((alpha - q(t)) / alpha)^2`` with ``q`` the clearance
  (paper eq. 3). With ``safety="at-least"`` (the default) only clearance *below* alpha counts: the paper's
  two-sided form (``safety="paper"``) also pulls paths in open space towards obstacles, which a desired
  safety distance should not do. alpha is never taken below the robot radius, so A cannot pull the path
  into a collision.
The optimiser also adds a barrier for samples closer than the robot radius (not part of F: infeasible
paths are failures, not trade-offs).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from planner_core import kernels
from planner_core.optimisation.spline import SplineBasis
from planner_core.world.obstacles import World
from planner_core.world.spatial import NeighborGrid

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
    safety: str = "at-least"  # or "paper": the two-sided (alpha - q)^2 of eq. 3

    @cached_property
    def l0(self) -> float:
        """The start-goal distance (at least the robot radius) every term is divided by: once per cost function
        (each new basis's kernel arguments take it)."""
        return max(float(np.hypot(*(self.goal - self.start))), self.world.robot_radius)

    @property
    def margin(self) -> float:
        """How far beyond its boundary a circle must be seen exactly: the safety distance's reach."""
        rr = self.world.robot_radius
        return max(4 * rr, 0.0 if self.alpha is None else 2.0 * max(self.alpha, rr))

    def potential(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Obstacle potential and clearance at points (M, 2).

        The clearance is exact up to ``margin``; beyond, that bound is returned (nothing closer exists).
        """
        phi, clear, _, _ = self._potential(points, gradient=False)
        return phi, clear

    def _potential(self, points: np.ndarray, gradient: bool) -> tuple[np.ndarray, ...]:
        """Potential, clearance and (with ``gradient``) their gradients with respect to the points."""
        w = self.world
        m = len(points)
        if w.n_circles == 0:
            zero = np.zeros((m, 2))
            return np.zeros(m), np.full(m, np.inf), zero, zero
        grid, inv_inflated = self._lookup
        cand = grid.candidates(points)
        dx = points[:, 0, None] - grid.cx[cand]
        dy = points[:, 1, None] - grid.cy[cand]
        dist = np.sqrt(dx * dx + dy * dy)
        inv = inv_inflated[cand]
        # beta * (1 + tanh(k * (1 - d / (r + rr)))) with one exp: 2 * beta / (1 + exp(2k (d / (r + rr) - 1)))
        sig = 1.0 / (1.0 + np.exp(np.minimum(2.0 * STEEPNESS * (dist * inv - 1.0), 700.0)))
        phi = (2.0 * BETA) * sig.sum(axis=1)
        clear_j = dist - grid.r[cand]
        nearest = clear_j.argmin(axis=1)
        rows = np.arange(m)
        cap = grid.margin
        clear = np.minimum(clear_j[rows, nearest], cap)
        if not gradient:
            return phi, clear, None, None
        ux = np.divide(dx, dist, out=np.zeros_like(dx), where=dist > 0)
        uy = np.divide(dy, dist, out=np.zeros_like(dy), where=dist > 0)
        dphi_dd = -(2.0 * BETA) * sig * (1.0 - sig) * (2.0 * STEEPNESS) * inv
        grad_phi = np.column_stack(((dphi_dd * ux).sum(axis=1), (dphi_dd * uy).sum(axis=1)))
        grad_clear = np.column_stack((ux[rows, nearest], uy[rows, nearest]))
        grad_clear[clear_j[rows, nearest] >= cap] = 0.0
        return phi, clear, grad_phi, grad_clear

    @cached_property
    def _lookup(self) -> tuple[NeighborGrid, np.ndarray]:
        return _world_side(self.world, self.margin)[:2]

    @cached_property
    def _kernel_args(self) -> tuple:
        """The world's side of the compiled kernel's arguments, laid out once (contiguous, fixed dtypes)."""
        return _world_side(self.world, self.margin)[2]

    def terms(self, basis: SplineBasis, knot_values: np.ndarray) -> Terms:
        """F's terms for the spline through ``knot_values`` (start, via points, goal) at ``basis``'s knots."""
        return self._evaluate(basis, knot_values, gradient=False)[0]

    def value_and_gradient(self, basis: SplineBasis, knot_values: np.ndarray) -> tuple[Terms, np.ndarray]:
        """F's terms and the gradient of F + barrier with respect to every knot value (analytic)."""
        terms, grad = self._evaluate(basis, knot_values, gradient=True)
        return terms, grad

    def objective(self, basis: SplineBasis, knot_values: np.ndarray,
                  gradient: bool) -> tuple[float, np.ndarray | None]:
        """F + barrier (what the optimiser minimises) and, with ``gradient``, its gradient: the optimiser's
        inner call, without building ``Terms``."""
        if kernels.active() is not None and self.world.n_circles:
            out, grad = self._run_kernel(basis, knot_values, gradient)
            return float(out[kernels.TOTAL_] + out[kernels.BARRIER_]), grad
        terms, grad = self._evaluate_numpy(basis, knot_values, gradient)
        return terms.total + terms.barrier, grad

    def kernel_arguments(self, basis: SplineBasis) -> tuple[tuple, tuple]:
        """The compiled cost kernel's arguments before and after the knot values (``kernels_jit.cost_kernel``),
        laid out once per basis: the optimiser calls it hundreds of times per basis (and kept on the basis for
        this cost function: its iteration's terms and the next class's first iteration take them again)."""
        kept = basis.__dict__.get("_kernel_arguments")
        if kept is not None and kept[0] is self:
            return kept[1]
        f = kernels.arg
        g1, g2, g3, g4 = (float(g) for g in self.weights)
        alpha = np.nan if self.alpha is None else float(self.alpha)
        head = (f(basis.piece, np.int64), f(basis.coef), f(basis.slopes), basis.band, f(basis.weights))
        tail = (*self._kernel_args, float(self.world.robot_radius), float(self.l0), g1, g2, g3, g4, alpha,
                self.safety == "paper", STEEPNESS, BETA, BARRIER_WEIGHT, BARRIER_MARGIN)
        basis.__dict__["_kernel_arguments"] = (self, (head, tail))
        return basis.__dict__["_kernel_arguments"][1]

    def bound_objective(self, basis: SplineBasis) -> Callable[[np.ndarray, bool], tuple[float, np.ndarray | None]]:
        """``objective`` for one basis with every argument but the knot values laid out once (the argument
        handling would cost a fifth of a kernel call)."""
        if kernels.active() is None or not self.world.n_circles:
            return lambda y, gradient: self.objective(basis, y, gradient)
        head, tail = self.kernel_arguments(basis)
        kernel = kernels.active().cost_kernel
        f = kernels.arg
        total, barrier = kernels.TOTAL_, kernels.BARRIER_

        def run(y: np.ndarray, gradient: bool) -> tuple[float, np.ndarray | None]:
            y = f(y)
            out = np.empty(8)
            grad = np.empty_like(y)
            kernel(*head, y, *tail, gradient, out, grad)
            return float(out[total] + out[barrier]), (grad if gradient else None)

        return run

    def _evaluate(self, basis: SplineBasis, knot_values: np.ndarray, gradient: bool) -> tuple[Terms, np.ndarray | None]:
        """The compiled kernel where the process turned it on and the world has circles, else numpy."""
        if kernels.active() is not None and self.world.n_circles:
            return self._evaluate_kernel(basis, knot_values, gradient)
        return self._evaluate_numpy(basis, knot_values, gradient)

    def _evaluate_kernel(self, basis: SplineBasis, knot_values: np.ndarray,
                         gradient: bool) -> tuple[Terms, np.ndarray | None]:
        """``_evaluate_numpy`` in one compiled pass (planner_core.kernels)."""
        out, grad = self._run_kernel(basis, knot_values, gradient)
        return Terms(*out.tolist()), grad  # Python floats, as float() of each

    def _run_kernel(self, basis: SplineBasis, knot_values: np.ndarray,
                    gradient: bool) -> tuple[np.ndarray, np.ndarray | None]:
        y = kernels.arg(knot_values)
        out = np.empty(8)
        grad = np.empty_like(y)
        jit = kernels.active() or _need_kernels()
        head, tail = self.kernel_arguments(basis)
        jit.cost_kernel(*head, y, *tail, gradient, out, grad)
        return out, (grad if gradient else None)

    def _evaluate_numpy(self, basis: SplineBasis, knot_values: np.ndarray,
                        gradient: bool) -> tuple[Terms, np.ndarray | None]:
        """The reference evaluation in numpy (the kernel is tested against it)."""
        g1, g2, g3, g4 = self.weights
        w = self.world
        rr = w.robot_radius
        l0 = self.l0
        q = basis.b0 @ knot_values
        dq = basis.b1 @ knot_values
        ddq = basis.b2 @ knot_values
        speed = np.hypot(dq[:, 0], dq[:, 1])
        ds = speed * basis.weights  # arc length carried by each sample
        length = float(ds.sum())
        phi, clear, grad_phi, grad_clear = self._potential(q, gradient)
        xmin, ymin, xmax, ymax = w.bounds
        sides = np.column_stack((q[:, 0] - xmin, xmax - q[:, 0], q[:, 1] - ymin, ymax - q[:, 1]))
        side = sides.argmin(axis=1)
        wall = sides[np.arange(len(q)), side]
        T = float(phi @ ds) / l0
        s2 = float((ddq**2).sum(axis=1) @ basis.weights)
        R = np.sqrt(s2) / l0
        L = 0.5 * length / l0
        A = 0.0
        alpha = None
        if self.alpha is not None and length > 0:
            alpha = max(self.alpha, rr)
            below = alpha - clear if self.safety == "paper" else np.maximum(alpha - clear, 0.0)
            a_s = (below / alpha) ** 2
            A = float(a_s @ ds) / length
        need = rr * (1 + BARRIER_MARGIN)
        wall_shifted = wall + rr * BARRIER_MARGIN
        by_wall = wall_shifted < clear
        closest = np.where(by_wall, wall_shifted, clear)
        short = np.maximum(need - closest, 0.0) / rr
        barrier = BARRIER_WEIGHT * float((short**2) @ ds) / l0
        total = g1 * T + g2 * R + g3 * L + g4 * A
        terms = Terms(T, R, L, A, total, barrier, length, float(min(clear.min(), wall.min()) - rr))
        if not gradient:
            return terms, None
        wt = basis.weights
        unit = np.divide(dq, speed[:, None], out=np.zeros_like(dq), where=speed[:, None] > 0)
        g_q = (g1 / l0) * ds[:, None] * grad_phi
        g_dq = ((g1 / l0) * phi * wt + (0.5 * g3 / l0) * wt)[:, None] * unit
        g_ddq = (g2 / (np.sqrt(s2) * l0)) * wt[:, None] * ddq if s2 > 0 else np.zeros_like(ddq)
        if alpha is not None and g4:
            g_q += (g4 / length) * (ds * (-2.0 * below / alpha**2))[:, None] * grad_clear
            g_dq += (g4 / length) * (wt * (a_s - A))[:, None] * unit
        if barrier > 0:
            wall_dir = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])[side]
            grad_closest = np.where(by_wall[:, None], wall_dir, grad_clear)
            g_q += (BARRIER_WEIGHT / l0) * (ds * 2.0 * short * (-1.0 / rr))[:, None] * grad_closest
            g_dq += (BARRIER_WEIGHT / l0) * (wt * short**2)[:, None] * unit
        grad = basis.b0.T @ g_q + basis.b1.T @ g_dq + basis.b2.T @ g_ddq
        return terms, grad


def _world_side(world: World, margin: float) -> tuple[NeighborGrid, np.ndarray, tuple]:
    """The candidate grid for ``margin``, its circles' inverse inflated radii and the kernel's arguments made of
    them, once per world snapshot and margin (every plan of a warm world makes a new ``CostFunction``). Kept in
    the world's own ``__dict__`` beside its grids, which ``World.edited`` does not hand on: a changed world is a
    new snapshot and lays them out anew."""
    cache = world.__dict__.setdefault("_cost_side", {})
    got = cache.get(margin)
    if got is None:
        grid = world.neighbor_grid(margin)
        inv_inflated = 1.0 / (grid.r + world.robot_radius)
        f = kernels.arg
        args = (f(grid.origin), float(grid.cell), int(grid.shape[0]), int(grid.shape[1]), f(grid.table, np.int64),
                f(grid.cx), f(grid.cy), f(grid.r), f(inv_inflated), float(grid.margin), f(world.bounds))
        got = cache[margin] = (grid, inv_inflated, args)
    return got


def _need_kernels():  # noqa: ANN202 - the kernels' module
    """The compiled kernels, turned on for a direct call of ``_evaluate_kernel`` (tests compare both paths)."""
    if not kernels.enable():
        raise RuntimeError("the compiled kernels are not available (numba missing or SPLINENAV_KERNELS=0)")
    return kernels.active()


def potential_field(world: World, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """The obstacle potential T's integrand on a grid (ny, nx), for heat maps."""
    gx, gy = np.meshgrid(xs, ys)
    pts = np.column_stack((gx.ravel(), gy.ravel()))
    cost = CostFunction(world, np.zeros(2), np.ones(2), (1, 0, 0, 0))
    phi, _ = cost.potential(pts)
    return phi.reshape(gy.shape)
