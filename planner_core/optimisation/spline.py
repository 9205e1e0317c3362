"""The curve: an interpolating cubic spline (not-a-knot ends) through start, via points and goal.

For fixed knots the spline is linear in the points it interpolates, so its samples and derivatives are
fixed matrices times the via points: ``SplineBasis`` computes those matrices once per knot count, and every
cost evaluation of the optimiser is then three small matrix products instead of a spline fit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline


def chord_knots(points: np.ndarray) -> np.ndarray:
    """Spline parameters in [0, 1] proportional to the cumulative chord length (uniform for equal spacing)."""
    d = np.hypot(*np.diff(points, axis=0).T)
    total = d.sum()
    if not np.isfinite(total) or total <= 0 or np.any(d <= total * 1e-9):
        return np.linspace(0.0, 1.0, len(points))
    t = np.concatenate([[0.0], np.cumsum(d)]) / total
    t[-1] = 1.0
    return t


@dataclass(frozen=True)
class SplineBasis:
    """Sample positions of a spline with knots ``knots`` and the matrices that map knot values to samples."""

    knots: np.ndarray  # (n+2,)
    t: np.ndarray  # (S,) sample parameters
    weights: np.ndarray  # (S,) trapezoid weights in t
    b0: np.ndarray  # (S, n+2) value
    b1: np.ndarray  # first derivative
    b2: np.ndarray  # second derivative

    @classmethod
    def create(cls, knots: np.ndarray, samples_per_piece: np.ndarray | int = 12) -> SplineBasis:
        """Basis for ``knots`` with ``samples_per_piece`` samples on each piece (an int or one per piece)."""
        knots = np.asarray(knots, dtype=float)
        m = len(knots)
        per = np.broadcast_to(np.asarray(samples_per_piece, dtype=np.int64), (m - 1,))
        piece = np.repeat(np.arange(m - 1), per)
        first = np.cumsum(per) - per
        frac = (np.arange(len(piece)) - first[piece]) / per[piece]
        t = np.append(knots[piece] + frac * np.diff(knots)[piece], knots[-1])
        w = np.zeros_like(t)
        dt = np.diff(t)
        w[:-1] += dt / 2
        w[1:] += dt / 2
        bc = "not-a-knot" if m >= 4 else "natural"
        spline = CubicSpline(knots, np.eye(m), bc_type=bc) if m > 2 else None
        if spline is None:  # two points: the straight segment
            b0 = np.column_stack((1 - t, t))
            b1 = np.column_stack((-np.ones_like(t), np.ones_like(t)))
            b2 = np.zeros_like(b0)
        else:
            b0, b1, b2 = spline(t), spline(t, 1), spline(t, 2)
        c = np.ascontiguousarray  # one memory layout: the compiled cost kernel is specialised on it
        return cls(knots, c(t), c(w), c(b0, dtype=float), c(b1, dtype=float), c(b2, dtype=float))


def samples_per_piece(points: np.ndarray, spacing: float, total_cap: int = 4000) -> np.ndarray:
    """Samples on each piece of the polyline through ``points`` so that they are about ``spacing`` apart."""
    lengths = np.hypot(*np.diff(points, axis=0).T)
    per = np.maximum(4, np.ceil(lengths / spacing)).astype(np.int64)
    if per.sum() > total_cap:
        per = np.maximum(4, np.ceil(per * total_cap / per.sum())).astype(np.int64)
    return per


def dense_polyline(points: np.ndarray, knots: np.ndarray, spacing: float, max_points: int = 20000) -> np.ndarray:
    """The spline through ``points`` at ``knots`` sampled about every ``spacing`` of arc length (ends exact)."""
    points = np.asarray(points, dtype=float)
    if len(points) < 3:
        length = float(np.hypot(*(points[-1] - points[0])))
        n = int(np.clip(np.ceil(length / spacing), 1, max_points))
        s = np.linspace(0.0, 1.0, n + 1)[:, None]
        return points[0] + s * (points[-1] - points[0])
    bc = "not-a-knot" if len(points) >= 4 else "natural"
    spline = CubicSpline(knots, points, bc_type=bc)
    t_fine = np.linspace(0.0, 1.0, 64 * len(points))
    fine = spline(t_fine)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(fine, axis=0).T))])
    n = int(np.clip(np.ceil(arc[-1] / spacing), len(points), max_points))
    t = np.interp(np.linspace(0.0, arc[-1], n + 1), arc, t_fine)
    out = spline(t)
    out[0], out[-1] = points[0], points[-1]
    return out


def reseed_equal_arc(curve: np.ndarray, n_via: int) -> np.ndarray:
    """``n_via`` points cutting a sampled curve into ``n_via + 1`` pieces of equal arc length."""
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(curve, axis=0).T))])
    targets = np.linspace(0.0, arc[-1], n_via + 2)[1:-1]
    return np.column_stack((np.interp(targets, arc, curve[:, 0]), np.interp(targets, arc, curve[:, 1])))
