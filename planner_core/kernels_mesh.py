"""The compiled local re-triangulation (numba), imported only through ``planner_core.kernels`` once a process
turns the kernels on.

``mesh_replace`` is the compiled twin of ``Triangulation._replace_numpy`` (the reference, which a test compares
it with): the same cavity (the triangles touching a removed sample, and those whose circumcircle a new sample
enters), the same local Delaunay triangulation of the cavity's samples kept where it lies inside the cavity,
the same checks (the cavity tiled to rounding, every side matched) and the same stitching. What it does not
do is look at the whole triangulation: the cavity is found by walking from the removed samples' triangles
and from the triangle each new sample lies in (the triangles whose circumcircle holds a point form a
connected region around it), and the local triangulation is an incremental Bowyer-Watson on those few points
instead of a Qhull call. A kernel that cannot decide (a sample whose triangle it does not know, a walk that
leaves the mesh, a local triangulation that does not tile the cavity) says so and the reference runs.
"""

from __future__ import annotations

import numpy as np
from numba import njit

OK, NO_CAVITY, UNKNOWN_SAMPLE, LOST_WALK, NOT_TILED, UNMATCHED = 0, 1, -1, -2, -3, -4
_EPS = 1e-9  # the reference's barycentric margin (``triangulation._points_in_triangles``)
_SUPER = 1e3  # the super triangle's size, in units of the local points' extent


@njit(cache=True, nogil=True)
def _xy(pts, new_pts, n_pts, v):  # noqa: ANN001, ANN202
    if v < n_pts:
        return pts[v, 0], pts[v, 1]
    return new_pts[v - n_pts, 0], new_pts[v - n_pts, 1]


@njit(cache=True, nogil=True)
def _has(tri, t, v):  # noqa: ANN001, ANN202
    return tri[t, 0] == v or tri[t, 1] == v or tri[t, 2] == v


@njit(cache=True, nogil=True)
def _cavity(pts, tri, nbr, alive, cc, cr2, vtri, removed, new_pts, seen, incav, stamp, hint):  # noqa: ANN001, ANN202
    """The cavity's triangles (sorted) and a status."""
    cav = []
    stamp[0] += 1
    mine = stamp[0]
    for v in removed:  # the star of each removed sample, around it from the triangle it knows
        t0 = vtri[v]
        if t0 < 0 or t0 >= len(alive) or not alive[t0] or not _has(tri, t0, v):
            return np.zeros(0, dtype=np.int64), UNKNOWN_SAMPLE
        stamp[0] += 1
        walk = stamp[0]
        stack = [t0]
        seen[t0] = walk
        while len(stack):
            t = stack.pop()
            if incav[t] != mine:
                incav[t] = mine
                cav.append(t)
            for k in range(3):
                n = nbr[t, k]
                if n >= 0 and alive[n] and seen[n] != walk and _has(tri, n, v):
                    seen[n] = walk
                    stack.append(n)
    start = hint
    if len(cav):
        start = cav[0]
    max_steps = 4 * len(alive) + 16
    for i in range(len(new_pts)):
        px, py = new_pts[i, 0], new_pts[i, 1]
        # The triangle the point lies in: a walk towards it (the first side to cross varies, so it cannot cycle).
        t = start
        steps = 0
        while True:
            steps += 1
            if steps > max_steps:
                return np.zeros(0, dtype=np.int64), LOST_WALK
            crossed = False
            for j in range(3):
                k = (j + steps) % 3
                a, b, c = tri[t, (k + 1) % 3], tri[t, (k + 2) % 3], tri[t, k]
                ax, ay = pts[a, 0], pts[a, 1]
                bx, by = pts[b, 0], pts[b, 1]
                cx, cy = pts[c, 0], pts[c, 1]
                side_p = (bx - ax) * (py - ay) - (by - ay) * (px - ax)
                side_c = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
                if side_p * side_c < 0:
                    n = nbr[t, k]
                    if n < 0:
                        return np.zeros(0, dtype=np.int64), LOST_WALK
                    t = n
                    crossed = True
                    break
            if not crossed:
                break
        start = t
        # Every live triangle whose circumcircle holds the point, from that one outwards.
        stamp[0] += 1
        walk = stamp[0]
        seen[t] = walk
        stack = [t]
        while len(stack):
            u = stack.pop()
            dx, dy = cc[u, 0] - px, cc[u, 1] - py
            if not (dx * dx + dy * dy < cr2[u]):
                continue
            if incav[u] != mine:
                incav[u] = mine
                cav.append(u)
            for k in range(3):
                n = nbr[u, k]
                if n >= 0 and alive[n] and seen[n] != walk:
                    seen[n] = walk
                    stack.append(n)
    out = np.empty(len(cav), dtype=np.int64)
    for i in range(len(cav)):
        out[i] = cav[i]
    out.sort()
    return out, OK


@njit(cache=True, nogil=True)
def _circum(ax, ay, bx, by, cx, cy):  # noqa: ANN001, ANN202
    """Circumcentre and squared radius, as ``triangulation.circumcircles`` computes them."""
    bx, by, cx, cy = bx - ax, by - ay, cx - ax, cy - ay
    d = 2 * (bx * cy - by * cx)
    bb, c2 = bx * bx + by * by, cx * cx + cy * cy
    if d == 0.0:
        return np.nan, np.nan, np.nan
    ux, uy = (cy * bb - by * c2) / d, (bx * c2 - cx * bb) / d
    return ax + ux, ay + uy, ux * ux + uy * uy


@njit(cache=True, nogil=True)
def local_delaunay(x, y):  # noqa: ANN001, ANN201
    """Delaunay triangles (indices into ``x``, ``y``) of a few points: Bowyer-Watson from a super triangle, on
    coordinates scaled to the points' extent. Each insertion scans the live triangles only (a list of them,
    swap-removed), and pairs the bad region's sides by an insertion sort of their keys in a reused buffer;
    triangles are stored in the order they are made."""
    n = len(x)
    x0, x1, y0, y1 = x.min(), x.max(), y.min(), y.max()
    size = max(x1 - x0, y1 - y0)
    if n < 3 or not size > 0:
        return np.zeros((0, 3), dtype=np.int64)
    mx, my = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    px = np.empty(n + 3)
    py = np.empty(n + 3)
    for i in range(n):
        px[i], py[i] = (x[i] - mx) / size, (y[i] - my) / size
    px[n], py[n] = -_SUPER, -_SUPER
    px[n + 1], py[n + 1] = _SUPER, -_SUPER
    py[n + 2], px[n + 2] = _SUPER, 0.0
    cap = 8 * n + 16
    tv = np.empty((cap, 3), dtype=np.int64)
    tc = np.empty((cap, 3))
    act = np.empty(cap, dtype=np.int64)  # the live triangles, unordered
    where = np.empty(cap, dtype=np.int64)  # each live triangle's place in ``act``
    tv[0, 0], tv[0, 1], tv[0, 2] = n, n + 1, n + 2
    tc[0, 0], tc[0, 1], tc[0, 2] = _circum(px[n], py[n], px[n + 1], py[n + 1], px[n + 2], py[n + 2])
    act[0], where[0] = 0, 0
    n_act = 1
    count = 1
    bad = np.empty(cap, dtype=np.int64)
    keys = np.empty(3 * cap, dtype=np.int64)
    code = np.empty(3 * cap, dtype=np.int64)  # 3 * (index into ``bad``) + side
    edges = np.empty((3 * cap, 2), dtype=np.int64)
    big = np.int64(n + 3)
    for i in range(n):
        qx, qy = px[i], py[i]
        nb = 0
        for a in range(n_act):
            t = act[a]
            dx, dy = tc[t, 0] - qx, tc[t, 1] - qy
            if dx * dx + dy * dy < tc[t, 2]:
                bad[nb] = t
                nb += 1
        # The sides of the bad region's boundary: those of one bad triangle only (keys sorted by insertion;
        # nearly co-circular samples, a new circle's, make the region large).
        m = 0
        for a in range(nb):
            t = bad[a]
            for k in range(3):
                u, v = tv[t, (k + 1) % 3], tv[t, (k + 2) % 3]
                key = min(u, v) * big + max(u, v)
                j = m
                while j > 0 and keys[j - 1] > key:
                    keys[j], code[j] = keys[j - 1], code[j - 1]
                    j -= 1
                keys[j], code[j] = key, 3 * a + k
                m += 1
        ne = 0
        j = 0
        while j < m:
            run = 1
            while j + run < m and keys[j + run] == keys[j]:
                run += 1
            if run == 1:
                t, k = bad[code[j] // 3], code[j] % 3
                edges[ne, 0], edges[ne, 1] = tv[t, (k + 1) % 3], tv[t, (k + 2) % 3]
                ne += 1
            j += run
        for a in range(nb):  # swap-remove the bad triangles from the live list
            t = bad[a]
            w = where[t]
            last = act[n_act - 1]
            act[w], where[last] = last, w
            n_act -= 1
        if count + ne > cap:  # grow (the dead stay: the output keeps the order triangles were made in)
            cap2 = 2 * (count + ne) + 16
            tv2 = np.empty((cap2, 3), dtype=np.int64)
            tc2 = np.empty((cap2, 3))
            tv2[:count] = tv[:count]
            tc2[:count] = tc[:count]
            tv, tc = tv2, tc2
            act2 = np.empty(cap2, dtype=np.int64)
            act2[:n_act] = act[:n_act]
            where2 = np.empty(cap2, dtype=np.int64)
            where2[:count] = where[:count]
            act, where = act2, where2
            bad = np.empty(cap2, dtype=np.int64)
            keys = np.empty(3 * cap2, dtype=np.int64)
            code = np.empty(3 * cap2, dtype=np.int64)
            edges2 = np.empty((3 * cap2, 2), dtype=np.int64)
            edges2[:ne] = edges[:ne]
            edges = edges2
            cap = cap2
        for e in range(ne):
            u, v = edges[e, 0], edges[e, 1]
            tv[count, 0], tv[count, 1], tv[count, 2] = u, v, i
            tc[count, 0], tc[count, 1], tc[count, 2] = _circum(px[u], py[u], px[v], py[v], qx, qy)
            act[n_act], where[count] = count, n_act
            n_act += 1
            count += 1
    live = np.zeros(count, dtype=np.bool_)
    for a in range(n_act):
        live[act[a]] = True
    m = 0
    for t in range(count):
        if live[t] and tv[t, 0] < n and tv[t, 1] < n and tv[t, 2] < n:
            m += 1
    out = np.empty((m, 3), dtype=np.int64)
    m = 0
    for t in range(count):
        if live[t] and tv[t, 0] < n and tv[t, 1] < n and tv[t, 2] < n:
            out[m] = tv[t]
            m += 1
    return out


@njit(cache=True, nogil=True)
def _area(ax, ay, bx, by, cx, cy):  # noqa: ANN001, ANN202
    return 0.5 * abs((bx - ax) * (cy - ay) - (by - ay) * (cx - ax))


@njit(cache=True, nogil=True)
def mesh_replace(pts, tri, nbr, alive, cc, cr2, vtri, removed, new_pts, seen, incav, stamp, hint):  # noqa: ANN001, ANN201
    """Status, the cavity, the triangles that fill it (global sample indices; new samples numbered after the
    ``len(pts)`` old ones), their neighbours (new triangles numbered from ``len(tri)``) and the links
    (outer triangle, its side, new triangle) from outside into them. ``removed`` sorted."""
    e3 = np.zeros((0, 3), dtype=np.int64)
    cav, status = _cavity(pts, tri, nbr, alive, cc, cr2, vtri, removed, new_pts, seen, incav, stamp, hint)
    if status != OK:
        return status, cav, e3, e3, e3
    if len(cav) == 0:
        return NO_CAVITY, cav, e3, e3, e3
    n_pts, base = len(pts), len(tri)
    # The cavity's samples that stay, then the new ones (sorted, as the reference's ``np.unique``).
    verts = np.unique(tri[cav].ravel())
    keep = np.ones(len(verts), dtype=np.bool_)
    for i in range(len(verts)):
        j = np.searchsorted(removed, verts[i])
        keep[i] = not (j < len(removed) and removed[j] == verts[i])
    verts = np.concatenate((verts[keep], n_pts + np.arange(len(new_pts))))
    lx = np.empty(len(verts))
    ly = np.empty(len(verts))
    for i in range(len(verts)):
        lx[i], ly[i] = _xy(pts, new_pts, n_pts, verts[i])
    local = local_delaunay(lx, ly)
    # Kept where the centroid lies inside one of the cavity's triangles; they must tile it.
    chosen = np.zeros(len(local), dtype=np.bool_)
    area_new = 0.0
    for j in range(len(local)):
        ax, ay = lx[local[j, 0]], ly[local[j, 0]]
        bx, by = lx[local[j, 1]], ly[local[j, 1]]
        cx, cy = lx[local[j, 2]], ly[local[j, 2]]
        gx, gy = (ax + bx + cx) / 3.0, (ay + by + cy) / 3.0
        for t in cav:
            t0x, t0y = pts[tri[t, 0], 0], pts[tri[t, 0], 1]
            v0x, v0y = pts[tri[t, 1], 0] - t0x, pts[tri[t, 1], 1] - t0y
            v1x, v1y = pts[tri[t, 2], 0] - t0x, pts[tri[t, 2], 1] - t0y
            v2x, v2y = gx - t0x, gy - t0y
            den = v0x * v1y - v0y * v1x
            if den == 0.0:
                continue
            s = (v2x * v1y - v2y * v1x) / den
            u = (v0x * v2y - v0y * v2x) / den
            if s > _EPS and u > _EPS and s + u < 1 - _EPS:
                chosen[j] = True
                break
        if chosen[j]:
            area_new += _area(ax, ay, bx, by, cx, cy)
    area_cav = 0.0
    for t in cav:
        area_cav += _area(pts[tri[t, 0], 0], pts[tri[t, 0], 1], pts[tri[t, 1], 0], pts[tri[t, 1], 1],
                          pts[tri[t, 2], 0], pts[tri[t, 2], 1])
    if not abs(area_new - area_cav) <= 1e-9 * abs(area_cav):
        return NOT_TILED, cav, e3, e3, e3
    sel = np.flatnonzero(chosen)
    new_tris = np.empty((len(sel), 3), dtype=np.int64)
    for j in range(len(sel)):
        for k in range(3):
            new_tris[j, k] = verts[local[sel[j], k]]
    # Stitching: a side of a new triangle is shared with another new one, or is a side of the cavity's rim.
    m = len(new_tris)
    keys = np.empty(3 * m, dtype=np.int64)
    for j in range(m):
        for k in range(3):
            a, b = new_tris[j, (k + 1) % 3], new_tris[j, (k + 2) % 3]
            keys[3 * j + k] = min(a, b) * np.int64(1 << 31) + max(a, b)
    order = np.argsort(keys)
    new_nbr = np.full((m, 3), -1, dtype=np.int64)
    singles = []
    i = 0
    while i < 3 * m:
        run = 1
        while i + run < 3 * m and keys[order[i + run]] == keys[order[i]]:
            run += 1
        if run > 2:
            return UNMATCHED, cav, e3, e3, e3
        if run == 2:
            a, b = order[i], order[i + 1]
            new_nbr[a // 3, a % 3] = base + b // 3
            new_nbr[b // 3, b % 3] = base + a // 3
        else:
            singles.append(order[i])
        i += run
    rim_t = []
    rim_k = []
    for t in cav:
        for k in range(3):
            o = nbr[t, k]
            if o < 0 or not _in_sorted(cav, o):
                rim_t.append(t)
                rim_k.append(k)
    if len(rim_t) != len(singles):
        return UNMATCHED, cav, e3, e3, e3
    rim_keys = np.empty(len(rim_t), dtype=np.int64)
    for r in range(len(rim_t)):
        t, k = rim_t[r], rim_k[r]
        a, b = tri[t, (k + 1) % 3], tri[t, (k + 2) % 3]
        rim_keys[r] = min(a, b) * np.int64(1 << 31) + max(a, b)
    rim_order = np.argsort(rim_keys)
    sorted_rim = rim_keys[rim_order]
    links = np.empty((len(singles), 3), dtype=np.int64)
    n_links = 0
    for s in singles:
        r = np.searchsorted(sorted_rim, keys[s])
        if r >= len(sorted_rim) or sorted_rim[r] != keys[s]:
            return UNMATCHED, cav, e3, e3, e3
        w = rim_order[r]
        t, k = rim_t[w], rim_k[w]
        o = nbr[t, k]
        new_nbr[s // 3, s % 3] = o
        if o >= 0:
            back = 0
            while nbr[o, back] != t:
                back += 1
            links[n_links, 0], links[n_links, 1], links[n_links, 2] = o, back, s // 3
            n_links += 1
    return OK, cav, new_tris, new_nbr, links[:n_links]


@njit(cache=True, nogil=True)
def _in_sorted(a, v):  # noqa: ANN001, ANN202
    j = np.searchsorted(a, v)
    return j < len(a) and a[j] == v


# --- the Voronoi graph's edge flags ------------------------------------------------------------------------
WALL = -1  # owner of a workspace-edge sample (``sampling.WALL``)


@njit(cache=True, nogil=True)
def _samples_around(r, spacing):  # noqa: ANN001, ANN202
    """``sampling.samples_per_circle`` of one radius."""
    return min(max(np.ceil(2 * np.pi * r / spacing), 8.0), 96.0)


@njit(cache=True, nogil=True)
def _wall_side(x, y, xmin, ymin, xmax, ymax):  # noqa: ANN001, ANN202
    best, side = abs(x - xmin), 0
    for k, v in ((1, abs(y - ymin)), (2, abs(xmax - x)), (3, abs(ymax - y))):
        if v < best:
            best, side = v, k
    return side


@njit(cache=True, nogil=True)
def _far_along(p, q, pts, owner, ordinal, slot_circle, spacing, bounds, kappa):  # noqa: ANN001, ANN202
    """``VoronoiGraph._far_along_boundary`` of one pair of samples."""
    op, oq = owner[p], owner[q]
    ax, ay, bx, by = pts[p, 0], pts[p, 1], pts[q, 0], pts[q, 1]
    chord = np.hypot(ax - bx, ay - by)
    along = np.inf
    if op == oq and op >= 0:
        r = slot_circle[op, 2]
        n = _samples_around(r, spacing)
        k = abs(ordinal[p] - ordinal[q]) % n
        along = r * 2 * np.pi * min(k, n - k) / n
    elif op >= 0 and oq >= 0:
        x1, y1, r1 = slot_circle[op, 0], slot_circle[op, 1], slot_circle[op, 2]
        x2, y2, r2 = slot_circle[oq, 0], slot_circle[oq, 1], slot_circle[oq, 2]
        dx, dy = x2 - x1, y2 - y1
        d = np.hypot(dx, dy)
        if d <= r1 + r2 and d > abs(r1 - r2):
            x = (d**2 + r1**2 - r2**2) / (2 * d)
            h = np.sqrt(max(r1**2 - x**2, 0.0))
            ux, uy = dx / d, dy / d
            cx, cy = x1 + x * ux, y1 + x * uy
            nx, ny = -uy * h, ux * h
            via1 = np.hypot(ax - (cx + nx), ay - (cy + ny)) + np.hypot((cx + nx) - bx, (cy + ny) - by)
            via2 = np.hypot(ax - (cx - nx), ay - (cy - ny)) + np.hypot((cx - nx) - bx, (cy - ny) - by)
            along = min(via1, via2)
    elif op == WALL and oq == WALL:
        xmin, ymin, xmax, ymax = bounds[0], bounds[1], bounds[2], bounds[3]
        sa = _wall_side(ax, ay, xmin, ymin, xmax, ymax)
        sb = _wall_side(bx, by, xmin, ymin, xmax, ymax)
        if sa == sb:
            along = chord
        elif (sa - sb) % 4 != 2:
            kx = xmin if (sa == 0 or sb == 0) else xmax
            ky = ymin if (sa == 1 or sb == 1) else ymax
            along = np.hypot(ax - kx, ay - ky) + np.hypot(kx - bx, ky - by)
    return along > kappa * chord


@njit(cache=True, nogil=True)
def edge_flags(tris, tri, nbr, alive, vclear, cc, seg, pts, owner, ordinal, slot_circle, spacing, bounds, rr,  # noqa: ANN001, ANN201
               kappa, recheck):
    """The first pass of ``VoronoiGraph._refresh_slots`` over the three edges of each of ``tris`` (unique):
    whether each may be kept, whether its ends' clearance leaves it unsure, and the unsure ones whose exact
    segment clearance is not known yet (indices into the 3 * len(tris) edges)."""
    m = 3 * len(tris)
    ok = np.zeros(m, dtype=np.bool_)
    unsure = np.zeros(m, dtype=np.bool_)
    need = []
    for i in range(len(tris)):
        t = tris[i]
        for k in range(3):
            e = 3 * i + k
            n = nbr[t, k]
            if n < 0 or not alive[t] or not alive[n] or not (vclear[t] >= rr) or not (vclear[n] >= rr):
                continue
            if not _far_along(tri[t, (k + 1) % 3], tri[t, (k + 2) % 3], pts, owner, ordinal, slot_circle,
                              spacing, bounds, kappa):
                continue
            ok[e] = True
            length = np.hypot(cc[t, 0] - cc[n, 0], cc[t, 1] - cc[n, 1])
            if 0.5 * (vclear[t] + vclear[n] - length) < rr:
                unsure[e] = True
                if recheck or np.isnan(seg[t, k]):
                    need.append(e)
    out = np.empty(len(need), dtype=np.int64)
    for j in range(len(need)):
        out[j] = need[j]
    return ok, unsure, out


@njit(cache=True, nogil=True)
def set_edge_flags(tris, nbr, ok, unsure, seg, keep, rr):  # noqa: ANN001, ANN201
    """The second pass: an unsure edge is kept where its exact clearance leaves the robot room; the flag (and
    the segment clearance) then goes to the other side of the edge, in the reference's order."""
    m = 3 * len(tris)
    flag = np.empty(m, dtype=np.bool_)
    for i in range(len(tris)):
        t = tris[i]
        for k in range(3):
            e = 3 * i + k
            flag[e] = ok[e] and (not unsure[e] or seg[t, k] >= rr)
            keep[t, k] = flag[e]
    carried = np.empty(m)
    for i in range(len(tris)):
        for k in range(3):
            carried[3 * i + k] = seg[tris[i], k]
    for i in range(len(tris)):
        t = tris[i]
        for k in range(3):
            n = nbr[t, k]
            if n < 0:
                continue
            back = 0
            for j in range(3):
                if nbr[n, j] == t:
                    back = j
                    break
            keep[n, back] = flag[3 * i + k]
            seg[n, back] = carried[3 * i + k]


@njit(cache=True, nogil=True)
def edge_sides(tris, nbr, cc, bounds, rr, side):  # noqa: ANN001, ANN201
    """``VoronoiGraph._update_sides``: the longest Voronoi edge of each of ``tris`` that could ever be kept
    (both ends keep the robot inside the bounds; a circumcentre that is not finite never does)."""
    lo_x, lo_y, hi_x, hi_y = bounds[0] + rr, bounds[1] + rr, bounds[2] - rr, bounds[3] - rr
    for i in range(len(tris)):
        t = tris[i]
        x, y = cc[t, 0], cc[t, 1]
        best = 0.0
        if lo_x <= x <= hi_x and lo_y <= y <= hi_y:
            for k in range(3):
                n = nbr[t, k]
                if n < 0:
                    continue
                ox, oy = cc[n, 0], cc[n, 1]
                if lo_x <= ox <= hi_x and lo_y <= oy <= hi_y:
                    best = max(best, np.hypot(ox - x, oy - y))
        side[t] = best


# --- the living world's update: circles by the cell of their centre, windows of triangles ------------------
@njit(cache=True, nogil=True)
def _cell_of(v, lo, cell, n):  # noqa: ANN001, ANN202
    """The cell index of coordinate ``v``, clamped to the grid (``floor`` then ``clip``; nan: the first)."""
    u = (v - lo) / cell
    if not u >= 0.0:
        return 0
    if u >= n:
        return n - 1
    return int(u)


@njit(cache=True, nogil=True)
def centre_grid(circles, max_cells):  # noqa: ANN001, ANN201
    """``spatial.CentreGrid.build`` in one call: the columns, the largest radius, the grid over the centres (cells
    of about one circle each, at most ``max_cells`` a side) and ``centre_cells``."""
    n = len(circles)
    cx, cy, cr = np.empty(n), np.empty(n), np.empty(n)
    for c in range(n):
        cx[c], cy[c], cr[c] = circles[c, 0], circles[c, 1], circles[c, 2]
    x0, x1, y0, y1, r_max = cx.min(), cx.max(), cy.min(), cy.max(), cr.max()
    span = max(x1 - x0, y1 - y0, 1e-300)
    w, h = max(x1 - x0, 1e-12 * span), max(y1 - y0, 1e-12 * span)
    cell = max(np.sqrt(w * h / n), span / max_cells)
    nx, ny = int(min(w // cell + 1, max_cells)), int(min(h // cell + 1, max_cells))
    start, items = centre_cells(cx, cy, x0, y0, cell, nx, ny)
    return cx, cy, cr, r_max, x0, y0, cell, nx, ny, start, items


@njit(cache=True, nogil=True)
def centre_cells(cx, cy, x0, y0, cell, nx, ny):  # noqa: ANN001, ANN201
    """Circles by the cell of their centre (a counting sort, column by column): ``start`` (nx * ny + 1) and
    ``items`` (circle rows, ascending within a cell)."""
    n = len(cx)
    which = np.empty(n, dtype=np.int64)
    start = np.zeros(nx * ny + 1, dtype=np.int64)
    for c in range(n):
        which[c] = _cell_of(cx[c], x0, cell, nx) * ny + _cell_of(cy[c], y0, cell, ny)
        start[which[c] + 1] += 1
    for k in range(nx * ny):
        start[k + 1] += start[k]
    fill = start[:-1].copy()
    items = np.empty(n, dtype=np.int64)
    for c in range(n):
        items[fill[which[c]]] = c
        fill[which[c]] += 1
    return start, items


@njit(cache=True, nogil=True)
def edit_centre_cells(cx, cy, start, items, x0, y0, cell, nx, ny, circles, old_dirty, new_dirty):  # noqa: ANN001, ANN201
    """``centre_cells`` of ``circles`` on the cells of the grid of ``cx, cy`` (its ``start`` and ``items``),
    patched: the rows ``old_dirty`` of the old circles leave their cells, the rows ``new_dirty`` of ``circles``
    enter theirs (every other row is the same in both). The same ``start`` and ``items`` as the counting sort
    with these cells, by a few shifts instead of a pass with a division per circle. Returns ok (False: a new
    centre outside the cells' extent, or a row not where it should be; then the caller builds the grid), the
    new columns, their largest radius, ``start`` and ``items``."""
    n = len(circles)
    ncx, ncy, ncr = np.empty(n), np.empty(n), np.empty(n)
    r_max = -np.inf
    for c in range(n):
        ncx[c], ncy[c], ncr[c] = circles[c, 0], circles[c, 1], circles[c, 2]
        r_max = max(r_max, ncr[c])
    cells = nx * ny
    st = start.copy()
    it = np.empty(len(items) + len(new_dirty), dtype=np.int64)
    it[:len(items)] = items
    size = len(items)
    fail = (False, ncx, ncy, ncr, r_max, st, it[:0])
    for r in new_dirty:
        if not (x0 <= ncx[r] < x0 + nx * cell and y0 <= ncy[r] < y0 + ny * cell):
            return fail
    for r in old_dirty:  # out of its cell: the items after it move one place down
        c = _cell_of(cx[r], x0, cell, nx) * ny + _cell_of(cy[r], y0, cell, ny)
        p = st[c]
        while p < st[c + 1] and it[p] != r:
            p += 1
        if p == st[c + 1]:
            return fail
        for q in range(p, size - 1):
            it[q] = it[q + 1]
        size -= 1
        for k in range(c + 1, cells + 1):
            st[k] -= 1
    for r in new_dirty:  # into its cell, in row order: the items after it move one place up
        c = _cell_of(ncx[r], x0, cell, nx) * ny + _cell_of(ncy[r], y0, cell, ny)
        p = st[c]
        while p < st[c + 1] and it[p] < r:
            p += 1
        for q in range(size, p, -1):
            it[q] = it[q - 1]
        it[p] = r
        size += 1
        for k in range(c + 1, cells + 1):
            st[k] += 1
    if size != n:
        return fail
    return True, ncx, ncy, ncr, r_max, st, it[:size]


@njit(cache=True, nogil=True)
def ring_clearance(p, cx, cy, cr, r_max, x0, y0, cell, nx, ny, start, items, max_rings, out, sure):  # noqa: ANN001
    """Exact ``min_c |p - c| - r_c`` by rings of centre cells around each point, stopping once no circle beyond
    the ring can be nearer (its centre is beyond the ring's edge, its radius at most ``r_max``); ``sure`` false
    where ``max_rings`` did not suffice (one huge circle, a far point: the caller asks the world)."""
    for k in range(len(p)):
        px, py = p[k, 0], p[k, 1]
        ci, cj = _cell_of(px, x0, cell, nx), _cell_of(py, y0, cell, ny)
        best = np.inf
        done = False
        for ring in range(max_rings + 1):
            i_lo, i_hi, j_lo, j_hi = ci - ring, ci + ring, cj - ring, cj + ring
            for i in range(max(i_lo, 0), min(i_hi, nx - 1) + 1):
                edge_i = i in (i_lo, i_hi)
                for j in range(max(j_lo, 0), min(j_hi, ny - 1) + 1):
                    if not edge_i and j != j_lo and j != j_hi:
                        continue
                    cid = i * ny + j
                    for s in range(start[cid], start[cid + 1]):
                        c = items[s]
                        d = np.hypot(px - cx[c], py - cy[c]) - cr[c]
                        if d < best:
                            best = d
            gap = np.inf  # every centre not seen yet lies outside the block of cells [i_lo, i_hi] x [j_lo, j_hi]
            if i_lo > 0:
                gap = min(gap, px - (x0 + i_lo * cell))
            if i_hi < nx - 1:
                gap = min(gap, x0 + (i_hi + 1) * cell - px)
            if j_lo > 0:
                gap = min(gap, py - (y0 + j_lo * cell))
            if j_hi < ny - 1:
                gap = min(gap, y0 + (j_hi + 1) * cell - py)
            if gap == np.inf or gap - r_max >= best:
                done = True
                break
        out[k] = best
        sure[k] = done


@njit(cache=True, nogil=True)
def disk_pairs(q, reach, cx, cy, cr, r_max, x0, y0, cell, nx, ny, start, items):  # noqa: ANN001, ANN201
    """Pairs (query, circle row) of every circle whose boundary is within ``reach[i]`` of point ``q[i]``
    (``|q - c| - r <= reach``; ``World.near_circles``): the centre cells within ``reach + r_max``, or every
    circle where those cells would outnumber them."""
    qi, ci = [], []
    n = len(cx)
    for k in range(len(q)):
        px, py, h = q[k, 0], q[k, 1], reach[k] + r_max
        i0, i1 = _cell_of(px - h, x0, cell, nx), _cell_of(px + h, x0, cell, nx)
        j0, j1 = _cell_of(py - h, y0, cell, ny), _cell_of(py + h, y0, cell, ny)
        if (i1 - i0 + 1) * (j1 - j0 + 1) > n:
            for c in range(n):
                if np.hypot(px - cx[c], py - cy[c]) - cr[c] <= reach[k]:
                    qi.append(k)
                    ci.append(c)
            continue
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                cid = i * ny + j
                for s in range(start[cid], start[cid + 1]):
                    c = items[s]
                    if np.hypot(px - cx[c], py - cy[c]) - cr[c] <= reach[k]:
                        qi.append(k)
                        ci.append(c)
    a = np.empty(len(qi), dtype=np.int64)
    b = np.empty(len(qi), dtype=np.int64)
    for m in range(len(qi)):
        a[m], b[m] = qi[m], ci[m]
    return a, b


@njit(cache=True, nogil=True)
def buried_samples(p, owner, cx, cy, cr, r_max, x0, y0, cell, nx, ny, start, items, out):  # noqa: ANN001
    """Whether each sample lies strictly inside a circle other than its ``owner`` row (``sampling._buried``,
    with ``kernels_roadmap.grid_buried``'s test): the centre cells within ``r_max``, or every circle where
    those cells would outnumber them."""
    n = len(cx)
    for k in range(len(p)):
        px, py = p[k, 0], p[k, 1]
        out[k] = False
        i0, i1 = _cell_of(px - r_max, x0, cell, nx), _cell_of(px + r_max, x0, cell, nx)
        j0, j1 = _cell_of(py - r_max, y0, cell, ny), _cell_of(py + r_max, y0, cell, ny)
        brute = (i1 - i0 + 1) * (j1 - j0 + 1) > n
        for i in range(i0 if not brute else 0, (i1 if not brute else 0) + 1):
            for j in range(j0 if not brute else 0, (j1 if not brute else 0) + 1):
                lo, hi = (start[i * ny + j], start[i * ny + j + 1]) if not brute else (0, n)
                for s in range(lo, hi):
                    c = items[s] if not brute else s
                    if c != owner[k] and np.hypot(px - cx[c], py - cy[c]) < cr[c] * (1 - 1e-9):
                        out[k] = True
                        break
                if out[k]:
                    break
            if out[k]:
                break


@njit(cache=True, nogil=True)
def _window(x, y, radius, cc, alive, order, keys, x0, y0, cell, ny, nx, tail, found):  # noqa: ANN001, ANN202
    """``VoronoiGraph._window``: live triangles whose circumcentre lies in the square of half-side ``radius``
    around (x, y), from the sorted cell index of the triangles before ``tail`` (a few ranges of cell
    numbers) and a pass over the newer ones; appended to ``found``."""
    i0, i1 = _cell_of(x - radius, x0, cell, nx), _cell_of(x + radius, x0, cell, nx)
    j0, j1 = _cell_of(y - radius, y0, cell, ny), _cell_of(y + radius, y0, cell, ny)
    for i in range(i0, i1 + 1):
        lo = np.searchsorted(keys, i * ny + j0, side="left")
        hi = np.searchsorted(keys, i * ny + j1, side="right")
        for s in range(lo, hi):
            t = order[s]
            if alive[t] and abs(cc[t, 1] - y) <= radius and abs(cc[t, 0] - x) <= radius:
                found.append(t)
    for t in range(tail, len(cc)):
        if alive[t] and abs(cc[t, 1] - y) <= radius and abs(cc[t, 0] - x) <= radius:
            found.append(t)


@njit(cache=True, nogil=True)
def _as_array(items):  # noqa: ANN001, ANN202
    out = np.empty(len(items), dtype=np.int64)
    for m in range(len(items)):
        out[m] = items[m]
    return out


@njit(cache=True, nogil=True)
def near_removed(disks, far, first_new, cc, alive, vclear, side, seg, rr, order, keys, x0, y0, cell, ny, nx,  # noqa: ANN001, ANN201
                 tail):
    """The first half of ``VoronoiGraph._refresh_near``: for each circle ``(x, y, r)`` removed or moved away,
    the triangles older than ``first_new`` in its window whose vertex it may have been nearest to (their
    clearance may grow: ``redo``), and those whose edges it may have cut (segment clearances forgotten);
    returns ``redo`` and every triangle touched."""
    redo, touched, found = [0], [0], [0]
    redo.pop()
    touched.pop()
    for m in range(len(disks)):
        x, y, r = disks[m, 0], disks[m, 1], disks[m, 2]
        found.clear()
        _window(x, y, r + far, cc, alive, order, keys, x0, y0, cell, ny, nx, tail, found)
        for t in found:
            if t >= first_new:
                continue
            d = np.hypot(cc[t, 0] - x, cc[t, 1] - y) - r
            if d <= vclear[t] + 1e-9 * (abs(vclear[t]) + rr):
                redo.append(t)
                touched.append(t)
            if d < rr + side[t]:
                seg[t, 0] = seg[t, 1] = seg[t, 2] = np.nan
                touched.append(t)
    return _as_array(redo), _as_array(touched)


@njit(cache=True, nogil=True)
def near_added(disks, far, cc, alive, vclear, side, seg, rr, order, keys, x0, y0, cell, ny, nx, tail):  # noqa: ANN001, ANN201
    """The second half of ``VoronoiGraph._refresh_near``: for each circle ``(x, y, r)`` added or moved here, the
    clearance of the vertices in its window it comes nearer to, and the segment clearances of the edges it
    may cut forgotten; returns every triangle touched."""
    touched, found = [0], [0]
    touched.pop()
    for m in range(len(disks)):
        x, y, r = disks[m, 0], disks[m, 1], disks[m, 2]
        found.clear()
        _window(x, y, r + far, cc, alive, order, keys, x0, y0, cell, ny, nx, tail, found)
        for t in found:
            d = np.hypot(cc[t, 0] - x, cc[t, 1] - y) - r
            if d < vclear[t]:
                vclear[t] = d
                touched.append(t)
            if d < rr + side[t]:
                seg[t, 0] = seg[t, 1] = seg[t, 2] = np.nan
                touched.append(t)
    return _as_array(touched)


@njit(cache=True, nogil=True)
def vertex_clearance(p, bounds, cx, cy, cr, r_max, x0, y0, cell, nx, ny, start, items, max_rings, out, sure):  # noqa: ANN001
    """``VoronoiGraph._vertex_clearance``: the exact clearance of points to the circles and the walls (-inf
    where a point is not finite); the circles by ``ring_clearance``, only for points less than ``r_max``
    outside the bounds (no point farther out is nearer to a circle than to the wall). ``sure`` false where
    the rings did not suffice: the caller measures those another way and takes the minimum with ``out``."""
    one = np.empty((1, 2))
    best = np.empty(1)
    done = np.empty(1, dtype=np.bool_)
    for k in range(len(p)):
        px, py = p[k, 0], p[k, 1]
        sure[k] = True
        if not (np.isfinite(px) and np.isfinite(py)):
            out[k] = -np.inf
            continue
        wall = min(px - bounds[0], bounds[2] - px, py - bounds[1], bounds[3] - py)
        if len(cx) and wall > -r_max:
            one[0, 0], one[0, 1] = px, py
            ring_clearance(one, cx, cy, cr, r_max, x0, y0, cell, nx, ny, start, items, max_rings, best, done)
            wall = min(wall, best[0])
            sure[k] = done[0]
        out[k] = wall


@njit(cache=True, nogil=True)
def edit_overlaps(i, j, d, n_old, old_dirty, new_dirty, circles, slack, cx, cy, cr, r_max, x0, y0, cell, nx, ny,  # noqa: ANN001, ANN201
                  start, items):
    """``World._edit_overlaps``: the old pairs between unchanged rows, then the pairs of each changed row of
    ``circles`` (the new world's), found in its centre cells (``disk_pairs`` with the reach ``r (1 + 1e-9) +
    slack``) and kept where the circles touch, by the same test as ``World._overlaps``."""
    gone = np.zeros(n_old, dtype=np.bool_)
    for r in old_dirty:
        gone[r] = True
    n = len(circles)
    dirty = np.zeros(n, dtype=np.bool_)
    for r in new_dirty:
        dirty[r] = True
    q = np.empty((len(new_dirty), 2))
    reach = np.empty(len(new_dirty))
    for k in range(len(new_dirty)):
        q[k, 0], q[k, 1] = circles[new_dirty[k], 0], circles[new_dirty[k], 1]
        reach[k] = circles[new_dirty[k], 2] * (1 + 1e-9) + slack
    p, c = disk_pairs(q, reach, cx, cy, cr, r_max, x0, y0, cell, nx, ny, start, items) if n >= 2 else (
        np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
    keep = 0
    for m in range(len(i)):
        keep += not (gone[i[m]] or gone[j[m]])
    oi = np.empty(keep + len(p), dtype=np.int64)
    oj = np.empty(keep + len(p), dtype=np.int64)
    od = np.empty(keep + len(p))
    k = 0
    for m in range(len(i)):
        if not (gone[i[m]] or gone[j[m]]):
            oi[k], oj[k], od[k] = i[m], j[m], d[m]
            k += 1
    for m in range(len(p)):
        a, b = new_dirty[p[m]], c[m]
        if a == b or (dirty[b] and a > b):  # itself; a pair of two changed circles is found twice: once
            continue
        lo, hi = min(a, b), max(a, b)
        dd = np.hypot(circles[lo, 0] - circles[hi, 0], circles[lo, 1] - circles[hi, 1])
        if dd <= circles[lo, 2] + circles[hi, 2]:
            oi[k], oj[k], od[k] = lo, hi, dd
            k += 1
    return oi[:k], oj[:k], od[:k]


@njit(cache=True, nogil=True)
def edit_redundant(was_redundant, oi, oj, old_dirty, i, j, d, new_dirty, circles):  # noqa: ANN001, ANN201
    """``World._edit_redundant``: the old flags, recomputed for the changed rows, the rows that shared an old pair
    with one, and the rows that share a new pair with any of those."""
    n, n_old = len(circles), len(was_redundant)
    out = np.zeros(n, dtype=np.bool_)
    for r in range(min(n, n_old)):
        out[r] = was_redundant[r]
    gone = np.zeros(n_old, dtype=np.bool_)
    for r in old_dirty:
        gone[r] = True
    seed = np.zeros(n, dtype=np.bool_)
    for r in new_dirty:
        seed[r] = True
    for m in range(len(oi)):
        if gone[oi[m]] and oj[m] < n:
            seed[oj[m]] = True
        if gone[oj[m]] and oi[m] < n:
            seed[oi[m]] = True
    redo = seed.copy()
    for m in range(len(i)):
        if seed[j[m]]:
            redo[i[m]] = True
        if seed[i[m]]:
            redo[j[m]] = True
    for r in range(n):
        if redo[r]:
            out[r] = False
    for m in range(len(i)):
        a, b = i[m], j[m]
        if not (redo[a] or redo[b]):
            continue
        ra, rb = circles[a, 2], circles[b, 2]
        if redo[a] and d[m] + ra <= rb and not (d[m] == 0 and ra == rb):  # a inside b
            out[a] = True
        if redo[b] and d[m] + rb <= ra:  # b inside a (an exact duplicate drops the later one)
            out[b] = True
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def circumcircles(p, tris, cc, cr2):  # noqa: ANN001
    """``triangulation.circumcircles`` (the same arithmetic in the same order, corners sorted by index, so the
    same bits; a test compares them) of the few triangles an update adds, into ``cc`` and ``cr2``."""
    for t in range(len(tris)):
        i, j, k = tris[t, 0], tris[t, 1], tris[t, 2]
        if i > j:
            i, j = j, i
        if j > k:
            j, k = k, j
        if i > j:
            i, j = j, i
        ax, ay = p[i, 0], p[i, 1]
        bx, by = p[j, 0] - ax, p[j, 1] - ay
        cx, cy = p[k, 0] - ax, p[k, 1] - ay
        d = 2 * (bx * cy - by * cx)
        bb, c2 = bx * bx + by * by, cx * cx + cy * cy
        ux, uy = (cy * bb - by * c2) / d, (bx * c2 - cx * bb) / d
        cc[t, 0], cc[t, 1] = ax + ux, ay + uy
        cr2[t] = ux * ux + uy * uy


@njit(cache=True, nogil=True)
def overlapping(i, j, rows, n):  # noqa: ANN001, ANN201
    """``World.overlapping``: the rows (ascending) that share a pair ``(i, j)`` with one of ``rows``, those
    themselves excluded."""
    mark = np.zeros(n, dtype=np.bool_)
    for r in rows:
        mark[r] = True
    hit = np.zeros(n, dtype=np.bool_)
    for m in range(len(i)):
        if mark[i[m]] and not mark[j[m]]:
            hit[j[m]] = True
        if mark[j[m]] and not mark[i[m]]:
            hit[i[m]] = True
    return np.flatnonzero(hit)


REFRESHED, RINGS_UNSURE, SEGMENTS_LEFT = 0, 1, 2


@njit(cache=True, nogil=True)
def refresh_near(old_disks, new_disks, running, running_n, first_new, fresh_tris, touched_tris, cc, alive, vclear,  # noqa: ANN001, ANN201, E501
                 side, seg, rr,
                 order, keys, x0, y0, cell, ny, nx, tail, bounds, cx, cy, cr, r_max, gx0, gy0, gcell, gnx, gny,
                 start, items, max_rings, tri, nbr, pts, owner, ordinal, slot_circle, spacing, kappa, keep,
                 brute_pairs):
    """``VoronoiGraph._refresh_near`` and its edge flags in one call: ``near_removed``, the clearance of the
    vertices that changed (``vertex_clearance``), ``near_added``, then ``edge_flags``, the exact segment checks
    over every circle (while at most ``brute_pairs`` segment-circle pairs) and ``set_edge_flags``.

    How far a circle can matter comes from ``VoronoiGraph._bound``'s two running bounds (``running``: the finite
    vertex clearances' and longest sides' maxima over their first ``running_n`` rows), brought up to date here.

    Returns (status, that reach, touched triangles, ok, unsure, need). ``RINGS_UNSURE``: a clearance the centre
    cells could not decide; nothing but the running bounds and forgotten segment clearances was written, the
    caller takes the step by step path. ``SEGMENTS_LEFT``: clearances and flags are written except the last
    pass; the caller measures the segments ``need`` and runs ``set_edge_flags``."""
    none = np.zeros(0, dtype=np.int64)
    nob = np.zeros(0, dtype=np.bool_)
    _raise_bound(running, running_n, 0, vclear, first_new)
    _raise_bound(running, running_n, 1, side, len(side))
    far = max(running[0], rr + running[1])
    if len(old_disks):
        redo0, near_old = near_removed(old_disks, far, first_new, cc, alive, vclear, side, seg, rr, order, keys, x0,
                                       y0, cell, ny, nx, tail)
    else:
        redo0, near_old = none, none
    redo = np.concatenate((fresh_tris, redo0))
    value = np.empty(len(redo))
    sure = np.empty(len(redo), dtype=np.bool_)
    p = np.empty((len(redo), 2))
    for k in range(len(redo)):
        p[k, 0], p[k, 1] = cc[redo[k], 0], cc[redo[k], 1]
    vertex_clearance(p, bounds, cx, cy, cr, r_max, gx0, gy0, gcell, gnx, gny, start, items, max_rings, value, sure)
    for k in range(len(redo)):
        if not sure[k]:
            return RINGS_UNSURE, far, none, nob, nob, none
    for k in range(len(redo)):
        vclear[redo[k]] = value[k]
    if len(redo):  # a clearance may grow past the running bound
        _raise_bound(running, running_n, 0, vclear, len(vclear))
        for k in range(len(redo)):
            if np.isfinite(value[k]) and value[k] > running[0]:
                running[0] = value[k]
    near_new = near_added(new_disks, far, cc, alive, vclear, side, seg, rr, order, keys, x0, y0, cell, ny, nx,
                          tail) if len(new_disks) else none
    tris = np.unique(np.concatenate((touched_tris, redo0, near_old, near_new)))
    ok, unsure, need = edge_flags(tris, tri, nbr, alive, vclear, cc, seg, pts, owner, ordinal, slot_circle, spacing,
                                  bounds, rr, kappa, False)
    if len(need) * len(cx) > brute_pairs:
        return SEGMENTS_LEFT, far, tris, ok, unsure, need
    if len(need):
        a = np.empty((len(need), 2))
        b = np.empty((len(need), 2))
        for m in range(len(need)):
            t, k = tris[need[m] // 3], need[m] % 3
            n = nbr[t, k]
            a[m, 0], a[m, 1], b[m, 0], b[m, 1] = cc[t, 0], cc[t, 1], cc[n, 0], cc[n, 1]
        out = np.empty(len(need))
        segment_clearance(a, b, cx, cy, cr, out)
        for m in range(len(need)):
            seg[tris[need[m] // 3], need[m] % 3] = out[m]
    set_edge_flags(tris, nbr, ok, unsure, seg, keep, rr)
    return REFRESHED, far, tris, ok, unsure, need


@njit(cache=True, nogil=True)
def _raise_bound(running, running_n, k, values, upto):  # noqa: ANN001, ANN202
    """``VoronoiGraph._bound``: bound ``k`` over the finite ``values[running_n[k]:upto]`` too."""
    if running_n[k] < upto:
        for t in range(running_n[k], upto):
            v = values[t]
            if np.isfinite(v) and v > running[k]:
                running[k] = v
        running_n[k] = upto


@njit(cache=True, nogil=True)
def segment_clearance(a, b, cx, cy, cr, out):  # noqa: ANN001
    """Exact ``min_c distance(segment a[i] b[i], centre c) - r_c`` over every circle (``World.segment_clearance``,
    the segment whole; ``kernels_jit.brute_segment_clearance``'s arithmetic): for the few edges an update checks."""
    for i in range(len(a)):
        ax, ay = a[i, 0], a[i, 1]
        ex, ey = b[i, 0] - ax, b[i, 1] - ay
        den = ex * ex + ey * ey
        best = np.inf
        for c in range(len(cx)):
            px, py = cx[c] - ax, cy[c] - ay
            t = (px * ex + py * ey) / den if den > 0 else 0.0
            t = min(max(t, 0.0), 1.0)
            dx, dy = px - t * ex, py - t * ey
            d = np.sqrt(dx * dx + dy * dy) - cr[c]
            if d < best:
                best = d
        out[i] = best


_JITTER = 1e-4  # ``sampling.JITTER``


@njit(cache=True, nogil=True)
def update_samples(circles, rows, slots, phase, spacing, bounds, cx, cy, cr, r_max, x0, y0, cell, nx, ny, start,  # noqa: ANN001, ANN201
                   items):
    """``VoronoiGraph._circle_samples`` of the few circles ``rows`` of an update: ``sampling.circle_samples`` (the
    same arithmetic in the same order: the same bits, a test compares them; ``phase`` from the ids), kept where
    no other circle buries them (``buried_samples``) and inside the workspace; points, slots and ordinals."""
    total = 0
    for m in range(len(rows)):
        total += int(_samples_around(circles[rows[m], 2], spacing))
    pts = np.empty((total, 2))
    owner_row = np.empty(total, dtype=np.int64)
    slot = np.empty(total, dtype=np.int64)
    ordinal = np.empty(total, dtype=np.int64)
    s = 0
    for m in range(len(rows)):
        x, y, r = circles[rows[m], 0], circles[rows[m], 1], circles[rows[m], 2]
        count = int(_samples_around(r, spacing))
        for k in range(count):
            angle = 2 * np.pi * (k + phase[m]) / count
            radius = r * (1.0 + _JITTER * ((k * 0.6180339887) % 1.0))
            pts[s, 0], pts[s, 1] = x + radius * np.cos(angle), y + radius * np.sin(angle)
            owner_row[s], slot[s], ordinal[s] = rows[m], slots[m], k
            s += 1
    buried = np.empty(total, dtype=np.bool_)
    buried_samples(pts, owner_row, cx, cy, cr, r_max, x0, y0, cell, nx, ny, start, items, buried)
    keep = np.empty(total, dtype=np.bool_)
    for s in range(total):
        px, py = pts[s, 0], pts[s, 1]
        keep[s] = not buried[s] and bounds[0] < px < bounds[2] and bounds[1] < py < bounds[3]
    sel = np.flatnonzero(keep)
    return pts[sel], slot[sel], ordinal[sel]


@njit(cache=True, nogil=True)
def commit_mesh(pts, owner, ordinal, vtri, tri, nbr, alive, cc, cr2, cr, n_pts, n_tri, removed, new_pts, new_owner,  # noqa: ANN001
                new_ord, cavity, new_tris, new_nbr, links):
    """``Triangulation._commit`` in one call, into the buffers' arrays (room made for the new rows; the first
    ``n_pts`` samples and ``n_tri`` triangles are in use): removed samples dead, new samples and triangles
    appended, the cavity dead, the links from outside set, the circumcircles (``circumcircles``) and every
    sample's triangle, in the reference's order."""
    k, m = len(new_pts), len(new_tris)
    for v in removed:
        owner[v] = -2  # ``triangulation.DEAD``
    for s in range(k):
        pts[n_pts + s, 0], pts[n_pts + s, 1] = new_pts[s, 0], new_pts[s, 1]
        owner[n_pts + s], ordinal[n_pts + s] = new_owner[s], new_ord[s]
    for t in cavity:
        alive[t] = False
    for r in range(len(links)):
        nbr[links[r, 0], links[r, 1]] = n_tri + links[r, 2]
    for j in range(m):
        for c in range(3):
            tri[n_tri + j, c], nbr[n_tri + j, c] = new_tris[j, c], new_nbr[j, c]
        alive[n_tri + j] = True
    circumcircles(pts[:n_pts + k], new_tris, cc[n_tri:n_tri + m], cr2[n_tri:n_tri + m])
    for j in range(m):
        cr[n_tri + j] = np.sqrt(cr2[n_tri + j])
    for s in range(k):
        vtri[n_pts + s] = -1
    for v in removed:
        vtri[v] = -1
    for c in range(3):
        for j in range(m):
            vtri[new_tris[j, c]] = n_tri + j


@njit(cache=True, nogil=True)
def replace_commit(pts, owner, ordinal, vtri, tri, nbr, alive, cc, cr2, cr, n_pts, n_tri, removed, new_pts, new_owner,  # noqa: ANN001, ANN201
                   new_ord, seen, incav, stamp, hint):
    """``mesh_replace`` on the buffers' first ``n_pts`` samples and ``n_tri`` triangles, then ``commit_mesh`` into
    them where they have room for the new rows (one call instead of two, for the few-sample updates of a living
    world). Returns ``mesh_replace``'s five results and whether they were committed (False with ``OK``: no room;
    the caller makes it and commits them)."""
    status, cav, new_tris, new_nbr, links = mesh_replace(pts[:n_pts], tri[:n_tri], nbr[:n_tri], alive[:n_tri],
                                                         cc[:n_tri], cr2[:n_tri], vtri[:n_pts], removed, new_pts,
                                                         seen, incav, stamp, hint)
    k, m = len(new_pts), len(new_tris)
    room = (n_pts + k <= min(len(pts), len(owner), len(ordinal), len(vtri))
            and n_tri + m <= min(len(tri), len(nbr), len(alive), len(cc), len(cr2), len(cr)))
    if status != OK or not room:
        return status, cav, new_tris, new_nbr, links, False
    commit_mesh(pts, owner, ordinal, vtri, tri, nbr, alive, cc, cr2, cr, n_pts, n_tri, removed, new_pts, new_owner,
                new_ord, cav, new_tris, new_nbr, links)
    return status, cav, new_tris, new_nbr, links, True


@njit(cache=True, nogil=True)
def extend_graph(keep, vclear, seg, side, first, m, cavity, touched, nbr, cc, bounds, rr):  # noqa: ANN001
    """``VoronoiGraph._replace_samples``' per-triangle data for the ``m`` triangles from ``first`` (room made):
    the cavity's flags cleared, the new rows' clearances unknown, and the longest sides of ``touched``
    (``edge_sides``)."""
    for t in cavity:
        keep[t, 0] = keep[t, 1] = keep[t, 2] = False
    for t in range(first, first + m):
        vclear[t] = np.nan
        keep[t, 0] = keep[t, 1] = keep[t, 2] = False
        seg[t, 0] = seg[t, 1] = seg[t, 2] = np.nan
        side[t] = 0.0
    edge_sides(touched, nbr, cc, bounds, rr, side)


@njit(cache=True, nogil=True)
def cell_index(cc, x0, y0, cell, ny, nx):  # noqa: ANN001, ANN201
    """``VoronoiGraph._window_index``'s sorted cell index of the circumcentres by a counting sort (stable: the
    order of ``np.argsort(key, kind="stable")``): the order and the sorted keys (``_cell_key``: column by
    column, points outside in the border cells, not finite past all)."""
    n = len(cc)
    past = nx * ny
    key = np.empty(n, dtype=np.int64)
    count = np.zeros(past + 2, dtype=np.int64)
    for t in range(n):
        x, y = cc[t, 0], cc[t, 1]
        if np.isfinite(x) and np.isfinite(y):
            key[t] = _cell_of(x, x0, cell, nx) * ny + _cell_of(y, y0, cell, ny)
        else:
            key[t] = past
        count[key[t] + 1] += 1
    for k in range(past + 1):
        count[k + 1] += count[k]
    order = np.empty(n, dtype=np.int64)
    keys = np.empty(n, dtype=np.int64)
    for t in range(n):
        at = count[key[t]]
        order[at], keys[at] = t, key[t]
        count[key[t]] = at + 1
    return order, keys


@njit(cache=True, nogil=True)
def merge_cell_index(order, keys, cc, alive, tail, x0, y0, cell, ny, nx):  # noqa: ANN001, ANN201
    """The window index grown by the triangles from ``tail`` on, its dead triangles dropped: the newer ones
    keyed (``cell_index``'s keys) and sorted, then merged, older first within a cell. The live part is the
    order of ``cell_index`` of every triangle (a stable sort: within a cell by triangle number)."""
    n = len(cc)
    m = n - tail
    past = nx * ny
    fresh_key = np.empty(m, dtype=np.int64)
    for j in range(m):
        x, y = cc[tail + j, 0], cc[tail + j, 1]
        if np.isfinite(x) and np.isfinite(y):
            fresh_key[j] = _cell_of(x, x0, cell, nx) * ny + _cell_of(y, y0, cell, ny)
        else:
            fresh_key[j] = past
    fresh = np.argsort(fresh_key, kind="mergesort")  # stable: within a cell by triangle number
    out_order = np.empty(len(order) + m, dtype=np.int64)
    out_keys = np.empty(len(order) + m, dtype=np.int64)
    i = j = k = 0
    while i < len(order) or j < m:
        if j >= m or (i < len(order) and keys[i] <= fresh_key[fresh[j]]):
            if alive[order[i]]:
                out_order[k], out_keys[k] = order[i], keys[i]
                k += 1
            i += 1
        else:
            t = tail + fresh[j]
            if alive[t]:
                out_order[k], out_keys[k] = t, fresh_key[fresh[j]]
                k += 1
            j += 1
    return out_order[:k].copy(), out_keys[:k].copy()
