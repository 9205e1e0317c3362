"""Compiled pieces of a warm plan's loop that numpy did in a dozen small calls each (numba, loaded with the
kernels: ``planner_core.kernels``): the spline bases' slope system (its reference ``optimisation.spline``, the
same numbers bit for bit) and the grid pass of the exact path check (``world.safety``, the same decisions).
Tests: ``tests/test_route_kernels.py``."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from planner_core.kernels_jit import dense_spline, grid_segment_clearance, spline_basis


@njit(cache=True, nogil=True)
def slope_system(x, two):  # noqa: ANN001, ANN201
    """``spline._slope_system``: the tridiagonal system ``a @ D = b`` of the knot slopes' map ``D`` for knots
    ``x`` (m >= 3), with the same floating-point operations as the numpy reference, so that one solve of it
    gives the same matrix to the last bit. ``two`` is 2.0: numpy's ``h ** 2`` is libm's ``pow``, which is not
    always ``h * h``, and a constant exponent would let the compiler turn the ``pow`` into that product."""
    m = len(x)
    h = np.empty(m - 1)
    for i in range(m - 1):
        h[i] = x[i + 1] - x[i]
    a = np.zeros((m, m))
    b = np.zeros((m, m))
    for i in range(1, m - 1):
        a[i, i - 1] = h[i]
        a[i, i] = 2.0 * (h[i - 1] + h[i])
        a[i, i + 1] = h[i - 1]
        # 3 (h[i] sl[i - 1] + h[i - 1] sl[i]), sl[p] = (-1 / h[p] at p, 1 / h[p] at p + 1): three non-zero columns
        b[i, i - 1] = 3.0 * (h[i] * (-1.0 / h[i - 1]) + h[i - 1] * 0.0)
        b[i, i] = 3.0 * (h[i] * (1.0 / h[i - 1]) + h[i - 1] * (-1.0 / h[i]))
        b[i, i + 1] = 3.0 * (h[i] * 0.0 + h[i - 1] * (1.0 / h[i]))
    if m >= 4:  # not-a-knot
        d = x[2] - x[0]
        a[0, 0] = h[1]
        a[0, 1] = d
        c0 = (h[0] + 2 * d) * h[1]
        c1 = math.pow(h[0], two)
        b[0, 0] = (c0 * (-1.0 / h[0]) + c1 * 0.0) / d
        b[0, 1] = (c0 * (1.0 / h[0]) + c1 * (-1.0 / h[1])) / d
        b[0, 2] = (c0 * 0.0 + c1 * (1.0 / h[1])) / d
        d = x[m - 1] - x[m - 3]
        a[m - 1, m - 1] = h[m - 3]
        a[m - 1, m - 2] = d
        c0 = math.pow(h[m - 2], two)
        c1 = (2 * d + h[m - 2]) * h[m - 3]
        b[m - 1, m - 3] = (c0 * (-1.0 / h[m - 3]) + c1 * 0.0) / d
        b[m - 1, m - 2] = (c0 * (1.0 / h[m - 3]) + c1 * (-1.0 / h[m - 2])) / d
        b[m - 1, m - 1] = (c0 * 0.0 + c1 * (1.0 / h[m - 2])) / d
    else:  # natural ends
        a[0, 0] = 2 * h[0]
        a[0, 1] = h[0]
        b[0, 0] = 3.0 * h[0] * (-1.0 / h[0])
        b[0, 1] = 3.0 * h[0] * (1.0 / h[0])
        a[m - 1, m - 1] = 2 * h[m - 2]
        a[m - 1, m - 2] = h[m - 2]
        b[m - 1, m - 2] = 3.0 * h[m - 2] * (-1.0 / h[m - 2])
        b[m - 1, m - 1] = 3.0 * h[m - 2] * (1.0 / h[m - 2])
    return a, b


@njit(cache=True, nogil=True)
def path_grid_check(path, origin, cell, nx, ny, table, cx, cy, cr, margin, bounds, rr, out, inside):  # noqa: ANN001, ANN201
    """The grid pass of ``safety`` over the polyline ``path``'s segments in one call: fills ``out`` / ``inside``
    as ``kernels_jit.grid_segment_clearance`` does and returns whether every segment stayed in the grid, the
    smallest clearance among the segments inside it (inf: none), the smallest below ``margin`` (inf: none) and
    whether every point keeps the robot's disk in ``bounds`` (``World.inside_bounds``)."""
    m = len(path) - 1
    grid_segment_clearance(path[:m], path[1:], origin, cell, nx, ny, table, cx, cy, cr, out, inside)
    all_inside = True
    best_in = np.inf
    best_near = np.inf
    for i in range(m):
        if inside[i]:
            best_in = min(best_in, out[i])
            if out[i] < margin:
                best_near = min(best_near, out[i])
        else:
            all_inside = False
    in_bounds = True
    for i in range(len(path)):
        x = path[i, 0]
        y = path[i, 1]
        if not (x >= bounds[0] + rr and x <= bounds[2] - rr and y >= bounds[1] + rr and y <= bounds[3] - rr):
            in_bounds = False
            break
    return all_inside, best_in, best_near, in_bounds


@njit(cache=True, nogil=True)
def _block_sum(a, lo, n):  # noqa: ANN001, ANN202
    """numpy's pairwise sum of ``a[lo:lo + n]`` for n <= 128: 8 accumulators (sequential below 8 items)."""
    if n < 8:
        res = -0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - (n % 8):
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True, nogil=True)
def _pairwise_sum(a, lo, n):  # noqa: ANN001, ANN202
    """``np.sum`` of ``a[lo:lo + n]`` as numpy adds doubles (blocks of at most 128 split in halves, a multiple of 8
    first): the same number to the last bit. Written without recursion (numba's cache cannot load a recursive
    function)."""
    if n <= 128:
        return _block_sum(a, lo, n)
    # post-order walk of numpy's split tree with explicit stacks
    s_lo = np.empty(128, dtype=np.int64)
    s_n = np.empty(128, dtype=np.int64)
    s_state = np.zeros(128, dtype=np.int64)
    vals = np.empty(128)
    top = 0
    nv = 0
    s_lo[0], s_n[0], s_state[0] = lo, n, 0
    while top >= 0:
        cl, cn = s_lo[top], s_n[top]
        if cn <= 128:
            vals[nv] = _block_sum(a, cl, cn)
            nv += 1
            top -= 1
            continue
        n2 = cn // 2
        n2 -= n2 % 8
        if s_state[top] == 0:  # left half first
            s_state[top] = 1
            top += 1
            s_lo[top], s_n[top], s_state[top] = cl, n2, 0
        elif s_state[top] == 1:  # then the right half
            s_state[top] = 2
            top += 1
            s_lo[top], s_n[top], s_state[top] = cl + n2, cn - n2, 0
        else:  # both done: left + right
            right = vals[nv - 1]
            left = vals[nv - 2]
            nv -= 2
            vals[nv] = left + right
            nv += 1
            top -= 1
    return vals[0]


@njit(cache=True, nogil=True)
def _steps(points):  # noqa: ANN001, ANN202
    """``np.hypot(*np.diff(points, axis=0).T)``."""
    d = np.empty(len(points) - 1)
    for i in range(len(points) - 1):
        d[i] = math.hypot(points[i + 1, 0] - points[i, 0], points[i + 1, 1] - points[i, 1])
    return d


@njit(cache=True, nogil=True)
def chord_knots(points):  # noqa: ANN001, ANN201
    """``spline.chord_knots`` (the same numbers; ``points`` has at least two rows)."""
    m = len(points)
    d = _steps(points)
    total = _pairwise_sum(d, 0, m - 1)
    t = np.empty(m)
    degenerate = not (total > 0 and total < np.inf)
    for i in range(m - 1):
        if d[i] <= total * 1e-9:
            degenerate = True
    if degenerate:  # np.linspace(0, 1, m)
        step = 1.0 / (m - 1)
        for i in range(m):
            t[i] = i * step + 0.0
        t[m - 1] = 1.0
        return t
    acc = 0.0
    t[0] = 0.0 / total
    for i in range(m - 1):
        acc = d[i] if i == 0 else acc + d[i]
        t[i + 1] = acc / total
    t[m - 1] = 1.0
    return t


@njit(cache=True, nogil=True)
def samples_per_piece(points, spacing, total_cap):  # noqa: ANN001, ANN201
    """``spline.samples_per_piece`` (the same counts)."""
    d = _steps(points)
    per = np.empty(len(d), dtype=np.int64)
    total = 0
    for i in range(len(d)):
        per[i] = int(max(4.0, math.ceil(d[i] / spacing)))
        total += per[i]
    if total > total_cap:
        for i in range(len(d)):
            per[i] = int(max(4.0, math.ceil(float(per[i] * total_cap) / float(total))))
    return per


@njit(cache=True, nogil=True)
def mean_step(points):  # noqa: ANN001, ANN201
    """``float(np.hypot(*np.diff(points, axis=0).T).mean())``."""
    d = _steps(points)
    return _pairwise_sum(d, 0, len(d)) / len(d)


@njit(cache=True, nogil=True)
def reseed_equal_arc(curve, n_via):  # noqa: ANN001, ANN201
    """``spline.reseed_equal_arc`` (``np.cumsum``, ``np.linspace`` and ``np.interp`` as numpy computes them)."""
    m = len(curve)
    arc = np.empty(m)
    arc[0] = 0.0
    d = _steps(curve)
    for i in range(m - 1):
        arc[i + 1] = d[i] if i == 0 else arc[i] + d[i]
    out = np.empty((n_via, 2))
    div = n_via + 1
    step = arc[m - 1] / div
    for k in range(n_via):
        x = (k + 1) / div * arc[m - 1] + 0.0 if step == 0 else (k + 1) * step + 0.0
        # np.interp: the last j with arc[j] <= x
        if x > arc[m - 1]:
            j = m
        elif x < arc[0]:
            j = -1
        else:
            lo, hi = 0, m
            while lo < hi:
                mid = (lo + hi) >> 1
                if x >= arc[mid]:
                    lo = mid + 1
                else:
                    hi = mid
            j = lo - 1
        for c in range(2):
            if j == -1:
                v = curve[0, c]
            elif j >= m - 1:
                v = curve[m - 1, c]
            elif arc[j] == x:
                v = curve[j, c]
            else:
                slope = (curve[j + 1, c] - curve[j, c]) / (arc[j + 1] - arc[j])
                v = slope * (x - arc[j]) + curve[j, c]
                if np.isnan(v):
                    v = slope * (x - arc[j + 1]) + curve[j + 1, c]
                    if np.isnan(v) and curve[j, c] == curve[j + 1, c]:
                        v = curve[j, c]
            out[k, c] = v
    return out


@njit(cache=True, nogil=True)
def iteration_basis(points, spacing, total_cap, two):  # noqa: ANN001, ANN201
    """A knot iteration's spline inputs from its knot values ``points`` (m >= 3) in one call: ``chord_knots``,
    ``samples_per_piece``, ``kernels_jit.spline_basis`` of those, the slopes' system (``slope_system``) and
    ``mean_step``, each the same numbers as its own kernel (and so as its numpy reference). The slopes' solve
    stays numpy's (LAPACK), as ``spline.slope_matrix`` does it."""
    knots = chord_knots(points)
    per = samples_per_piece(points, spacing, total_cap)
    t, w, piece, coef = spline_basis(knots, per)
    a, b = slope_system(knots, two)
    return knots, per, t, w, piece, coef, a, b, mean_step(points)


@njit(cache=True, nogil=True)
def row_band(slopes):  # noqa: ANN001, ANN201
    """``SplineBasis.band``: for each row of ``slopes`` the columns [lo, hi) outside which it is zero ((0, 0) for a
    row of zeros), as the numpy reference's ``!= 0`` (a NaN counts as non-zero)."""
    m, n = slopes.shape
    out = np.zeros((m, 2), dtype=np.int64)
    for i in range(m):
        lo = -1
        for j in range(n):
            if slopes[i, j] != 0.0:
                lo = j
                break
        if lo < 0:
            continue
        hi = n
        for j in range(n - 1, -1, -1):
            if slopes[i, j] != 0.0:
                hi = j + 1
                break
        out[i, 0] = lo
        out[i, 1] = hi
    return out


@njit(cache=True, nogil=True)
def dense_check(points, slopes, knots, n_fine, spacing, max_points, origin, cell, nx, ny, table, cx, cy, cr,  # noqa: ANN001, ANN201
                margin, bounds, rr):
    """An iteration's dense polyline (``kernels_jit.dense_spline``) and, when it is finite, the grid pass of its
    exact check (``path_grid_check``) in one call: (path, finite, every segment in the grid, smallest clearance
    inside it, smallest below ``margin``, inside the bounds, clearances, in-grid flags). Not finite: the flags are
    False / inf and the caller's ``check_path`` decides."""
    path = dense_spline(points, slopes, knots, n_fine, spacing, max_points)
    m = len(path) - 1
    out = np.empty(max(m, 0))
    inside = np.zeros(max(m, 0), dtype=np.bool_)
    finite = True
    for i in range(len(path)):
        if not (np.isfinite(path[i, 0]) and np.isfinite(path[i, 1])):
            finite = False
            break
    if not finite or m < 1:
        return path, False, False, np.inf, np.inf, False, out, inside
    all_inside, best_in, best_near, in_bounds = path_grid_check(path, origin, cell, nx, ny, table, cx, cy, cr, margin,
                                                                bounds, rr, out, inside)
    return path, True, all_inside, best_in, best_near, in_bounds, out, inside


@njit(cache=True, nogil=True)
def polyline_length(path):  # noqa: ANN001, ANN201
    """``geometry.polyline_length`` (``np.hypot`` of the steps, numpy's pairwise sum: the same number); at least
    two points."""
    d = _steps(path)
    return _pairwise_sum(d, 0, len(d))
