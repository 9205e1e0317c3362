"""The compiled damped Newton optimiser: the Hessian of F + barrier and a Levenberg-Marquardt loop around it.

``cost_hessian`` is the twin of ``optimisation.newton.hessian_numpy`` (a test compares them to rounding, and
both with central differences of the analytic gradient); it works on the spline's local form (each sample a
Hermite piece of y_p, sl_p, y_{p+1}, sl_{p+1}), assembles the Hessian in (knot values, knot slopes) space where
it is banded, and maps it to the knot values with [I; slopes]. ``spline_newton`` is ``newton.newton_numpy``'s
loop compiled, calling ``kernels_jit.cost_kernel`` for F and its gradient: run in chunks (its state lives in
the arrays it is given) so that the caller can ask its deadline and interrupt between them.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from planner_core.kernels_jit import BARRIER_, SIG_CUT, TOTAL_, cost_kernel

# The Newton loop's state: rows of ``vec`` (n,), entries of ``ist`` and ``fst``, its answers.
NV_X, NV_G, NV_XT, NV_GT, NV_P = range(5)
NI_ITER, NI_EVALS, NI_HESS, NI_MAXITER, NI_PHASE, NI_REJECTS, NI_MAXREJ, NI_STATUS = range(8)
NF_F, NF_FT, NF_LAM, NF_NU, NF_FTOL, NF_GTOL, NF_XTOL, NF_LAMBDA0 = range(8)
NT_RUNNING, NT_CONVERGED, NT_MAXITER, NT_STALLED = range(4)
HESS_WORK = 2  # a Hessian costs about two cost evaluations of a chunk's budget


@njit(cache=True, fastmath=False, nogil=True)
def cost_hessian(piece, coef, slopes, wt, y, origin, cell, nx, ny, table, cx, cy, cr, inv_inf, cap,  # noqa: ANN001
                 bounds, rr, l0, g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin, hess):
    """The Hessian of F + barrier with respect to the knot values ``y`` (m, 2) into ``hess`` (2m, 2m), index
    ``2 j + k``: the same arguments as ``cost_kernel`` (the grid's candidates, the same cut of far sigmoids)."""
    s_count = len(piece)
    m = y.shape[0]
    kk = table.shape[1]
    dummy = len(cx) - 1
    xmin, ymin, xmax, ymax = bounds[0], bounds[1], bounds[2], bounds[3]
    sl = np.zeros((m, 2))
    for i in range(m):
        for j in range(m):
            c = slopes[i, j]
            sl[i, 0] += c * y[j, 0]
            sl[i, 1] += c * y[j, 1]
    k2 = 2.0 * steep
    need = rr * (1.0 + bmargin)
    use_a = not np.isnan(alpha)
    a_eff = max(alpha, rr)
    # Pass 1: per sample the geometry and h(q)'s parts.
    dq = np.empty((s_count, 2))
    dd = np.empty((s_count, 2))
    sp = np.empty(s_count)
    phi = np.empty(s_count)
    gp = np.zeros((s_count, 2))
    hp = np.zeros((s_count, 3))  # the potential's Hessian: xx, xy, yy
    clear = np.empty(s_count)
    un = np.zeros((s_count, 2))  # the clearance's gradient (0 beyond the cap)
    ic = np.zeros(s_count)  # 1 / distance to the nearest circle (its curvature), 0 beyond the cap
    wall = np.empty(s_count)
    side = np.empty(s_count, dtype=np.int64)
    length = 0.0
    s2 = 0.0
    for s in range(s_count):
        p = piece[s]
        qq = np.empty(2)
        for k in range(2):
            ya = y[p, k]
            sa = sl[p, k]
            yb = y[p + 1, k]
            sb = sl[p + 1, k]
            qq[k] = coef[s, 0] * ya + coef[s, 1] * sa + coef[s, 2] * yb + coef[s, 3] * sb
            dq[s, k] = coef[s, 4] * ya + coef[s, 5] * sa + coef[s, 6] * yb + coef[s, 7] * sb
            dd[s, k] = coef[s, 8] * ya + coef[s, 9] * sa + coef[s, 10] * yb + coef[s, 11] * sb
        px = qq[0]
        py = qq[1]
        v = np.sqrt(dq[s, 0] * dq[s, 0] + dq[s, 1] * dq[s, 1])
        sp[s] = v
        length += v * wt[s]
        s2 += (dd[s, 0] * dd[s, 0] + dd[s, 1] * dd[s, 1]) * wt[s]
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
        for c in range(kk):
            idx = table[row, c]
            if idx == dummy:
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
            if z > SIG_CUT:
                continue
            sig = 1.0 / (1.0 + np.exp(z))
            sig_sum += sig
            if d > 0:
                ux = dx / d
                uy = dy / d
                d1 = -(2.0 * beta) * sig * (1.0 - sig) * k2 * inv
                d2 = (2.0 * beta) * sig * (1.0 - sig) * (1.0 - 2.0 * sig) * (k2 * inv) * (k2 * inv)
                cv = d1 / d
                gp[s, 0] += d1 * ux
                gp[s, 1] += d1 * uy
                hp[s, 0] += d2 * ux * ux + cv * (1.0 - ux * ux)
                hp[s, 1] += (d2 - cv) * ux * uy
                hp[s, 2] += d2 * uy * uy + cv * (1.0 - uy * uy)
        phi[s] = (2.0 * beta) * sig_sum
        if best >= cap:
            clear[s] = cap
        else:
            clear[s] = best
            if bd > 0:
                un[s, 0] = bdx / bd
                un[s, 1] = bdy / bd
                ic[s] = 1.0 / bd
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
    use_a = use_a and length > 0 and g4 != 0.0
    a_sum = 0.0
    if use_a:
        for s in range(s_count):
            below = a_eff - clear[s]
            if not paper and below < 0.0:
                below = 0.0
            a_sum += (below / a_eff) ** 2 * sp[s] * wt[s]
    a_term = a_sum / length if use_a else 0.0
    r_root = np.sqrt(s2)
    hdd_c = g2 / (l0 * r_root) if (s2 > 0 and g2 != 0.0) else 0.0
    # Pass 2: per sample the 8 x 8 block in the local (y_p, sl_p, y_p+1, sl_p+1) x (x, y) variables.
    m2 = 2 * m
    hz = np.zeros((3, m2, m2))  # coordinate pairs xx, xy, yy in (values, slopes) space
    g_len = np.zeros((m2, 2))  # gradients in (values, slopes) space: length, A's numerator, S
    g_num = np.zeros((m2, 2))
    g_s = np.zeros((m2, 2))
    cb = bweight / l0
    ca = g4 / length if use_a else 0.0
    hqq = np.empty(3)
    zi = np.empty(4, dtype=np.int64)
    for s in range(s_count):
        w = wt[s]
        v = sp[s]
        ds = v * w
        ux = dq[s, 0] / v if v > 0 else 0.0
        uy = dq[s, 1] / v if v > 0 else 0.0
        h = (g1 / l0) * phi[s] + 0.5 * g3 / l0
        ghx = (g1 / l0) * gp[s, 0]
        ghy = (g1 / l0) * gp[s, 1]
        hxx = (g1 / l0) * hp[s, 0]
        hxy = (g1 / l0) * hp[s, 1]
        hyy = (g1 / l0) * hp[s, 2]
        nx_ = un[s, 0]
        ny_ = un[s, 1]
        kc = ic[s]
        ws = wall[s] + rr * bmargin
        by_wall = ws < clear[s]
        short = need - (ws if by_wall else clear[s])
        if short > 0.0:
            short /= rr
            if by_wall:
                sd = side[s]
                gsx = -(1.0 if sd == 0 else (-1.0 if sd == 1 else 0.0)) / rr
                gsy = -(1.0 if sd == 2 else (-1.0 if sd == 3 else 0.0)) / rr
                cs = 0.0
            else:
                gsx = -nx_ / rr
                gsy = -ny_ / rr
                cs = -kc / rr  # the short's Hessian: cs (I - n n^T)
            h += cb * short * short
            ghx += cb * 2.0 * short * gsx
            ghy += cb * 2.0 * short * gsy
            hxx += cb * (2.0 * gsx * gsx + 2.0 * short * cs * (1.0 - nx_ * nx_))
            hxy += cb * (2.0 * gsx * gsy - 2.0 * short * cs * nx_ * ny_)
            hyy += cb * (2.0 * gsy * gsy + 2.0 * short * cs * (1.0 - ny_ * ny_))
        ga_x = 0.0
        ga_y = 0.0
        a_s = 0.0
        if use_a:
            below = a_eff - clear[s]
            act = paper or below > 0.0
            if not act:
                below = 0.0
            a_s = (below / a_eff) ** 2
            h += ca * (a_s - a_term)
            ga_x = -2.0 * below / (a_eff * a_eff) * nx_
            ga_y = -2.0 * below / (a_eff * a_eff) * ny_
            ghx += ca * ga_x
            ghy += ca * ga_y
            if act:
                e2 = 2.0 / (a_eff * a_eff)
                eb = 2.0 * below / (a_eff * a_eff) * kc
                hxx += ca * (e2 * nx_ * nx_ - eb * (1.0 - nx_ * nx_))
                hxy += ca * (e2 * nx_ * ny_ + eb * nx_ * ny_)
                hyy += ca * (e2 * ny_ * ny_ - eb * (1.0 - ny_ * ny_))
        hqq[0] = ds * hxx
        hqq[1] = ds * hxy
        hqq[2] = ds * hyy
        hv = w * h / v if v > 0 else 0.0
        p = piece[s]
        zi[0] = p
        zi[1] = m + p
        zi[2] = p + 1
        zi[3] = m + p + 1
        for pair in range(3):
            k = 0 if pair < 2 else 1
            lc = 0 if pair == 0 else 1
            gk = ghx if k == 0 else ghy
            gl = ghx if lc == 0 else ghy
            uk = ux if k == 0 else uy
            ul = ux if lc == 0 else uy
            qv_kl = w * gk * ul  # d2 f / dq_k dv_l
            qv_lk = w * gl * uk
            vv = hv * ((1.0 if k == lc else 0.0) - uk * ul)
            hd = hdd_c * w if k == lc else 0.0
            qq_ = hqq[pair]
            for a in range(4):
                ta = qq_ * coef[s, a] + qv_lk * coef[s, 4 + a]
                va = qv_kl * coef[s, a] + vv * coef[s, 4 + a]
                da = hd * coef[s, 8 + a]
                za = zi[a]
                for b in range(4):
                    hz[pair, za, zi[b]] += ta * coef[s, b] + va * coef[s, 4 + b] + da * coef[s, 8 + b]
        if use_a:
            for a in range(4):
                za = zi[a]
                g_len[za, 0] += w * ux * coef[s, 4 + a]
                g_len[za, 1] += w * uy * coef[s, 4 + a]
                g_num[za, 0] += ds * ga_x * coef[s, a] + w * a_s * ux * coef[s, 4 + a]
                g_num[za, 1] += ds * ga_y * coef[s, a] + w * a_s * uy * coef[s, 4 + a]
        if hdd_c != 0.0:
            for a in range(4):
                za = zi[a]
                g_s[za, 0] += 2.0 * w * dd[s, 0] * coef[s, 8 + a]
                g_s[za, 1] += 2.0 * w * dd[s, 1] * coef[s, 8 + a]
    # Map (values, slopes) -> values: H = P^T Z P with P = [I; slopes]; Z's slope columns are banded.
    for pair in range(3):
        k = 0 if pair < 2 else 1
        lc = 0 if pair == 0 else 1
        zp = np.zeros((m2, m))  # Z P
        for r in range(m2):
            kr = r % m
            for j in range(m):
                zp[r, j] = hz[pair, r, j]
            for i in range(max(0, kr - 1), min(m, kr + 2)):
                zri = hz[pair, r, m + i]
                if zri != 0.0:
                    for j in range(m):
                        zp[r, j] += zri * slopes[i, j]
        for a in range(m):
            for j in range(m):
                acc = zp[a, j]
                for i in range(m):
                    acc += slopes[i, a] * zp[m + i, j]
                hess[2 * a + k, 2 * j + lc] = acc
                if pair == 1:
                    hess[2 * j + lc, 2 * a + k] = acc
    # The global low-rank parts: R's - g2 / (4 l0 S^1.5) grad S grad S^T, A's - (gA gL^T + gL gA^T) / length.
    if hdd_c != 0.0:
        vs = _to_values(g_s, slopes)
        c = -g2 / (4.0 * l0 * s2 * r_root)
        for i in range(m2):
            for j in range(m2):
                hess[i, j] += c * vs[i] * vs[j]
    if use_a:
        vl = _to_values(g_len, slopes)
        vn = _to_values(g_num, slopes)
        for i in range(m2):
            vn[i] = (vn[i] - a_term * vl[i]) / length  # grad A
        for i in range(m2):
            for j in range(m2):
                hess[i, j] -= ca * (vn[i] * vl[j] + vl[i] * vn[j])


@njit(cache=True, nogil=True)
def _to_values(gz, slopes):  # noqa: ANN001, ANN202
    """A gradient in (values, slopes) space (2m, 2) as one over the values, flat (2m,): gy + slopes^T gs."""
    m = slopes.shape[0]
    out = np.empty(2 * m)
    for j in range(m):
        for k in range(2):
            acc = gz[j, k]
            for i in range(m):
                acc += slopes[i, j] * gz[m + i, k]
            out[2 * j + k] = acc
    return out


@njit(cache=True, nogil=True)
def cholesky(a, out):  # noqa: ANN001
    """Lower Cholesky factor of the symmetric ``a`` into ``out``; False when ``a`` is not positive definite."""
    n = a.shape[0]
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= out[j, k] * out[j, k]
        if not s > 0.0:  # also NaN
            return False
        d = np.sqrt(s)
        out[j, j] = d
        for i in range(j + 1, n):
            t = a[i, j]
            for k in range(j):
                t -= out[i, k] * out[j, k]
            out[i, j] = t / d
        for i in range(j):
            out[i, j] = 0.0
    return True


@njit(cache=True, nogil=True)
def chol_solve(low, b, out):  # noqa: ANN001
    """(L L^T)^-1 b into ``out``."""
    n = len(b)
    for i in range(n):
        t = b[i]
        for k in range(i):
            t -= low[i, k] * out[k]
        out[i] = t / low[i, i]
    for i in range(n - 1, -1, -1):
        t = out[i]
        for k in range(i + 1, n):
            t -= low[k, i] * out[k]
        out[i] = t / low[i, i]


@njit(cache=True, nogil=True)
def _evaluate(piece, coef, slopes, wt, base, sigma, x, origin, cell, nx, ny, table, cx, cy, cr,  # noqa: ANN001, ANN202
              inv_inf, cap, bounds, rr, l0, g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin, g_out,
              y, grad, out):
    """F + barrier at the variables ``x`` (knots = base + sigma x), its gradient in x into ``g_out``."""
    m = base.shape[0]
    for r in range(1, m - 1):
        y[r, 0] = base[r, 0] + sigma * x[2 * (r - 1)]
        y[r, 1] = base[r, 1] + sigma * x[2 * (r - 1) + 1]
    cost_kernel(piece, coef, slopes, wt, y, origin, cell, nx, ny, table, cx, cy, cr, inv_inf, cap, bounds, rr, l0,
                g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin, True, out, grad)
    for r in range(1, m - 1):
        g_out[2 * (r - 1)] = sigma * grad[r, 0]
        g_out[2 * (r - 1) + 1] = sigma * grad[r, 1]
    return out[TOTAL_] + out[BARRIER_]


@njit(cache=True, nogil=True)
def _hessian(piece, coef, slopes, wt, base, sigma, x, origin, cell, nx, ny, table, cx, cy, cr,  # noqa: ANN001, ANN202
             inv_inf, cap, bounds, rr, l0, g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin, h_out,
             y, hy):
    """The Hessian in the variables x (the free knots' rows and columns of the knots' one, times sigma^2)."""
    m = base.shape[0]
    for r in range(1, m - 1):
        y[r, 0] = base[r, 0] + sigma * x[2 * (r - 1)]
        y[r, 1] = base[r, 1] + sigma * x[2 * (r - 1) + 1]
    cost_hessian(piece, coef, slopes, wt, y, origin, cell, nx, ny, table, cx, cy, cr, inv_inf, cap, bounds, rr, l0,
                 g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin, hy)
    n = h_out.shape[0]
    s2 = sigma * sigma
    for i in range(n):
        for j in range(n):
            h_out[i, j] = s2 * hy[2 + i, 2 + j]


@njit(cache=True, nogil=True)
def spline_newton(piece, coef, slopes, wt, base, sigma, origin, cell, nx, ny, table, cx, cy, cr, inv_inf, cap,  # noqa: ANN001
                  bounds, rr, l0, g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin,
                  vec, hmat, ist, fst, max_work):
    """Up to ``max_work`` units (a cost evaluation 1, a Hessian ``HESS_WORK``) of ``newton.newton_numpy``'s
    Levenberg-Marquardt loop on F + barrier of the spline through ``base`` moved by ``sigma`` times the
    variables (``vec[NV_X]``, zero at the start). Returns ``NT_RUNNING`` when the budget is spent (call again
    with the same arrays) or why it stopped."""
    m = base.shape[0]
    n = hmat.shape[0]
    y = base.copy()
    grad = np.empty((m, 2))
    out = np.empty(8)
    hy = np.empty((2 * m, 2 * m))
    low = np.empty((n, n))
    damped = np.empty((n, n))
    x = vec[NV_X]
    g = vec[NV_G]
    xt = vec[NV_XT]
    gt = vec[NV_GT]
    p = vec[NV_P]
    work = 0
    if ist[NI_PHASE] == 0:  # the start: F, gradient and Hessian at x
        fst[NF_F] = _evaluate(piece, coef, slopes, wt, base, sigma, x, origin, cell, nx, ny, table, cx, cy, cr,
                              inv_inf, cap, bounds, rr, l0, g1, g2, g3, g4, alpha, paper, steep, beta, bweight,
                              bmargin, g, y, grad, out)
        ist[NI_EVALS] += 1
        _hessian(piece, coef, slopes, wt, base, sigma, x, origin, cell, nx, ny, table, cx, cy, cr, inv_inf, cap,
                 bounds, rr, l0, g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin, hmat, y, hy)
        ist[NI_HESS] += 1
        work += 1 + HESS_WORK
        big = 0.0
        for i in range(n):
            big = max(big, abs(hmat[i, i]))
        fst[NF_LAM] = fst[NF_LAMBDA0] * max(big, 1e-300)
        fst[NF_NU] = 2.0
        ist[NI_PHASE] = 1
    while True:
        if ist[NI_ITER] >= ist[NI_MAXITER]:
            ist[NI_STATUS] = NT_MAXITER
            return NT_MAXITER
        gmax = 0.0
        for i in range(n):
            gmax = max(gmax, abs(g[i]))
        if gmax <= fst[NF_GTOL]:
            ist[NI_STATUS] = NT_CONVERGED
            return NT_CONVERGED
        if work >= max_work:
            return NT_RUNNING
        lam = fst[NF_LAM]
        for i in range(n):
            for j in range(n):
                damped[i, j] = hmat[i, j]
            damped[i, i] += lam
        if not cholesky(damped, low):
            if _reject(ist, fst):
                return NT_STALLED
            continue
        chol_solve(low, g, p)
        pred = 0.0
        for i in range(n):
            p[i] = -p[i]
            hp = 0.0
            for j in range(n):
                hp += hmat[i, j] * p[j]
            pred -= g[i] * p[i] + 0.5 * p[i] * hp
        for i in range(n):
            xt[i] = x[i] + p[i]
        ft = _evaluate(piece, coef, slopes, wt, base, sigma, xt, origin, cell, nx, ny, table, cx, cy, cr, inv_inf,
                       cap, bounds, rr, l0, g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin, gt, y, grad,
                       out)
        ist[NI_EVALS] += 1
        work += 1
        f = fst[NF_F]
        rho = (f - ft) / pred if pred > 0 else -1.0
        if np.isfinite(ft) and rho > 0:
            ist[NI_ITER] += 1
            ist[NI_REJECTS] = 0
            drop = f - ft
            pmax = 0.0
            for i in range(n):
                x[i] = xt[i]
                g[i] = gt[i]
                pmax = max(pmax, abs(p[i]))
            fst[NF_F] = ft
            fst[NF_LAM] = lam * max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            fst[NF_NU] = 2.0
            if drop <= fst[NF_FTOL] * max(abs(ft), abs(f), 1.0) or pmax <= fst[NF_XTOL]:
                ist[NI_STATUS] = NT_CONVERGED
                return NT_CONVERGED
            if ist[NI_ITER] >= ist[NI_MAXITER]:
                ist[NI_STATUS] = NT_MAXITER
                return NT_MAXITER
            _hessian(piece, coef, slopes, wt, base, sigma, x, origin, cell, nx, ny, table, cx, cy, cr, inv_inf, cap,
                     bounds, rr, l0, g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin, hmat, y, hy)
            ist[NI_HESS] += 1
            work += HESS_WORK
        elif _reject(ist, fst):
            return NT_STALLED


@njit(cache=True, nogil=True)
def _reject(ist, fst):  # noqa: ANN001, ANN202
    """A rejected step (or a damped Hessian that is not positive definite): more damping. True: give up."""
    ist[NI_REJECTS] += 1
    if ist[NI_REJECTS] >= ist[NI_MAXREJ]:
        ist[NI_STATUS] = NT_STALLED
        return True
    fst[NF_LAM] *= fst[NF_NU]
    fst[NF_NU] *= 2.0
    return False
