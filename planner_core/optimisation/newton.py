"""The Hessian of F + barrier and a damped Newton (Levenberg-Marquardt) optimiser on it.

Why: L-BFGS-B converges linearly on this ill-conditioned objective (the barrier's weight 1e4, the potential's
steep sigmoids) and stops at its iteration cap before F has settled. The Hessian is cheap to have exactly:
the samples' position q, velocity dq and acceleration dd are linear in the knot values y (Hermite pieces of
y_p, sl_p, y_{p+1}, sl_{p+1}, with the knot slopes sl = slopes @ y), so

    H = sum_s J_s^T H_s J_s + (R's rank one part) + (A's rank two part from its division by the length),

with H_s the Hessian of sample s's integrand ``w |dq| h(q)`` (h: potential, length, barrier and safety per
unit arc length) in (q, dq) and R's constant ``sum w dd^2`` part. It is the exact second derivative of the
piecewise smooth objective (kinks: the nearest circle changing, the barrier and ``max(alpha - q, 0)``
switching on; there it is the one-sided one). It is indefinite where the barrier or the potential bends
the wrong way; the optimiser damps it (H + lambda I, lambda raised until Cholesky succeeds and the step
lowers F as the model promised).

``hessian_numpy`` is the reference (dense rows ``b0, b1, b2``) that ``kernels_newton.cost_hessian`` (the
local form, compiled) is tested against; ``newton_numpy`` is the optimiser with the kernels off, the same
algorithm as the compiled ``kernels_newton.spline_newton``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.linalg import solve_triangular

from planner_core.optimisation.cost import BARRIER_MARGIN, BARRIER_WEIGHT, BETA, STEEPNESS, CostFunction
from planner_core.optimisation.spline import SplineBasis

RESCUE_ITER = 10  # iterations of the gradient optimiser before a second run (see optimizer._newton)
STUCK_BARRIER = 0.1  # a run that ends with the barrier above this fraction of F is held by it: run again
LAMBDA_CAP = 1e20  # lambda above this times H's start scale: no positive definite H + lambda I (NaN): give up
MAX_ITER = 40  # accepted Newton steps per knot iteration (it converges in 5-20 where L-BFGS-B needs 60+)
MAX_REJECTS = 10  # rejected steps in a row before giving up (lambda has grown by 2^55: no descent left)
FTOL = 1e-6  # relative F reduction of an accepted step below which it stops (L-BFGS-B's ftol as factr)
GTOL = 1e-6  # largest gradient component (normalised variables) below which it stops
XTOL = 1e-4  # accepted step below this fraction of the robot radius (every via point): stop
MAX_STEP = 1.0  # largest move of a via point coordinate per step, in sigma (a quarter of the via points' spacing,
# at least the robot radius): a full Newton step can jump a via point across an obstacle into a poor local minimum
LAMBDA_DOWN = 0.1  # the most lambda falls after a step (Nielsen: max(this, 1 - (2 rho - 1)^3), his floor 1/3)
CHOL_UP = 2.0  # lambda's factor when H + lambda I is not positive definite (no evaluation spent)
LAMBDA0 = 1e-3  # initial damping relative to the largest diagonal entry of H (Nielsen's tau)


def hessian_numpy(cost: CostFunction, basis: SplineBasis, y: np.ndarray) -> np.ndarray:
    """The Hessian (2m, 2m) of F + barrier with respect to the knot values ``y`` (m, 2), index ``2 j + k``."""
    g1, g2, g3, g4 = (float(g) for g in cost.weights)
    w = cost.world
    rr = w.robot_radius
    l0 = cost.l0
    m = len(y)
    wt = basis.weights
    b0, b1, b2 = basis.b0, basis.b1, basis.b2
    q = b0 @ y
    dq = b1 @ y
    dd = b2 @ y
    s_count = len(q)
    sp = np.hypot(dq[:, 0], dq[:, 1])
    u = np.divide(dq, sp[:, None], out=np.zeros_like(dq), where=sp[:, None] > 0)
    ds = sp * wt
    length = float(ds.sum())
    eye = np.eye(2)

    phi, grad_phi, hess_phi, clear, un, curv = _circles(cost, q)
    xmin, ymin, xmax, ymax = w.bounds
    sides = np.column_stack((q[:, 0] - xmin, xmax - q[:, 0], q[:, 1] - ymin, ymax - q[:, 1]))
    side = sides.argmin(axis=1)
    wall = sides[np.arange(s_count), side]

    # h(q) per unit arc length, its gradient and Hessian: potential, length, barrier, safety.
    h = (g1 / l0) * phi + 0.5 * g3 / l0
    gh = (g1 / l0) * grad_phi
    hh = (g1 / l0) * hess_phi
    need = rr * (1 + BARRIER_MARGIN)
    wall_shifted = wall + rr * BARRIER_MARGIN
    by_wall = wall_shifted < clear
    short = np.maximum(need - np.where(by_wall, wall_shifted, clear), 0.0) / rr
    wall_dir = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])[side]
    g_short = -np.where(by_wall[:, None], wall_dir, un) / rr
    h_short = -np.where(by_wall[:, None, None], 0.0, curv) / rr
    on = short > 0
    cb = BARRIER_WEIGHT / l0
    h = h + cb * short**2
    gh = gh + cb * (2.0 * short)[:, None] * g_short
    hh = hh + cb * on[:, None, None] * (2.0 * g_short[:, :, None] * g_short[:, None, :]
                                        + (2.0 * short)[:, None, None] * h_short)
    a_term = 0.0
    use_a = cost.alpha is not None and length > 0 and g4 != 0.0
    if use_a:
        alpha = max(cost.alpha, rr)
        below = alpha - clear
        act = np.ones(s_count, bool) if cost.safety == "paper" else below > 0
        below = np.where(act, below, 0.0)
        a_s = (below / alpha) ** 2
        a_term = float(a_s @ ds) / length
        ca = g4 / length
        h = h + ca * (a_s - a_term)
        ga = (-2.0 * below / alpha**2)[:, None] * un
        gh = gh + ca * ga
        hh = hh + ca * act[:, None, None] * ((2.0 / alpha**2) * un[:, :, None] * un[:, None, :]
                                             - (2.0 * below / alpha**2)[:, None, None] * curv)

    # Per-sample Hessian of w |v| h(q) in (q, v).
    hqq = (ds)[:, None, None] * hh
    hqv = wt[:, None, None] * gh[:, :, None] * u[:, None, :]  # d2 / dq_k dv_l
    inv_sp = np.divide(1.0, sp, out=np.zeros_like(sp), where=sp > 0)
    hvv = (wt * h * inv_sp)[:, None, None] * (eye - u[:, :, None] * u[:, None, :])
    hess = np.empty((m, 2, m, 2))  # sum_s J_s^T H_s J_s, one coordinate pair at a time (matrix products)
    for k in range(2):
        for li in range(2):
            hess[:, k, :, li] = (b0.T @ (hqq[:, k, li, None] * b0 + hqv[:, k, li, None] * b1)
                                 + b1.T @ (hqv[:, li, k, None] * b0 + hvv[:, k, li, None] * b1))
    hess = hess.reshape(2 * m, 2 * m)

    # R = sqrt(S) / l0: S's constant Hessian and the rank one part.
    s2 = float((dd**2).sum(axis=1) @ wt)
    if s2 > 0 and g2:
        m_dd = b2.T @ (wt[:, None] * b2)
        grad_s = (2.0 * (b2.T @ (wt[:, None] * dd))).ravel()
        hess += (g2 / (l0 * np.sqrt(s2))) * np.kron(m_dd, eye)
        hess -= (g2 / (4.0 * l0 * s2**1.5)) * np.outer(grad_s, grad_s)
    if use_a:  # A = N / length: - (grad A grad len^T + grad len grad A^T) / length
        grad_len = (b1.T @ (wt[:, None] * u)).ravel()
        grad_n = (b0.T @ (ds[:, None] * ga) + b1.T @ ((wt * a_s)[:, None] * u)).ravel()
        grad_a = (grad_n - a_term * grad_len) / length
        hess -= (g4 / length) * (np.outer(grad_a, grad_len) + np.outer(grad_len, grad_a))
    return hess


def _circles(cost: CostFunction, q: np.ndarray) -> tuple[np.ndarray, ...]:
    """At the samples q (S, 2): the potential, its gradient and Hessian (all candidate circles, as the
    gradient's reference), the clearance (nearest circle, capped at the grid's margin), its gradient and
    Hessian (zero beyond the cap)."""
    s_count = len(q)
    eye = np.eye(2)
    if cost.world.n_circles == 0:
        zero = np.zeros((s_count, 2))
        return np.zeros(s_count), zero, np.zeros((s_count, 2, 2)), np.full(s_count, np.inf), zero, \
            np.zeros((s_count, 2, 2))
    grid, inv_inflated = cost._lookup
    cand = grid.candidates(q)
    dx = q[:, 0, None] - grid.cx[cand]
    dy = q[:, 1, None] - grid.cy[cand]
    dist = np.sqrt(dx * dx + dy * dy)
    inv = inv_inflated[cand]
    k2 = 2.0 * STEEPNESS
    sig = 1.0 / (1.0 + np.exp(np.minimum(k2 * (dist * inv - 1.0), 700.0)))
    phi = (2.0 * BETA) * sig.sum(axis=1)
    safe = np.where(dist > 0, dist, 1.0)
    ux, uy = np.where(dist > 0, dx / safe, 0.0), np.where(dist > 0, dy / safe, 0.0)
    d1 = -(2.0 * BETA) * sig * (1.0 - sig) * k2 * inv  # d phi_j / d dist
    d2 = (2.0 * BETA) * sig * (1.0 - sig) * (1.0 - 2.0 * sig) * (k2 * inv) ** 2
    grad_phi = np.stack(((d1 * ux).sum(1), (d1 * uy).sum(1)), axis=1)
    c = np.where(dist > 0, d1 / safe, 0.0)  # with the distance's curvature (I - u u^T) / d
    hxx = (d2 * ux * ux + c * (1 - ux * ux)).sum(1)
    hxy = (d2 * ux * uy - c * ux * uy).sum(1)
    hyy = (d2 * uy * uy + c * (1 - uy * uy)).sum(1)
    hess_phi = np.stack((np.stack((hxx, hxy), 1), np.stack((hxy, hyy), 1)), 1)
    clear_j = dist - grid.r[cand]
    rows = np.arange(s_count)
    nearest = clear_j.argmin(axis=1)
    clear = np.minimum(clear_j[rows, nearest], grid.margin)
    live = clear_j[rows, nearest] < grid.margin
    un = np.stack((ux[rows, nearest], uy[rows, nearest]), 1) * live[:, None]
    dn = dist[rows, nearest]
    curv = np.where((dn > 0) & live, 1.0 / np.where(dn > 0, dn, 1.0), 0.0)[:, None, None] * (
        eye - un[:, :, None] * un[:, None, :])
    return phi, grad_phi, hess_phi, clear, un, curv


def newton_numpy(fun: Callable[[np.ndarray, bool], tuple[float, np.ndarray | None]],
                 hess: Callable[[np.ndarray], np.ndarray], x0: np.ndarray, *, maxiter: int = MAX_ITER,
                 ftol: float = FTOL, gtol: float = GTOL, xtol: float = 0.0, max_step: float = np.inf,
                 max_rejects: int = MAX_REJECTS) -> tuple[np.ndarray, float, int, int]:
    """Levenberg-Marquardt from ``x0``: ``fun(x, gradient)`` gives F (and its gradient), ``hess(x)`` its
    Hessian. Returns (x, F, evaluations of ``fun``, accepted steps). The reference of the compiled
    ``kernels_newton.spline_newton``, step for step."""
    x = np.array(x0, dtype=float)
    f, g = fun(x, True)
    evals = 1
    h = hess(x)
    scale = max(float(np.max(np.abs(np.diag(h)))), 1e-300)
    state = {"lam": LAMBDA0 * scale, "nu": 2.0, "rejects": 0}
    it = 0
    n = len(x)

    def reject() -> bool:
        state["rejects"] += 1
        if state["rejects"] >= max_rejects:
            return True
        state["lam"] *= state["nu"]
        state["nu"] *= 2.0
        return False

    while it < maxiter and float(np.max(np.abs(g))) > gtol:
        lam = state["lam"]
        try:
            chol = np.linalg.cholesky(h + lam * np.eye(n))
        except np.linalg.LinAlgError:  # indefinite: more damping (not counted as a rejected step)
            state["lam"] = lam * CHOL_UP
            if not state["lam"] <= LAMBDA_CAP * scale:
                break
            continue
        p = -_chol_solve(chol, g)
        p_max = float(np.max(np.abs(p)))
        if p_max > max_step:  # no via point moves further than max_step in one step
            p *= max_step / p_max
        pred = -(float(g @ p) + 0.5 * float(p @ h @ p))
        xt = x + p
        ft, gt = fun(xt, True)
        evals += 1
        rho = (f - ft) / pred if pred > 0 else -1.0
        if np.isfinite(ft) and rho > 0:
            it += 1
            state["rejects"] = 0
            drop = f - ft
            x, f_old, f, g = xt, f, ft, gt
            state["lam"] = lam * max(LAMBDA_DOWN, 1.0 - (2.0 * rho - 1.0) ** 3)
            state["nu"] = 2.0
            if drop <= ftol * max(abs(f), abs(f_old), 1.0) or float(np.max(np.abs(p))) <= xtol:
                break
            if it < maxiter:
                h = hess(x)
        elif reject():
            break
    return x, float(f), evals, it


def _chol_solve(chol: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(L L^T)^-1 b by two triangular solves."""
    return solve_triangular(chol, solve_triangular(chol, b, lower=True), lower=True, trans="T")
