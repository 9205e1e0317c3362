"""Reference answers for benchmarks: the exact shortest path and the largest achievable minimum clearance.

A planner's length is only meaningful against the optimum, and its safety against the best possible margin.

Shortest path. A disk robot among circles is a point among the circles inflated by the robot radius, inside
the bounds shrunk by it. A shortest path there is made of straight segments tangent to the inflated circles
(bitangents between two circles, tangents from start and goal) and arcs along the circles between tangent
points: the tangent (visibility) graph. Walls never bend a shortest path (the shrunk box is convex), they only
forbid tangent points and arcs outside it. Intersecting inflated circles are handled exactly: a tangent
point inside another circle is unusable, and an arc is blocked where another circle (or a wall) overlaps it.
Dijkstra on that graph gives the exact length.

Scaling: all O(N^2) bitangents of a 1000-circle forest would be two million segments. Two exact prunings keep
it to seconds: (1) an upper bound ``U`` on the optimum, from the same graph restricted to near neighbours
(any path in it is valid), drops every segment ``P-Q`` with ``|s-P| + |PQ| + |Q-g| > U`` - no shortest path
can use it; (2) candidate segments are culled by sample points that fall in raster cells lying strictly
inside an inflated circle (a proof of collision); only survivors get the exact segment check
(``World.segment_clearance``).

Largest achievable clearance. A maximin path runs on the Voronoi diagram of the obstacles, so the widest
path (bottleneck) of the Voronoi graph, with every edge weighted by its exact clearance to the circles, is the
reference. It is an achievable value (a lower bound of the true maximum, within 1-2 % of it where a
gap between two circles decides, from graphs of two sample spacings). The graph treats the workspace edges as
obstacles too, so where the way runs along a wall, a path hugging that wall can keep more from the circles.

Tolerance: tangent points are computed in floating point, so the graph accepts a segment whose exact clearance
is within ``TOL`` of the scene extent below the robot radius (rounding is about 1e-16 of it). The returned
polyline is safe without any tolerance: arcs are drawn as polygons *circumscribing* the arc (every piece is
tangent to the inflated circle, ``ARC_DEVIATION`` outside it at the corners), and points on circles are pushed
out by ``_PUSH`` of the extent, far above rounding and far below anything measurable.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

from planner_core.roadmap.voronoi import VoronoiGraph, build_graph, sample_spacing
from planner_core.world.obstacles import World

TOL = 1e-9
"""Accepted rounding of the exact checks, relative to the scene extent."""

_PUSH = 1e-12  # drawn points on a circle are moved out by this fraction of the scene extent

ARC_DEVIATION = 1e-4
"""Outward deviation of a drawn arc's circumscribing polygon, relative to the inflated radius."""

_SMALL = 120  # up to this many circles, every pair is a candidate straight away (no upper-bound pass)
_NEIGHBOURS = 16  # neighbours per circle in the upper-bound pass
_RASTER_CELLS = 1 << 22  # at most this many raster cells
_SAMPLES_PER_ROUND = 16


@dataclass(frozen=True)
class ShortestPath:
    """The exact shortest collision-free path: its length (segments + true arcs) and a polyline."""

    length: float
    path: np.ndarray  # (M, 2) from start to goal; arcs as circumscribing polygons


@dataclass(frozen=True)
class Bottleneck:
    """The widest route of the Voronoi graph: its minimum clearance above the robot radius, and the route."""

    clearance: float
    path: np.ndarray


# --- small geometry ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Disks:
    """The non-redundant circles, inflated by the robot radius, and the shrunk bounds."""

    centre: np.ndarray  # (K, 2)
    radius: np.ndarray  # (K,)
    box: np.ndarray  # (4,) bounds shrunk by the robot radius

    @classmethod
    def of(cls, world: World) -> _Disks:
        keep = ~world.redundant if world.n_circles else np.zeros(0, dtype=bool)
        c = world.circles[keep]
        rr = world.robot_radius
        b = world.bounds
        return cls(c[:, :2].copy(), c[:, 2] + rr, np.array([b[0] + rr, b[1] + rr, b[2] - rr, b[3] - rr]))

    def point(self, disk: np.ndarray, angle: np.ndarray) -> np.ndarray:
        return self.centre[disk] + self.radius[disk, None] * np.column_stack((np.cos(angle), np.sin(angle)))

    def in_box(self, p: np.ndarray, eps: float) -> np.ndarray:
        b = self.box
        return (p[:, 0] >= b[0] - eps) & (p[:, 0] <= b[2] + eps) & (p[:, 1] >= b[1] - eps) & (p[:, 1] <= b[3] + eps)


def _point_tangents(p: np.ndarray, disks: _Disks, which: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angles (on each disk) of the two tangent points seen from ``p``; disks containing ``p`` are dropped."""
    d_vec = p - disks.centre[which]
    d = np.hypot(*d_vec.T)
    ok = d >= disks.radius[which]
    which, d_vec, d = which[ok], d_vec[ok], d[ok]
    base = np.arctan2(d_vec[:, 1], d_vec[:, 0])
    half = np.arccos(np.clip(disks.radius[which] / d, -1.0, 1.0))
    return np.repeat(which, 2), np.column_stack((base - half, base + half)).ravel()


def _bitangents(disks: _Disks, i: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, ...]:
    """All bitangents of the pairs (i, j): disk and angle of each end. External ones exist when neither disk
    contains the other, internal (crossing) ones when the disks are apart."""
    ci, cj, ri, rj = disks.centre[i], disks.centre[j], disks.radius[i], disks.radius[j]
    d = np.hypot(*(cj - ci).T)
    phi = np.arctan2(cj[:, 1] - ci[:, 1], cj[:, 0] - ci[:, 0])
    out_i, out_j, ang_i, ang_j = [], [], [], []
    with np.errstate(invalid="ignore", divide="ignore"):
        ext = d > np.abs(ri - rj)
        a = np.arccos(np.clip((ri - rj) / d, -1.0, 1.0))
        for sign in (1.0, -1.0):
            out_i.append(i[ext]), out_j.append(j[ext])
            ang_i.append(phi[ext] + sign * a[ext]), ang_j.append(phi[ext] + sign * a[ext])
        inn = d > ri + rj
        b = np.arccos(np.clip((ri + rj) / d, -1.0, 1.0))
        for sign in (1.0, -1.0):
            out_i.append(i[inn]), out_j.append(j[inn])
            ang_i.append(phi[inn] + sign * b[inn]), ang_j.append(phi[inn] + sign * b[inn] + np.pi)
    return tuple(np.concatenate(x) for x in (out_i, ang_i, out_j, ang_j))


# --- culling -----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Raster:
    """Cells lying strictly inside some inflated circle: a sample point in one proves a segment blocked."""

    origin: np.ndarray
    cell: float
    shape: tuple[int, int]
    solid: np.ndarray  # (nx * ny,) bool

    @classmethod
    def build(cls, disks: _Disks, bounds: np.ndarray) -> _Raster:
        lo, hi = bounds[:2], bounds[2:]
        area = float(np.prod(hi - lo))
        cell = max(0.5 * float(disks.radius.min()), float(np.sqrt(area / _RASTER_CELLS)))
        shape = (int(np.ceil((hi[0] - lo[0]) / cell)), int(np.ceil((hi[1] - lo[1]) / cell)))
        solid = np.zeros(shape, dtype=bool)
        half_diag = cell * np.sqrt(0.5)
        for (cx, cy), r in zip(disks.centre, disks.radius, strict=True):
            if r * (1 - TOL) <= half_diag:
                continue
            i0, i1 = (np.clip(np.floor((np.array([cx - r, cx + r]) - lo[0]) / cell), 0, shape[0])).astype(int)
            j0, j1 = (np.clip(np.floor((np.array([cy - r, cy + r]) - lo[1]) / cell), 0, shape[1])).astype(int)
            xs = lo[0] + (np.arange(i0, i1 + 1) + 0.5) * cell
            ys = lo[1] + (np.arange(j0, j1 + 1) + 0.5) * cell
            inside = np.hypot(xs[:, None] - cx, ys[None, :] - cy) + half_diag < r * (1 - TOL)
            i1c, j1c = min(i1 + 1, shape[0]), min(j1 + 1, shape[1])
            solid[i0:i1c, j0:j1c] |= inside[: i1c - i0, : j1c - j0]
        return cls(lo.copy(), cell, shape, solid.ravel())

    def solid_at(self, p: np.ndarray) -> np.ndarray:
        """Points in a solid cell (surely inside an inflated circle)."""
        ij = np.floor((p - self.origin) / self.cell).astype(np.int64)
        inside = (ij[:, 0] >= 0) & (ij[:, 0] < self.shape[0]) & (ij[:, 1] >= 0) & (ij[:, 1] < self.shape[1])
        flat = np.where(inside, ij[:, 0] * self.shape[1] + ij[:, 1], 0)
        return inside & self.solid[flat]

    def blocked(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Segments with a sample point in a solid cell (surely blocked); the others are undecided.

        Samples come in van der Corput order (coarse first, then refining), so a blocked long segment is found
        in a few rounds; the rounds stop at a spacing of one cell.
        """
        n = len(a)
        length = np.hypot(*(b - a).T)
        need = np.maximum(1, 2 ** np.ceil(np.log2(np.maximum(length / self.cell, 1.0)))).astype(np.int64)
        hit = np.zeros(n, dtype=bool)
        alive = np.arange(n)
        m0 = 0
        while len(alive):
            m = np.arange(m0, m0 + _SAMPLES_PER_ROUND)
            t = _van_der_corput(m)
            seg = np.repeat(alive, len(m))
            tt = np.tile(t, len(alive))
            use = np.tile(m, len(alive)) < need[seg]
            seg, tt = seg[use], tt[use]
            solid = self.solid_at(a[seg] + tt[:, None] * (b[seg] - a[seg]))
            hit[seg[solid]] = True
            m0 += _SAMPLES_PER_ROUND
            alive = alive[~hit[alive] & (need[alive] > m0)]
        return hit


def _van_der_corput(m: np.ndarray) -> np.ndarray:
    """Base-2 radical inverse: 0, 1/2, 1/4, 3/4, ... (every prefix of length 2^k is a uniform grid)."""
    out = np.zeros(len(m))
    m = m.copy()
    scale = 0.5
    while m.any():
        out += (m & 1) * scale
        m >>= 1
        scale *= 0.5
    return out


# --- the tangent graph -------------------------------------------------------------------------------------
@dataclass
class _Graph:
    """Nodes: 0 start, 1 goal, then tangent points (disk, angle). Edges: segments and arcs."""

    disks: _Disks
    start: np.ndarray
    goal: np.ndarray
    node_disk: np.ndarray
    node_angle: np.ndarray
    node_xy: np.ndarray
    u: np.ndarray
    v: np.ndarray
    w: np.ndarray
    arc_sweep: np.ndarray  # signed angle from u to v along the disk; nan for segments
    extent: float

    def solve(self) -> tuple[float, list[int]] | None:
        n = len(self.node_xy)
        if len(self.u) == 0:
            return None
        w = self.w + 1e-300  # explicit zeros (coincident tangent points) must stay edges
        a = csr_matrix((np.concatenate([w, w]), (np.concatenate([self.u, self.v]),
                                                          np.concatenate([self.v, self.u]))), shape=(n, n))
        dist, pred = dijkstra(a, directed=True, indices=0, return_predecessors=True)
        if not np.isfinite(dist[1]):
            return None
        chain = [1]
        while chain[-1] != 0:
            chain.append(int(pred[chain[-1]]))
        return float(dist[1]), chain[::-1]

    def polyline(self, nodes: list[int]) -> np.ndarray:
        """Straight segments as they are; arcs as circumscribing polygons (pieces tangent to the circle).

        Points on a circle are pushed out by ``_PUSH`` of the scene extent, so that rounding of the tangent
        points never leaves the drawn path a hair inside a circle (the exact check allows no tolerance).
        """
        n = len(self.node_xy)
        keys = self.u * n + self.v
        order = np.argsort(keys)
        push = _PUSH * self.extent

        def edge(a: int, b: int) -> int | None:
            k = np.searchsorted(keys[order], a * n + b)
            return int(order[k]) if k < len(keys) and keys[order[k]] == a * n + b else None

        def xy(node: int) -> np.ndarray:
            disk = self.node_disk[node]
            if disk < 0:
                return self.node_xy[node][None]
            out = self.node_xy[node] - self.disks.centre[disk]
            return (self.disks.centre[disk] + out * (1 + push / self.disks.radius[disk]))[None]

        out = [xy(nodes[0])]
        for a, b in zip(nodes[:-1], nodes[1:], strict=True):
            k, sweep = edge(a, b), None
            if k is not None:
                sweep = self.arc_sweep[k]
            elif (back := edge(b, a)) is not None:
                sweep = -self.arc_sweep[back]
            if sweep is not None and np.isfinite(sweep) and sweep != 0.0:
                out.append(_circumscribed_arc(self.disks, int(self.node_disk[a]), float(self.node_angle[a]), sweep,
                                              push))
            out.append(xy(b))
        return np.concatenate(out)


def _circumscribed_arc(disks: _Disks, disk: int, theta0: float, sweep: float, push: float) -> np.ndarray:
    """Interior vertices of a polygon whose pieces are tangent to the circle at evenly spaced angles."""
    r = disks.radius[disk] + push
    step = 2.0 * np.arccos(1.0 / (1.0 + ARC_DEVIATION))
    pieces = max(1, int(np.ceil(abs(sweep) / step)))
    delta = sweep / pieces
    mid = theta0 + (np.arange(pieces) + 0.5) * delta
    rad = r / np.cos(0.5 * delta)
    return disks.centre[disk] + rad * np.column_stack((np.cos(mid), np.sin(mid)))


def _arc_blockers(disks: _Disks) -> np.ndarray:
    """Sorted keys ``disk * 8 + angle`` of the centres of the arcs of each disk covered by another disk or
    lying outside the shrunk box. Tangent points are never inside those arcs, so an arc between two tangent
    points is blocked exactly when it contains one of these centres."""
    k = len(disks.radius)
    keys = []
    if k > 1:
        tree = cKDTree(disks.centre)
        pairs = tree.query_pairs(2 * float(disks.radius.max()), output_type="ndarray")
        if len(pairs):
            i, j = pairs[:, 0], pairs[:, 1]
            d_vec = disks.centre[j] - disks.centre[i]
            d = np.hypot(*d_vec.T)
            cross = d < disks.radius[i] + disks.radius[j]
            i, j, d_vec = i[cross], j[cross], d_vec[cross]
            a_ij = np.arctan2(d_vec[:, 1], d_vec[:, 0])
            keys += [i * 8 + np.mod(a_ij, 2 * np.pi), j * 8 + np.mod(a_ij + np.pi, 2 * np.pi)]
    c, r, b = disks.centre, disks.radius, disks.box
    idx = np.arange(k)
    for mask, angle in ((c[:, 0] - r < b[0], np.pi), (c[:, 0] + r > b[2], 0.0),
                        (c[:, 1] - r < b[1], 1.5 * np.pi), (c[:, 1] + r > b[3], 0.5 * np.pi)):
        keys.append(idx[mask] * 8 + angle)
    return np.sort(np.concatenate(keys)) if keys else np.zeros(0)


def _arcs(disks: _Disks, node_disk: np.ndarray, node_angle: np.ndarray, first: int,
          blockers: np.ndarray) -> tuple[np.ndarray, ...]:
    """Free arcs between angularly consecutive tangent points of every disk (nodes ``first`` onwards)."""
    ids = np.arange(first, len(node_disk))
    if len(ids) == 0:
        return (np.zeros(0, dtype=np.int64),) * 2 + (np.zeros(0),) * 2
    ang = np.mod(node_angle[ids], 2 * np.pi)
    dk = node_disk[ids]
    order = np.lexsort((ang, dk))
    ids, ang, dk = ids[order], ang[order], dk[order]
    starts = np.flatnonzero(np.r_[True, dk[1:] != dk[:-1]])
    ends = np.r_[starts[1:], len(ids)]
    size = ends - starts
    nxt = np.arange(len(ids)) + 1
    nxt[ends - 1] = starts  # the last tangent point of a disk wraps to its first
    many = np.repeat(size, size) >= 2
    u, v = ids[many], ids[nxt][many]
    a0, a1 = ang[many], ang[nxt][many]
    sweep = np.mod(a1 - a0, 2 * np.pi)
    disk = dk[many]
    base = disk * 8.0
    lo = np.searchsorted(blockers, base + a0, side="right")
    hi_end = base + a0 + sweep
    wrap = hi_end > base + 2 * np.pi
    count = np.searchsorted(blockers, np.where(wrap, base + 2 * np.pi, hi_end), side="left") - lo
    count += np.where(wrap, np.searchsorted(blockers, base + (hi_end - base - 2 * np.pi), side="left")
                      - np.searchsorted(blockers, base, side="left"), 0)
    free = count == 0
    return u[free], v[free], (disks.radius[disk] * sweep)[free], sweep[free]


class _TangentSolver:
    """Builds and searches tangent graphs for one world, start and goal."""

    def __init__(self, world: World, start: np.ndarray, goal: np.ndarray) -> None:
        self.world, self.start, self.goal = world, start, goal
        self.disks = _Disks.of(world)
        self.eps = TOL * max(world.extent, world.robot_radius)
        self.raster = _Raster.build(self.disks, world.bounds)
        self.blockers = _arc_blockers(self.disks)

    def solve(self, pairs: np.ndarray, candidates: np.ndarray, bound: float) -> tuple[float, np.ndarray] | None:
        """Shortest path using the bitangents of ``pairs`` and the start/goal tangents to ``candidates``;
        segments that cannot be on a path shorter than ``bound`` are dropped."""
        d = self.disks
        s, g = self.start, self.goal
        # Segments as (disk or -1/-2, angle) at both ends; -1 start, -2 goal.
        sd, sa = _point_tangents(s, d, candidates)
        gd, ga = _point_tangents(g, d, candidates)
        bi, ba, bj, bb = _bitangents(d, pairs[:, 0], pairs[:, 1]) if len(pairs) else (np.zeros(0, int),) * 4
        end0_disk = np.concatenate([np.full(len(sd), -1), np.full(len(gd), -2), bi]).astype(np.int64)
        end0_ang = np.concatenate([np.zeros(len(sd)), np.zeros(len(gd)), ba])
        end1_disk = np.concatenate([sd, gd, bj]).astype(np.int64)
        end1_ang = np.concatenate([sa, ga, bb])
        p = self._xy(end0_disk, end0_ang)
        q = self._xy(end1_disk, end1_ang)
        length = np.hypot(*(q - p).T)
        keep = np.ones(len(p), dtype=bool)
        if np.isfinite(bound):
            lb = np.minimum(np.hypot(*(p - s).T) + np.hypot(*(g - q).T), np.hypot(*(q - s).T) + np.hypot(*(g - p).T))
            keep &= lb + length <= bound + self.eps
        # Tangent points must be usable: inside the shrunk box and not inside another inflated circle.
        idx = np.flatnonzero(keep)
        from_disk = end0_disk[idx] >= 0
        good = self._usable(np.concatenate([p[idx][from_disk], q[idx]]))
        ok = good[int(from_disk.sum()):]
        ok[from_disk] &= good[: int(from_disk.sum())]
        idx = idx[ok]
        idx = idx[~self.raster.blocked(p[idx], q[idx])]
        clear = self.world.segment_clearance(p[idx], q[idx]) if len(idx) else np.zeros(0)
        idx = idx[clear >= self.world.robot_radius - self.eps]
        return self._search(end0_disk[idx], end0_ang[idx], p[idx], end1_disk[idx], end1_ang[idx], q[idx])

    def _usable(self, pts: np.ndarray) -> np.ndarray:
        if len(pts) == 0:
            return np.zeros(0, dtype=bool)
        ok = self.disks.in_box(pts, self.eps) & ~self.raster.solid_at(pts)  # the raster decides most points
        idx = np.flatnonzero(ok)
        ok[idx] = self.world.clearance(pts[idx]) >= self.world.robot_radius - self.eps
        return ok

    def _xy(self, disk: np.ndarray, angle: np.ndarray) -> np.ndarray:
        out = np.empty((len(disk), 2))
        on = disk >= 0
        out[on] = self.disks.point(disk[on], angle[on])
        out[disk == -1] = self.start
        out[disk == -2] = self.goal
        return out

    def _search(self, d0, a0, p, d1, a1, q) -> tuple[float, np.ndarray] | None:  # noqa: ANN001 - arrays
        m = len(d0)
        # Node ids: start 0, goal 1, then one node per segment end on a disk.
        node0 = np.where(d0 == -1, 0, np.where(d0 == -2, 1, -1))
        on0 = np.flatnonzero(node0 < 0)
        node0[on0] = 2 + np.arange(len(on0))
        node1 = 2 + len(on0) + np.arange(m)
        n_nodes = 2 + len(on0) + m
        node_disk = np.full(n_nodes, -1, dtype=np.int64)
        node_angle = np.zeros(n_nodes)
        node_xy = np.zeros((n_nodes, 2))
        node_xy[0], node_xy[1] = self.start, self.goal
        node_disk[node0[on0]], node_angle[node0[on0]], node_xy[node0[on0]] = d0[on0], a0[on0], p[on0]
        node_disk[node1], node_angle[node1], node_xy[node1] = d1, a1, q
        au, av, aw, asw = _arcs(self.disks, node_disk, node_angle, 2, self.blockers)
        u = np.concatenate([node0, au])
        v = np.concatenate([node1, av])
        w = np.concatenate([np.hypot(*(q - p).T), aw])
        sweep = np.concatenate([np.full(m, np.nan), asw])
        # Two nodes of a disk with only two tangent points are joined twice (both ways round): keep the shorter.
        lo, hi = np.minimum(u, v), np.maximum(u, v)
        order = np.lexsort((w, hi, lo))
        first = np.r_[True, (lo[order][1:] != lo[order][:-1]) | (hi[order][1:] != hi[order][:-1])]
        sel = order[first]
        graph = _Graph(self.disks, self.start, self.goal, node_disk, node_angle, node_xy, u[sel], v[sel], w[sel],
                       sweep[sel], self.world.extent)
        found = graph.solve()
        if found is None:
            return None
        length, nodes = found
        return length, graph.polyline(nodes)


def _endpoint_ok(world: World, point: np.ndarray) -> bool:
    return bool(world.inside_bounds(point)[0] and world.clearance(point[None])[0] >= world.robot_radius)


def shortest_path(world: World, start: np.ndarray, goal: np.ndarray) -> ShortestPath | None:
    """The exact shortest collision-free path from ``start`` to ``goal``, or None when there is none."""
    start, goal = np.asarray(start, float).reshape(2), np.asarray(goal, float).reshape(2)
    if not (_endpoint_ok(world, start) and _endpoint_ok(world, goal)):
        return None
    eps = TOL * max(world.extent, world.robot_radius)
    if world.segment_clearance(start[None], goal[None])[0] >= world.robot_radius - eps:
        return ShortestPath(float(np.hypot(*(goal - start))), np.stack([start, goal]))
    solver = _TangentSolver(world, start, goal)
    k = len(solver.disks.radius)
    everyone = np.arange(k)
    bound = np.inf
    if k > _SMALL:
        # Upper bound from near-neighbour bitangents only: a valid path, so a true bound on the optimum.
        _, nn = cKDTree(solver.disks.centre).query(solver.disks.centre, k=min(k, _NEIGHBOURS + 1))
        i = np.repeat(np.arange(k), nn.shape[1] - 1)
        j = nn[:, 1:].ravel()
        near = np.unique(np.column_stack((np.minimum(i, j), np.maximum(i, j))), axis=0)
        first = solver.solve(near, everyone, np.inf)
        if first is not None:
            bound = first[0]
    cand = everyone
    if np.isfinite(bound):
        # A disk can hold a node of a shorter path only if it meets the ellipse |p-s| + |p-g| <= bound.
        c = solver.disks.centre
        reach = np.hypot(*(c - start).T) + np.hypot(*(c - goal).T) - 2 * solver.disks.radius
        cand = everyone[reach <= bound + eps]
    ii, jj = np.triu_indices(len(cand), k=1)
    found = solver.solve(np.column_stack((cand[ii], cand[jj])), cand, bound)
    if found is None:
        return None
    return ShortestPath(found[0], found[1])


# --- the largest achievable clearance ----------------------------------------------------------------------
BOTTLENECK_SPACINGS = (1.0, 0.5)
"""Boundary sample spacings of the reference's Voronoi graphs, relative to the planner's. Every widest route is
an achievable path, so the best over several graphs is still a lower bound of the true maximum; finer samples
put the edges closer to the true medial axis, while a different sampling sometimes finds a better way out of a
tight start. On our scenes the two agree within 0.3 %."""

_ANCHORS = 64  # start and goal join up to this many nearest graph vertices; the widest search picks among them


def _near_vertices(verts: np.ndarray, edges: np.ndarray, point: np.ndarray) -> np.ndarray:
    """The graph vertices nearest to ``point``, visible or not: the exact edge weights decide (the graph's own
    ``visible_vertices`` adds the nearest visible ones when these are all hidden)."""
    used = np.unique(edges)
    if len(used) == 0:
        return used
    d = np.hypot(*(verts[used] - point).T)
    return used[np.argsort(d)[:_ANCHORS]]


def max_clearance(world: World, start: np.ndarray, goal: np.ndarray,
                  graph: VoronoiGraph | None = None) -> Bottleneck | None:
    """The widest start-goal route of the Voronoi graph (every edge weighted by its exact clearance to the
    circles), the best over ``BOTTLENECK_SPACINGS`` unless ``graph`` is given; None when start and goal are
    not connected."""
    start, goal = np.asarray(start, float).reshape(2), np.asarray(goal, float).reshape(2)
    if not (_endpoint_ok(world, start) and _endpoint_ok(world, goal)):
        return None
    if world.n_circles == 0:
        return Bottleneck(float(world.segment_clearance(start[None], goal[None])[0]) - world.robot_radius,
                          np.stack([start, goal]))
    graphs = [graph] if graph is not None else [build_graph(world, spacing=f * sample_spacing(world))
                                                for f in BOTTLENECK_SPACINGS]
    found = [b for b in (_widest(world, g, start, goal) for g in graphs) if b is not None]
    return max(found, key=lambda b: b.clearance) if found else None


def _widest(world: World, graph: VoronoiGraph, start: np.ndarray, goal: np.ndarray) -> Bottleneck | None:
    """Bottleneck search: the largest width at which start and goal are still connected (binary search over
    the edge widths with a connected-components test), then the shortest route at that width."""
    rr = world.robot_radius
    verts = np.asarray(graph.vertices, float)
    edges = np.asarray(graph.edges, dtype=np.int64).reshape(-1, 2)
    n = len(verts)
    s_idx, g_idx = (np.union1d(_near_vertices(verts, edges, p), graph.visible_vertices(p)[0]) for p in (start, goal))
    u = np.concatenate([edges[:, 0], np.full(len(s_idx), n), np.full(len(g_idx), n + 1), [n]])
    v = np.concatenate([edges[:, 1], s_idx, g_idx, [n + 1]])
    pts = np.vstack([verts, start, goal])
    width = world.segment_clearance(pts[u], pts[v])
    usable = width >= rr
    u, v, width = u[usable], v[usable], width[usable]
    if len(u) == 0:
        return None

    def joined(threshold: float) -> bool:
        m = width >= threshold
        a = csr_matrix((np.ones(int(m.sum())), (u[m], v[m])), shape=(n + 2, n + 2))
        _, comp = connected_components(a, directed=False)
        return comp[n] == comp[n + 1]

    levels = np.unique(width)
    if not joined(levels[0]):
        return None
    lo, hi = 0, len(levels) - 1  # joined(levels[lo]) holds; find the largest such level
    while lo < hi:
        mid = (lo + hi + 1) // 2
        lo, hi = (mid, hi) if joined(levels[mid]) else (lo, mid - 1)
    best = levels[lo]
    m = width >= best
    lengths = np.hypot(*(pts[u[m]] - pts[v[m]]).T)
    a = csr_matrix((np.concatenate([lengths, lengths]) + 1e-300,
                    (np.concatenate([u[m], v[m]]), np.concatenate([v[m], u[m]]))), shape=(n + 2, n + 2))
    _, pred = dijkstra(a, directed=True, indices=n, return_predecessors=True)
    chain = [n + 1]
    while chain[-1] != n:
        chain.append(int(pred[chain[-1]]))
    return Bottleneck(float(best) - rr, pts[chain[::-1]])
