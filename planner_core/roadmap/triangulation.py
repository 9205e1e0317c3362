"""A Delaunay triangulation of labelled samples that replaces samples locally.

Qhull (``scipy.spatial.Delaunay``) builds it once. A change removes some samples and adds others: the
triangles touching a removed sample, or whose circumcircle a new sample enters, form the cavity; the
Delaunay triangles of the cavity's vertices that lie inside it replace it (star deletion and Bowyer-Watson
insertion for a whole batch, one small Qhull call), and their sides are stitched to the triangles around.
Row indices never move: removed samples and triangles stay as dead rows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay, QhullError

from planner_core import kernels
from planner_core.roadmap import compiled

QHULL_OPTIONS = "Qbb Qc Qz Q12"
DEAD = -2  # owner of a removed sample


class Buffer:
    """A growable array (amortised appends) for the triangulation's per-triangle and per-sample data."""

    def __init__(self, data: np.ndarray) -> None:
        self.data = data
        self.n = len(data)

    def append(self, rows: np.ndarray) -> np.ndarray:
        """Append rows; returns their indices."""
        first = self.n
        self.extend(rows)
        return np.arange(first, self.n)

    def reserve(self, count: int) -> np.ndarray:
        """Room for ``count`` more rows (``data`` beyond ``n``, for a kernel to fill); returns ``data``."""
        need = self.n + count
        if need > len(self.data):
            grown = np.empty((max(need, 2 * len(self.data)),) + self.data.shape[1:], dtype=self.data.dtype)
            grown[:self.n] = self.data[:self.n]
            self.data = grown
        return self.data

    def extend(self, rows: np.ndarray | float, count: int | None = None) -> None:
        """Append rows (or ``count`` rows of one value)."""
        count = len(rows) if count is None else count
        self.reserve(count)[self.n:self.n + count] = rows
        self.n += count

    @property
    def view(self) -> np.ndarray:
        return self.data[: self.n]


@dataclass(frozen=True)
class Replacement:
    """What ``Triangulation.replace`` changed."""

    new_points: np.ndarray  # indices of the added samples
    new_triangles: np.ndarray  # indices of the triangles that fill the cavity
    outer: np.ndarray  # triangles outside the cavity whose neighbour changed
    cavity: np.ndarray  # the triangles that died


class Triangulation:
    """Samples (points with an owner and an ordinal) and their Delaunay triangles with neighbours."""

    def __init__(self, pts: np.ndarray, owner: np.ndarray, ordinal: np.ndarray) -> None:
        self.pts = Buffer(np.asarray(pts, dtype=float))
        self.owner = Buffer(np.asarray(owner, dtype=np.int64))
        self.ordinal = Buffer(np.asarray(ordinal, dtype=np.int64))
        fast = compiled.delaunay(self.pts.view)  # the compiled sweep (same triangles) where kernels are on
        if fast is None:
            d = Delaunay(self.pts.view, qhull_options=QHULL_OPTIONS)
            fast = d.simplices.astype(np.int64), d.neighbors.astype(np.int64)
        self.tri = Buffer(fast[0])
        self.nbr = Buffer(fast[1])
        self.alive = Buffer(np.ones(len(fast[0]), dtype=bool))
        cc, cr2 = circumcircles(self.pts.view, self.tri.view)
        self.cc = Buffer(cc)
        self.cr2 = Buffer(cr2)
        self.cr = Buffer(np.sqrt(cr2))

    def replace(self, removed: np.ndarray, new_pts: np.ndarray, new_owner: np.ndarray,
                new_ord: np.ndarray) -> Replacement | None:
        """Remove the samples ``removed`` and add ``new_pts``; None (and no change) when the local
        triangulation does not tile the cavity exactly (the caller then rebuilds).

        With the compiled kernels on, ``kernels_mesh.mesh_replace`` finds the same cavity by walking from the
        changed samples and triangulates it without Qhull, in time that depends on the cavity alone; where it
        cannot decide, this reference (``_replace_numpy``) runs."""
        removed = np.asarray(removed, dtype=np.int64)
        new_pts = np.asarray(new_pts, dtype=float).reshape(-1, 2)
        jit = kernels.mesh()
        if jit is not None:
            done = self._replace_jit(jit, removed, new_pts, new_owner, new_ord)
            if done is not None:
                return done
        return self._replace_numpy(removed, new_pts, new_owner, new_ord)

    def _replace_jit(self, jit, removed: np.ndarray, new_pts: np.ndarray, new_owner: np.ndarray,  # noqa: ANN001
                     new_ord: np.ndarray) -> Replacement | None:
        """The compiled replacement (None: the kernel could not decide; nothing changed): found and committed
        into the buffers in one call where they have room for a few more rows (``kernels_mesh.replace_commit``)."""
        self._vertex_triangles()
        n_pts, n_tri, k = self.pts.n, self.tri.n, len(new_pts)
        if len(self._seen) < n_tri:
            self._seen = np.zeros(2 * n_tri, dtype=np.int64)
            self._incav = np.zeros(2 * n_tri, dtype=np.int64)
        alive = self.alive.view
        hint = self._hint if 0 <= self._hint < n_tri and alive[self._hint] else int(np.argmax(alive))
        points, triangles = self._points, self._triangles
        room = 4 * (k + len(removed)) + 64  # new triangles: about the cavity's plus two per added sample
        for b in points:
            if b.n + k > len(b.data):
                b.reserve(k)
        for b in triangles:
            if b.n + room > len(b.data):
                b.reserve(room)
        f, i8 = kernels.arg, np.int64
        removed = f(np.sort(removed), i8) if len(removed) > 1 else f(removed, i8)
        new_owner, new_ord = f(new_owner, i8), f(new_ord, i8)
        status, cavity, new_tris, new_nbr, links, committed = jit.replace_commit(
            *(b.data for b in points), *(b.data for b in triangles), n_pts, n_tri, removed, f(new_pts), new_owner,
            new_ord, self._seen, self._incav, self._stamp, hint)
        if status != jit.OK:
            return None
        m = len(new_tris)
        if not committed:  # more new triangles than the room made: make it, then commit (the same rows)
            jit.commit_mesh(*(b.reserve(k) for b in points), *(b.reserve(m) for b in triangles), n_pts, n_tri, removed,
                            new_pts, new_owner, new_ord, cavity, new_tris, new_nbr, links)
        for b in points:
            b.n += k
        for b in triangles:
            b.n += m
        if m:
            self._hint = n_tri
        return Replacement(np.arange(n_pts, n_pts + k), np.arange(n_tri, n_tri + m), links[:, 0].copy(), cavity)

    def _vertex_triangles(self) -> np.ndarray:
        """One live triangle of every sample (-1: none), kept up to date by ``_commit`` once it exists: where
        the compiled replacement starts the walk around a removed sample."""
        vt = getattr(self, "_vtri", None)
        if vt is None:
            data = np.full(self.pts.n, -1, dtype=np.int64)
            live = np.flatnonzero(self.alive.view)
            for k in range(3):
                data[self.tri.view[live, k]] = live
            vt = self._vtri = Buffer(data)
            self._points = (self.pts, self.owner, self.ordinal, vt)  # the buffers a compiled commit writes
            self._triangles = (self.tri, self.nbr, self.alive, self.cc, self.cr2, self.cr)
            self._seen = np.zeros(0, dtype=np.int64)
            self._incav = np.zeros(0, dtype=np.int64)
            self._stamp = np.zeros(1, dtype=np.int64)
            self._hint = -1
        return vt.view

    def _replace_numpy(self, removed: np.ndarray, new_pts: np.ndarray, new_owner: np.ndarray,
                       new_ord: np.ndarray) -> Replacement | None:
        """The reference: the cavity by a pass over every triangle, the local triangulation by Qhull."""
        n_tri = self.tri.n
        tri, nbr, alive = self.tri.view, self.nbr.view, self.alive.view
        gone = np.zeros(self.pts.n, dtype=bool)
        gone[removed] = True
        bad = alive & (gone[tri[:, 0]] | gone[tri[:, 1]] | gone[tri[:, 2]])
        if len(new_pts):
            cc, cr2 = self.cc.view, self.cr2.view
            lo, hi = new_pts.min(axis=0), new_pts.max(axis=0)
            centre, half = 0.5 * (lo + hi), 0.5 * np.hypot(*(hi - lo))
            cr = self.cr.view
            dx, dy = cc[:, 0] - centre[0], cc[:, 1] - centre[1]
            with np.errstate(invalid="ignore"):
                cand = np.flatnonzero(alive & ~bad & (dx * dx + dy * dy < (cr + half) ** 2))
            if len(cand):
                d2 = ((cc[cand, None, :] - new_pts[None]) ** 2).sum(-1)
                bad[cand[(d2 < cr2[cand, None]).any(axis=1)]] = True
        cavity = np.flatnonzero(bad)
        if len(cavity) == 0:
            return None
        local = np.unique(tri[cavity].ravel())
        local = local[~gone[local]]
        pts_all = np.concatenate([self.pts.view, new_pts])
        local = np.concatenate([local, self.pts.n + np.arange(len(new_pts))])
        try:
            dl = Delaunay(pts_all[local], qhull_options=QHULL_OPTIONS)
        except QhullError:
            return None
        cand_tris = local[dl.simplices]
        # The local triangles inside the cavity (their centroids lie in one of its triangles) must tile it.
        inside = _points_in_triangles(pts_all[cand_tris].mean(axis=1), pts_all, tri[cavity])
        new_tris = cand_tris[inside]
        if not np.isclose(_area(pts_all, new_tris).sum(), _area(pts_all, tri[cavity]).sum(), rtol=1e-9, atol=0):
            return None
        linked = _stitch(tri, nbr, cavity, new_tris, n_tri)
        if linked is None:
            return None
        new_nbr, outer_links = linked
        return self._commit(removed, new_pts, new_owner, new_ord, cavity, new_tris, new_nbr,
                            np.array(outer_links, dtype=np.int64).reshape(-1, 3))

    def _commit(self, removed: np.ndarray, new_pts: np.ndarray, new_owner: np.ndarray, new_ord: np.ndarray,
                cavity: np.ndarray, new_tris: np.ndarray, new_nbr: np.ndarray, links: np.ndarray) -> Replacement:
        """Samples, triangles, and the ``links`` (outer triangle, its side, new triangle) from outside into the
        new triangles (``kernels_mesh.commit_mesh`` is its compiled twin)."""
        n_tri = self.tri.n
        self.owner.view[removed] = DEAD
        idx_pts = self.pts.append(new_pts)
        self.owner.extend(new_owner)
        self.ordinal.extend(new_ord)
        self.alive.view[cavity] = False
        if len(links):
            self.nbr.view[links[:, 0], links[:, 1]] = n_tri + links[:, 2]
        idx = self.tri.append(new_tris)
        self.nbr.extend(new_nbr)
        self.alive.extend(True, len(idx))
        cc_new, cr2_new = circumcircles(self.pts.view, new_tris)
        self.cc.extend(cc_new)
        self.cr2.extend(cr2_new)
        self.cr.extend(np.sqrt(cr2_new))
        vt = getattr(self, "_vtri", None)
        if vt is not None:
            vt.extend(-1, len(new_pts))
            vt.view[removed] = -1
            for k in range(3):
                vt.view[new_tris[:, k]] = idx
            if len(idx):
                self._hint = int(idx[0])
        return Replacement(idx_pts, idx, links[:, 0].copy(), cavity)


def circumcircles(p: np.ndarray, tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centres and squared radii of the triangles' circumcircles (the Voronoi vertices), computed from the
    vertices in index order: a triangle's centre is the same to the last bit whichever way a triangulation
    (Qhull, the compiled sweep, a local update) lists its corners."""
    tri = np.sort(tri, axis=1)
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    b, c = b - a, c - a
    d = 2 * (b[:, 0] * c[:, 1] - b[:, 1] * c[:, 0])
    bb, cc = (b**2).sum(1), (c**2).sum(1)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.column_stack(((c[:, 1] * bb - b[:, 1] * cc) / d, (b[:, 0] * cc - c[:, 0] * bb) / d))
    return a + u, (u**2).sum(1)


def _stitch(tri: np.ndarray, nbr: np.ndarray, cavity: np.ndarray, new_tris: np.ndarray,
            base: int) -> tuple[np.ndarray, list[tuple[int, int, int]]] | None:
    """Neighbours of the new triangles: each side is shared with another new triangle or with the triangle
    outside the cavity that had it. None when the sides do not match up (the cavity was not tiled)."""
    n_old, n_new = len(cavity), len(new_tris)
    # Sides of the cavity's triangles that face outside (or the hull), with the triangle beyond.
    k = np.tile(np.arange(3), n_old)
    t = np.repeat(cavity, 3)
    o = nbr[t, k]
    in_cavity = np.zeros(len(nbr), dtype=bool)
    in_cavity[cavity] = True
    rim = (o < 0) | ~in_cavity[np.maximum(o, 0)]
    t, k, o = t[rim], k[rim], o[rim]
    rim_keys = _side_keys(tri[t, (k + 1) % 3], tri[t, (k + 2) % 3])
    # Sides of the new triangles (side k is opposite vertex k).
    j = np.repeat(np.arange(n_new), 3)
    kj = np.tile(np.arange(3), n_new)
    new_keys = _side_keys(new_tris[j, (kj + 1) % 3], new_tris[j, (kj + 2) % 3])
    order = np.argsort(new_keys, kind="stable")
    keys = new_keys[order]
    first = np.r_[True, keys[1:] != keys[:-1]]
    count = np.diff(np.r_[np.flatnonzero(first), len(keys)])
    if (count > 2).any():
        return None
    new_nbr = np.full((n_new, 3), -1, dtype=np.int64)
    # Shared by two new triangles: they are each other's neighbours.
    pair = np.flatnonzero(first)[count == 2]
    a, b = order[pair], order[pair + 1]
    new_nbr[j[a], kj[a]] = base + j[b]
    new_nbr[j[b], kj[b]] = base + j[a]
    # Alone: it must be a rim side, linked to the triangle outside.
    single = order[np.flatnonzero(first)[count == 1]]
    pos = np.searchsorted(np.sort(rim_keys), new_keys[single])
    rim_order = np.argsort(rim_keys, kind="stable")
    sorted_rim = rim_keys[rim_order]
    if len(single) != len(rim_keys) or not np.array_equal(sorted_rim[np.minimum(pos, len(sorted_rim) - 1)],
                                                            new_keys[single]):
        return None
    which = rim_order[pos]
    outer = o[which]
    new_nbr[j[single], kj[single]] = outer
    inward = outer >= 0
    back = np.argmax(nbr[outer[inward]] == t[which][inward, None], axis=1)
    links = list(zip(outer[inward].tolist(), back.tolist(), j[single][inward].tolist(), strict=True))
    return new_nbr, links


def _side_keys(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """One integer per undirected triangle side."""
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    return lo * np.int64(1 << 31) + hi


def _points_in_triangles(p: np.ndarray, pts: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Whether each point lies strictly inside one of the triangles (barycentric test, all pairs)."""
    a, b, c = pts[tris[:, 0]], pts[tris[:, 1]], pts[tris[:, 2]]
    v0, v1 = b - a, c - a
    v2 = p[:, None, :] - a[None]
    den = v0[:, 0] * v1[:, 1] - v0[:, 1] * v1[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (v2[..., 0] * v1[:, 1] - v2[..., 1] * v1[:, 0]) / den
        t = (v0[:, 0] * v2[..., 1] - v0[:, 1] * v2[..., 0]) / den
    eps = 1e-9
    return ((s > eps) & (t > eps) & (s + t < 1 - eps)).any(axis=1)


def _area(pts: np.ndarray, tris: np.ndarray) -> np.ndarray:
    a, b, c = pts[tris[:, 0]], pts[tris[:, 1]], pts[tris[:, 2]]
    return 0.5 * np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
