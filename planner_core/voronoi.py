"""The Voronoi graph of the compound obstacles' outer boundaries (paper section 4).

Boundaries are sampled, the samples triangulated (Qhull, as ``scipy.spatial.Delaunay``: its dual is the
classical Voronoi diagram and comes twice as fast as ``scipy.spatial.Voronoi``), and a Voronoi edge is kept
only where it separates samples of *different* obstacles (labels, not point-in-obstacle tests) and leaves
the robot room. Any route on the graph is collision free and locally as far from obstacles as possible.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import Delaunay, cKDTree

from planner_core.world import World

WALL_LABEL = -1
_MIN_PER_CIRCLE = 8
_MAX_PER_CIRCLE = 96
_MAX_SAMPLES = 80_000


def sample_spacing(world: World) -> float:
    """Boundary sample spacing: twice the robot radius, finer for small obstacles, coarser past a budget."""
    radii = world.circles[:, 2]
    h = 2.0 * world.robot_radius
    if len(radii):
        h = min(h, float(np.median(radii)))
        total = np.clip(np.ceil(2 * np.pi * radii / h), _MIN_PER_CIRCLE, _MAX_PER_CIRCLE).sum()
        if total > _MAX_SAMPLES:
            h *= total / _MAX_SAMPLES
    return h


def sample_boundaries(world: World, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points on the outer boundaries of the compound obstacles and on the workspace edges, with labels.

    Arcs inside another circle of the same compound obstacle are dropped ("remove inner boundaries");
    arcs around an enclosed hole keep their obstacle's label, so no kept Voronoi edge leads into the hole.
    """
    xmin, ymin, xmax, ymax = world.bounds
    keep = ~world.redundant
    circles = world.circles[keep]
    owner = np.flatnonzero(keep)
    counts = np.clip(np.ceil(2 * np.pi * circles[:, 2] / spacing), _MIN_PER_CIRCLE, _MAX_PER_CIRCLE).astype(int)
    which = np.repeat(np.arange(len(circles)), counts)
    first = np.cumsum(counts) - counts
    angle = 2 * np.pi * (np.arange(len(which)) - first[which]) / counts[which]
    # A per-circle phase keeps samples of tangent or equal circles from coinciding.
    angle = angle + 0.5 * np.pi * (owner[which] % 7) / 7.0
    pts = circles[which, :2] + circles[which, 2:3] * np.column_stack((np.cos(angle), np.sin(angle)))
    labels = world.labels[owner[which]]
    inside = (pts[:, 0] > xmin) & (pts[:, 0] < xmax) & (pts[:, 1] > ymin) & (pts[:, 1] < ymax)
    pts, labels, src = pts[inside], labels[inside], owner[which][inside]
    if len(pts) and world.n_circles > 1:
        near = world.tree.query_ball_point(pts, world.r_max, return_sorted=False)
        counts_n = np.fromiter(map(len, near), dtype=np.int64, count=len(near))
        s_idx = np.repeat(np.arange(len(pts)), counts_n)
        c_idx = np.fromiter((c for lst in near for c in lst), dtype=np.int64, count=int(counts_n.sum()))
        d = np.hypot(*(pts[s_idx] - world.circles[c_idx, :2]).T)
        covered = (c_idx != src[s_idx]) & (d < world.circles[c_idx, 2] * (1 - 1e-9))
        buried = np.zeros(len(pts), dtype=bool)
        buried[s_idx[covered]] = True
        pts, labels = pts[~buried], labels[~buried]
    wall_step = max(spacing, world.extent / 600.0)
    nx = max(2, int(np.ceil((xmax - xmin) / wall_step)))
    ny = max(2, int(np.ceil((ymax - ymin) / wall_step)))
    xs = np.linspace(xmin, xmax, nx + 1)
    ys = np.linspace(ymin, ymax, ny + 1)[1:-1]
    wall = np.concatenate([
        np.column_stack((xs, np.full_like(xs, ymin))),
        np.column_stack((xs, np.full_like(xs, ymax))),
        np.column_stack((np.full_like(ys, xmin), ys)),
        np.column_stack((np.full_like(ys, xmax), ys)),
    ])
    return np.concatenate([pts, wall]), np.concatenate([labels, np.full(len(wall), WALL_LABEL)])


def _circumcenters(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    b, c = b - a, c - a
    d = 2 * (b[:, 0] * c[:, 1] - b[:, 1] * c[:, 0])
    bb, cc = (b**2).sum(1), (c**2).sum(1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ux = (c[:, 1] * bb - b[:, 1] * cc) / d
        uy = (b[:, 0] * cc - c[:, 0] * bb) / d
    return a + np.column_stack((ux, uy))


@dataclass
class Route:
    """A route on the graph from start to goal: its polyline and the clearance at every vertex."""

    points: np.ndarray
    clearance: np.ndarray
    nodes: np.ndarray  # graph vertex index of every interior point (-1 for start and goal)

    @property
    def length(self) -> float:
        return float(np.hypot(*np.diff(self.points, axis=0).T).sum())


@dataclass
class VoronoiGraph:
    """The pruned Voronoi graph: vertices with their clearance and undirected edges with their length."""

    world: World
    vertices: np.ndarray  # (V, 2)
    clearance: np.ndarray  # (V,) exact clearance of each vertex
    edges: np.ndarray  # (E, 2) vertex indices, i < j
    spacing: float
    build_ms: float = 0.0
    _adjacency: csr_matrix = field(init=False, repr=False)
    _component: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n = len(self.vertices)
        w = self.edge_lengths()
        a = coo_matrix((np.concatenate([w, w]), (np.concatenate([self.edges[:, 0], self.edges[:, 1]]),
                                                   np.concatenate([self.edges[:, 1], self.edges[:, 0]]))),
                       shape=(n, n))
        self._adjacency = a.tocsr()
        _, self._component = connected_components(self._adjacency, directed=False)

    @cached_property
    def _vertex_tree(self) -> cKDTree:
        return cKDTree(self.vertices)

    def edge_lengths(self) -> np.ndarray:
        return np.hypot(*(self.vertices[self.edges[:, 0]] - self.vertices[self.edges[:, 1]]).T)

    def segments(self) -> np.ndarray:
        """(E, 2, 2) edge end points, for drawing."""
        return np.stack([self.vertices[self.edges[:, 0]], self.vertices[self.edges[:, 1]]], axis=1)

    def degree(self) -> np.ndarray:
        return np.bincount(self.edges.ravel(), minlength=len(self.vertices))

    def visible_vertices(self, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Graph vertices joined to ``point`` by a collision-free segment (nearest first), with distances."""
        n = len(self.vertices)
        if n == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        tree = self._vertex_tree
        k = 16
        while True:
            k = min(k, n)
            dist, idx = tree.query(point, k=k)
            dist, idx = np.atleast_1d(dist), np.atleast_1d(idx)
            clear = self.world.segment_clearance(np.repeat(point[None], k, 0), self.vertices[idx])
            ok = clear >= self.world.robot_radius
            if ok.any() or k == n or k >= 1024:
                return idx[ok], dist[ok]
            k *= 4

    def route(self, start: np.ndarray, goal: np.ndarray) -> Route | None:
        """Shortest collision-free route start -> graph -> goal (Dijkstra), or None when none exists."""
        start, goal = np.asarray(start, float), np.asarray(goal, float)
        rr = self.world.robot_radius
        n = len(self.vertices)
        direct = self.world.segment_clearance(start[None], goal[None])[0] >= rr
        if direct:
            return Route(np.stack([start, goal]), self.world.clearance(np.stack([start, goal])),
                         np.array([-1, -1]))
        s_idx, s_d = self.visible_vertices(start)
        g_idx, g_d = self.visible_vertices(goal)
        if len(s_idx) == 0 or len(g_idx) == 0:
            return None
        if not np.intersect1d(self._component[s_idx], self._component[g_idx]).size:
            return None  # answered without a search: start and goal lie in different parts of free space
        S, G = n, n + 1
        extra_rows = np.concatenate([np.full(len(s_idx), S), s_idx, np.full(len(g_idx), G), g_idx])
        extra_cols = np.concatenate([s_idx, np.full(len(s_idx), S), g_idx, np.full(len(g_idx), G)])
        extra_w = np.concatenate([s_d, s_d, g_d, g_d])
        base = self._adjacency.tocoo()
        a = csr_matrix((np.concatenate([base.data, extra_w]),
                        (np.concatenate([base.row, extra_rows]), np.concatenate([base.col, extra_cols]))),
                       shape=(n + 2, n + 2))
        dist, pred = dijkstra(a, directed=True, indices=S, return_predecessors=True)
        if not np.isfinite(dist[G]):
            return None
        chain = [G]
        while chain[-1] != S:
            chain.append(pred[chain[-1]])
        nodes = np.array(chain[::-1][1:-1], dtype=np.int64)
        pts = np.concatenate([start[None], self.vertices[nodes], goal[None]])
        ends = self.world.clearance(np.stack([start, goal]))
        clr = np.concatenate([ends[:1], self.clearance[nodes], ends[1:]])
        return Route(pts, clr, np.concatenate([[-1], nodes, [-1]]))


def build_graph(world: World, spacing: float | None = None) -> VoronoiGraph:
    """Sample, triangulate, keep edges between different obstacles that leave the robot room."""
    t0 = time.perf_counter()
    h = sample_spacing(world) if spacing is None else float(spacing)
    pts, labels = sample_boundaries(world, h)
    rr = world.robot_radius
    tri = Delaunay(pts, qhull_options="Qbb Qc Qz Q12")
    simplices, neighbors = tri.simplices, tri.neighbors
    centers = _circumcenters(pts, simplices)
    # Voronoi edge (t, neighbors[t, k]) is dual to the Delaunay edge opposite vertex k of triangle t.
    t_idx = np.repeat(np.arange(len(simplices)), 3)
    k_idx = np.tile(np.arange(3), len(simplices))
    nb = neighbors.ravel()
    p = simplices[t_idx, (k_idx + 1) % 3]
    q = simplices[t_idx, (k_idx + 2) % 3]
    keep = (nb > t_idx) & (labels[p] != labels[q])
    a, b = t_idx[keep], nb[keep]
    used, inverse = np.unique(np.concatenate([a, b]), return_inverse=True)
    verts = centers[used]
    ea, eb = inverse[: len(a)], inverse[len(a):]
    vclear = world.clearance(verts)
    vclear = np.minimum(vclear, _wall_distance(world, verts))
    ok_v = np.isfinite(verts).all(axis=1) & world.inside_bounds(np.nan_to_num(verts)) & (vclear >= rr)
    ok = ok_v[ea] & ok_v[eb]
    ea, eb = ea[ok], eb[ok]
    # Along an edge clearance is 1-Lipschitz: the ends' clearances bound it; check exactly only where they don't.
    seg_len = np.hypot(*(verts[ea] - verts[eb]).T)
    lower = 0.5 * (vclear[ea] + vclear[eb] - seg_len)
    unsure = np.flatnonzero(lower < rr)
    if len(unsure):
        exact = world.segment_clearance(verts[ea[unsure]], verts[eb[unsure]])
        bad = unsure[exact < rr]
        mask = np.ones(len(ea), dtype=bool)
        mask[bad] = False
        ea, eb = ea[mask], eb[mask]
    # Compact to the vertices still used.
    used2, inv2 = np.unique(np.concatenate([ea, eb]), return_inverse=True)
    edges = np.column_stack((inv2[: len(ea)], inv2[len(ea):]))
    edges = np.sort(edges, axis=1)
    graph = VoronoiGraph(world, verts[used2], vclear[used2], edges, h)
    graph.build_ms = (time.perf_counter() - t0) * 1e3
    return graph


def _wall_distance(world: World, p: np.ndarray) -> np.ndarray:
    xmin, ymin, xmax, ymax = world.bounds
    with np.errstate(invalid="ignore"):
        return np.minimum.reduce([p[:, 0] - xmin, xmax - p[:, 0], p[:, 1] - ymin, ymax - p[:, 1]])
