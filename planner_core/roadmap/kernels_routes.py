"""Compiled kernels of a warm query's route search (numba), loaded with the roadmap's (``roadmap.compiled``).

A warm query on a large forest spent most of its route search in scipy's Dijkstra over the whole graph (with an
adjacency matrix assembled per query) and in numpy passes over every edge. Here:

- ``search_tree``: one shortest-path tree over the graph's fixed-stride adjacency (``VoronoiGraph._base_csr``,
  built once per graph) plus the query's anchor edges, without assembling a matrix. Bounded, it is an A*
  towards the other end (the straight distance is a lower bound of every route's rest, all edges being straight
  segments), stopped once no vertex can lie on a route up to ``stretch`` times the shortest: the vertices that
  the bounded trees need (``ds + dg <= stretch * L``) lie in an ellipse around start and goal instead of two
  disks of radius ``stretch * L``, and their distances and tree predecessors are Dijkstra's (a settled vertex
  that gets a shorter distance later is searched again, so rounding in the bound cannot leave one wrong).
- ``rank_edges``: ``homotopy._ranked_edges`` over the edges at the searched vertices only.
- ``select_routes``: ``homotopy.distinct_routes``'s loop over the ranked edges (route, loop against the shortest
  route, class) in one call.
- ``loop_winding_banded``: ``kernels_jit.loop_winding_kernel`` for many points, each segment tested only against
  the points in its y band (points sorted by y once per world): the same integer counts.
- ``sight_walk``: the via points' line of sight with the segments the grid
  cannot decide measured against the circles near them instead of every circle: the same kept vertices.

References (tests/test_route_kernels.py): scipy's Dijkstra (and networkx), the numpy ranking, the Python loop.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from planner_core.kernels_jit import (
    grid_segment_clearance,
    loop_box,
    route_nodes,
    segment_gap,
    segment_grid_gap,
    tree_walk,
)
from planner_core.roadmap.kernels_roadmap import loop_polyline

NO_PRED = -9999  # scipy.sparse.csgraph's "no predecessor"
BOUND_SLACK = 1e-9  # the bounded search runs this fraction beyond stretch * L: rounding in the A* keys


@njit(cache=True, nogil=True, inline="always")
def _dist(dx, dy):  # noqa: ANN001, ANN202
    """The A* key's straight distance (within an ulp of ``hypot``, which is slower)."""
    return math.sqrt(dx * dx + dy * dy)


@njit(cache=True, nogil=True, inline="always")
def _push(hk, hd, hv, size, key, d, v):  # noqa: ANN001, ANN202
    """Push (key, distance, vertex) on the binary min-heap of keys ``hk`` holding ``size`` entries; the new size."""
    i = size
    while i > 0:
        p = (i - 1) >> 1
        if hk[p] <= key:
            break
        hk[i] = hk[p]
        hd[i] = hd[p]
        hv[i] = hv[p]
        i = p
    hk[i] = key
    hd[i] = d
    hv[i] = v
    return size + 1


@njit(cache=True, nogil=True)
def search_tree(idx, w, n, root, src_idx, src_d, tgt_idx, tgt_d, cc, tx, ty, guided, hvals, stretch,  # noqa: ANN001
                bound, dist, pred, settled):
    """``search_tree_in`` with its working arrays allocated here (see there)."""
    cap = heap_capacity(n, len(src_idx))
    return search_tree_in(idx, w, n, root, src_idx, src_d, tgt_idx, tgt_d, cc, tx, ty, guided, hvals, stretch, bound,
                          dist, pred, settled, np.empty(n, dtype=np.bool_), np.empty(n, dtype=np.bool_), np.empty(n),
                          np.empty(cap), np.empty(cap), np.empty(cap, dtype=np.int64))


@njit(cache=True, nogil=True)
def heap_capacity(n, sources):  # noqa: ANN001, ANN201
    """The search's heap size: a push per strict improvement, and each vertex searched once offers at most 4."""
    return 4 * n + sources + 64


@njit(cache=True, nogil=True)
def search_tree_in(idx, w, n, root, src_idx, src_d, tgt_idx, tgt_d, cc, tx, ty, guided, hvals, stretch,  # noqa: ANN001
                   bound, dist, pred, settled, done, listed, tgt_w, hk, hd, hv):
    """One shortest-path tree from the virtual vertex ``root`` (n: start, n + 1: goal), joined to graph vertices
    ``src_idx`` by edges ``src_d``, over the stride-3 adjacency ``idx``/``w`` (self-loops: no edge). ``dist``
    and ``pred`` (n + 2 each) are filled as scipy's ``dijkstra`` fills them (inf / ``NO_PRED`` where not
    reached); ``settled`` gets the reached graph vertices; their count is returned with the route length L
    (count -1: the heap was full, the caller uses scipy's search).

    The other end, reached from ``tgt_idx`` by edges ``tgt_d`` (not part of the tree), at (``tx``, ``ty``).
    Unguided: every vertex reachable (plain Dijkstra). Guided: A* with the straight distance to the other end,
    stopped when the smallest key exceeds ``bound`` (given) or ``stretch * L`` (L found on the way): every
    vertex v with ``d(v) + |v - end| <= stretch * L`` is reached with Dijkstra's distance and predecessor (up
    to ties of equal lengths), which is all a route up to that stretch passes. With ``hvals`` (one per vertex,
    the other tree's distances where it is exact, inf elsewhere) instead of the straight distance, only the
    vertices with ``d(v) + hvals(v) <= bound`` are searched: those that routes up to the stretch pass (every
    vertex on the way to one of them is one of them too). The heap is written out here
    (binary, lazy deletion, fixed size): helper calls and growing arrays cost the search twice its time; its
    sift-down picks the child without a branch on the keys (the same child, so the same heap: a tenth of the
    search on forest_1000 was the mispredicted child test).

    The working arrays are the caller's (set here; a warm query's search reuses them instead of fresh pages of
    memory per call, which cost the kernel's page faults): ``done``, ``listed``, ``tgt_w`` of ``n`` and the heap
    ``hk``, ``hd``, ``hv`` of ``heap_capacity(n, len(src_idx))`` items exactly (its size is the full-heap test)."""
    inf = np.inf
    use_h = len(hvals) > 0
    for i in range(n + 2):
        dist[i] = inf
        pred[i] = NO_PRED
    for i in range(n):
        done[i] = False
        listed[i] = False
        tgt_w[i] = -1.0
    for j in range(len(tgt_idx)):
        tgt_w[tgt_idx[j]] = tgt_d[j]
    cap = len(hk)
    size = 0
    limit = bound
    target = n + 2  # the other end, as a heap item
    dist[root] = 0.0
    best_end = inf
    length = inf
    count = 0
    j = 0
    while True:
        # the next item to push: the source's edges first, then what the popped vertex offers
        if j < len(src_idx):
            v = src_idx[j]
            d = src_d[j]
            j += 1
            if not d < dist[v]:
                continue
            key = (d + hvals[v] if use_h else d + _dist(cc[v, 0] - tx, cc[v, 1] - ty)) if guided else d
            if key > limit:
                continue
            dist[v] = d
            pred[v] = root
            size = _push(hk, hd, hv, size, key, d, v)
            continue
        if size == 0:
            break
        key = hk[0]
        d = hd[0]
        v = hv[0]
        size -= 1
        if size > 0:
            lk = hk[size]
            ld = hd[size]
            lv = hv[size]
            i = 0
            while True:
                c = 2 * i + 1
                if c >= size:
                    break
                if c + 1 < size:
                    c += hk[c + 1] < hk[c]  # the right child only when strictly smaller, without a branch on it
                if hk[c] >= lk:
                    break
                hk[i] = hk[c]
                hd[i] = hd[c]
                hv[i] = hv[c]
                i = c
            hk[i] = lk
            hd[i] = ld
            hv[i] = lv
        if key > limit:
            break
        if v == target:
            if length == inf:
                length = d
                if guided and stretch * length * (1.0 + BOUND_SLACK) < limit:
                    limit = stretch * length * (1.0 + BOUND_SLACK)
            continue
        if d > dist[v] or done[v]:
            continue  # stale: the vertex got shorter since (or was searched at this distance already)
        done[v] = True
        if not listed[v]:
            listed[v] = True
            settled[count] = v
            count += 1
        if size + 4 > cap:  # only vertices searched again (rounding in the keys) can fill it: the caller falls back
            return -1, length
        if tgt_w[v] >= 0.0:
            e = d + tgt_w[v]
            if e < best_end:
                best_end = e
                size = _push(hk, hd, hv, size, e, e, target)
        base = 3 * v
        for k in range(3):
            u = idx[base + k]
            if u == v:
                continue
            nd = d + w[base + k]
            if nd < dist[u]:
                key_u = (nd + hvals[u] if use_h else nd + _dist(cc[u, 0] - tx, cc[u, 1] - ty)) if guided else nd
                if key_u > limit:
                    continue
                dist[u] = nd
                pred[u] = v
                done[u] = False
                size = _push(hk, hd, hv, size, key_u, nd, u)
    # What was given a distance but not searched at it is beyond the bound: unreached, as in a bounded Dijkstra.
    kept = 0
    for i in range(count):
        v = settled[i]
        if done[v]:
            settled[kept] = v
            kept += 1
    for v in range(n):
        if not done[v]:
            dist[v] = inf
            pred[v] = NO_PRED
    return kept, length


@njit(cache=True, nogil=True)
def rank_edges(idx, w, settled, dist_settled, dist_s, dist_g, length, max_stretch, limit):  # noqa: ANN001, ANN201
    """``homotopy._ranked_edges``: the graph edges (u, v) by the length of the shortest route through them
    (start ~ u, (u, v), v ~ goal), one per distinct length, the first ``limit`` (< 0: all), ties in the order of
    ``VoronoiGraph.edges``; only the edges at one tree's ``settled`` vertices (``dist_settled``: that tree's
    distances) can have a finite length."""
    m = len(settled)
    key = np.empty(3 * m, dtype=np.int64)
    cost = np.empty(3 * m)
    eu = np.empty(3 * m, dtype=np.int64)
    ev = np.empty(3 * m, dtype=np.int64)
    top = max_stretch * length
    low = length * (1.0 + 1e-9)
    c = 0
    for i in range(m):
        a = settled[i]
        for k in range(3):
            b = idx[3 * a + k]
            if b == a:
                continue
            if a < b:
                slot = 3 * a + k
            else:
                if dist_settled[b] < np.inf:
                    continue  # b is settled too: the edge is counted from b, its lower end
                slot = -1
                for j in range(3):
                    if idx[3 * b + j] == a:
                        slot = 3 * b + j
                        break
                if slot < 0:
                    continue
            t, s = (a, b) if a < b else (b, a)
            ww = w[slot]
            fwd = dist_s[t] + ww + dist_g[s]
            bwd = dist_s[s] + ww + dist_g[t]
            flip = bwd < fwd
            cst = bwd if flip else fwd
            if not (cst < np.inf and cst <= top and cst > low):
                continue
            key[c] = slot
            cost[c] = cst
            eu[c] = s if flip else t
            ev[c] = t if flip else s
            c += 1
    # The edges by (length, position in VoronoiGraph.edges) - the numpy ranking's stable sort - popped from a
    # heap: only the first ``limit`` distinct lengths are ever sorted.
    heap = np.arange(c)
    for i in range(c // 2 - 1, -1, -1):
        _down(heap, i, c, cost, key)
    want = c if limit < 0 else limit
    out = np.empty(min(want, c), dtype=np.int64)
    got = 0
    size = c
    last = -np.inf
    while size > 0 and got < want:
        top_i = heap[0]
        size -= 1
        heap[0] = heap[size]
        _down(heap, 0, size, cost, key)
        if got == 0 or cost[top_i] - last > 1e-9 * length:  # ``_distinct``: one edge per route length
            out[got] = top_i
            got += 1
        last = cost[top_i]
    out = out[:got]
    return eu[out], ev[out]


@njit(cache=True, nogil=True)
def _down(heap, i, size, cost, key):  # noqa: ANN001, ANN202
    """Sift heap item ``i`` down a min-heap of indices ordered by (cost, key)."""
    x = heap[i]
    cx, kx = cost[x], key[x]
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        y = heap[c]
        if c + 1 < size:
            z = heap[c + 1]
            if cost[z] < cost[y] or (cost[z] == cost[y] and key[z] < key[y]):
                c += 1
                y = z
        if cost[y] < cx or (cost[y] == cx and key[y] < kx):
            heap[i] = y
            i = c
        else:
            break
    heap[i] = x


@njit(cache=True, nogil=True)
def _distinct(order, cost, length):  # noqa: ANN001, ANN202
    """``homotopy._distinct``: the first of each run of equal route lengths."""
    if len(order) == 0:
        return order
    keep = np.empty(len(order), dtype=np.bool_)
    keep[0] = True
    for i in range(1, len(order)):
        keep[i] = cost[order[i]] - cost[order[i - 1]] > 1e-9 * length
    return order[keep]


@njit(cache=True, nogil=True)
def loop_winding_banded(loop, points, ys, order, out):  # noqa: ANN001
    """``loop_winding_kernel(loop, points, out)`` with ``ys``/``order`` the points' y sorted and their order: each
    segment counts only for the points whose y lies in its half-open band, the same tests in another order."""
    lox, loy, hix, hiy = loop_box(loop)
    for k in range(len(points)):
        out[k] = 0
    for i in range(len(loop) - 1):
        ay = loop[i, 1]
        by = loop[i + 1, 1]
        if ay == by:
            continue
        lo = np.searchsorted(ys, min(ay, by), side="left")
        hi = np.searchsorted(ys, max(ay, by), side="left")
        ax = loop[i, 0]
        bx = loop[i + 1, 0]
        for j in range(lo, hi):
            k = order[j]
            px = points[k, 0]
            py = points[k, 1]
            if not (px >= lox and px <= hix and py >= loy and py <= hiy):
                continue
            cross = (bx - ax) * (py - ay) - (px - ax) * (by - ay)
            if ay <= py:
                if cross > 0:
                    out[k] += 1
            elif cross < 0:
                out[k] -= 1


@njit(cache=True, nogil=True)
def _same(turns, seen_idx, seen_val, seen_ptr, j):  # noqa: ANN001, ANN202
    """Whether the dense winding vector ``turns`` equals the sparse one ``j`` of the seen list."""
    a, b = seen_ptr[j], seen_ptr[j + 1]
    nz = 0
    for i in range(len(turns)):
        if turns[i] != 0:
            nz += 1
    if nz != b - a:
        return False
    for i in range(a, b):  # noqa: SIM110 - numba: no generators
        if turns[seen_idx[i]] != seen_val[i]:
            return False
    return True


@njit(cache=True, nogil=True)
def _route_class(nodes, size, cc, start, start_lead, goal_lead, goal, refs, ys, order, buf, out):  # noqa: ANN001, ANN202
    """``homotopy.homotopy_class`` of ``VoronoiGraph.route_of(nodes)``'s polyline as a dense winding vector."""
    c = 0
    buf[c, 0], buf[c, 1] = start[0], start[1]
    c += 1
    for i in range(len(start_lead)):
        buf[c, 0], buf[c, 1] = start_lead[i, 0], start_lead[i, 1]
        c += 1
    for i in range(size):
        buf[c, 0], buf[c, 1] = cc[nodes[i], 0], cc[nodes[i], 1]
        c += 1
    for i in range(len(goal_lead) - 1, -1, -1):
        buf[c, 0], buf[c, 1] = goal_lead[i, 0], goal_lead[i, 1]
        c += 1
    buf[c, 0], buf[c, 1] = goal[0], goal[1]
    c += 1
    buf[c, 0], buf[c, 1] = start[0], start[1]
    loop_winding_banded(buf[: c + 1], refs, ys, order, out)


@njit(cache=True, nogil=True)
def _loop_turns(nodes, best, verts, start, goal, refs, ys, order, buf, out):  # noqa: ANN001, ANN202
    """``kernels_roadmap.loop_turns`` with the banded winding count (the same loop, the same integers)."""
    n = loop_polyline(nodes, best, verts, start[0], start[1], goal[0], goal[1], buf)
    if n == 0:
        return False
    loop_winding_banded(buf[:n], refs, ys, order, out)
    return True


@njit(cache=True, nogil=True)
def select_routes(eu, ev, pred_s, pred_g, n, best, cc, start, start_lead, goal_lead, goal, refs, ys, order,  # noqa: ANN001, ANN201
                  seen_classes, wanted, kept_classes):
    """``distinct_routes``'s loop over the ranked edges ``eu``/``ev``: each edge's route (``route_nodes``), its
    loop against the shortest route ``best`` (``loop_turns``), skipped when that loop was seen (or is empty),
    else its class, kept when it is not among the classes seen so far (``seen_classes``, dense rows, growing).
    Stops after ``wanted`` new classes. Returns the kept edges' positions and -1 for an edge whose vertex the
    trees did not reach (the caller raises the search's own error there); the i-th kept route's class (its
    ``homotopy_class`` as a dense winding vector) goes to row i of ``kept_classes`` (``wanted`` rows)."""
    r = len(refs)
    pos = np.full(n, -1, dtype=np.int64)
    nodes = np.empty(n, dtype=np.int64)
    buf = np.empty((len(best) + n + 5, 2))
    route_buf = np.empty((n + len(start_lead) + len(goal_lead) + 3, 2))
    turns = np.zeros(r, dtype=np.int64)
    cls = np.zeros(r, dtype=np.int64)
    seen_idx = np.empty(64, dtype=np.int64)
    seen_val = np.empty(64, dtype=np.int64)
    seen_ptr = np.zeros(len(eu) + 1, dtype=np.int64)
    loops = 0
    classes = seen_classes.copy()
    n_classes = len(classes)
    out = np.empty(wanted, dtype=np.int64)
    got = 0
    for e in range(len(eu)):
        if got >= wanted:
            break
        size = route_nodes(pred_s, pred_g, n, eu[e], ev[e], pos, nodes)
        if size < 0:
            out[got] = -1 - e
            got += 1
            break
        if r == 0 or not _loop_turns(nodes[:size], best, cc, start, goal, refs, ys, order, buf, turns):
            continue  # the empty loop: seen from the start
        empty = True
        for i in range(r):
            if turns[i] != 0:
                empty = False
                break
        if empty:
            continue
        seen = False
        for j in range(loops):
            if _same(turns, seen_idx, seen_val, seen_ptr, j):
                seen = True
                break
        if seen:
            continue
        at = seen_ptr[loops]
        for i in range(r):
            if turns[i] != 0:
                if at >= len(seen_idx):
                    grown_i = np.empty(2 * len(seen_idx), dtype=np.int64)
                    grown_v = np.empty(2 * len(seen_idx), dtype=np.int64)
                    grown_i[:at] = seen_idx[:at]
                    grown_v[:at] = seen_val[:at]
                    seen_idx, seen_val = grown_i, grown_v
                seen_idx[at] = i
                seen_val[at] = turns[i]
                at += 1
        loops += 1
        seen_ptr[loops] = at
        _route_class(nodes, size, cc, start, start_lead, goal_lead, goal, refs, ys, order, route_buf, cls)
        new = True
        for j in range(n_classes):
            same = True
            for i in range(r):
                if classes[j, i] != cls[i]:
                    same = False
                    break
            if same:
                new = False
                break
        if new:
            grown = np.empty((n_classes + 1, r), dtype=np.int64)
            grown[:n_classes] = classes[:n_classes]
            grown[n_classes] = cls
            classes = grown
            n_classes += 1
            kept_classes[got] = cls
            out[got] = e
            got += 1
    return out[:got]


@njit(cache=True, nogil=True)
def walk_up(pred, node, root, out):  # noqa: ANN001, ANN201
    """``RouteSearch._walk`` reversed: the vertices from the tree's root (without it) down to ``node`` into
    ``out``, their count returned; -1 when the walk meets an unreached vertex."""
    size = tree_walk(pred, node, root, out)
    if size < 0:
        return -1
    for i in range(size // 2):
        out[i], out[size - 1 - i] = out[size - 1 - i], out[i]
    return size


@njit(cache=True, nogil=True)
def nearest_first(xs, ys, px, py, k, out):  # noqa: ANN001, ANN201
    """``voronoi._nearest_first`` of the squared distances from (px, py) to the points (xs, ys) for
    ``len(xs) > 4 k``: the ``k`` nearest (and any tied with the k-th) by distance, ties by index, into ``out``
    (k entries); their count, or -1 when more than ``k`` tie at the k-th distance (numpy's sort may order those
    otherwise: the caller uses it)."""
    best = np.full(k, np.inf)
    for i in range(len(xs)):
        dx = xs[i] - px
        dy = ys[i] - py
        d = dx * dx + dy * dy
        if d < best[k - 1]:
            j = k - 1
            while j > 0 and best[j - 1] > d:
                best[j] = best[j - 1]
                j -= 1
            best[j] = d
    cut = best[k - 1]
    count = 0
    for i in range(len(xs)):
        dx = xs[i] - px
        dy = ys[i] - py
        d = dx * dx + dy * dy
        if d <= cut:
            if count >= k:
                return -1
            j = count
            while j > 0:  # insertion by (distance, index): stable, as numpy's sort of k <= 16 items
                dj = xs[out[j - 1]] - px
                ej = ys[out[j - 1]] - py
                if dj * dj + ej * ej <= d:
                    break
                out[j] = out[j - 1]
                j -= 1
            out[j] = i
            count += 1
    return count


@njit(cache=True, nogil=True)
def nearest_sight(xs, ys, px, py, k, order, origin, cell, nx, ny, table, cx, cy, cr, clear, inside):  # noqa: ANN001, ANN201
    """``nearest_first`` into ``order`` and, for the vertices found, the grid pass of the segments from (px, py) to
    them (``kernels_jit.grid_segment_clearance`` into ``clear`` / ``inside``, k entries each): a join's first
    batch in one call. Returns ``nearest_first``'s count (-1: ties, nothing measured)."""
    count = nearest_first(xs, ys, px, py, k, order)
    if count <= 0:
        return count
    a = np.empty((count, 2))
    b = np.empty((count, 2))
    for i in range(count):
        a[i, 0] = px
        a[i, 1] = py
        b[i, 0] = xs[order[i]]
        b[i, 1] = ys[order[i]]
    grid_segment_clearance(a, b, origin, cell, nx, ny, table, cx, cy, cr, clear, inside)
    return count


@njit(cache=True, nogil=True)
def segment_below(ax, ay, bx, by, need, origin, cell, nx, ny, table, cx, cy, cr, margin):  # noqa: ANN001, ANN201
    """Whether the segment (ax, ay)-(bx, by) comes closer than ``need`` to a circle, by
    ``kernels_jit.grid_segment_clearance``'s pass (the same cells, candidates and gaps) stopped at the first
    candidate closer than ``need``: 1 (closer: its clearance is below ``need``, exact or not), 0 (every candidate at
    least ``need`` away, ``need`` below ``margin``: the clearance is at least ``need``), -1 where the pass cannot
    tell (the segment leaves the grid, or ``need`` is not below ``margin`` and no candidate is closer)."""
    best, inside = segment_grid_gap(ax, ay, bx, by, origin, cell, nx, ny, table, cx, cy, cr, need)
    if not inside:
        return -1
    if best < need:
        return 1
    return 0 if need < margin else -1


@njit(cache=True, nogil=True)
def nearest_visible(xs, ys, used, px, py, k, rr, origin, cell, nx, ny, table, cx, cy, cr, margin, ids, off):  # noqa: ANN001, ANN201
    """``VoronoiGraph.visible_vertices``' first batch decided in one call where ``nearest_sight`` decides it: of the
    ``k`` nearest vertices (``nearest_first``), those whose segment from (px, py) keeps ``rr`` (grid clearance
    ``>= rr``), nearest first, as graph vertices (``used``) into ``ids`` and their offsets from (px, py) into
    ``off`` (count, 2: the reference's ``ends - point``, whose ``np.hypot`` the caller takes). Returns their count,
    or -1 where the reference has more to do: ties at the k-th, a segment the grid cannot decide (``inside`` false,
    or at or above ``margin`` with ``rr`` too), or no vertex in sight."""
    order = np.empty(k, dtype=np.int64)
    clear = np.empty(k)
    inside = np.empty(k, dtype=np.bool_)
    count = nearest_sight(xs, ys, px, py, k, order, origin, cell, nx, ny, table, cx, cy, cr, clear, inside)
    if count <= 0:
        return -1
    for i in range(count):
        if not inside[i] or (clear[i] >= margin and rr >= margin):
            return -1
    c = 0
    for i in range(count):
        if clear[i] >= rr:
            o = order[i]
            ids[c] = used[o]
            off[c, 0] = xs[o] - px
            off[c, 1] = ys[o] - py
            c += 1
    return c if c > 0 else -1


@njit(cache=True, nogil=True)
def _near_segment_clearance(ax, ay, bx, by, reach, cx, cy, cr, x0, y0, cell, nx, ny, start, items):  # noqa: ANN001, ANN202
    """``brute_segment_clearance`` of one segment over the circles whose centre lies within ``reach`` of its
    bounding box (by centre cells, ``kernels_mesh.centre_cells``): the same value wherever the true
    clearance is below ``reach - r_max`` (the nearest circle is then among them), otherwise at least that."""
    ex = bx - ax
    ey = by - ay
    den = ex * ex + ey * ey
    i_lo = min(max(int(math.floor((min(ax, bx) - reach - x0) / cell)) - 1, 0), nx - 1)
    i_hi = min(max(int(math.floor((max(ax, bx) + reach - x0) / cell)) + 1, 0), nx - 1)
    j_lo = min(max(int(math.floor((min(ay, by) - reach - y0) / cell)) - 1, 0), ny - 1)
    j_hi = min(max(int(math.floor((max(ay, by) + reach - y0) / cell)) + 1, 0), ny - 1)
    best = np.inf
    for i in range(i_lo, i_hi + 1):
        for j in range(j_lo, j_hi + 1):
            cell_id = i * ny + j
            for s in range(start[cell_id], start[cell_id + 1]):
                c = items[s]
                d = segment_gap(cx[c] - ax, cy[c] - ay, ex, ey, den, cr[c])
                if d < best:
                    best = d
    return best


@njit(cache=True, nogil=True)
def sight_walk(route, clear, rr, sight_margin, origin, cell, nx, ny, table, gx, gy, gr, margin, cx, cy, cr,  # noqa: ANN001, ANN201
               r_max, x0, y0, c_cell, c_nx, c_ny, start, items, kept):
    """``via_points.line_of_sight_via_points`` compiled: from the last kept vertex walk along the route and keep
    the vertex before the first whose segment comes closer than ``rr + sight_margin * (route clearance between
    - rr)``. Each segment by the grid pass, exact below its margin; where that cannot decide, against the circles
    near it (by centre cells): a segment only has to be told apart from ``need``, and every circle closer than
    that is near it. Writes the kept indices into ``kept`` and returns their number."""
    m = len(route)
    a = np.empty((1, 2))
    b = np.empty((1, 2))
    out = np.empty(1)
    inside = np.empty(1, dtype=np.bool_)
    count = 0
    i = 0
    while i < m - 1:
        j_stop = m - 1
        running = clear[i]
        for j in range(i + 1, m):
            running = min(running, clear[j])
            need = rr + sight_margin * max(running - rr, 0.0)
            a[0, 0] = route[i, 0]
            a[0, 1] = route[i, 1]
            b[0, 0] = route[j, 0]
            b[0, 1] = route[j, 1]
            grid_segment_clearance(a, b, origin, cell, nx, ny, table, gx, gy, gr, out, inside)
            if not inside[0] or (out[0] >= margin and need > margin):
                reach = need + r_max
                out[0] = _near_segment_clearance(a[0, 0], a[0, 1], b[0, 0], b[0, 1], reach * (1.0 + 1e-9) + 1e-300,
                                                 cx, cy, cr, x0, y0, c_cell, c_nx, c_ny, start, items)
            if out[0] < need:
                j_stop = max(j - 1, i + 1)  # always progress: a route edge itself is safe
                break
        if j_stop >= m - 1:
            break
        kept[count] = j_stop
        count += 1
        i = j_stop
    return count
