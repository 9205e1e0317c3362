"""Compiled kernels for the planner's inner loops, switched on per process.

The numba kernels (``kernels_jit``: F and its gradient in one pass, loop winding, grid line of sight, route
walks) replace some sixty numpy calls on small arrays per cost evaluation. They cost a process about 0.35 s
once (importing numba and loading the cached machine code; the first run on a machine also compiles, some
10 s), which a long-lived process earns back within a few plans but a one-shot ``splinenav plan`` would not.
So they are off until a process asks: the daemon calls ``warm_up`` at start, the benchmarks before timing;
``SPLINENAV_KERNELS=1`` turns them on at import, ``=0`` keeps them off even when asked. Off, the numpy
references run: the same answers to rounding (a test compares both), more slowly.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from types import ModuleType

import numpy as np

T_, R_, L_, A_, TOTAL_, BARRIER_, LENGTH_, MINCLEAR_ = range(8)
"""Indices into the cost kernel's ``out`` vector (the fields of cost.Terms, in order)."""

_jit: ModuleType | None = None
_mesh: ModuleType | None = None
_newton: ModuleType | None = None
_warmers: list[Callable[[], None]] = []


def on_warm_up(fn: Callable[[], None]) -> Callable[[], None]:
    """Have ``warm_up`` also load ``fn``'s kernels (compiled modules above this layer, e.g. the roadmap's)."""
    _warmers.append(fn)
    return fn


def active() -> ModuleType | None:
    """The compiled kernels' module when this process has turned them on, else None (use numpy)."""
    return _jit


def mesh() -> ModuleType | None:
    """The compiled local re-triangulation (``kernels_mesh``) when the kernels are on, else None."""
    return _mesh


def newton() -> ModuleType | None:
    """The compiled Newton optimiser (``kernels_newton``) when the kernels are on, else None."""
    return _newton


def enable() -> bool:
    """Turn the compiled kernels on (imports numba); False where numba is missing or ``SPLINENAV_KERNELS=0``."""
    global _jit, _mesh, _newton
    if _jit is None and os.environ.get("SPLINENAV_KERNELS", "") != "0":
        try:
            from planner_core import kernels_jit, kernels_mesh, kernels_newton
        except ImportError:  # numba is a dependency; without it the numpy references serve
            return False
        _jit, _mesh, _newton = kernels_jit, kernels_mesh, kernels_newton
    return _jit is not None


def disable() -> None:
    """Back to the numpy references (tests compare both paths)."""
    global _jit, _mesh, _newton
    _jit = _mesh = _newton = None


def arg(a: np.ndarray, dtype: type = np.float64) -> np.ndarray:
    """``a`` as the kernels take it: C-contiguous, writable, of ``dtype``. numba compiles (and caches) one
    specialisation per layout and read-only flag, so every call passes the same kind of array."""
    a = np.asarray(a)
    if a.dtype == dtype and a.flags.c_contiguous and a.flags.writeable:
        return a
    return np.array(a, dtype=dtype, order="C")


def warm_up() -> bool:
    """Turn the kernels on and load (the first time on a machine: compile and cache) each one with the
    argument types the planner passes, so no plan of this process waits for them. False when unavailable."""
    if not enable():
        return False
    k = _jit
    f8, i8 = np.float64, np.int64
    b = np.full((3, 3), 1.0 / 3.0, dtype=f8)
    piece = np.array([0, 0, 1], dtype=i8)
    coef = np.full((3, 12), 0.25, dtype=f8)
    y = np.arange(6, dtype=f8).reshape(3, 2)
    wt = np.full(3, 0.5, dtype=f8)
    table = np.zeros((1, 1), dtype=i8)
    circ = np.array([5.0, 1.0], dtype=f8)
    bounds = np.array([-10.0, -10.0, 10.0, 10.0], dtype=f8)
    origin = bounds[:2].copy()
    out = np.empty(8, dtype=f8)
    grad = np.empty((3, 2), dtype=f8)
    band = np.array([[0, 3], [0, 3], [0, 3]], dtype=i8)
    for gradient in (False, True):
        k.cost_kernel(piece, coef, b, band, wt, y, origin, 20.0, 1, 1, table, circ, circ, np.array([1.0, 1e-300]),
                      circ, 2.0, bounds, 0.5, 1.0, 1.0, 1.0, 1.0, 1.0, np.nan, False, 4.0, 1.0, 1e4, 0.05, gradient,
                      out, grad)
    vec = np.zeros((5, 2), dtype=f8)
    s_mem = np.zeros((2, 2), dtype=f8)
    rho = np.zeros((2, 2), dtype=f8)
    ist = np.zeros(10, dtype=i8)
    ist[k.LBI_MAXITER], ist[k.LBI_MAXLS] = 2, 2
    fst = np.zeros(17, dtype=f8)
    inv = np.array([1.0, 1e-300])
    k.spline_lbfgs(piece, coef, b, band, wt, y, 1.0, origin, 20.0, 1, 1, table, circ, circ, inv, circ, 2.0, bounds, 0.5,
                   1.0, 1.0, 1.0, 1.0, 1.0, np.nan, False, 4.0, 1.0, 1e4, 0.05, vec, s_mem, s_mem.copy(), rho, ist, fst,
                   3, *k.lbfgs_scratch(piece, coef, len(y), table.shape[1]))
    k.lbfgs_tell(vec, s_mem, s_mem.copy(), rho, ist, fst, 1.0)
    _warm_newton(piece, coef, b, band, wt, y, (origin, 20.0, 1, 1, table, circ, circ, inv, circ, 2.0, bounds, 0.5, 1.0,
                                         1.0, 1.0, 1.0, 1.0, np.nan, False, 4.0, 1.0, 1e4, 0.05))
    k.spline_basis(np.array([0.0, 0.4, 0.7, 1.0]), np.array([2, 3, 2], dtype=i8))
    k.dense_spline(y, y.copy(), np.array([0.0, 0.5, 1.0]), 8, 0.5, 100)
    seg = y[:2].copy()
    clear = np.empty(2, dtype=f8)
    k.grid_segment_clearance(seg, seg, origin, 20.0, 1, 1, table, circ, circ, circ, clear, np.empty(2, dtype=np.bool_))
    k.brute_segment_clearance(seg, seg, circ, circ, circ, clear)
    k.loop_winding_kernel(y.copy(), seg, np.empty(2, dtype=i8))
    pred = np.array([1, 1, -1], dtype=i8)
    k.route_nodes(pred, pred, 1, 0, 0, np.full(3, -1, dtype=i8), np.empty(3, dtype=i8))
    _warm_mesh()
    for fn in _warmers:
        fn()
    return True


def _warm_newton(piece: np.ndarray, coef: np.ndarray, b: np.ndarray, band: np.ndarray, wt: np.ndarray,
                 y: np.ndarray, tail: tuple) -> None:
    """Load the Newton optimiser's kernels with the planner's argument types (one free knot)."""
    nk = _newton
    nk.cost_hessian(piece, coef, b, band, wt, y, *tail, np.empty(8), np.empty((3, 2)), np.empty((6, 6)))
    vec = np.zeros((5, 2))
    ist = np.zeros(8, dtype=np.int64)
    ist[nk.NI_MAXITER], ist[nk.NI_MAXREJ] = 2, 2
    fst = np.zeros(11)
    nk.spline_newton(piece, coef, b, band, wt, y, 1.0, *tail, vec, np.zeros((2, 2, 2)), ist, fst, 3)


def _warm_mesh() -> None:
    """Load the local re-triangulation with the types ``Triangulation`` passes: two triangles of a square, the
    sample of one corner moved inwards."""
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    tri = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64)
    nbr = np.array([[-1, 1, -1], [-1, -1, 0]], dtype=np.int64)
    cc = np.array([[0.5, 0.5], [0.5, 0.5]])
    z = np.zeros(4, dtype=np.int64)
    alive = np.ones(2, dtype=np.bool_)
    _mesh.mesh_replace(pts, tri, nbr, alive, cc, np.full(2, 0.5), np.array([0, 0, 0, 1]),
                       np.array([2], dtype=np.int64), np.array([[0.9, 0.9]]), z, z.copy(), np.zeros(1, np.int64), 0)
    i8 = np.int64
    _mesh.replace_commit(pts.copy(), np.zeros(4, i8), np.zeros(4, i8), np.array([0, 0, 0, 1]), tri.copy(), nbr.copy(),
                         alive.copy(), cc.copy(), np.full(2, 0.5), np.full(2, 0.5), 4, 2, np.array([2], dtype=i8),
                         np.array([[0.9, 0.9]]), np.zeros(1, i8), np.zeros(1, i8), z, z.copy(), np.zeros(1, i8), 0)
    circles = np.array([[0.0, 0.0, 1.0], [3.0, 1.0, 0.5]])
    circles.setflags(write=False)  # as a world holds them
    cx, cy, cr, _, x0, y0, cell, nx, ny, start, items = _mesh.centre_grid(circles, 1024)
    _mesh.edit_centre_cells(cx, cy, start, items, x0, y0, cell, nx, ny, circles, np.array([1], dtype=i8),
                            np.array([1], dtype=i8))
    tris, seg = np.arange(2, dtype=np.int64), np.full((2, 3), np.nan)
    ok, unsure, _ = _mesh.edge_flags(tris, tri, nbr, alive, np.ones(2), cc, seg, pts, np.full(4, -1, dtype=np.int64),
                                     z, np.zeros((1, 3)), 1.0, np.array([0.0, 0.0, 1.0, 1.0]), 0.1, 2.0, False)
    _mesh.set_edge_flags(tris, nbr, ok, unsure, seg, np.zeros((2, 3), dtype=np.bool_), 0.1)
    _mesh.edge_sides(tris, nbr, cc, np.array([0.0, 0.0, 1.0, 1.0]), 0.1, np.zeros(2))


if os.environ.get("SPLINENAV_KERNELS", "") == "1":
    enable()
