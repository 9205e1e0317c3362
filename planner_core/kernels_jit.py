"""The compiled kernels (numba), imported only through ``planner_core.kernels`` once a process turns them on.

Each is the compiled twin of a numpy reference that a test compares it with: ``cost_kernel`` of
``cost.CostFunction._evaluate_numpy``, ``loop_winding_kernel`` of ``homotopy._loop_winding_numpy``,
``route_nodes`` of ``voronoi.RouteSearch.nodes_through``, ``grid_segment_clearance`` and
``brute_segment_clearance`` of ``world.segment_clearance``. ``cache=True`` keeps the machine code beside this
file (or in numba's user cache when that is not writable), so a process loads it instead of compiling.
"""

from __future__ import annotations

from decimal import Decimal, localcontext

import numpy as np
from llvmlite import ir
from llvmlite.binding import get_host_cpu_features
from numba import njit, types
from numba.extending import intrinsic

SIG_CUT = 37.0
"""Where the potential's sigmoid 1 / (1 + e^z) is below 1e-16 of its peak and is skipped (rounding level)."""

# Indices into the kernel's ``out`` vector (the fields of cost.Terms, in order).
T_, R_, L_, A_, TOTAL_, BARRIER_, LENGTH_, MINCLEAR_ = range(8)


@njit(cache=True, nogil=True, inline="always")
def grid_cell(px, py, o0, o1, cell, nxf, nyf):  # noqa: ANN001, ANN201
    """The cell (column, row, as floats) of ``spatial.NeighborGrid`` holding (px, py), clamped to its ``nxf + 1`` x
    ``nyf + 1`` cells (a non-finite index, ``f - f`` not zero: the first cell), as ``NeighborGrid.candidates``
    finds it; selects, no branches, so a loop over samples vectorises."""
    fx = np.floor((px - o0) / cell)
    fy = np.floor((py - o1) / cell)
    ix = fx if fx > 0.0 else 0.0
    ix = ix if ix < nxf else nxf
    ix = ix if fx - fx == 0.0 else 0.0
    iy = fy if fy > 0.0 else 0.0
    iy = iy if iy < nyf else nyf
    iy = iy if fy - fy == 0.0 else 0.0
    return ix, iy


@njit(cache=True, nogil=True, inline="always")
def grid_row(px, py, origin, cell, nx, ny):  # noqa: ANN001, ANN201
    """The row of ``spatial.NeighborGrid``'s table for the point (px, py) (``grid_cell``)."""
    ix, iy = grid_cell(px, py, origin[0], origin[1], cell, nx - 1.0, ny - 1.0)
    return int(ix) * ny + int(iy)


@njit(cache=True, nogil=True, inline="always")
def loop_box(loop):  # noqa: ANN001, ANN201
    """The bounding box (x min, y min, x max, y max) of a polyline: a point outside it has winding number 0."""
    lox = np.inf
    loy = np.inf
    hix = -np.inf
    hiy = -np.inf
    for i in range(len(loop)):
        lox = min(lox, loop[i, 0])
        loy = min(loy, loop[i, 1])
        hix = max(hix, loop[i, 0])
        hiy = max(hiy, loop[i, 1])
    return lox, loy, hix, hiy


@njit(cache=True, nogil=True, inline="always")
def nearest_wall(px, py, xmin, ymin, xmax, ymax):  # noqa: ANN001, ANN201
    """The distance from (px, py) to the nearest side of the bounds and which side it is (0: x min, 1: x max,
    2: y min, 3: y max; the first of equals): the barrier's wall term, in the cost kernels of both optimisers.
    Selects, no branches, so a loop over samples vectorises."""
    wv = px - xmin
    sd = 0
    t = xmax - px
    sd = 1 if t < wv else sd
    wv = t if t < wv else wv
    t = py - ymin
    sd = 2 if t < wv else sd
    wv = t if t < wv else wv
    t = ymax - py
    sd = 3 if t < wv else sd
    wv = t if t < wv else wv
    return wv, sd


# Rows of the cost kernel's per-sample workspace ``work`` (WORK_ROWS, samples), one array per quantity so the
# passes over the samples are loops the compiler vectorises: the sample's point, velocity and acceleration, speed,
# arc-length weight, squared acceleration times its weight, grid row; the circle pass's potential sum (then phi),
# nearest surface distance, its offset and centre distance, the potential's gradient; the clearance, the nearest
# wall and its side; each sample's share of T, A and the barrier, with the two quotients the gradient takes again
# (the safety term's below / a_eff, the barrier's shortfall / rr); its eight gradient contributions to its piece's
# two knots (value and slope, x and y, of the left knot, then of the right).
(W_QX, W_QY, W_VX, W_VY, W_AX, W_AY, W_SP, W_DS, W_A2, W_ROW, W_PHI, W_BEST, W_BDX, W_BDY, W_BD, W_HX, W_HY,
 W_CLEAR, W_WALL, W_SIDE, W_TP, W_AS, W_BS, W_Q, W_SH, W_G0, W_G1, W_G2, W_G3, W_G4, W_G5, W_G6, W_G7) = range(33)
WORK_ROWS = 33
KNOT_COLS = 6  # ``knot`` (m, KNOT_COLS): the knot slopes (x, y), then the gradient through the values and the slopes
# Rows of ``near`` (NEAR_ROWS, CIRCLE_BLOCK x K): a block's (sample, circle) pairs the potential has not left, their
# offset, distance, inverse influence radius, sigmoid argument, sample; then the sigmoid and the potential's gradient.
N_DX, N_DY, N_D, N_INV, N_Z, N_S, N_SIG, N_GX, N_GY = range(9)
NEAR_ROWS = 9
CIRCLE_BLOCK = 32  # samples per block of the circle pass (its pairs stay in the L1 cache)


def _noalias_option() -> dict:
    """``noalias=True`` for ``njit`` where numba has it: numba's compiler flag ``noalias`` (array arguments do not
    overlap), which its decorator does not expose, mapped as an option. With it the loop vectoriser needs no
    run-time overlap checks, which it gives up on beyond a handful of arrays. Only the cost kernel's passes take
    it, and every caller passes distinct rows of one workspace or distinct arrays. Empty (the same code, not
    vectorised) where numba's internals differ."""
    try:
        from numba.core import cpu, options

        if not hasattr(cpu.CPUTargetOptions, "noalias"):
            cpu.CPUTargetOptions.noalias = options.TargetOptions.Mapping("noalias")
        return {"noalias": True}
    except (ImportError, AttributeError):  # pragma: no cover - another numba layout
        return {}


VECTOR = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy", **_noalias_option()}
"""The cost kernel's sample passes: IEEE division (no zero-divisor branch out of the loop; every divisor there is
positive or its quotient discarded by a select), arguments that do not alias: loops the compiler vectorises with the
same arithmetic, operation for operation."""


def _exp_table() -> np.ndarray:
    """``exp``'s table of 2^(i/128), i < 128, as glibc (and ARM's optimized-routines) define it: per entry the bits
    of the tail (2^(i/128) - scale) / scale, then those of the scale (the nearest double) minus i << 45. In 50-digit
    decimals, 2^(i/128) as the i-th power of 2's seventh square root (a millisecond; a fractional power per entry
    took a tenth of a second at import)."""
    with localcontext() as ctx:
        ctx.prec = 50
        root = Decimal(2)
        for _ in range(7):
            root = root.sqrt()
        tab = np.empty(256, np.uint64)
        exact = Decimal(1)
        for i in range(128):
            scale = float(exact)
            tab[2 * i] = np.float64(float((exact - Decimal(scale)) / Decimal(scale))).view(np.uint64)
            tab[2 * i + 1] = np.float64(scale).view(np.uint64) - np.uint64(i << 45)
            exact *= root
    return tab


EXP_TABLE = _exp_table()
_FEATURES = get_host_cpu_features().flatten()
EXP_FMA = "+fma" in _FEATURES and "+avx2" in _FEATURES
"""Whether the sigmoid's ``exp`` is ``fast_exp`` or the C library's: ``fast_exp`` where the processor has fused
multiply-add and AVX2, where glibc itself takes the ``__exp_fma`` that ``fast_exp`` follows."""
_INVLN2N = float.fromhex("0x1.71547652b82fep0") * 128
_NEGLN2HIN = -float.fromhex("0x1.62e42fefa0000p-8")
_NEGLN2LON = -float.fromhex("0x1.cf79abc9e3b3ap-47")
_SHIFT = float.fromhex("0x1.8p52")
_C2, _C3, _C4, _C5 = (float.fromhex(h) for h in ("0x1.ffffffffffdbdp-2", "0x1.555555555543cp-3",
                                                   "0x1.55555cf172b91p-5", "0x1.1111167a4d017p-7"))
EXP_FAST_BELOW = 512.0  # |x| from which ``fast_exp`` does not hold (glibc's special cases): ``np.exp`` there
_EXP_TINY = 2.0 ** -54  # |x| below which exp(x) is 1 + x


@intrinsic
def _fma(typingctx, a, b, c):  # noqa: ANN001, ANN202, ARG001
    """a * b + c rounded once (``llvm.fma``)."""
    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202, ARG001
        return builder.fma(*args)
    return types.float64(types.float64, types.float64, types.float64), codegen


@intrinsic
def _bits(typingctx, x):  # noqa: ANN001, ANN202, ARG001
    """The bits of a float64 as a uint64."""
    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202, ARG001
        return builder.bitcast(args[0], ir.IntType(64))
    return types.uint64(types.float64), codegen


@intrinsic
def _double(typingctx, b):  # noqa: ANN001, ANN202, ARG001
    """The float64 of a uint64's bits."""
    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202, ARG001
        return builder.bitcast(args[0], ir.DoubleType())
    return types.float64(types.uint64), codegen


@njit(cache=True, nogil=True, inline="always")
def fast_exp(x, tab):  # noqa: ANN001, ANN201
    """exp(x) for 2^-54 <= |x| < ``EXP_FAST_BELOW``, operation for operation as the C library's (glibc's
    ``__exp_fma``, the variant it takes on a processor with fused multiply-add): the same bits, in straight-line
    code the compiler vectorises (a library call it cannot). ``tests/test_kernels.py`` compares it with
    ``np.exp`` bit for bit; ``EXP_FMA`` says whether the cost kernel takes it."""
    kd = _fma(x, _INVLN2N, _SHIFT)  # x = k ln2 / 128 + r, |r| <= ln2 / 256
    ki = _bits(kd)
    kd = kd - _SHIFT
    r = _fma(kd, _NEGLN2HIN, x)
    r = _fma(kd, _NEGLN2LON, r)
    idx = 2 * (ki & np.uint64(127))
    sbits = tab[idx + 1] + (ki << np.uint64(45))  # 2^(k/128) = scale (1 + tail)
    p23 = _fma(r, _C3, _C2)
    t0 = _double(tab[idx]) + r
    r2 = r * r
    p45 = _fma(r, _C5, _C4)
    tmp = _fma(r2 * r2, p45, _fma(p23, r2, t0))
    scale = _double(sbits)
    return _fma(scale, tmp, scale)


@njit(cache=True, nogil=True)
def cost_workspace(samples, m, k):  # noqa: ANN001, ANN201
    """``cost_eval``'s scratch (``work``, ``knot``, ``near``, ``kv``) for ``samples`` spline samples, ``m`` knots
    and a candidate table ``k`` wide."""
    return (np.empty((WORK_ROWS, samples)), np.empty((m, KNOT_COLS)), np.empty((NEAR_ROWS, CIRCLE_BLOCK * k)),
            np.empty((4, m)))


@njit(cache=True, nogil=True)
def lbfgs_scratch(piece, coef, m, k):  # noqa: ANN001, ANN201
    """``spline_lbfgs``'s last seven arguments for a basis (``piece``, ``coef``) of ``m`` knots and a candidate
    table ``k`` wide: ``cost_workspace``, ``cost_layout`` and ``end_out`` (NaN until the start is evaluated)."""
    work, knot, near, kv = cost_workspace(len(piece), m, k)
    coef_t, starts = cost_layout(piece, coef, m)
    return work, knot, near, kv, coef_t, starts, np.full(8, np.nan)


@njit(cache=True, nogil=True)
def cost_layout(piece, coef, m):  # noqa: ANN001, ANN201
    """The basis in the layout of ``cost_eval``'s passes, made once per basis: the Hermite coefficients by rows
    (12, samples) and where each of the ``m - 1`` pieces' samples start (``m`` entries, the last the sample count)."""
    s_count = len(piece)
    starts = np.empty(m, np.int64)
    p = 0
    for s in range(s_count):
        while p <= piece[s]:
            starts[p] = s
            p += 1
    while p < m:
        starts[p] = s_count
        p += 1
    return np.ascontiguousarray(coef.T), starts


@njit(cache=True, nogil=True, inline="always")
def segment_gap(px, py, ex, ey, den, r):  # noqa: ANN001, ANN201
    """Distance from the segment (0, 0)-(ex, ey) (``den`` = its squared length) to the point (px, py), minus ``r``:
    the segment-to-circle gap every exact segment pass takes, with the circle's centre relative to the segment's
    start."""
    t = (px * ex + py * ey) / den if den > 0 else 0.0
    t = min(max(t, 0.0), 1.0)
    dx = px - t * ex
    dy = py - t * ey
    return np.sqrt(dx * dx + dy * dy) - r


@njit(cache=True, fastmath=False, nogil=True)
def cost_kernel(piece, coef, slopes, band, wt, y, origin, cell, nx, ny, table, cx, cy, cr, inv_inf, cap,  # noqa: ANN001
                bounds, rr, l0, g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin, gradient, out, grad):
    """F's terms into ``out`` (8,) and, with ``gradient``, d(F + barrier)/d(knot values) into ``grad`` (m, 2):
    ``cost_eval`` with a workspace and layout of its own (callers that evaluate many times keep them:
    ``spline_lbfgs``)."""
    m = y.shape[0]
    work, knot, near, kv = cost_workspace(len(piece), m, table.shape[1])
    coef_t, starts = cost_layout(piece, coef, m)
    cost_eval(piece, coef, slopes, band, wt, y, origin, cell, nx, ny, table, cx, cy, cr, inv_inf, cap, bounds, rr, l0,
              g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin, gradient, out, grad, work, knot, near, kv,
              coef_t, starts)


@njit(cache=True, fastmath=False, nogil=True)
def cost_eval(piece, coef, slopes, band, wt, y, origin, cell, nx, ny, table, cx, cy, cr, inv_inf, cap,  # noqa: ANN001
              bounds, rr, l0, g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin, gradient, out, grad,
              work, knot, near, kv, coef_t, starts):
    """``cost_kernel`` in a caller's scratch (``cost_workspace``: ``work``, ``knot``, ``near``, ``kv``, of any
    contents: every cell read is written first in the same call) and the basis's layout (``cost_layout``:
    ``coef_t``, ``starts``).

    The spline comes in local form (``spline.SplineBasis``: ``piece``, ``coef``, ``slopes``): each sample is a
    cubic Hermite piece of two knot values and two knot slopes, so a sample costs a dozen products whatever
    the knot count. The slope products run over each row's ``band`` (``SplineBasis.band``), so a long route's
    hundreds of knots cost O(knots x band), not O(knots^2).
    ``alpha`` NaN means no safety term; ``paper`` the two-sided A. Same formulas as the numpy reference, and
    every sum in the same order as the single-pass kernel this replaced, so the optimiser's iterates are the same
    bit for bit. The work is a sequence of passes over the samples: the samples' values (``_sample_pass``,
    ``_grid_rows``), the circles (``_circle_pass``), each sample's share of the sums (``_sum_shares``) and of the
    gradient (``_gradient_shares``), every one a loop the compiler vectorises (``VECTOR``); the sums themselves
    stay scalar loops in sample order (the bits of one pass). ``docs/bench/kernel_eval.py`` times an evaluation.
    """
    s_count = len(piece)
    m = y.shape[0]
    xmin, ymin, xmax, ymax = bounds[0], bounds[1], bounds[2], bounds[3]
    _slope_products(slopes, band, y, knot)
    for j in range(m):  # the knot values and slopes by rows: what the sample pass gathers from
        kv[0, j] = y[j, 0]
        kv[1, j] = y[j, 1]
        kv[2, j] = knot[j, 0]
        kv[3, j] = knot[j, 1]
    _sample_pass(piece, coef_t, wt, kv[0], kv[1], kv[2], kv[3], work[W_QX], work[W_QY], work[W_VX], work[W_VY],
                 work[W_AX], work[W_AY], work[W_SP], work[W_DS], work[W_A2])
    _grid_rows(work[W_QX], work[W_QY], work[W_ROW], origin[0], origin[1], cell, nx - 1.0, ny - 1.0, float(ny))
    k2 = 2.0 * steep
    _circle_pass(work, s_count, table, cx, cy, cr, inv_inf, k2, beta, gradient, near)
    use_a = not np.isnan(alpha)  # (and a curve of positive length, checked after the sums)
    a_eff = max(alpha, rr)
    need = rr * (1.0 + bmargin)
    _sum_shares(work[W_PHI], work[W_BEST], work[W_BD], work[W_CLEAR], work[W_DS], work[W_TP], work[W_QX],
                work[W_QY], work[W_WALL], work[W_SIDE], work[W_AS], work[W_BS], work[W_Q], work[W_SH], cap, 2.0 * beta,
                xmin, ymin, xmax, ymax, paper, a_eff, rr, bmargin, need)
    length = 0.0
    s2 = 0.0
    t_sum = 0.0
    min_clear = np.inf
    min_wall = np.inf
    a_sum = 0.0
    b_sum = 0.0
    for s in range(s_count):  # the sums, in sample order (one loop: its seven chains of additions overlap)
        length += work[W_DS, s]
        s2 += work[W_A2, s]
        t_sum += work[W_TP, s]
        clear = work[W_CLEAR, s]
        if clear < min_clear:
            min_clear = clear
        wv = work[W_WALL, s]
        if wv < min_wall:
            min_wall = wv
        if use_a:
            a_sum += work[W_AS, s]
        b_sum += work[W_BS, s]  # (a zero where the sample is clear: x + 0 = x)
    use_a = use_a and length > 0
    t_term = t_sum / l0
    r_root = np.sqrt(s2)
    r_term = r_root / l0
    l_term = 0.5 * length / l0
    a_term = a_sum / length if use_a else 0.0
    barrier = bweight * b_sum / l0
    out[T_] = t_term
    out[R_] = r_term
    out[L_] = l_term
    out[A_] = a_term
    out[TOTAL_] = g1 * t_term + g2 * r_term + g3 * l_term + g4 * a_term
    out[BARRIER_] = barrier
    out[LENGTH_] = length
    out[MINCLEAR_] = min(min_clear, min_wall) - rr
    if not gradient:
        return
    do_a = use_a and g4 != 0.0
    do_b = barrier > 0.0
    cr2 = g2 / (r_root * l0) if s2 > 0 else 0.0
    ga4 = 0.0
    if do_a:
        ga4 = g4 / length
    _gradient_shares(coef_t, wt, work[W_SP], work[W_DS], work[W_VX], work[W_VY], work[W_HX], work[W_HY],
                     work[W_PHI], work[W_BD], work[W_BDX], work[W_BDY], work[W_CLEAR], work[W_WALL], work[W_Q],
                     work[W_SH], work[W_SIDE], work[W_AX], work[W_AY], work[W_G0], work[W_G1], work[W_G2], work[W_G3],
                     work[W_G4], work[W_G5], work[W_G6], work[W_G7], do_a, do_b, g1 / l0, 0.5 * g3 / l0, cr2,
                     bweight / l0, ga4, a_eff, paper, a_term, need, rr, bmargin)
    for i in range(m):  # d/d(knot values) through the values (columns 2, 3), and through the slopes (4, 5)
        knot[i, 2] = 0.0
        knot[i, 3] = 0.0
        knot[i, 4] = 0.0
        knot[i, 5] = 0.0
    for p in range(m - 1):  # each knot's sum in sample order: its left piece's samples, then its right piece's
        a0 = knot[p, 2]
        a1 = knot[p, 3]
        a2 = knot[p, 4]
        a3 = knot[p, 5]
        b0 = 0.0
        b1 = 0.0
        b2 = 0.0
        b3 = 0.0
        for s in range(starts[p], starts[p + 1]):
            a0 += work[W_G0, s]
            a1 += work[W_G1, s]
            a2 += work[W_G2, s]
            a3 += work[W_G3, s]
            b0 += work[W_G4, s]
            b1 += work[W_G5, s]
            b2 += work[W_G6, s]
            b3 += work[W_G7, s]
        knot[p, 2] = a0
        knot[p, 3] = a1
        knot[p, 4] = a2
        knot[p, 5] = a3
        knot[p + 1, 2] = b0
        knot[p + 1, 3] = b1
        knot[p + 1, 4] = b2
        knot[p + 1, 5] = b3
    for j in range(m):  # grad = gy + slopes.T @ gs
        grad[j, 0] = knot[j, 2]
        grad[j, 1] = knot[j, 3]
    _slope_transpose(slopes, band, knot, grad)


@njit(**VECTOR)
def _sample_pass(piece, coef_t, wt, y0, y1, k0, k1, qx, qy, vx_, vy_, ax_, ay_, sp_, ds_, a2_):  # noqa: ANN001, ANN202
    """Each sample's point, velocity, acceleration, speed, arc-length weight and weighted squared acceleration from
    its piece's knot values (``y0``, ``y1``) and slopes (``k0``, ``k1``)."""
    for s in range(len(piece)):
        p = piece[s]
        ya = y0[p]
        sa = k0[p]
        yb = y0[p + 1]
        sb = k0[p + 1]
        za = y1[p]
        ta = k1[p]
        zb = y1[p + 1]
        tb = k1[p + 1]
        px = coef_t[0, s] * ya + coef_t[1, s] * sa + coef_t[2, s] * yb + coef_t[3, s] * sb
        vx = coef_t[4, s] * ya + coef_t[5, s] * sa + coef_t[6, s] * yb + coef_t[7, s] * sb
        ax = coef_t[8, s] * ya + coef_t[9, s] * sa + coef_t[10, s] * yb + coef_t[11, s] * sb
        py = coef_t[0, s] * za + coef_t[1, s] * ta + coef_t[2, s] * zb + coef_t[3, s] * tb
        vy = coef_t[4, s] * za + coef_t[5, s] * ta + coef_t[6, s] * zb + coef_t[7, s] * tb
        ay = coef_t[8, s] * za + coef_t[9, s] * ta + coef_t[10, s] * zb + coef_t[11, s] * tb
        qx[s] = px
        qy[s] = py
        vx_[s] = vx
        vy_[s] = vy
        ax_[s] = ax
        ay_[s] = ay
        sp = np.sqrt(vx * vx + vy * vy)
        sp_[s] = sp
        ds_[s] = sp * wt[s]
        a2_[s] = (ax * ax + ay * ay) * wt[s]


@njit(**VECTOR)
def _grid_rows(qx, qy, row, o0, o1, cell, nxf, nyf, nyd):  # noqa: ANN001, ANN202
    """``grid_row`` of every sample, as a float (exact below 2^53)."""
    for s in range(len(qx)):
        ix, iy = grid_cell(qx[s], qy[s], o0, o1, cell, nxf, nyf)
        row[s] = ix * nyd + iy


@njit(cache=True, fastmath=False, nogil=True)
def _circle_pass(work, s_count, table, cx, cy, cr, inv_inf, k2, beta, gradient, near):  # noqa: ANN001, ANN202
    """Each sample's candidate circles (its grid row, ``spatial.NeighborGrid.candidates``): the potential's sum,
    the nearest surface (distance, offset, centre distance; the first of equals) and, with ``gradient``, the
    potential's gradient, into ``work``.

    By blocks of ``CIRCLE_BLOCK`` samples: first the distances (and the nearest surface) of every pair of a
    sample and a circle the potential has not left, into ``near`` (a loop over rows of varying length: scalar);
    then the pairs' sigmoids and gradients (``_sigmoid_pass``, vectorised, ``exp`` as ``fast_exp``); then each
    sample's sums, adding its pairs' terms in the order of the candidates, so the bits are those of one loop over
    the circles with the C library's ``exp``. Without fused multiply-add (``EXP_FMA``) the pairs take ``np.exp``
    one by one, as before."""
    kk = table.shape[1]
    dummy = len(cx) - 1
    b2 = -(2.0 * beta)
    fast = EXP_FMA and 0.0 <= k2 < EXP_FAST_BELOW
    for s0 in range(0, s_count, CIRCLE_BLOCK):
        n = 0
        for s in range(s0, min(s0 + CIRCLE_BLOCK, s_count)):
            px = work[W_QX, s]
            py = work[W_QY, s]
            row = int(work[W_ROW, s])
            best = np.inf
            bdx = 0.0
            bdy = 0.0
            bd = 0.0
            for c in range(kk):
                idx = table[row, c]
                if idx == dummy:  # the rest of the row is padding (spatial.NeighborGrid: candidates come first)
                    break
                dx = px - cx[idx]
                dy = py - cy[idx]
                d = np.sqrt(dx * dx + dy * dy)
                cj = d - cr[idx]
                if cj < best:
                    best = cj
                    bdx = dx
                    bdy = dy
                    bd = d
                inv = inv_inf[idx]
                z = k2 * (d * inv - 1.0)
                if z > SIG_CUT:  # sigmoid below 1e-16 of its peak: no exp for circles the potential has left
                    continue
                near[N_DX, n] = dx
                near[N_DY, n] = dy
                near[N_D, n] = d
                near[N_INV, n] = inv
                near[N_Z, n] = z
                near[N_S, n] = s
                n += 1
            work[W_BEST, s] = best
            work[W_BDX, s] = bdx
            work[W_BDY, s] = bdy
            work[W_BD, s] = bd
            work[W_PHI, s] = 0.0
            work[W_HX, s] = 0.0
            work[W_HY, s] = 0.0
        if fast:  # the pairs' z lie in [-k2, SIG_CUT] (or are NaN, which fast_exp keeps): within fast_exp's range
            _sigmoid_pass(n, near[N_Z], near[N_D], near[N_INV], near[N_DX], near[N_DY], near[N_SIG], near[N_GX],
                          near[N_GY], k2, b2, EXP_TABLE)
            for i in range(n):  # a pair at a circle's centre has a zero gradient: x + 0 = x (no sum here is -0)
                s = int(near[N_S, i])
                work[W_PHI, s] += near[N_SIG, i]
                if gradient:
                    work[W_HX, s] += near[N_GX, i]
                    work[W_HY, s] += near[N_GY, i]
        else:
            for i in range(n):
                s = int(near[N_S, i])
                sig = 1.0 / (1.0 + np.exp(near[N_Z, i]))
                work[W_PHI, s] += sig
                d = near[N_D, i]
                if gradient and d > 0:
                    dphi = b2 * sig * (1.0 - sig) * k2 * near[N_INV, i] / d
                    work[W_HX, s] += dphi * near[N_DX, i]
                    work[W_HY, s] += dphi * near[N_DY, i]


@njit(**VECTOR)
def _sigmoid_pass(n, z_, d_, inv_, dx_, dy_, sig_, gx_, gy_, k2, b2, tab):  # noqa: ANN001, ANN202
    """The first ``n`` pairs' sigmoid 1 / (1 + e^z) and the potential's gradient by the sample (zero at a circle's
    centre), with ``fast_exp`` (1 + z below its range; beyond it the caller takes ``np.exp``)."""
    for i in range(n):
        x = z_[i]
        e = fast_exp(x, tab)
        e = e if abs(x) >= _EXP_TINY else 1.0 + x
        sig = 1.0 / (1.0 + e)
        sig_[i] = sig
        d = d_[i]
        dphi = b2 * sig * (1.0 - sig) * k2 * inv_[i] / d
        gx_[i] = dphi * dx_[i] if d > 0 else 0.0
        gy_[i] = dphi * dy_[i] if d > 0 else 0.0


@njit(**VECTOR)
def _sum_shares(phi_, best_, bd_, clear_, ds_, tp_, qx, qy, wall_, side_, as_, bs_, q_, sh_, cap, tb, xmin, ymin,  # noqa: ANN001, ANN202
                xmax, ymax, paper, a_eff, rr, bmargin, need):
    """Each sample's phi (in place of the potential's sum), clearance (capped; no clearance direction beyond the
    cap), nearest wall and side (``nearest_wall``), and its shares of T, A and the barrier."""
    for s in range(len(phi_)):
        phi = tb * phi_[s]
        phi_[s] = phi
        best = best_[s]
        over = best >= cap
        clear = cap if over else best
        bd_[s] = 0.0 if over else bd_[s]  # (the gradient pass reads a zero direction)
        clear_[s] = clear
        ds = ds_[s]
        tp_[s] = phi * ds
        wv, sd = nearest_wall(qx[s], qy[s], xmin, ymin, xmax, ymax)
        wall_[s] = wv
        side_[s] = sd
        below = a_eff - clear
        below = 0.0 if (not paper and below < 0.0) else below
        q = below / a_eff
        q_[s] = q
        as_[s] = q * q * ds
        ws = wv + rr * bmargin
        short = need - (ws if ws < clear else clear)
        sh = short / rr
        sh_[s] = sh
        bs_[s] = sh * sh * ds if short > 0.0 else 0.0


@njit(**VECTOR)
def _gradient_shares(coef_t, wt, sp_, ds_, vx_, vy_, hx_, hy_, phi_, bd_, bdx_, bdy_, clear_, wall_, q_, sh_,  # noqa: ANN001, ANN202
                     side_, ax_, ay_, g0, g1, g2, g3, g4, g5, g6, g7, do_a, do_b, ct, cl, cr2, cbw, ga4, a_eff, paper,
                     a_term, need, rr, bmargin):
    """Each sample's contributions to the gradient of F + barrier by its piece's two knots (``g0`` .. ``g7``:
    value x, value y, slope x, slope y of the left knot, then of the right): through its point (T, A and the
    barrier's directions), its speed (T, L, A, barrier) and its acceleration (R)."""
    for s in range(len(wt)):
        w = wt[s]
        sp = sp_[s]
        ds = ds_[s]
        ux = vx_[s] / sp if sp > 0 else 0.0
        uy = vy_[s] / sp if sp > 0 else 0.0
        gqx = ct * ds * hx_[s]
        gqy = ct * ds * hy_[s]
        f = ct * phi_[s] * w + cl * w
        bd = bd_[s]
        gcx = bdx_[s] / bd if bd > 0 else 0.0  # the clearance's gradient (zero beyond the cap)
        gcy = bdy_[s] / bd if bd > 0 else 0.0
        clear = clear_[s]
        if do_a:
            below = a_eff - clear
            below = 0.0 if (not paper and below < 0.0) else below
            q = q_[s]  # below / a_eff, from ``_sum_shares``
            a_s = q * q  # (numba's q ** 2)
            ca = ga4 * (ds * (-2.0 * below / (a_eff * a_eff)))
            gqx += ca * gcx
            gqy += ca * gcy
            f += ga4 * (w * (a_s - a_term))
        if do_b:
            ws = wall_[s] + rr * bmargin
            by_wall = ws < clear
            sh = sh_[s]  # (need - closest) / rr, from ``_sum_shares``: its sign is the shortfall's
            short = 0.0 if sh < 0.0 else sh
            # Most samples are clear: their term is a finite zero, which leaves gqx, gqy and f as they are
            # wherever those are not zero (x + 0 = x, either zero's sign); kept there, bit for bit.
            zero = (short == 0.0 and gqx != 0.0 and gqy != 0.0 and f != 0.0 and ds < np.inf and cbw < np.inf
                    and (by_wall or bd < np.inf))
            sd = side_[s]
            cgx = (1.0 if sd == 0 else (-1.0 if sd == 1 else 0.0)) if by_wall else gcx
            cgy = (1.0 if sd == 2 else (-1.0 if sd == 3 else 0.0)) if by_wall else gcy
            cb = cbw * (ds * 2.0 * short * (-1.0 / rr))
            gqx = gqx if zero else gqx + cb * cgx
            gqy = gqy if zero else gqy + cb * cgy
            f = f if zero else f + cbw * (w * short * short)
        gdx = f * ux
        gdy = f * uy
        c2 = cr2 * w
        gax = c2 * ax_[s]
        gay = c2 * ay_[s]
        g0[s] = coef_t[0, s] * gqx + coef_t[4, s] * gdx + coef_t[8, s] * gax
        g1[s] = coef_t[0, s] * gqy + coef_t[4, s] * gdy + coef_t[8, s] * gay
        g2[s] = coef_t[1, s] * gqx + coef_t[5, s] * gdx + coef_t[9, s] * gax
        g3[s] = coef_t[1, s] * gqy + coef_t[5, s] * gdy + coef_t[9, s] * gay
        g4[s] = coef_t[2, s] * gqx + coef_t[6, s] * gdx + coef_t[10, s] * gax
        g5[s] = coef_t[2, s] * gqy + coef_t[6, s] * gdy + coef_t[10, s] * gay
        g6[s] = coef_t[3, s] * gqx + coef_t[7, s] * gdx + coef_t[11, s] * gax
        g7[s] = coef_t[3, s] * gqy + coef_t[7, s] * gdy + coef_t[11, s] * gay


@njit(cache=True, nogil=True, inline="always")
def _same_band(band, i, rows):  # noqa: ANN001, ANN202
    """Rows ``i`` .. ``i + rows - 1`` exist and share row ``i``'s band."""
    if i + rows > len(band):
        return False
    for r in range(i + 1, i + rows):  # noqa: SIM110 - a loop numba compiles (no generator)
        if band[r, 0] != band[i, 0] or band[r, 1] != band[i, 1]:
            return False
    return True


@njit(cache=True, fastmath=False, nogil=True)
def _slope_products(slopes, band, y, knot):  # noqa: ANN001, ANN202
    """The knot slopes ``knot[:, :2] = slopes @ y`` over each row's band. Four rows of one band at a time: eight
    independent sums instead of two chains of additions (each sum still adds in column order: the same bits);
    a dense map's product in 60 % of the time."""
    m = len(band)
    i = 0
    while i < m:
        lo = band[i, 0]
        hi = band[i, 1]
        if _same_band(band, i, 4):
            a0 = 0.0
            a1 = 0.0
            b0 = 0.0
            b1 = 0.0
            c0 = 0.0
            c1 = 0.0
            d0 = 0.0
            d1 = 0.0
            for j in range(lo, hi):
                y0 = y[j, 0]
                y1 = y[j, 1]
                c = slopes[i, j]
                a0 += c * y0
                a1 += c * y1
                c = slopes[i + 1, j]
                b0 += c * y0
                b1 += c * y1
                c = slopes[i + 2, j]
                c0 += c * y0
                c1 += c * y1
                c = slopes[i + 3, j]
                d0 += c * y0
                d1 += c * y1
            knot[i, 0] = a0
            knot[i, 1] = a1
            knot[i + 1, 0] = b0
            knot[i + 1, 1] = b1
            knot[i + 2, 0] = c0
            knot[i + 2, 1] = c1
            knot[i + 3, 0] = d0
            knot[i + 3, 1] = d1
            i += 4
        else:
            a0 = 0.0
            a1 = 0.0
            for j in range(lo, hi):
                c = slopes[i, j]
                a0 += c * y[j, 0]
                a1 += c * y[j, 1]
            knot[i, 0] = a0
            knot[i, 1] = a1
            i += 1


@njit(cache=True, fastmath=False, nogil=True)
def _slope_transpose(slopes, band, knot, grad):  # noqa: ANN001, ANN202
    """``grad += slopes.T @ knot[:, 4:6]`` over each row's band, every ``grad[j]`` summed in row order as one row
    at a time would; four rows of one band per sweep load and store ``grad`` once instead of four times."""
    m = len(band)
    i = 0
    while i < m:
        lo = band[i, 0]
        hi = band[i, 1]
        if _same_band(band, i, 4):
            ga0 = knot[i, 4]
            ga1 = knot[i, 5]
            gb0 = knot[i + 1, 4]
            gb1 = knot[i + 1, 5]
            gc0 = knot[i + 2, 4]
            gc1 = knot[i + 2, 5]
            gd0 = knot[i + 3, 4]
            gd1 = knot[i + 3, 5]
            for j in range(lo, hi):
                sa = slopes[i, j]
                sb = slopes[i + 1, j]
                sc = slopes[i + 2, j]
                sd = slopes[i + 3, j]
                grad[j, 0] = (((grad[j, 0] + sa * ga0) + sb * gb0) + sc * gc0) + sd * gd0
                grad[j, 1] = (((grad[j, 1] + sa * ga1) + sb * gb1) + sc * gc1) + sd * gd1
            i += 4
        else:
            g0 = knot[i, 4]
            g1 = knot[i, 5]
            for j in range(lo, hi):
                c = slopes[i, j]
                grad[j, 0] += c * g0
                grad[j, 1] += c * g1
            i += 1


@njit(cache=True, nogil=True)
def loop_winding_kernel(loop, points, out):  # noqa: ANN001
    """Winding number of the closed polyline ``loop`` (last point == first) around each of ``points`` into
    ``out``: signed crossings of a ray from each point, exactly as ``homotopy._loop_winding`` counts them."""
    n_seg = len(loop) - 1
    lox, loy, hix, hiy = loop_box(loop)
    for k in range(len(points)):
        px = points[k, 0]
        py = points[k, 1]
        out[k] = 0
        if not (px >= lox and px <= hix and py >= loy and py <= hiy):
            continue
        m = 0
        for i in range(n_seg):
            ay = loop[i, 1]
            by = loop[i + 1, 1]
            if ay <= py:
                if by > py:
                    ax = loop[i, 0]
                    cross = (loop[i + 1, 0] - ax) * (py - ay) - (px - ax) * (by - ay)
                    if cross > 0:
                        m += 1
            elif by <= py:
                ax = loop[i, 0]
                cross = (loop[i + 1, 0] - ax) * (py - ay) - (px - ax) * (by - ay)
                if cross < 0:
                    m -= 1
        out[k] = m


@njit(cache=True, nogil=True)
def grid_segment_clearance(a, b, origin, cell, nx, ny, table, cx, cy, cr, out, inside):  # noqa: ANN001
    """Smallest ``distance(segment, centre) - r`` over the grid candidates of every cell segment i touches
    (``segment_grid_gap``), into ``out[i]``; ``inside[i]`` is false (and ``out[i]`` inf) when the segment leaves the
    grid, where the lists prove nothing.

    ``NeighborGrid`` lists in a cell every circle within its margin of any point of the cell, so the result is
    the exact segment clearance wherever it is below that margin (above, it is only an upper bound: the true
    clearance is then at least the margin).
    """
    for i in range(len(a)):
        best, ok = segment_grid_gap(a[i, 0], a[i, 1], b[i, 0], b[i, 1], origin, cell, nx, ny, table, cx, cy, cr,
                                    -np.inf)
        inside[i] = ok
        out[i] = best if ok else np.inf


@njit(cache=True, nogil=True, inline="always")
def segment_grid_gap(ax, ay, bx, by, origin, cell, nx, ny, table, cx, cy, cr, stop):  # noqa: ANN001, ANN201
    """The smallest ``segment_gap`` of the segment (ax, ay)-(bx, by) over the grid candidates of every cell it
    touches, and whether it stays inside the grid (False: inf, nothing measured). Cells are found by conservative
    rasterisation (per column, the segment's y-range widened by a rounding slack), so no touched cell is missed.
    The pass stops at the first gap below ``stop`` (``-inf``: never), returning that gap: the decision-only callers'
    answer (``kernels_routes.segment_below``) with the same cells, candidates and gaps."""
    dummy = len(cx) - 1
    kk = table.shape[1]
    slack = 1e-9
    ua = (ax - origin[0]) / cell
    va = (ay - origin[1]) / cell
    ub = (bx - origin[0]) / cell
    vb = (by - origin[1]) / cell
    for v in (ua, ub):
        if not (v >= 0.0 and v <= nx):
            return np.inf, False
    for v in (va, vb):
        if not (v >= 0.0 and v <= ny):
            return np.inf, False
    best = np.inf
    ex = bx - ax
    ey = by - ay
    den = ex * ex + ey * ey
    u_lo = min(ua, ub)
    u_hi = max(ua, ub)
    c0 = max(int(np.floor(u_lo - slack)), 0)
    c1 = min(int(np.floor(u_hi + slack)), nx - 1)
    for col in range(c0, c1 + 1):
        # The segment's v-range over the column's u-interval (clamped to the segment).
        lo = max(float(col), u_lo)
        hi = min(float(col + 1), u_hi)
        if ub != ua:
            v1 = va + (vb - va) * (lo - ua) / (ub - ua)
            v2 = va + (vb - va) * (hi - ua) / (ub - ua)
        else:
            v1 = va
            v2 = vb
        r0 = max(int(np.floor(min(v1, v2) - slack)), 0)
        r1 = min(int(np.floor(max(v1, v2) + slack)), ny - 1)
        for rw in range(r0, r1 + 1):
            row = col * ny + rw
            for c in range(kk):
                idx = table[row, c]
                if idx == dummy:
                    break
                d = segment_gap(cx[idx] - ax, cy[idx] - ay, ex, ey, den, cr[idx])
                if d < best:
                    best = d
                    if best < stop:
                        return best, True
    return best, True


@njit(cache=True, nogil=True, inline="always")
def tree_walk(pred, node, root, out):  # noqa: ANN001, ANN201
    """``node``, its predecessor, ... up a shortest-path tree to ``root`` (not included) into ``out``; their count,
    -1 when the walk meets an unreached vertex or does not fit."""
    size = 0
    x = node
    while True:
        if size >= len(out):
            return -1
        out[size] = x
        size += 1
        nxt = pred[x]
        if nxt == root:
            return size
        if nxt < 0:
            return -1
        x = nxt


@njit(cache=True, nogil=True)
def route_nodes(pred_s, pred_g, n, u, v, pos, out):  # noqa: ANN001
    """Vertices of the route start ~ u, (u, v), v ~ goal over two shortest-path trees, every revisit cut out
    (``voronoi.RouteSearch.nodes_through`` without the lists): written to ``out``, their count returned, -1
    when a vertex is not reached. ``pos`` (one per vertex, all -1) is scratch and is left all -1."""
    chain = np.empty(len(pred_s), dtype=np.int64)
    c = tree_walk(pred_s, u, n, chain)  # u up the start tree
    if c < 0:
        return -1
    size = 0
    for step in range(c + len(pred_g) + 1):
        if step < c:
            x = chain[c - 1 - step]
        elif step == c:
            x = v
        else:
            nxt = pred_g[x]
            if nxt == n + 1:
                break
            if nxt < 0:
                size = -1
                break
            x = nxt
        p = pos[x]
        if p >= 0:  # a revisit: cut the loop back to the first visit
            for i in range(p + 1, size):
                pos[out[i]] = -1
            size = p + 1
        else:
            pos[x] = size
            out[size] = x
            size += 1
    for i in range(max(size, 0)):
        pos[out[i]] = -1
    if size < 0:
        for i in range(len(pos)):
            pos[i] = -1
    return size


@njit(cache=True, nogil=True)
def brute_segment_clearance(a, b, cx, cy, cr, out):  # noqa: ANN001
    """Exact ``min_c distance(segment i, centre c) - r_c`` over every circle: for the few segments whose
    clearance the grid cannot tell (above its margin), a compiled pass over all circles is cheaper than a
    tree search along a long segment."""
    for i in range(len(a)):
        ax = a[i, 0]
        ay = a[i, 1]
        ex = b[i, 0] - ax
        ey = b[i, 1] - ay
        den = ex * ex + ey * ey
        best = np.inf
        for c in range(len(cx)):
            d = segment_gap(cx[c] - ax, cy[c] - ay, ex, ey, den, cr[c])
            if d < best:
                best = d
        out[i] = best



# ---- L-BFGS, compiled, in reverse communication ----------------------------------------------------------------
# ``lbfgs_tell`` takes f and g at the point it asked for last and writes the next point to ask for: the spline
# driver below calls it with the cost kernel in one compiled loop, a test calls it from Python on closed-form
# functions. Its whole state lives in the arrays below, so a run can stop after any evaluation and go on later.
# Without bounds, L-BFGS-B is L-BFGS: the same direction (two-loop recursion, H0 = s.y / y.y of the newest
# pair), the same line search (More and Thuente's dcsrch with L-BFGS-B's constants, ported from scipy's
# ``_dcsrch.py``), the same first step, memory rule, restarts and stops; so the iterates are scipy's to rounding.
LB_X, LB_G, LB_XT, LB_GT, LB_D = range(5)  # rows of ``vec`` (5, n): iterate, gradient, trial point, its gradient,
# search direction
LBI_PHASE, LBI_ITER, LBI_NMEM, LBI_HEAD, LBI_LS, LBI_BRACKT, LBI_EVALS, LBI_MAXITER, LBI_MAXLS, LBI_STAGE = range(10)
(LBF_F, LBF_FINIT, LBF_GINIT, LBF_STP, LBF_GTEST, LBF_WIDTH, LBF_WIDTH1, LBF_STX, LBF_FX, LBF_GX, LBF_STY, LBF_FY,
 LBF_GY, LBF_STMIN, LBF_STMAX, LBF_FTOL, LBF_GTOL) = range(17)  # ``fst``
LB_RUNNING, LB_FTOL, LB_GTOL, LB_MAXITER, LB_LINESEARCH = range(5)
"""``lbfgs_tell``'s answers: ask again, stopped by the relative decrease of f, by the gradient, by the
iteration cap, or because the line search failed from steepest descent (L-BFGS-B's abnormal termination)."""
WOLFE_C1 = 1e-3  # sufficient decrease, as L-BFGS-B's line search (its "ftol")
WOLFE_C2 = 0.9  # curvature (strong Wolfe), as L-BFGS-B
LS_XTOL = 0.1  # relative width of the bracket below which the line search stops, as L-BFGS-B
STPMAX = 1e10  # L-BFGS-B's largest step without bounds


@njit(cache=True, nogil=True)
def lbfgs_tell(vec, s_mem, y_mem, rho, ist, fst, ft):  # noqa: ANN001
    """Take ``ft`` and ``vec[LB_GT]`` (f and its gradient at ``vec[LB_XT]``), write the next point to evaluate
    to ``vec[LB_XT]`` and return ``LB_RUNNING``, or another ``LB_*`` when the run has ended (the result is
    ``vec[LB_X]``, f ``fst[LBF_F]``). Stops as scipy's L-BFGS-B: ``ist[LBI_MAXITER]`` iterations, largest
    gradient component below ``fst[LBF_GTOL]``, relative decrease of f below ``fst[LBF_FTOL]``."""
    ist[LBI_EVALS] += 1
    x = vec[LB_X]
    g = vec[LB_G]
    xt = vec[LB_XT]
    gt = vec[LB_GT]
    d = vec[LB_D]
    n = len(x)
    if ist[LBI_PHASE] == 0:  # the start point
        x[:] = xt
        g[:] = gt
        fst[LBF_F] = ft
        ist[LBI_PHASE] = 1
        if not np.isfinite(ft):
            return LB_LINESEARCH
        if _max_abs(g) <= fst[LBF_GTOL]:
            return LB_GTOL
        return _new_direction(vec, s_mem, y_mem, rho, ist, fst)
    ist[LBI_LS] += 1
    dgt = 0.0
    for i in range(n):
        dgt += gt[i] * d[i]
    if np.isfinite(ft) and np.isfinite(dgt):
        stp, done = _dcsrch(fst, ist, fst[LBF_STP], ft, dgt)
    else:  # not in L-BFGS-B (its objective is finite): step back towards the best point so far
        stp, done = fst[LBF_STX] + 0.1 * (fst[LBF_STP] - fst[LBF_STX]), False
        fst[LBF_STMAX] = fst[LBF_STP]
    if done:
        return _accept(vec, s_mem, y_mem, rho, ist, fst, ft, dgt)
    if ist[LBI_LS] >= ist[LBI_MAXLS]:  # L-BFGS-B: back to the iterate; restart from steepest descent once
        if ist[LBI_NMEM] == 0:
            return LB_LINESEARCH
        ist[LBI_NMEM] = 0
        ist[LBI_HEAD] = 0
        return _new_direction(vec, s_mem, y_mem, rho, ist, fst)
    fst[LBF_STP] = stp
    _trial(x, d, stp, xt)
    return LB_RUNNING


@njit(cache=True, nogil=True)
def _trial(x, d, stp, xt):  # noqa: ANN001, ANN202
    if stp == 1.0:
        for i in range(len(x)):
            xt[i] = x[i] + d[i]
    else:
        for i in range(len(x)):
            xt[i] = stp * d[i] + x[i]


@njit(cache=True, nogil=True)
def _max_abs(v):  # noqa: ANN001, ANN202
    out = 0.0
    for i in range(len(v)):
        out = max(out, abs(v[i]))
    return out


@njit(cache=True, nogil=True)
def _accept(vec, s_mem, y_mem, rho, ist, fst, f_new, gd):  # noqa: ANN001, ANN202
    """Move to the trial point, test the stops (L-BFGS-B's order), update the memory (skipped where
    s.y <= eps * (-g_old.s), as L-BFGS-B), and ask for the next direction's first trial."""
    x = vec[LB_X]
    g = vec[LB_G]
    xt = vec[LB_XT]
    gt = vec[LB_GT]
    n = len(x)
    stp = fst[LBF_STP]
    gdold = fst[LBF_GINIT]
    f_old = fst[LBF_F]
    fst[LBF_F] = f_new
    ist[LBI_ITER] += 1
    mem = s_mem.shape[0]
    head = ist[LBI_HEAD]
    if stp == 1.0:
        dr = gd - gdold
        ddum = -gdold
    else:
        dr = (gd - gdold) * stp
        ddum = -gdold * stp
    rr = 0.0
    for i in range(n):
        yi = gt[i] - g[i]
        rr += yi * yi
    keep = dr > 2.220446049250313e-16 * ddum and dr > 0.0 and rr > 0.0
    if keep:
        for i in range(n):
            y_mem[head, i] = gt[i] - g[i]
            s_mem[head, i] = xt[i] - x[i]
    x[:] = xt
    g[:] = gt
    if ist[LBI_ITER] >= ist[LBI_MAXITER]:
        return LB_MAXITER
    if _max_abs(g) <= fst[LBF_GTOL]:
        return LB_GTOL
    if f_old - f_new <= fst[LBF_FTOL] * max(abs(f_old), abs(f_new), 1.0):
        return LB_FTOL
    if keep:
        rho[0, head] = 1.0 / dr
        rho[1, head] = dr / rr  # H0's scale while this pair is the newest
        ist[LBI_HEAD] = (head + 1) % mem
        ist[LBI_NMEM] = min(ist[LBI_NMEM] + 1, mem)
    return _new_direction(vec, s_mem, y_mem, rho, ist, fst)


@njit(cache=True, nogil=True)
def _new_direction(vec, s_mem, y_mem, rho, ist, fst):  # noqa: ANN001, ANN202
    """d = -H g by the two-loop recursion, the line search's first step (1, or min(1 / |d|, STPMAX) on the
    first iteration, as L-BFGS-B) and its first trial point; restarts (or ends) where d is not downhill."""
    x = vec[LB_X]
    g = vec[LB_G]
    d = vec[LB_D]
    n = len(x)
    mem = s_mem.shape[0]
    alpha = np.empty(mem)
    while True:
        k = ist[LBI_NMEM]
        for i in range(n):
            d[i] = -g[i]
        newest = (ist[LBI_HEAD] - 1) % mem
        for j in range(k):
            p = (newest - j) % mem
            a = 0.0
            for i in range(n):
                a += s_mem[p, i] * d[i]
            a *= rho[0, p]
            alpha[p] = a
            for i in range(n):
                d[i] -= a * y_mem[p, i]
        if k > 0:
            gamma = rho[1, newest]
            for i in range(n):
                d[i] *= gamma
        for j in range(k - 1, -1, -1):
            p = (newest - j) % mem
            b = 0.0
            for i in range(n):
                b += y_mem[p, i] * d[i]
            b *= rho[0, p]
            for i in range(n):
                d[i] += (alpha[p] - b) * s_mem[p, i]
        dg = 0.0
        dnorm = 0.0
        for i in range(n):
            dg += d[i] * g[i]
            dnorm += d[i] * d[i]
        if dg < 0.0:
            break
        if k == 0:  # L-BFGS-B: the line search is impossible from steepest descent
            return LB_LINESEARCH
        ist[LBI_NMEM] = 0  # refresh the memory and restart
        ist[LBI_HEAD] = 0
    stp = min(1.0 / np.sqrt(dnorm), STPMAX) if ist[LBI_ITER] == 0 else 1.0
    _dcsrch_start(fst, ist, stp, fst[LBF_F], dg)
    ist[LBI_LS] = 0
    _trial(x, d, stp, vec[LB_XT])
    return LB_RUNNING


@njit(cache=True, nogil=True)
def _dcsrch_start(fst, ist, stp, f, g):  # noqa: ANN001, ANN202
    """dcsrch's START: the line search's state for f(0) = ``f``, f'(0) = ``g`` < 0, first step ``stp``."""
    fst[LBF_STP] = stp
    ist[LBI_BRACKT] = 0
    ist[LBI_STAGE] = 1
    fst[LBF_FINIT] = f
    fst[LBF_GINIT] = g
    fst[LBF_GTEST] = WOLFE_C1 * g
    fst[LBF_WIDTH] = STPMAX
    fst[LBF_WIDTH1] = STPMAX / 0.5
    fst[LBF_STX] = 0.0
    fst[LBF_FX] = f
    fst[LBF_GX] = g
    fst[LBF_STY] = 0.0
    fst[LBF_FY] = f
    fst[LBF_GY] = g
    fst[LBF_STMIN] = 0.0
    fst[LBF_STMAX] = stp + 4.0 * stp


@njit(cache=True, nogil=True)
def _dcsrch(fst, ist, stp, f, g):  # noqa: ANN001, ANN202
    """One step of More-Thuente's dcsrch (scipy's ``_dcsrch.DCSRCH._iterate``) after f, f' at ``stp``:
    (next step, False) or (stp, True) when the search is over (converged, or a warning: take the step)."""
    p5 = 0.5
    p66 = 0.66
    ftest = fst[LBF_FINIT] + stp * fst[LBF_GTEST]
    gtest = fst[LBF_GTEST]
    brackt = ist[LBI_BRACKT] == 1
    stmin = fst[LBF_STMIN]
    stmax = fst[LBF_STMAX]
    if ist[LBI_STAGE] == 1 and f <= ftest and g >= 0:
        ist[LBI_STAGE] = 2
    if brackt and (stp <= stmin or stp >= stmax):
        return stp, True  # rounding errors prevent progress
    if brackt and stmax - stmin <= LS_XTOL * stmax:
        return stp, True  # xtol test satisfied
    if stp == STPMAX and f <= ftest and g <= gtest:
        return stp, True
    if stp == 0.0 and (f > ftest or g >= gtest):
        return stp, True
    if f <= ftest and abs(g) <= WOLFE_C2 * -fst[LBF_GINIT]:
        return stp, True  # converged
    stx, fx, gx = fst[LBF_STX], fst[LBF_FX], fst[LBF_GX]
    sty, fy, gy = fst[LBF_STY], fst[LBF_FY], fst[LBF_GY]
    if ist[LBI_STAGE] == 1 and f <= fx and f > ftest:
        stx, fxm, gxm, sty, fym, gym, stp, brackt = _dcstep(
            stx, fx - stx * gtest, gx - gtest, sty, fy - sty * gtest, gy - gtest, stp, f - stp * gtest,
            g - gtest, brackt, stmin, stmax)
        fx = fxm + stx * gtest
        fy = fym + sty * gtest
        gx = gxm + gtest
        gy = gym + gtest
    else:
        stx, fx, gx, sty, fy, gy, stp, brackt = _dcstep(stx, fx, gx, sty, fy, gy, stp, f, g, brackt, stmin, stmax)
    if brackt:
        if abs(sty - stx) >= p66 * fst[LBF_WIDTH1]:
            stp = stx + p5 * (sty - stx)
        fst[LBF_WIDTH1] = fst[LBF_WIDTH]
        fst[LBF_WIDTH] = abs(sty - stx)
        stmin = min(stx, sty)
        stmax = max(stx, sty)
    else:
        stmin = stp + 1.1 * (stp - stx)
        stmax = stp + 4.0 * (stp - stx)
    stp = min(max(stp, 0.0), STPMAX)
    if brackt and (stp <= stmin or stp >= stmax) or (brackt and stmax - stmin <= LS_XTOL * stmax):
        stp = stx
    fst[LBF_STX], fst[LBF_FX], fst[LBF_GX] = stx, fx, gx
    fst[LBF_STY], fst[LBF_FY], fst[LBF_GY] = sty, fy, gy
    fst[LBF_STMIN], fst[LBF_STMAX] = stmin, stmax
    ist[LBI_BRACKT] = 1 if brackt else 0
    return stp, False


@njit(cache=True, nogil=True)
def _dcstep(stx, fx, dx, sty, fy, dy, stp, fp, dp, brackt, stpmin, stpmax):  # noqa: ANN001, ANN202
    """More-Thuente's dcstep (scipy's ``_dcsrch.dcstep``): the safeguarded step and the updated interval."""
    sgnd = np.sign(dp) * np.sign(dx)
    if fp > fx:
        theta = 3.0 * (fx - fp) / (stp - stx) + dx + dp
        s = max(abs(theta), abs(dx), abs(dp))
        gamma = s * np.sqrt((theta / s) ** 2 - (dx / s) * (dp / s))
        if stp < stx:
            gamma = -gamma
        p = (gamma - dx) + theta
        q = ((gamma - dx) + gamma) + dp
        r = p / q
        stpc = stx + r * (stp - stx)
        stpq = stx + ((dx / ((fx - fp) / (stp - stx) + dx)) / 2.0) * (stp - stx)
        stpf = stpc if abs(stpc - stx) <= abs(stpq - stx) else stpc + (stpq - stpc) / 2.0
        brackt = True
    elif sgnd < 0.0:
        theta = 3 * (fx - fp) / (stp - stx) + dx + dp
        s = max(abs(theta), abs(dx), abs(dp))
        gamma = s * np.sqrt((theta / s) ** 2 - (dx / s) * (dp / s))
        if stp > stx:
            gamma = -gamma
        p = (gamma - dp) + theta
        q = ((gamma - dp) + gamma) + dx
        r = p / q
        stpc = stp + r * (stx - stp)
        stpq = stp + (dp / (dp - dx)) * (stx - stp)
        stpf = stpc if abs(stpc - stp) > abs(stpq - stp) else stpq
        brackt = True
    elif abs(dp) < abs(dx):
        theta = 3 * (fx - fp) / (stp - stx) + dx + dp
        s = max(abs(theta), abs(dx), abs(dp))
        gamma = s * np.sqrt(max(0.0, (theta / s) ** 2 - (dx / s) * (dp / s)))
        if stp > stx:
            gamma = -gamma
        p = (gamma - dp) + theta
        q = (gamma + (dx - dp)) + gamma
        r = p / q
        if r < 0 and gamma != 0:
            stpc = stp + r * (stx - stp)
        elif stp > stx:
            stpc = stpmax
        else:
            stpc = stpmin
        stpq = stp + (dp / (dp - dx)) * (stx - stp)
        if brackt:
            stpf = stpc if abs(stpc - stp) < abs(stpq - stp) else stpq
            bound = stp + 0.66 * (sty - stp)
            stpf = min(bound, stpf) if stp > stx else max(bound, stpf)
        else:
            stpf = stpc if abs(stpc - stp) > abs(stpq - stp) else stpq
            stpf = min(max(stpf, stpmin), stpmax)
    elif brackt:
        theta = 3.0 * (fp - fy) / (sty - stp) + dy + dp
        s = max(abs(theta), abs(dy), abs(dp))
        gamma = s * np.sqrt((theta / s) ** 2 - (dy / s) * (dp / s))
        if stp > sty:
            gamma = -gamma
        p = (gamma - dp) + theta
        q = ((gamma - dp) + gamma) + dy
        r = p / q
        stpf = stp + r * (sty - stp)
    elif stp > stx:
        stpf = stpmax
    else:
        stpf = stpmin
    if fp > fx:
        sty = stp
        fy = fp
        dy = dp
    else:
        if sgnd < 0:
            sty = stx
            fy = fx
            dy = dx
        stx = stp
        fx = fp
        dx = dp
    return stx, fx, dx, sty, fy, dy, stpf, brackt


@njit(cache=True, nogil=True)
def spline_lbfgs(piece, coef, slopes, band, wt, base, sigma, origin, cell, nx, ny, table, cx, cy, cr, inv_inf, cap,  # noqa: ANN001
                 bounds, rr, l0, g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin,
                 vec, s_mem, y_mem, rho, ist, fst, max_evals, work, knot, near, kv, coef_t, starts, end_out):
    """Up to ``max_evals`` steps of ``lbfgs_tell`` on F + barrier of the spline through ``base`` (start, via
    points, goal) with the via points moved by ``sigma`` times the variables: the optimiser's inner loop in one
    compiled call. Returns ``lbfgs_tell``'s answer (``LB_RUNNING``: the budget is spent, call again). The cost's
    scratch and layout (``lbfgs_scratch``) are the caller's, kept across the calls of one run: made per call they
    cost a long route's evaluations a fifth more (fresh pages for a few hundred kilobytes). ``end_out`` gets F's
    terms (``cost_kernel``'s ``out``) at each point that becomes the iterate (the start, every accepted step), so
    at the end it holds those of ``vec[LB_X]``: the optimiser's caller need not evaluate its result again (with the
    gradient or without, the terms are the same numbers)."""
    m = base.shape[0]
    y = base.copy()
    grad = np.empty((m, 2))
    out = np.empty(8)
    xt = vec[LB_XT]
    gt = vec[LB_GT]
    status = LB_RUNNING
    for _ in range(max_evals):
        for r in range(1, m - 1):
            y[r, 0] = base[r, 0] + sigma * xt[2 * (r - 1)]
            y[r, 1] = base[r, 1] + sigma * xt[2 * (r - 1) + 1]
        cost_eval(piece, coef, slopes, band, wt, y, origin, cell, nx, ny, table, cx, cy, cr, inv_inf, cap, bounds, rr,
                  l0, g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin, True, out, grad, work, knot,
                  near, kv, coef_t, starts)
        for r in range(1, m - 1):
            gt[2 * (r - 1)] = sigma * grad[r, 0]
            gt[2 * (r - 1) + 1] = sigma * grad[r, 1]
        moved = ist[LBI_PHASE] == 0  # the start point becomes the iterate
        accepted = ist[LBI_ITER]
        status = lbfgs_tell(vec, s_mem, y_mem, rho, ist, fst, out[TOTAL_] + out[BARRIER_])
        if moved or ist[LBI_ITER] != accepted:  # this evaluation's point is now ``vec[LB_X]``
            end_out[:] = out
        if status != LB_RUNNING:
            break
    return status


@njit(cache=True, nogil=True)
def dense_spline(points, slopes, knots, n_fine, spacing, max_points):  # noqa: ANN001
    """``spline.dense_polyline`` compiled: the spline through ``points`` (knot slopes ``slopes``) sampled at
    ``n_fine`` equal parameter steps for its arc length, then at about every ``spacing`` of arc length."""
    m = len(knots)
    t_fine = _linspace(0.0, 1.0, n_fine)
    fine = _hermite_values(points, slopes, knots, t_fine)
    arc = np.zeros(n_fine)
    for i in range(1, n_fine):
        dx = fine[i, 0] - fine[i - 1, 0]
        dy = fine[i, 1] - fine[i - 1, 1]
        arc[i] = arc[i - 1] + np.sqrt(dx * dx + dy * dy)
    n = int(min(max(np.ceil(arc[-1] / spacing), m), max_points))
    at = _linspace(0.0, arc[-1], n + 1)
    t = np.empty(n + 1)
    j = 0
    for i in range(n + 1):  # np.interp(at, arc, t_fine) for ascending ``at``, by one walk
        x = at[i]
        while j < n_fine - 2 and arc[j + 1] <= x:
            j += 1
        if x >= arc[n_fine - 1]:
            t[i] = t_fine[n_fine - 1]
        else:
            t[i] = (t_fine[j + 1] - t_fine[j]) / (arc[j + 1] - arc[j]) * (x - arc[j]) + t_fine[j]
    out = _hermite_values(points, slopes, knots, t)
    out[0, 0] = points[0, 0]
    out[0, 1] = points[0, 1]
    out[n, 0] = points[m - 1, 0]
    out[n, 1] = points[m - 1, 1]
    return out


@njit(cache=True, nogil=True)
def _linspace(a, b, num):  # noqa: ANN001, ANN202
    """np.linspace(a, b, num) (numpy's formula: a + i * step, the last exactly b)."""
    out = np.empty(num)
    div = num - 1
    step = (b - a) / div if div > 0 else 0.0
    for i in range(num):
        out[i] = a + i * step
    if num > 1:
        out[num - 1] = b
    return out


@njit(cache=True, nogil=True)
def _hermite_values(points, slopes, knots, t):  # noqa: ANN001, ANN202
    """The cubic Hermite pieces through ``points`` with ``slopes`` at ascending parameters ``t``."""
    m = len(knots)
    out = np.empty((len(t), 2))
    p = 0
    for i in range(len(t)):
        while p < m - 2 and t[i] >= knots[p + 1]:
            p += 1
        h = knots[p + 1] - knots[p]
        u = (t[i] - knots[p]) / h
        u2 = u * u
        u3 = u2 * u
        c00 = 2 * u3 - 3 * u2 + 1
        c10 = h * (u3 - 2 * u2 + u)
        c01 = 3 * u2 - 2 * u3
        c11 = h * (u3 - u2)
        for k in range(2):
            out[i, k] = c00 * points[p, k] + c10 * slopes[p, k] + c01 * points[p + 1, k] + c11 * slopes[p + 1, k]
    return out


@njit(cache=True, nogil=True)
def spline_basis(knots, per):  # noqa: ANN001
    """``spline.SplineBasis.create``'s samples compiled: parameters ``per[i]`` to a piece (and the last knot),
    their trapezoid weights, pieces and Hermite coefficients (the slopes' map stays numpy's, one small solve)."""
    m = len(knots)
    count = 1
    for i in range(m - 1):
        count += per[i]
    t = np.empty(count)
    piece = np.empty(count, dtype=np.int64)
    k = 0
    for i in range(m - 1):
        h = knots[i + 1] - knots[i]
        for j in range(per[i]):
            t[k] = knots[i] + (j / per[i]) * h
            piece[k] = i
            k += 1
    t[k] = knots[m - 1]
    piece[k] = m - 2
    w = np.zeros(count)
    for i in range(count - 1):
        half = (t[i + 1] - t[i]) / 2
        w[i] += half
        w[i + 1] += half
    coef = np.empty((count, 12))
    for s in range(count):
        p = piece[s]
        h = knots[p + 1] - knots[p]
        u = (t[s] - knots[p]) / h
        u2 = u * u
        u3 = u2 * u
        coef[s, 0] = 2 * u3 - 3 * u2 + 1
        coef[s, 1] = h * (u3 - 2 * u2 + u)
        coef[s, 2] = 3 * u2 - 2 * u3
        coef[s, 3] = h * (u3 - u2)
        coef[s, 4] = (6 * u2 - 6 * u) / h
        coef[s, 5] = 3 * u2 - 4 * u + 1
        coef[s, 6] = (6 * u - 6 * u2) / h
        coef[s, 7] = 3 * u2 - 2 * u
        coef[s, 8] = (12 * u - 6) / (h * h)
        coef[s, 9] = (6 * u - 4) / h
        coef[s, 10] = (6 - 12 * u) / (h * h)
        coef[s, 11] = (6 * u - 2) / h
    return t, w, piece, coef
