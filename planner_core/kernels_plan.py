"""Compiled pieces of a warm plan's loop that numpy did in a dozen small calls each (numba, loaded with the
kernels: ``planner_core.kernels``): the spline bases' slope system (its reference ``optimisation.spline``, the
same numbers bit for bit) and the grid pass of the exact path check (``world.safety``, the same decisions).
Tests: ``tests/test_route_kernels.py``."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from planner_core.kernels_jit import grid_segment_clearance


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
