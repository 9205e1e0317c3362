"""The compiled kernels (numba), imported only through ``planner_core.kernels`` once a process turns them on.

Each is the compiled twin of a numpy reference that a test compares it with: ``cost_kernel`` of
``cost.CostFunction._evaluate_numpy``, ``loop_winding_kernel`` of ``homotopy._loop_winding_numpy``,
``route_nodes`` of ``voronoi.RouteSearch.nodes_through``, ``grid_segment_clearance`` and
``brute_segment_clearance`` of ``world.segment_clearance``. ``cache=True`` keeps the machine code beside this
file (or in numba's user cache when that is not writable), so a process loads it instead of compiling.
"""

from __future__ import annotations

import numpy as np
from numba import njit

SIG_CUT = 37.0
"""Where the potential's sigmoid 1 / (1 + e^z) is below 1e-16 of its peak and is skipped (rounding level)."""

# Indices into the kernel's ``out`` vector (the fields of cost.Terms, in order).
T_, R_, L_, A_, TOTAL_, BARRIER_, LENGTH_, MINCLEAR_ = range(8)


@njit(cache=True, fastmath=False, nogil=True)
def cost_kernel(b0, b1, b2, wt, y, origin, cell, nx, ny, table, cx, cy, cr, inv_inf, cap, bounds,  # noqa: ANN001
                rr, l0, g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin, gradient, out, grad):
    """F's terms into ``out`` (8,) and, with ``gradient``, d(F + barrier)/d(knot values) into ``grad`` (m, 2).

    ``alpha`` NaN means no safety term; ``paper`` the two-sided A. Same formulas as the numpy reference.
    """
    s_count, m = b0.shape
    kk = table.shape[1]
    dummy = len(cx) - 1
    xmin, ymin, xmax, ymax = bounds[0], bounds[1], bounds[2], bounds[3]
    # Samples and derivatives: three small products (BLAS), kept for the gradient pass.
    q = np.dot(b0, y)
    dq = np.dot(b1, y)
    dd = np.dot(b2, y)
    speed = np.empty(s_count)
    phi = np.empty(s_count)
    gpx = np.zeros(s_count)
    gpy = np.zeros(s_count)
    clear = np.empty(s_count)
    gcx = np.zeros(s_count)
    gcy = np.zeros(s_count)
    wall = np.empty(s_count)
    side = np.empty(s_count, dtype=np.int64)
    length = 0.0
    t_sum = 0.0
    s2 = 0.0
    min_clear = np.inf
    min_wall = np.inf
    k2 = 2.0 * steep
    use_a = not np.isnan(alpha)  # (and a curve of positive length, checked at the end)
    a_eff = max(alpha, rr)
    a_sum = 0.0
    need = rr * (1.0 + bmargin)
    b_sum = 0.0
    for s in range(s_count):
        px = q[s, 0]
        py = q[s, 1]
        vx = dq[s, 0]
        vy = dq[s, 1]
        ax = dd[s, 0]
        ay = dd[s, 1]
        sp = np.sqrt(vx * vx + vy * vy)
        speed[s] = sp
        ds = sp * wt[s]
        length += ds
        s2 += (ax * ax + ay * ay) * wt[s]
        # Candidate circles of the sample's grid cell (spatial.NeighborGrid.candidates).
        fx = np.floor((px - origin[0]) / cell)
        fy = np.floor((py - origin[1]) / cell)
        ix = 0 if not np.isfinite(fx) else int(min(max(fx, 0.0), nx - 1.0))
        iy = 0 if not np.isfinite(fy) else int(min(max(fy, 0.0), ny - 1.0))
        row = ix * ny + iy
        sig_sum = 0.0
        best = np.inf
        bdx = 0.0
        bdy = 0.0
        bd = 0.0
        hx = 0.0
        hy = 0.0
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
            sig = 1.0 / (1.0 + np.exp(z))
            sig_sum += sig
            if gradient and d > 0:
                dphi = -(2.0 * beta) * sig * (1.0 - sig) * k2 * inv / d
                hx += dphi * dx
                hy += dphi * dy
        bux = bdx / bd if bd > 0 else 0.0
        buy = bdy / bd if bd > 0 else 0.0
        phi[s] = (2.0 * beta) * sig_sum
        gpx[s] = hx
        gpy[s] = hy
        if best >= cap:
            clear[s] = cap
            gcx[s] = 0.0
            gcy[s] = 0.0
        else:
            clear[s] = best
            gcx[s] = bux
            gcy[s] = buy
        t_sum += phi[s] * ds
        w0 = px - xmin
        w1 = xmax - px
        w2 = py - ymin
        w3 = ymax - py
        sd = 0
        wv = w0
        if w1 < wv:
            sd = 1
            wv = w1
        if w2 < wv:
            sd = 2
            wv = w2
        if w3 < wv:
            sd = 3
            wv = w3
        wall[s] = wv
        side[s] = sd
        if clear[s] < min_clear:
            min_clear = clear[s]
        if wv < min_wall:
            min_wall = wv
        if use_a:
            below = a_eff - clear[s]
            if not paper and below < 0.0:
                below = 0.0
            a_sum += (below / a_eff) ** 2 * ds
        ws = wv + rr * bmargin
        short = need - (ws if ws < clear[s] else clear[s])
        if short > 0.0:
            short /= rr
            b_sum += short * short * ds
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
    gq = np.empty((s_count, 2))
    gd = np.empty((s_count, 2))
    ga = np.empty((s_count, 2))
    do_a = use_a and g4 != 0.0
    do_b = barrier > 0.0
    for s in range(s_count):
        w = wt[s]
        sp = speed[s]
        ds = sp * w
        ux = dq[s, 0] / sp if sp > 0 else 0.0
        uy = dq[s, 1] / sp if sp > 0 else 0.0
        gqx = (g1 / l0) * ds * gpx[s]
        gqy = (g1 / l0) * ds * gpy[s]
        f = (g1 / l0) * phi[s] * w + (0.5 * g3 / l0) * w
        if do_a:
            below = a_eff - clear[s]
            if not paper and below < 0.0:
                below = 0.0
            a_s = (below / a_eff) ** 2
            ca = (g4 / length) * (ds * (-2.0 * below / (a_eff * a_eff)))
            gqx += ca * gcx[s]
            gqy += ca * gcy[s]
            f += (g4 / length) * (w * (a_s - a_term))
        if do_b:
            ws = wall[s] + rr * bmargin
            by_wall = ws < clear[s]
            closest = ws if by_wall else clear[s]
            short = need - closest
            if short < 0.0:
                short = 0.0
            short /= rr
            if by_wall:
                sd = side[s]
                cgx = 1.0 if sd == 0 else (-1.0 if sd == 1 else 0.0)
                cgy = 1.0 if sd == 2 else (-1.0 if sd == 3 else 0.0)
            else:
                cgx = gcx[s]
                cgy = gcy[s]
            cb = (bweight / l0) * (ds * 2.0 * short * (-1.0 / rr))
            gqx += cb * cgx
            gqy += cb * cgy
            f += (bweight / l0) * (w * short * short)
        gq[s, 0] = gqx
        gq[s, 1] = gqy
        gd[s, 0] = f * ux
        gd[s, 1] = f * uy
        cr2 = (g2 / (r_root * l0)) * w if s2 > 0 else 0.0
        ga[s, 0] = cr2 * dd[s, 0]
        ga[s, 1] = cr2 * dd[s, 1]
    grad[:, :] = np.dot(b0.T, gq) + np.dot(b1.T, gd) + np.dot(b2.T, ga)


@njit(cache=True, nogil=True)
def loop_winding_kernel(loop, points, out):  # noqa: ANN001
    """Winding number of the closed polyline ``loop`` (last point == first) around each of ``points`` into
    ``out``: signed crossings of a ray from each point, exactly as ``homotopy._loop_winding`` counts them."""
    n_seg = len(loop) - 1
    lox = np.inf
    loy = np.inf
    hix = -np.inf
    hiy = -np.inf
    for i in range(len(loop)):
        lox = min(lox, loop[i, 0])
        loy = min(loy, loop[i, 1])
        hix = max(hix, loop[i, 0])
        hiy = max(hiy, loop[i, 1])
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
    """Smallest ``distance(segment, centre) - r`` over the grid candidates of every cell segment i touches.

    ``NeighborGrid`` lists in a cell every circle within its margin of any point of the cell, so the result is
    the exact segment clearance wherever it is below that margin (above, it is only an upper bound: the true
    clearance is then at least the margin). Cells are found by conservative rasterisation (per column, the
    segment's y-range widened by a rounding slack), so no touched cell is missed. ``inside[i]`` is false when
    the segment leaves the grid, where the lists prove nothing.
    """
    dummy = len(cx) - 1
    kk = table.shape[1]
    slack = 1e-9
    for i in range(len(a)):
        ax = a[i, 0]
        ay = a[i, 1]
        bx = b[i, 0]
        by = b[i, 1]
        ua = (ax - origin[0]) / cell
        va = (ay - origin[1]) / cell
        ub = (bx - origin[0]) / cell
        vb = (by - origin[1]) / cell
        best = np.inf
        ok = True
        for v in (ua, ub):
            if not (v >= 0.0 and v <= nx):
                ok = False
        for v in (va, vb):
            if not (v >= 0.0 and v <= ny):
                ok = False
        inside[i] = ok
        if not ok:
            out[i] = np.inf
            continue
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
                    px = cx[idx] - ax
                    py = cy[idx] - ay
                    t = (px * ex + py * ey) / den if den > 0 else 0.0
                    t = min(max(t, 0.0), 1.0)
                    dx = px - t * ex
                    dy = py - t * ey
                    d = np.sqrt(dx * dx + dy * dy) - cr[idx]
                    if d < best:
                        best = d
        out[i] = best


@njit(cache=True, nogil=True)
def route_nodes(pred_s, pred_g, n, u, v, pos, out):  # noqa: ANN001
    """Vertices of the route start ~ u, (u, v), v ~ goal over two shortest-path trees, every revisit cut out
    (``voronoi.RouteSearch.nodes_through`` without the lists): written to ``out``, their count returned, -1
    when a vertex is not reached. ``pos`` (one per vertex, all -1) is scratch and is left all -1."""
    chain = np.empty(len(pred_s), dtype=np.int64)
    c = 0
    x = u
    while True:  # u up the start tree
        if c >= len(chain):
            return -1
        chain[c] = x
        c += 1
        nxt = pred_s[x]
        if nxt == n:
            break
        if nxt < 0:
            return -1
        x = nxt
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
            px = cx[c] - ax
            py = cy[c] - ay
            t = (px * ex + py * ey) / den if den > 0 else 0.0
            t = min(max(t, 0.0), 1.0)
            dx = px - t * ex
            dy = py - t * ey
            d = np.sqrt(dx * dx + dy * dy) - cr[c]
            if d < best:
                best = d
        out[i] = best

