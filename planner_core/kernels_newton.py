"""The compiled damped Newton optimiser: the Hessian of F + barrier and a Levenberg-Marquardt loop around it.

``cost_hessian`` is the twin of ``optimisation.newton.hessian_numpy`` (a test compares them to rounding, and
both with central differences of the analytic gradient); it works on the spline's local form (each sample a
Hermite piece of y_p, sl_p, y_{p+1}, sl_{p+1}), assembles the Hessian in (knot values, knot slopes) space where
it is banded, and maps it to the knot values with [I; slopes]. ``spline_newton`` is ``newton.newton_numpy``'s
loop compiled, one ``cost_hessian`` call per point it tries: run in chunks (its state lives in
the arrays it is given) so that the caller can ask its deadline and interrupt between them.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from planner_core.kernels_jit import BARRIER_, SIG_CUT, TOTAL_, grid_row, nearest_wall

# The Newton loop's state: rows of ``vec`` (n,), entries of ``ist`` and ``fst``, its answers.
NV_X, NV_G, NV_XT, NV_GT, NV_P = range(5)
NI_ITER, NI_EVALS, NI_SPARE, NI_MAXITER, NI_PHASE, NI_REJECTS, NI_MAXREJ, NI_STATUS = range(8)
NF_F, NF_MAXSTEP, NF_LAM, NF_NU, NF_FTOL, NF_GTOL, NF_XTOL, NF_LAMBDA0, NF_DOWN, NF_CHOLUP, NF_SCALE = range(11)
LAMBDA_CAP = 1e20  # lambda above this times H's start scale: no positive definite H + lambda I (NaN): give up
NT_RUNNING, NT_CONVERGED, NT_MAXITER, NT_STALLED = range(4)


@njit(cache=True, fastmath=False, nogil=True)
def cost_hessian(piece, coef, slopes, band, wt, y, origin, cell, nx, ny, table, cx, cy, cr, inv_inf, cap,  # noqa: ANN001
                 bounds, rr, l0, g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin, out, grad, hess):
    """``cost_kernel``'s F terms into ``out`` (8,) and gradient into ``grad`` (m, 2) (the same formulas, in one
    pass with the rest), and the Hessian of F + barrier with respect to the knot values ``y`` (m, 2) into
    ``hess`` (2m, 2m), index ``2 j + k``: the same arguments as ``cost_kernel`` (the grid's candidates, the
    same cut of far sigmoids)."""
    s_count = len(piece)
    m = y.shape[0]
    kk = table.shape[1]
    dummy = len(cx) - 1
    xmin, ymin, xmax, ymax = bounds[0], bounds[1], bounds[2], bounds[3]
    sl = np.zeros((m, 2))
    for i in range(m):
        for j in range(band[i, 0], band[i, 1]):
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
    t_sum = 0.0
    min_clear = np.inf
    min_wall = np.inf
    qq = np.empty(2)
    for s in range(s_count):
        p = piece[s]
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
        row = grid_row(px, py, origin, cell, nx, ny)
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
        t_sum += phi[s] * v * wt[s]
        if best >= cap:
            clear[s] = cap
        else:
            clear[s] = best
            if bd > 0:
                un[s, 0] = bdx / bd
                un[s, 1] = bdy / bd
                ic[s] = 1.0 / bd
        wv, sd = nearest_wall(px, py, xmin, ymin, xmax, ymax)
        wall[s] = wv
        side[s] = sd
        min_clear = min(min_clear, clear[s])
        min_wall = min(min_wall, wv)
    a_on = use_a and length > 0
    use_a = a_on and g4 != 0.0
    a_sum = 0.0
    if a_on:
        for s in range(s_count):
            below = a_eff - clear[s]
            if not paper and below < 0.0:
                below = 0.0
            a_sum += (below / a_eff) ** 2 * sp[s] * wt[s]
    a_term = a_sum / length if a_on else 0.0
    r_root = np.sqrt(s2)
    hdd_c = g2 / (l0 * r_root) if (s2 > 0 and g2 != 0.0) else 0.0
    # Pass 2: per sample the 8 x 8 block in the local (y_p, sl_p, y_p+1, sl_p+1) x (x, y) variables.
    m2 = 2 * m
    hz = np.zeros((3, m2, m2))  # coordinate pairs xx, xy, yy in (values, slopes) space
    g_len = np.zeros((m2, 2))  # gradients in (values, slopes) space: length, A's numerator, S
    g_num = np.zeros((m2, 2))
    g_s = np.zeros((m2, 2))
    gz = np.zeros((m2, 2))  # the gradient
    b_sum = 0.0
    cd_c = g2 / (r_root * l0) if s2 > 0 else 0.0
    cb = bweight / l0
    ca = g4 / length if use_a else 0.0
    hqq = np.empty(3)
    zi = np.empty(4, dtype=np.int64)
    loc = np.zeros((3, 4, 4))  # the current piece's block
    cur = piece[0] if s_count else 0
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
            b_sum += short * short * ds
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
        if p != cur:  # samples come piece by piece: add the finished piece's block
            _flush(hz, loc, cur, m)
            cur = p
        # d2 f / dq_k dv_l = w gh_k u_l; the velocity block hv (I - u u^T); R's constant part hd I.
        qvxx = w * ghx * ux
        qvxy = w * ghx * uy
        qvyx = w * ghy * ux
        qvyy = w * ghy * uy
        vxx = hv * (1.0 - ux * ux)
        vxy = -hv * ux * uy
        vyy = hv * (1.0 - uy * uy)
        hd = hdd_c * w
        for a in range(4):
            cqa = coef[s, a]
            cva = coef[s, 4 + a]
            cda = hd * coef[s, 8 + a]
            t0 = hqq[0] * cqa + qvxx * cva  # xx
            v0 = qvxx * cqa + vxx * cva
            t2 = hqq[2] * cqa + qvyy * cva  # yy
            v2 = qvyy * cqa + vyy * cva
            t1 = hqq[1] * cqa + qvyx * cva  # xy
            v1 = qvxy * cqa + vxy * cva
            for b in range(4):  # full rows, branch free (the symmetric halves are added once, in _flush)
                cqb = coef[s, b]
                cvb = coef[s, 4 + b]
                cdb = coef[s, 8 + b]
                loc[0, a, b] += t0 * cqb + v0 * cvb + cda * cdb
                loc[1, a, b] += t1 * cqb + v1 * cvb
                loc[2, a, b] += t2 * cqb + v2 * cvb + cda * cdb
        zi[0] = p
        zi[1] = m + p
        zi[2] = p + 1
        zi[3] = m + p + 1
        gvx = w * h * ux
        gvy = w * h * uy
        gdx = cd_c * w * dd[s, 0]
        gdy = cd_c * w * dd[s, 1]
        for a in range(4):
            za = zi[a]
            gz[za, 0] += coef[s, a] * ds * ghx + coef[s, 4 + a] * gvx + coef[s, 8 + a] * gdx
            gz[za, 1] += coef[s, a] * ds * ghy + coef[s, 4 + a] * gvy + coef[s, 8 + a] * gdy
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
    if s_count:
        _flush(hz, loc, cur, m)
    t_term = t_sum / l0
    r_term = r_root / l0
    l_term = 0.5 * length / l0
    out[0] = t_term
    out[1] = r_term
    out[2] = l_term
    out[3] = a_term
    out[4] = g1 * t_term + g2 * r_term + g3 * l_term + g4 * a_term
    out[5] = bweight * b_sum / l0
    out[6] = length
    out[7] = min(min_clear, min_wall) - rr
    gv = _to_values(gz, slopes)
    for j in range(m):
        grad[j, 0] = gv[2 * j]
        grad[j, 1] = gv[2 * j + 1]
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
        hp = zp[:m].copy()  # + slopes^T Z_s P, row by row (contiguous inner loops)
        for i in range(m):
            for a in range(m):
                c = slopes[i, a]
                if c != 0.0:
                    for j in range(m):
                        hp[a, j] += c * zp[m + i, j]
        for a in range(m):
            for j in range(m):
                hess[2 * a + k, 2 * j + lc] = hp[a, j]
                if pair == 1:
                    hess[2 * j + lc, 2 * a + k] = hp[a, j]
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
def _flush(hz, loc, p, m):  # noqa: ANN001, ANN202
    """Add piece ``p``'s block (local variables y_p, sl_p, y_p+1, sl_p+1) to ``hz`` and clear it."""
    zi = np.empty(4, dtype=np.int64)
    zi[0] = p
    zi[1] = m + p
    zi[2] = p + 1
    zi[3] = m + p + 1
    for pair in range(3):
        for a in range(4):
            for b in range(4):
                hz[pair, zi[a], zi[b]] += loc[pair, a, b]
    loc[:] = 0.0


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
def cholesky(a, lam, out):  # noqa: ANN001
    """The upper Cholesky factor U (``a + lam I = U^T U``) of the symmetric ``a`` into ``out``'s upper
    triangle; False when ``a + lam I`` is not positive definite. Right-looking, so the inner loops are
    contiguous updates (no reductions: LLVM vectorises them without fastmath)."""
    n = a.shape[0]
    for i in range(n):
        for k in range(i, n):
            out[i, k] = a[i, k]
        out[i, i] += lam
    for j in range(n):
        d = out[j, j]
        if not d > 0.0:  # also NaN
            return False
        d = np.sqrt(d)
        out[j, j] = d
        inv = 1.0 / d
        for k in range(j + 1, n):
            out[j, k] *= inv
        for i in range(j + 1, n):
            c = out[j, i]
            if c != 0.0:
                for k in range(i, n):
                    out[i, k] -= c * out[j, k]
    return True


@njit(cache=True, nogil=True)
def chol_solve(up, b, out):  # noqa: ANN001
    """(U^T U)^-1 b into ``out`` for the upper factor ``up`` of ``cholesky``."""
    n = len(b)
    for i in range(n):
        out[i] = b[i]
    for i in range(n):  # U^T z = b
        out[i] /= up[i, i]
        zi = out[i]
        for k in range(i + 1, n):
            out[k] -= up[i, k] * zi
    for i in range(n - 1, -1, -1):  # U x = z
        t = out[i]
        for k in range(i + 1, n):
            t -= up[i, k] * out[k]
        out[i] = t / up[i, i]


@njit(cache=True, nogil=True)
def _evaluate(piece, coef, slopes, band, wt, base, sigma, x, origin, cell, nx, ny, table, cx, cy, cr,  # noqa: ANN001, ANN202
              inv_inf, cap, bounds, rr, l0, g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin, g_out, h_out,
              y, grad, out, hy):
    """F + barrier at the variables ``x`` (knots = base + sigma x), its gradient and Hessian in x (the free
    knots' rows and columns of the knots' ones, times sigma and sigma^2) into ``g_out`` and ``h_out``."""
    m = base.shape[0]
    for r in range(1, m - 1):
        y[r, 0] = base[r, 0] + sigma * x[2 * (r - 1)]
        y[r, 1] = base[r, 1] + sigma * x[2 * (r - 1) + 1]
    cost_hessian(piece, coef, slopes, band, wt, y, origin, cell, nx, ny, table, cx, cy, cr, inv_inf, cap, bounds, rr,
                 l0, g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin, out, grad, hy)
    n = h_out.shape[0]
    s2 = sigma * sigma
    for i in range(n):
        g_out[i] = sigma * grad[1 + i // 2, i % 2]
        for j in range(n):
            h_out[i, j] = s2 * hy[2 + i, 2 + j]
    return out[TOTAL_] + out[BARRIER_]


@njit(cache=True, nogil=True)
def spline_newton(piece, coef, slopes, band, wt, base, sigma, origin, cell, nx, ny, table, cx, cy, cr, inv_inf, cap,  # noqa: ANN001
                  bounds, rr, l0, g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin,
                  vec, hmat, ist, fst, max_evals):
    """Up to ``max_evals`` evaluations (F, gradient and Hessian at a point) of ``newton.newton_numpy``'s
    Levenberg-Marquardt loop on F + barrier of the spline through ``base`` moved by ``sigma`` times the
    variables (``vec[NV_X]``, zero at the start; ``hmat`` (2, n, n): the Hessian at x and at the trial point).
    Returns ``NT_RUNNING`` when the budget is spent (call again with the same arrays) or why it stopped."""
    m = base.shape[0]
    n = hmat.shape[1]
    y = base.copy()
    grad = np.empty((m, 2))
    out = np.empty(8)
    hy = np.empty((2 * m, 2 * m))
    low = np.empty((n, n))
    x = vec[NV_X]
    g = vec[NV_G]
    xt = vec[NV_XT]
    gt = vec[NV_GT]
    p = vec[NV_P]
    h = hmat[0]
    ht = hmat[1]
    evals = 0
    if ist[NI_PHASE] == 0:  # the start: F, gradient and Hessian at x
        fst[NF_F] = _evaluate(piece, coef, slopes, band, wt, base, sigma, x, origin, cell, nx, ny, table, cx, cy, cr,
                              inv_inf, cap, bounds, rr, l0, g1, g2, g3, g4, alpha, paper, steep, beta, bweight,
                              bmargin, g, h, y, grad, out, hy)
        ist[NI_EVALS] += 1
        evals += 1
        big = 0.0
        for i in range(n):
            big = max(big, abs(h[i, i]))
        fst[NF_SCALE] = max(big, 1e-300)
        fst[NF_LAM] = fst[NF_LAMBDA0] * fst[NF_SCALE]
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
        if evals >= max_evals:
            return NT_RUNNING
        lam = fst[NF_LAM]
        if not cholesky(h, lam, low):  # indefinite: more damping (not counted as a rejected step)
            fst[NF_LAM] = lam * fst[NF_CHOLUP]
            if not fst[NF_LAM] <= LAMBDA_CAP * fst[NF_SCALE]:
                ist[NI_STATUS] = NT_STALLED
                return NT_STALLED
            continue
        chol_solve(low, g, p)
        pmax = 0.0
        for i in range(n):
            pmax = max(pmax, abs(p[i]))
        cut = -1.0 if pmax <= fst[NF_MAXSTEP] else -fst[NF_MAXSTEP] / pmax  # no via point moves further
        for i in range(n):
            p[i] *= cut
        pred = 0.0
        for i in range(n):
            hp = 0.0
            for j in range(n):
                hp += h[i, j] * p[j]
            pred -= g[i] * p[i] + 0.5 * p[i] * hp
        for i in range(n):
            xt[i] = x[i] + p[i]
        ft = _evaluate(piece, coef, slopes, band, wt, base, sigma, xt, origin, cell, nx, ny, table, cx, cy, cr, inv_inf,
                       cap, bounds, rr, l0, g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin, gt, ht, y,
                       grad, out, hy)
        ist[NI_EVALS] += 1
        evals += 1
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
                for j in range(n):
                    h[i, j] = ht[i, j]
            fst[NF_F] = ft
            fst[NF_LAM] = lam * max(fst[NF_DOWN], 1.0 - (2.0 * rho - 1.0) ** 3)
            fst[NF_NU] = 2.0
            if drop <= fst[NF_FTOL] * max(abs(ft), abs(f), 1.0) or pmax <= fst[NF_XTOL]:
                ist[NI_STATUS] = NT_CONVERGED
                return NT_CONVERGED
        elif _reject(ist, fst):
            return NT_STALLED


@njit(cache=True, nogil=True)
def _reject(ist, fst):  # noqa: ANN001, ANN202
    """A rejected step: more damping (Nielsen's nu doubling). True: give up."""
    ist[NI_REJECTS] += 1
    if ist[NI_REJECTS] >= ist[NI_MAXREJ]:
        ist[NI_STATUS] = NT_STALLED
        return True
    fst[NF_LAM] *= fst[NF_NU]
    fst[NF_NU] *= 2.0
    return False
