"""Compiled kernels of the graph build and search (numba), used only once a process turned the kernels on.

Each has a reference that stays in the code and a test that compares the two (``tests/test_roadmap_kernels.py``):
``delaunay`` of Qhull (``scipy.spatial.Delaunay``: the same triangles for points in general position, which the
samples' jitter gives), ``vertex_clearance`` of ``World.clearance``, ``outer_boundary`` of
``sampling.on_outer_boundary``. They live beside the roadmap (not in ``kernels_jit``) and load lazily: a
process that never turns the kernels on never imports numba for them. ``cache=True`` keeps the machine code.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from planner_core.kernels_jit import loop_winding_kernel
from planner_core.kernels_mesh import ring_clearance  # noqa: F401 - the roadmap's point clearance (compiled.py)

_EPS = 2.0**-52


@njit(cache=True, nogil=True)
def _orient(ax, ay, bx, by, cx, cy):  # noqa: ANN001, ANN202
    """Negative when a, b, c turn counter-clockwise (delaunator's sign)."""
    return (ay - cy) * (bx - cx) - (ax - cx) * (by - cy)


@njit(cache=True, nogil=True)
def _in_circle(ax, ay, bx, by, cx, cy, px, py):  # noqa: ANN001, ANN202
    dx = ax - px
    dy = ay - py
    ex = bx - px
    ey = by - py
    fx = cx - px
    fy = cy - py
    ap = dx * dx + dy * dy
    bp = ex * ex + ey * ey
    cp = fx * fx + fy * fy
    return dx * (ey * cp - bp * fy) - dy * (ex * cp - bp * fx) + ap * (ex * fy - ey * fx) < 0.0


@njit(cache=True, nogil=True)
def _circumradius2(ax, ay, bx, by, cx, cy):  # noqa: ANN001, ANN202
    dx = bx - ax
    dy = by - ay
    ex = cx - ax
    ey = cy - ay
    bl = dx * dx + dy * dy
    cl = ex * ex + ey * ey
    den = dx * ey - dy * ex
    if den == 0.0:
        return np.inf
    d = 0.5 / den
    x = (ey * bl - dy * cl) * d
    y = (dx * cl - ex * bl) * d
    return x * x + y * y


@njit(cache=True, nogil=True)
def _pseudo_angle(dx, dy):  # noqa: ANN001, ANN202
    s = abs(dx) + abs(dy)
    if s == 0.0:
        return 0.0
    p = dx / s
    return (3.0 - p) / 4.0 if dy > 0 else (1.0 + p) / 4.0


@njit(cache=True, nogil=True)
def _hash_key(x, y, cx, cy, size):  # noqa: ANN001, ANN202
    return int(math.floor(_pseudo_angle(x - cx, y - cy) * size)) % size


@njit(cache=True, nogil=True)
def _link(half, a, b):  # noqa: ANN001, ANN202
    half[a] = b
    if b != -1:
        half[b] = a


@njit(cache=True, nogil=True)
def _legalize(a, xs, ys, tris, half, hull_tri, hull_prev, hull_start, stack):  # noqa: ANN001, ANN202
    """Flip the edges around the new point until every one is locally Delaunay (delaunator's ``_legalize``)."""
    i = 0
    ar = 0
    while True:
        b = half[a]
        a0 = a - a % 3
        ar = a0 + (a + 2) % 3
        if b == -1:
            if i == 0:
                break
            i -= 1
            a = stack[i]
            continue
        b0 = b - b % 3
        al = a0 + (a + 1) % 3
        bl = b0 + (b + 2) % 3
        p0 = tris[ar]
        pr = tris[a]
        pl = tris[al]
        p1 = tris[bl]
        if _in_circle(xs[p0], ys[p0], xs[pr], ys[pr], xs[pl], ys[pl], xs[p1], ys[p1]):
            tris[a] = p1
            tris[b] = p0
            hbl = half[bl]
            if hbl == -1:  # the flipped edge was on the hull: move the hull's triangle reference
                e = hull_start
                while True:
                    if hull_tri[e] == bl:
                        hull_tri[e] = a
                        break
                    e = hull_prev[e]
                    if e == hull_start:
                        break
            _link(half, a, hbl)
            _link(half, b, half[ar])
            _link(half, ar, bl)
            br = b0 + (b + 1) % 3
            if i < len(stack):
                stack[i] = br
                i += 1
        else:
            if i == 0:
                break
            i -= 1
            a = stack[i]
    return ar


@njit(cache=True, nogil=True)
def _delaunay_halfedges(xs, ys):  # noqa: ANN001, ANN202
    """Triangles (flat, three vertex indices each) and their half-edge twins; (empty, empty) when degenerate."""
    n = len(xs)
    max_tri = max(2 * n - 5, 0)
    tris = np.empty(max_tri * 3, dtype=np.int64)
    half = np.empty(max_tri * 3, dtype=np.int64)
    empty = np.empty(0, dtype=np.int64)
    if n < 3:
        return empty, empty
    min_x, min_y, max_x, max_y = np.inf, np.inf, -np.inf, -np.inf
    for i in range(n):
        min_x = min(min_x, xs[i])
        min_y = min(min_y, ys[i])
        max_x = max(max_x, xs[i])
        max_y = max(max_y, ys[i])
    cx = 0.5 * (min_x + max_x)
    cy = 0.5 * (min_y + max_y)
    # Seed: the point nearest the centre, its nearest point, and the third of smallest circumcircle.
    i0 = 0
    best = np.inf
    for i in range(n):
        d = (xs[i] - cx) ** 2 + (ys[i] - cy) ** 2
        if d < best:
            i0 = i
            best = d
    i1 = -1
    best = np.inf
    for i in range(n):
        if i == i0:
            continue
        d = (xs[i] - xs[i0]) ** 2 + (ys[i] - ys[i0]) ** 2
        if d < best and d > 0:
            i1 = i
            best = d
    if i1 < 0:
        return empty, empty
    i2 = -1
    best = np.inf
    for i in range(n):
        if i in (i0, i1):
            continue
        r = _circumradius2(xs[i0], ys[i0], xs[i1], ys[i1], xs[i], ys[i])
        if r < best:
            i2 = i
            best = r
    if i2 < 0 or not np.isfinite(best):
        return empty, empty  # all collinear
    if _orient(xs[i0], ys[i0], xs[i1], ys[i1], xs[i2], ys[i2]) < 0:
        i1, i2 = i2, i1
    # The seed's circumcentre; points are added in order of their distance to it.
    ax, ay = xs[i0], ys[i0]
    dx, dy = xs[i1] - ax, ys[i1] - ay
    ex, ey = xs[i2] - ax, ys[i2] - ay
    bl, cl = dx * dx + dy * dy, ex * ex + ey * ey
    dd = 0.5 / (dx * ey - dy * ex)
    ccx = ax + (ey * bl - dy * cl) * dd
    ccy = ay + (dx * cl - ex * bl) * dd
    dist = np.empty(n)
    for i in range(n):
        dist[i] = (xs[i] - ccx) ** 2 + (ys[i] - ccy) ** 2
    ids = np.argsort(dist, kind="mergesort")
    size = max(int(math.ceil(math.sqrt(n))), 1)
    hull_prev = np.zeros(n, dtype=np.int64)
    hull_next = np.zeros(n, dtype=np.int64)
    hull_tri = np.zeros(n, dtype=np.int64)
    hull_hash = np.full(size, -1, dtype=np.int64)
    stack = np.empty(max(3 * max_tri, 16), dtype=np.int64)
    hull_start = i0
    hull_next[i0] = i1
    hull_prev[i2] = i1
    hull_next[i1] = i2
    hull_prev[i0] = i2
    hull_next[i2] = i0
    hull_prev[i1] = i0
    hull_tri[i0] = 0
    hull_tri[i1] = 1
    hull_tri[i2] = 2
    hull_hash[_hash_key(xs[i0], ys[i0], ccx, ccy, size)] = i0
    hull_hash[_hash_key(xs[i1], ys[i1], ccx, ccy, size)] = i1
    hull_hash[_hash_key(xs[i2], ys[i2], ccx, ccy, size)] = i2
    tlen = 0
    tris[0], tris[1], tris[2] = i0, i1, i2
    half[0] = half[1] = half[2] = -1
    tlen = 3
    xp, yp = 0.0, 0.0
    for k in range(n):
        i = ids[k]
        x, y = xs[i], ys[i]
        if k > 0 and abs(x - xp) <= _EPS and abs(y - yp) <= _EPS:
            continue  # a near-duplicate point
        xp, yp = x, y
        if i in (i0, i1, i2):
            continue
        # A hull edge visible from the point, found through the angular hash.
        start = 0
        key = _hash_key(x, y, ccx, ccy, size)
        for j in range(size):
            start = hull_hash[(key + j) % size]
            if start != -1 and start != hull_next[start]:
                break
        start = hull_prev[start]
        e = start
        while True:
            q = hull_next[e]
            if _orient(x, y, xs[e], ys[e], xs[q], ys[q]) < 0:
                break
            e = q
            if e == start:
                e = -1
                break
        if e == -1:
            continue  # on the hull within rounding: skipped like a duplicate
        # The first triangle from the point, then the hull walked forward and backward.
        t = tlen
        tris[t], tris[t + 1], tris[t + 2] = e, i, hull_next[e]
        half[t] = -1
        half[t + 1] = -1
        _link(half, t + 2, hull_tri[e])
        tlen += 3
        hull_tri[i] = _legalize(t + 2, xs, ys, tris, half, hull_tri, hull_prev, hull_start, stack)
        hull_tri[e] = t
        nn = hull_next[e]
        while True:
            q = hull_next[nn]
            if not _orient(x, y, xs[nn], ys[nn], xs[q], ys[q]) < 0:
                break
            t = tlen
            tris[t], tris[t + 1], tris[t + 2] = nn, i, q
            _link(half, t, hull_tri[i])
            half[t + 1] = -1
            _link(half, t + 2, hull_tri[nn])
            tlen += 3
            hull_tri[i] = _legalize(t + 2, xs, ys, tris, half, hull_tri, hull_prev, hull_start, stack)
            hull_next[nn] = nn  # removed from the hull
            nn = q
        if e == start:
            while True:
                q = hull_prev[e]
                if not _orient(x, y, xs[q], ys[q], xs[e], ys[e]) < 0:
                    break
                t = tlen
                tris[t], tris[t + 1], tris[t + 2] = q, i, e
                half[t] = -1
                _link(half, t + 1, hull_tri[e])
                _link(half, t + 2, hull_tri[q])
                tlen += 3
                _legalize(t + 2, xs, ys, tris, half, hull_tri, hull_prev, hull_start, stack)
                hull_tri[q] = t
                hull_next[e] = e
                e = q
        hull_start = e
        hull_prev[i] = e
        hull_next[e] = i
        hull_prev[nn] = i
        hull_next[i] = nn
        hull_hash[_hash_key(x, y, ccx, ccy, size)] = i
        hull_hash[_hash_key(xs[e], ys[e], ccx, ccy, size)] = e
    return tris[:tlen], half[:tlen]


@njit(cache=True, nogil=True)
def _drop_flat_hull(pts, simplices, nbr, rel):  # noqa: ANN001, ANN202
    """Remove hull triangles flatter than ``rel`` times the points' extent (three nearly collinear hull points,
    e.g. jittered wall samples), repeatedly, as Qhull's precision handling does; returns the kept rows."""
    m = len(simplices)
    ext = max(pts[:, 0].max() - pts[:, 0].min(), pts[:, 1].max() - pts[:, 1].min())
    tol = rel * ext
    alive = np.ones(m, dtype=np.bool_)
    queue = np.empty(4 * m + 1, dtype=np.int64)
    top = 0
    for t in range(m):
        if nbr[t, 0] < 0 or nbr[t, 1] < 0 or nbr[t, 2] < 0:
            queue[top] = t
            top += 1
    while top > 0:
        top -= 1
        t = queue[top]
        if not alive[t] or (nbr[t, 0] >= 0 and nbr[t, 1] >= 0 and nbr[t, 2] >= 0):
            continue
        a, b, c = simplices[t, 0], simplices[t, 1], simplices[t, 2]
        ux, uy = pts[b, 0] - pts[a, 0], pts[b, 1] - pts[a, 1]
        area2 = abs(ux * (pts[c, 1] - pts[a, 1]) - uy * (pts[c, 0] - pts[a, 0]))
        longest = 0.0
        for u, v in ((a, b), (b, c), (c, a)):
            longest = max(longest, math.hypot(pts[u, 0] - pts[v, 0], pts[u, 1] - pts[v, 1]))
        if longest == 0.0 or area2 / longest >= tol:
            continue
        alive[t] = False
        for k in range(3):
            o = nbr[t, k]
            if o >= 0:
                for j in range(3):
                    if nbr[o, j] == t:
                        nbr[o, j] = -1
                if top < len(queue):
                    queue[top] = o
                    top += 1
    return alive


@njit(cache=True, nogil=True)
def delaunay(pts, flat):  # noqa: ANN001, ANN201
    """Delaunay triangles (T, 3) of ``pts`` (N, 2) and their neighbours (T, 3) as Qhull lays them out:
    ``nbr[t, k]`` is the triangle across the side opposite vertex ``k`` (-1 on the hull). Sweep-hull
    insertion with edge flips (delaunator's algorithm), O(N log N); hull triangles flatter than ``flat`` times
    the extent are dropped. (0, 3) arrays when all points are collinear (Qhull raises there)."""
    tris, half = _delaunay_halfedges(np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1]))
    m = len(tris) // 3
    simplices = tris.reshape(m, 3).copy()
    nbr = np.full((m, 3), -1, dtype=np.int64)
    for t in range(m):
        for j in range(3):
            h = half[3 * t + j]
            if h >= 0:
                nbr[t, (j + 2) % 3] = h // 3  # half-edge j runs from vertex j to j + 1: opposite vertex j + 2
    if m == 0:
        return simplices, nbr
    alive = _drop_flat_hull(pts, simplices, nbr, flat)
    new = np.full(m, -1, dtype=np.int64)
    count = 0
    for t in range(m):
        if alive[t]:
            new[t] = count
            count += 1
    out_s = np.empty((count, 3), dtype=np.int64)
    out_n = np.empty((count, 3), dtype=np.int64)
    for t in range(m):
        if alive[t]:
            r = new[t]
            for k in range(3):
                out_s[r, k] = simplices[t, k]
                o = nbr[t, k]
                out_n[r, k] = new[o] if o >= 0 else -1
    return out_s, out_n


@njit(cache=True, nogil=True)
def grid_point_clearance(p, origin, cell, nx, ny, table, cx, cy, cr, margin, out, sure):  # noqa: ANN001
    """``min_c |p - c| - r_c`` over the grid candidates of each point's cell: exact where it is below the
    grid's ``margin`` (every circle nearer than that is a candidate); ``sure[i]`` false elsewhere and for
    points outside the grid, which the caller measures another way."""
    dummy = len(cx) - 1
    kk = table.shape[1]
    for i in range(len(p)):
        u = (p[i, 0] - origin[0]) / cell
        v = (p[i, 1] - origin[1]) / cell
        if not (u >= 0.0 and u < nx and v >= 0.0 and v < ny):
            out[i] = np.inf
            sure[i] = False
            continue
        row = int(u) * ny + int(v)
        best = np.inf
        for c in range(kk):
            idx = table[row, c]
            if idx == dummy:
                break
            dx = p[i, 0] - cx[idx]
            dy = p[i, 1] - cy[idx]
            d = np.sqrt(dx * dx + dy * dy) - cr[idx]
            if d < best:
                best = d
        out[i] = best
        sure[i] = best < margin


@njit(cache=True, nogil=True)
def grid_buried(p, owner, origin, cell, nx, ny, table, cx, cy, cr, out, sure):  # noqa: ANN001
    """Whether each point lies strictly inside a circle other than its ``owner`` (a row of the world), by the
    grid's candidates (a circle around a point is one of its candidates); ``sure`` false outside the grid."""
    dummy = len(cx) - 1
    kk = table.shape[1]
    for i in range(len(p)):
        u = (p[i, 0] - origin[0]) / cell
        v = (p[i, 1] - origin[1]) / cell
        out[i] = False
        if not (u >= 0.0 and u < nx and v >= 0.0 and v < ny):
            sure[i] = False
            continue
        sure[i] = True
        row = int(u) * ny + int(v)
        for c in range(kk):
            idx = table[row, c]
            if idx == dummy:
                break
            if idx == owner[i]:
                continue
            dx = p[i, 0] - cx[idx]
            dy = p[i, 1] - cy[idx]
            if math.hypot(dx, dy) < cr[idx] * (1 - 1e-9):
                out[i] = True
                break


@njit(cache=True, nogil=True)
def _far_along(p, q, pts, owner, ordinal, slot_circle, spacing, bounds, kappa, n_min, n_max, wall):  # noqa: ANN001, ANN202
    """``VoronoiGraph._far_along_boundary`` for one pair of samples, the same formulas in the same order."""
    op = owner[p]
    oq = owner[q]
    ax, ay, bx, by = pts[p, 0], pts[p, 1], pts[q, 0], pts[q, 1]
    chord = math.hypot(ax - bx, ay - by)
    along = np.inf
    if op == oq and op >= 0:
        r = slot_circle[op, 2]
        n = min(max(math.ceil(2 * np.pi * r / spacing), n_min), n_max)
        k = abs(ordinal[p] - ordinal[q]) % n
        along = r * 2 * np.pi * min(k, n - k) / n
    elif op != oq and op >= 0 and oq >= 0:
        x1, y1, r1 = slot_circle[op, 0], slot_circle[op, 1], slot_circle[op, 2]
        x2, y2, r2 = slot_circle[oq, 0], slot_circle[oq, 1], slot_circle[oq, 2]
        dvx = x2 - x1
        dvy = y2 - y1
        d = math.hypot(dvx, dvy)
        if d <= r1 + r2 and d > abs(r1 - r2):
            x = (d**2 + r1**2 - r2**2) / (2 * d)
            h = math.sqrt(max(r1**2 - x**2, 0.0))
            ux = dvx / d
            uy = dvy / d
            basex = x1 + x * ux
            basey = y1 + x * uy
            nx_ = -uy * h
            ny_ = ux * h
            via1 = math.hypot(ax - (basex + nx_), ay - (basey + ny_)) + math.hypot(basex + nx_ - bx, basey + ny_ - by)
            via2 = math.hypot(ax - (basex - nx_), ay - (basey - ny_)) + math.hypot(basex - nx_ - bx, basey - ny_ - by)
            along = min(via1, via2)
    elif op == wall and oq == wall:
        xmin, ymin, xmax, ymax = bounds[0], bounds[1], bounds[2], bounds[3]
        sa = _side(ax, ay, xmin, ymin, xmax, ymax)
        sb = _side(bx, by, xmin, ymin, xmax, ymax)
        corner_x = xmin if (sa == 0 or sb == 0) else xmax
        corner_y = ymin if (sa == 1 or sb == 1) else ymax
        through = math.hypot(ax - corner_x, ay - corner_y) + math.hypot(corner_x - bx, corner_y - by)
        if sa == sb:
            along = chord
        elif ((sa - sb) % 4 + 4) % 4 == 2:
            along = np.inf
        else:
            along = through
    return along > kappa * chord


@njit(cache=True, nogil=True)
def _side(x, y, xmin, ymin, xmax, ymax):  # noqa: ANN001, ANN202
    """Which workspace edge a wall sample is on (0 left, 1 bottom, 2 right, 3 top; the first of equals)."""
    best = abs(x - xmin)
    side = 0
    for s, v in ((1, abs(y - ymin)), (2, abs(xmax - x)), (3, abs(ymax - y))):
        if v < best:
            best = v
            side = s
    return side


@njit(cache=True, nogil=True)
def build_flags(tri, nbr, alive, vclear, cc, pts, owner, ordinal, slot_circle, spacing, bounds, rr, kappa,  # noqa: ANN001
                n_min, n_max, wall, keep, unsure):
    """``VoronoiGraph._refresh_slots`` over every triangle before its exact segment checks, each edge once (from
    its lower triangle): ``keep`` the edges that pass the vertex, boundary and label tests, ``unsure`` those of
    them whose end clearances do not prove the segment free (1-Lipschitz bound)."""
    for t in range(len(tri)):
        for k in range(3):
            keep[t, k] = False
            unsure[t, k] = False
            n = nbr[t, k]
            if n < t or not alive[t] or not alive[n] or not vclear[t] >= rr or not vclear[n] >= rr:
                continue
            if not _far_along(tri[t, (k + 1) % 3], tri[t, (k + 2) % 3], pts, owner, ordinal, slot_circle, spacing,
                              bounds, kappa, n_min, n_max, wall):
                continue
            keep[t, k] = True
            length = math.hypot(cc[t, 0] - cc[n, 0], cc[t, 1] - cc[n, 1])
            if 0.5 * (vclear[t] + vclear[n] - length) < rr:
                unsure[t, k] = True


@njit(cache=True, nogil=True)
def mirror_flags(nbr, keep, seg):  # noqa: ANN001
    """Copy each edge's flag and segment clearance from its lower triangle to the triangle across it."""
    for t in range(len(nbr)):
        for k in range(3):
            n = nbr[t, k]
            if n <= t:
                continue
            for j in range(3):
                if nbr[n, j] == t:
                    keep[n, j] = keep[t, k]
                    seg[n, j] = seg[t, k]
                    break


@njit(cache=True, nogil=True)
def longest_sides(nbr, cc, lo_x, lo_y, hi_x, hi_y, out):  # noqa: ANN001
    """``VoronoiGraph._update_sides`` over every triangle: the longest Voronoi edge with both ends in the
    bounds shrunk by the robot radius (``lo``, ``hi``), 0 where none."""
    for t in range(len(nbr)):
        best = 0.0
        x, y = cc[t, 0], cc[t, 1]
        if x >= lo_x and x <= hi_x and y >= lo_y and y <= hi_y:
            for k in range(3):
                n = nbr[t, k]
                if n < 0:
                    continue
                u, v = cc[n, 0], cc[n, 1]
                if u >= lo_x and u <= hi_x and v >= lo_y and v <= hi_y:
                    best = max(best, math.hypot(u - x, v - y))
        out[t] = best


@njit(cache=True, nogil=True)
def _at(seq, idx):  # noqa: ANN001, ANN202
    """Item ``idx`` of ``[-1, *seq, -2]`` (the start and the goal around a route's graph vertices)."""
    if idx == 0:
        return -1
    if idx == len(seq) + 1:
        return -2
    return seq[idx - 1]


@njit(cache=True, nogil=True)
def _put(buf, count, node, verts, sx, sy, gx, gy):  # noqa: ANN001, ANN202
    if node == -1:
        buf[count, 0] = sx
        buf[count, 1] = sy
    elif node == -2:
        buf[count, 0] = gx
        buf[count, 1] = gy
    else:
        buf[count, 0] = verts[node, 0]
        buf[count, 1] = verts[node, 1]


@njit(cache=True, nogil=True)
def loop_polyline(nodes, best, verts, sx, sy, gx, gy, buf):  # noqa: ANN001, ANN201
    """The closed loop of route ``nodes`` then route ``best`` backwards, cut to where they differ (their common
    start and end dropped), into ``buf``; returns its point count with the closing point (0 when the routes are
    equal or the loop has fewer than three points)."""
    la = len(nodes) + 2
    lb = len(best) + 2
    if la == lb:
        same = True
        for i in range(len(nodes)):
            if nodes[i] != best[i]:
                same = False
                break
        if same:
            return 0
    shortest = min(la, lb)
    i = 0
    while i < shortest - 1 and _at(nodes, i) == _at(best, i):
        i += 1
    j = 0
    while j < shortest - i - 1 and _at(nodes, la - 1 - j) == _at(best, lb - 1 - j):
        j += 1
    count = 0
    for idx in range(i - 1, min(la - j + 1, la)):
        _put(buf, count, _at(nodes, idx), verts, sx, sy, gx, gy)
        count += 1
    for idx in range(min(lb - j + 1, lb) - 1, i - 2, -1):
        _put(buf, count, _at(best, idx), verts, sx, sy, gx, gy)
        count += 1
    if count < 3:
        return 0
    buf[count, 0] = buf[0, 0]
    buf[count, 1] = buf[0, 1]
    return count + 1


@njit(cache=True, nogil=True)
def loop_turns(nodes, best, verts, sx, sy, gx, gy, refs, buf, out):  # noqa: ANN001, ANN201
    """``homotopy._loop_class`` compiled: the winding numbers around ``refs`` of ``loop_polyline`` into ``out``;
    returns False (``out`` untouched) when the routes are equal or the loop has fewer than three points."""
    n = loop_polyline(nodes, best, verts, sx, sy, gx, gy, buf)
    if n == 0:
        return False
    loop_winding_kernel(buf[:n], refs, out)
    return True


@njit(cache=True, nogil=True)
def stride3_adjacency(keep, nbr, cc, idx, w):  # noqa: ANN001
    """``VoronoiGraph._make_csr`` compiled: triangle t's three sides at ``3 t .. 3 t + 2`` of ``idx`` (the
    neighbour, or t itself where the side is no edge) and ``w`` (the length between circumcentres, or 1)."""
    for t in range(len(keep)):
        for k in range(3):
            j = 3 * t + k
            if keep[t, k]:
                o = nbr[t, k]
                idx[j] = o
                w[j] = np.hypot(cc[o, 0] - cc[t, 0], cc[o, 1] - cc[t, 1])
            else:
                idx[j] = t
                w[j] = 1.0
