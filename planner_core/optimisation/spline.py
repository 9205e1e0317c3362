"""The curve: an interpolating cubic spline (not-a-knot ends) through start, via points and goal.

For fixed knots the spline is linear in the points it interpolates, so its samples and derivatives are
fixed matrices times the via points: ``SplineBasis`` computes those matrices once per knot count, and every
cost evaluation of the optimiser is then three small matrix products instead of a spline fit.

The spline is written in closed form (``slope_matrix``: the knot slopes as a linear map of the knot values,
then cubic Hermite pieces), the same curve as ``scipy.interpolate.CubicSpline`` with the same end conditions
(a test compares them to rounding) without building a spline object per basis or per polyline.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from planner_core import kernels


def chord_knots(points: np.ndarray) -> np.ndarray:
    """Spline parameters in [0, 1] proportional to the cumulative chord length (uniform for equal spacing)."""
    jit = _compiled()
    if jit is not None and len(points) >= 2:
        return jit.chord_knots(kernels.arg(points))
    d = np.hypot(*np.diff(points, axis=0).T)
    total = d.sum()
    if not np.isfinite(total) or total <= 0 or np.any(d <= total * 1e-9):
        return np.linspace(0.0, 1.0, len(points))
    t = np.concatenate([[0.0], np.cumsum(d)]) / total
    t[-1] = 1.0
    return t


def slope_matrix(knots: np.ndarray) -> np.ndarray:
    """(m, m) matrix ``D`` with ``D @ y`` the first derivatives at the knots of the interpolating cubic spline
    through values ``y`` (m, ...): not-a-knot ends for m >= 4, natural (zero second derivative) for m = 3,
    the straight segment for m = 2: ``CubicSpline``'s tridiagonal system for the slopes, solved for all values.
    The system is built in compiled code where the kernels are on (the same numbers, ``kernels_plan``).
    """
    x = np.asarray(knots, dtype=float)
    m = len(x)
    if m == 2:
        h = x[1] - x[0]
        return np.array([[-1.0, 1.0], [-1.0, 1.0]]) / h
    jit = _compiled()
    a, b = jit.slope_system(kernels.arg(x), 2.0) if jit is not None else _slope_system(x)
    return _solve_system(a, b)


def _solve_system(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The slopes' map from its system: the dense solve below ``BANDED_FROM`` knots, the banded one from there."""
    return _solve(a, b) if len(a) < BANDED_FROM else _solve_banded(a, b)


BANDED_FROM = 128
"""Knots from which the slopes' map is solved as the tridiagonal system it is and cut to its band: a long
route's dense via points (hundreds of knots) would cost LAPACK's dense O(m^3) solve per basis and O(m^2) slope
products per cost evaluation. Below, the dense solve (the same bits as before)."""
BAND_CUT = 2.0**-60
"""The map's entries fall off geometrically away from the diagonal; those below this fraction of their row's
largest are set to zero, below the rounding of the row's products with the knot values (each term of which is
at most the row's largest entry times a knot value)."""


def _solve_banded(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ D = b`` for the tridiagonal ``a`` (O(m^2) for the dense right-hand side), then cut to the band."""
    from scipy.linalg import solve_banded

    ab = np.zeros((3, len(a)))
    ab[0, 1:] = np.diagonal(a, 1)
    ab[1] = np.diagonal(a)
    ab[2, :-1] = np.diagonal(a, -1)
    try:
        d = solve_banded((1, 1), ab, b, check_finite=False)
    except np.linalg.LinAlgError:
        d = None
    if d is None or not np.isfinite(d).all():  # singular (coincident knots): numpy's own error, as the dense solve
        return np.linalg.solve(a, b)
    big = np.abs(d).max(axis=1, keepdims=True)
    d[np.abs(d) < big * BAND_CUT] = 0.0
    return d


def _slope_system(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The slopes' system ``a @ D = b`` for m >= 3 knots (the reference of ``kernels_plan.slope_system``)."""
    m = len(x)
    h = np.diff(x)
    # slope of piece i as a row over the values: (y[i+1] - y[i]) / h[i]
    sl = np.zeros((m - 1, m))
    ar = np.arange(m - 1)
    sl[ar, ar] = -1.0 / h
    sl[ar, ar + 1] = 1.0 / h
    a = np.zeros((m, m))
    b = np.zeros((m, m))
    i = np.arange(1, m - 1)
    a[i, i - 1] = h[1:]
    a[i, i] = 2.0 * (h[:-1] + h[1:])
    a[i, i + 1] = h[:-1]
    b[i] = 3.0 * (h[1:, None] * sl[:-1] + h[:-1, None] * sl[1:])
    if m >= 4:  # not-a-knot: the third derivative is continuous at the second and the second-last knot
        d = x[2] - x[0]
        a[0, 0], a[0, 1] = h[1], d
        b[0] = ((h[0] + 2 * d) * h[1] * sl[0] + h[0] ** 2 * sl[1]) / d
        d = x[-1] - x[-3]
        a[-1, -1], a[-1, -2] = h[-2], d
        b[-1] = (h[-1] ** 2 * sl[-2] + (2 * d + h[-1]) * h[-2] * sl[-1]) / d
    else:  # natural ends
        a[0, 0], a[0, 1] = 2 * h[0], h[0]
        b[0] = 3.0 * h[0] * sl[0]
        a[-1, -1], a[-1, -2] = 2 * h[-1], h[-1]
        b[-1] = 3.0 * h[-1] * sl[-1]
    return a, b


def _find_solve():  # noqa: ANN202 - numpy's inner solve or np.linalg.solve
    """``np.linalg.solve``'s own LAPACK call without its argument checks (a third of its time on these sizes);
    ``np.linalg.solve`` itself where numpy's internals differ."""
    try:
        from numpy.linalg import _umath_linalg

        inner = _umath_linalg.solve
    except (ImportError, AttributeError):  # pragma: no cover - another numpy layout
        return np.linalg.solve

    def solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        out = inner(a, b, signature="dd->d")
        return out if np.isfinite(out).all() else np.linalg.solve(a, b)  # singular: numpy's own error

    return solve


_solve = _find_solve()
_jit_spline: list = []


def _compiled():  # noqa: ANN202 - kernels_plan or None
    """``kernels_plan`` when the process turned the kernels on (loaded on first use), else None."""
    if kernels.active() is None:
        return None
    if not _jit_spline:
        from planner_core import kernels_plan

        _jit_spline.append(kernels_plan)
    return _jit_spline[0]


@kernels.on_warm_up
def _warm_up() -> None:
    jit = _compiled()
    jit.slope_system(np.array([0.0, 0.3, 0.6, 1.0]), 2.0)
    pts = np.array([[0.0, 0.0], [1.0, 0.5], [2.0, 0.0]])
    jit.chord_knots(pts)
    jit.samples_per_piece(pts, 0.5, 4000)
    jit.mean_step(pts)
    jit.reseed_equal_arc(pts, 2)
    jit.row_band(np.eye(3))
    jit.iteration_basis(pts, 0.5, 4000, 2.0)
    jit.polyline_length(pts)


def hermite_local(knots: np.ndarray, t: np.ndarray, orders: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """The spline at parameters ``t`` in local form: each parameter's piece ``p`` and 4 coefficients per
    derivative order (value, first, second: the first ``orders``) of (y[p], slope[p], y[p+1], slope[p+1])."""
    x = np.asarray(knots, dtype=float)
    piece = np.clip(np.searchsorted(x, t, side="right") - 1, 0, len(x) - 2)
    h = (x[1:] - x[:-1])[piece]
    u = (t - x[piece]) / h
    coef = np.empty((len(t), 4 * orders))
    for k in range(orders):
        c00, c10, c01, c11 = _hermite(u, k)
        scale = h ** -k if k else 1.0
        coef[:, 4 * k] = c00 * scale
        coef[:, 4 * k + 1] = h * c10 * scale
        coef[:, 4 * k + 2] = c01 * scale
        coef[:, 4 * k + 3] = h * c11 * scale
    return piece.astype(np.int64), coef


def _hermite(u: np.ndarray, deriv: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The cubic Hermite functions h00, h10, h01, h11 (or their derivatives) at u in [0, 1]."""
    if deriv == 0:
        u2 = u * u
        u3 = u2 * u
        return 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u, 3 * u2 - 2 * u3, u3 - u2
    if deriv == 1:
        u2 = u * u
        return 6 * u2 - 6 * u, 3 * u2 - 4 * u + 1, 6 * u - 6 * u2, 3 * u2 - 2 * u
    if deriv == 2:
        return 12 * u - 6, 6 * u - 4, 6 - 12 * u, 6 * u - 2
    raise ValueError(f"derivative {deriv} of a cubic spline is not supported")


def spline_points(points: np.ndarray, knots: np.ndarray, t: np.ndarray,
                  slopes: np.ndarray | None = None) -> np.ndarray:
    """The spline through ``points`` (m, 2) at ``knots`` evaluated at parameters ``t`` (``slopes``: the knot
    slopes ``slope_matrix(knots) @ points`` when known)."""
    slopes = slope_matrix(knots) @ points if slopes is None else slopes
    piece, coef = hermite_local(knots, t, orders=1)
    return (coef[:, 0:1] * points[piece] + coef[:, 1:2] * slopes[piece] + coef[:, 2:3] * points[piece + 1]
            + coef[:, 3:4] * slopes[piece + 1])


@dataclass(frozen=True)
class SplineBasis:
    """Sample positions of a spline with knots ``knots`` and the matrices that map knot values to samples."""

    knots: np.ndarray  # (n+2,)
    t: np.ndarray  # (S,) sample parameters
    weights: np.ndarray  # (S,) trapezoid weights in t
    piece: np.ndarray  # (S,) each sample's piece (``hermite_local``),
    coef: np.ndarray  # (S, 12) its Hermite coefficients,
    slopes: np.ndarray  # (n+2, n+2) and the knot slopes' map (``slope_matrix``): what the compiled kernel takes

    @cached_property
    def band(self) -> np.ndarray:
        """(n+2, 2) int64: for each row of ``slopes`` the columns [lo, hi) outside which it is zero (the whole row
        below ``BANDED_FROM`` knots): the compiled kernels' slope products run over these only."""
        nz = self.slopes != 0
        m = nz.shape[1]
        some = nz.any(axis=1)
        lo = np.where(some, nz.argmax(axis=1), 0)
        hi = np.where(some, m - nz[:, ::-1].argmax(axis=1), 0)
        return np.ascontiguousarray(np.column_stack((lo, hi)), dtype=np.int64)

    @cached_property
    def b0(self) -> np.ndarray:
        """(S, n+2) rows mapping knot values to the samples (the numpy reference's dense form)."""
        return self._rows(0)

    @cached_property
    def b1(self) -> np.ndarray:
        """The same for the first derivative in t."""
        return self._rows(1)

    @cached_property
    def b2(self) -> np.ndarray:
        """The same for the second derivative in t."""
        return self._rows(2)

    def _rows(self, d: int) -> np.ndarray:
        c = self.coef[:, 4 * d:4 * d + 4]
        p = self.piece
        b = c[:, 1:2] * self.slopes[p] + c[:, 3:4] * self.slopes[p + 1]
        k = np.arange(len(p))
        b[k, p] += c[:, 0]
        b[k, p + 1] += c[:, 2]
        return np.ascontiguousarray(b)

    @classmethod
    def create(cls, knots: np.ndarray, samples_per_piece: np.ndarray | int = 12) -> SplineBasis:
        """Basis for ``knots`` with ``samples_per_piece`` samples on each piece (an int or one per piece)."""
        knots = np.ascontiguousarray(knots, dtype=float)
        per = samples_per_piece
        if not (isinstance(per, np.ndarray) and per.dtype == np.int64 and per.shape == (len(knots) - 1,)):
            per = np.broadcast_to(np.asarray(per, dtype=np.int64), (len(knots) - 1,))
        return cls._create(knots, np.ascontiguousarray(per))

    @classmethod
    def _create(cls, knots: np.ndarray, per: np.ndarray) -> SplineBasis:
        m = len(knots)
        jit = kernels.active()
        if jit is not None and m >= 3:
            return cls(knots, *jit.spline_basis(kernels.arg(knots), kernels.arg(per, np.int64)), slope_matrix(knots))
        piece = np.repeat(np.arange(m - 1), per)
        first = np.cumsum(per) - per
        frac = (np.arange(len(piece)) - first[piece]) / per[piece]
        t = np.append(knots[piece] + frac * np.diff(knots)[piece], knots[-1])
        w = np.zeros_like(t)
        dt = np.diff(t)
        w[:-1] += dt / 2
        w[1:] += dt / 2
        piece, coef = hermite_local(knots, t)
        c = np.ascontiguousarray  # one memory layout: the compiled cost kernel is specialised on it
        return cls(knots, c(t), c(w), c(piece, dtype=np.int64), c(coef), c(slope_matrix(knots), dtype=float))


def iteration_basis(points: np.ndarray, spacing: float,
                    total_cap: int = 4000) -> tuple[np.ndarray, np.ndarray, SplineBasis, float] | None:
    """``chord_knots(points)``, ``samples_per_piece(points, spacing, total_cap)``, ``SplineBasis.create`` of those
    (its ``band`` too) and ``mean_step(points)``: an optimiser iteration's spline inputs, the same arrays, from one
    compiled call and the slopes' solve. None with the kernels off or fewer than three points (call those)."""
    jit = _compiled()
    if jit is None or len(points) < 3:
        return None
    knots, per, t, w, piece, coef, a, b, mean = jit.iteration_basis(kernels.arg(points), float(spacing),
                                                                    int(total_cap), 2.0)
    slopes = _solve_system(a, b)
    basis = SplineBasis(knots, t, w, piece, coef, slopes)
    basis.__dict__["band"] = jit.row_band(slopes)  # the cached property, from one compiled pass
    mean = float(mean)
    # What it was made from, for a caller that hands the basis on (the planner's first spline of a class): the
    # same points and spacing give the same knots and mean spacing, without computing them again.
    basis.__dict__["made_from"] = (float(spacing), points.copy(), knots, mean)
    return knots, per, basis, mean


def samples_per_piece(points: np.ndarray, spacing: float, total_cap: int = 4000) -> np.ndarray:
    """Samples on each piece of the polyline through ``points`` so that they are about ``spacing`` apart."""
    jit = _compiled()
    if jit is not None and len(points) >= 2:
        return jit.samples_per_piece(kernels.arg(points), float(spacing), int(total_cap))
    lengths = np.hypot(*np.diff(points, axis=0).T)
    per = np.maximum(4, np.ceil(lengths / spacing)).astype(np.int64)
    if per.sum() > total_cap:
        per = np.maximum(4, np.ceil(per * total_cap / per.sum())).astype(np.int64)
    return per


def dense_polyline(points: np.ndarray, knots: np.ndarray, spacing: float, max_points: int = 20000, *,
                   slope_map: np.ndarray | None = None) -> np.ndarray:
    """The spline through ``points`` at ``knots`` sampled about every ``spacing`` of arc length (ends exact);
    ``slope_map``: ``slope_matrix(knots)`` when known (a basis's ``slopes``)."""
    points = np.asarray(points, dtype=float)
    if len(points) < 3:
        length = float(np.hypot(*(points[-1] - points[0])))
        n = int(np.clip(np.ceil(length / spacing), 1, max_points))
        s = np.linspace(0.0, 1.0, n + 1)[:, None]
        return points[0] + s * (points[-1] - points[0])
    slopes = (slope_matrix(knots) if slope_map is None else slope_map) @ points
    jit = kernels.active()
    if jit is not None:
        return jit.dense_spline(kernels.arg(points), slopes, kernels.arg(knots), 64 * len(points), float(spacing),
                                int(max_points))
    t_fine = np.linspace(0.0, 1.0, 64 * len(points))
    step = np.diff(spline_points(points, knots, t_fine, slopes), axis=0)
    arc = np.zeros(len(t_fine))
    np.cumsum(np.sqrt(step[:, 0] * step[:, 0] + step[:, 1] * step[:, 1]), out=arc[1:])
    n = int(np.clip(np.ceil(arc[-1] / spacing), len(points), max_points))
    t = np.interp(np.linspace(0.0, arc[-1], n + 1), arc, t_fine)
    out = spline_points(points, knots, t, slopes)
    out[0], out[-1] = points[0], points[-1]
    return out


def reseed_equal_arc(curve: np.ndarray, n_via: int) -> np.ndarray:
    """``n_via`` points cutting a sampled curve into ``n_via + 1`` pieces of equal arc length."""
    jit = _compiled()
    if jit is not None and len(curve) >= 2:
        return jit.reseed_equal_arc(kernels.arg(curve), int(n_via))
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(curve, axis=0).T))])
    targets = np.linspace(0.0, arc[-1], n_via + 2)[1:-1]
    return np.column_stack((np.interp(targets, arc, curve[:, 0]), np.interp(targets, arc, curve[:, 1])))


def mean_step(points: np.ndarray) -> float:
    """The mean distance between consecutive ``points`` (at least two)."""
    jit = _compiled()
    if jit is not None:
        return float(jit.mean_step(kernels.arg(points)))
    return float(np.hypot(*np.diff(points, axis=0).T).mean())
