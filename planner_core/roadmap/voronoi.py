"""The Voronoi graph of the compound obstacles' outer boundaries (paper section 4), updated locally.

Boundaries are sampled and the samples triangulated (Qhull, as ``scipy.spatial.Delaunay``; its dual is the
classical Voronoi diagram and comes twice as fast as ``scipy.spatial.Voronoi``). A Voronoi vertex is a
triangle's circumcentre and a Voronoi edge joins two triangles that share a side. An edge is kept where it
separates samples of different obstacles, or of one obstacle far apart along its boundary (the walls of a
room or a corridor: the paper's label pruning dropped those and left rooms unreachable), and where it leaves
the robot room (exact checks); any route on the graph is then collision free and locally as far from
obstacles as possible.

The graph is kept on that triangulation (``planner_core.roadmap.triangulation``) so that a changed circle
re-triangulates only the cavity of the triangles it can affect; everything else keeps its triangles,
clearances and edge flags.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from planner_core import kernels
from planner_core.roadmap import compiled
from planner_core.roadmap.sampling import (
    MAX_PER_CIRCLE,
    MIN_PER_CIRCLE,
    WALL,
    circle_phases,
    circle_samples,
    inside_workspace,
    on_outer_boundary,
    sample_spacing,
    samples_per_circle,
    wall_samples,
)
from planner_core.roadmap.triangulation import Buffer, Triangulation
from planner_core.world.obstacles import World
from planner_core.world.safety import _grid_arguments
from planner_core.world.spatial import PointBuckets

KAPPA = 2.0
"""An edge between two samples of one obstacle is kept when they are more than this many times their distance
apart along its boundary: two walls meeting at 60 degrees or less form a corridor, a flat boundary does not."""


_MAX_RINGS = 24  # rings of centre cells an update's clearance query searches before it asks the world
_BRUTE_PAIRS = 1 << 16  # segment-circle pairs below which an update's few exact segment checks go over all circles
_ANCHORS = 64  # nearest free vertices a start or goal tries to see in the bridged search
_BRIDGE = 3.0  # bridges join free vertices up to this many sample spacings apart (a wall of circles is two thick)


@dataclass
class Route:
    """A route on the graph from start to goal: its polyline and the clearance at every vertex."""

    points: np.ndarray
    clearance: np.ndarray

    @property
    def length(self) -> float:
        return float(np.hypot(*np.diff(self.points, axis=0).T).sum())


@dataclass
class UpdateStats:
    """What one incremental update did."""

    removed_samples: int = 0
    added_samples: int = 0
    cavity_triangles: int = 0
    rebuilt: bool = False
    update_ms: float = 0.0


class VoronoiGraph:
    """The pruned Voronoi graph of a world, as the dual of a sample triangulation that can be updated."""

    def __init__(self, world: World, spacing: float | None = None) -> None:
        t0 = time.perf_counter()
        self.spacing = sample_spacing(world) if spacing is None else float(spacing)
        self._build(world)
        self.build_ms = (time.perf_counter() - t0) * 1e3

    # --- construction -------------------------------------------------------------------------------------
    def _build(self, world: World) -> None:
        self.world = world
        self._bounds_arg = world.bounds.copy()  # as the kernels take it (writable), once: an update keeps the bounds
        # The update's running state describes the triangles of the build before (a rebuild renumbers them).
        self._running = np.full(2, -np.inf)  # upper bounds of the finite vertex clearances and longest sides
        self._running_n = np.zeros(2, dtype=np.int64)  # how many rows of each they have seen
        for name in ("_xorder", "_xsorted", "_xindex_n", "_rindex_n", "_rorder", "_rsorted", "_cell", "_grid"):
            self.__dict__.pop(name, None)
        self._slot: dict[str, int] = {cid: i for i, cid in enumerate(world.ids)}  # circle id -> slot
        self._slot_ids: list[str] = list(world.ids)
        self._slot_circle = Buffer(world.circles.copy())
        rows = np.flatnonzero(~world.redundant)
        pts, owner, ordinal = self._circle_samples(world, rows)
        wall = wall_samples(world, self.spacing)
        self._mesh = Triangulation(np.concatenate([pts, wall]), np.concatenate([owner, np.full(len(wall), WALL)]),
                                   np.concatenate([ordinal, np.zeros(len(wall), dtype=np.int64)]))
        self._samples_of: dict[str, np.ndarray] = {}  # circle id -> indices of its live samples
        order = np.argsort(owner, kind="stable")
        cuts = np.r_[0, np.flatnonzero(np.diff(owner[order])) + 1, len(order)] if len(order) else np.zeros(1, int)
        for a, b in zip(cuts[:-1].tolist(), cuts[1:].tolist(), strict=True):  # slices: no copy per circle
            self._samples_of[self._slot_ids[owner[order[a]]]] = order[a:b]
        cc = self._mesh.cc.view
        self._vclear = Buffer(self._vertex_clearance(world, cc))
        self._keep = Buffer(np.zeros((len(cc), 3), dtype=bool))
        self._seg_clear = Buffer(np.full((len(cc), 3), np.nan))
        self._side = Buffer(np.zeros(len(cc)))
        self._csr: tuple[np.ndarray, np.ndarray] | None = None
        self._edge_cache: tuple[np.ndarray, np.ndarray] | None = None
        self._bridge: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        if not self._build_flags():
            self._update_sides(np.arange(len(cc)))
            self._refresh_slots(np.arange(len(cc)))

    def _build_flags(self) -> bool:
        """Every triangle's longest side and edge flags in compiled passes, each edge once (what
        ``_update_sides`` and ``_refresh_slots`` compute for all triangles; the same flags, the segment checks
        exact); False with kernels off."""
        jit = compiled.active()
        if jit is None:
            return False
        m, world, f = self._mesh, self.world, kernels.arg
        rr = world.robot_radius
        tri, nbr, cc = f(m.tri.view, np.int64), f(m.nbr.view, np.int64), f(m.cc.view)
        lo, hi = world.bounds[:2] + rr, world.bounds[2:] - rr
        jit.longest_sides(nbr, cc, float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]), self._side.view)
        keep, seg = self._keep.view, self._seg_clear.view
        unsure = np.empty_like(keep)
        jit.build_flags(tri, nbr, f(m.alive.view, np.bool_), f(self._vclear.view), cc, f(m.pts.view),
                        f(m.owner.view, np.int64), f(m.ordinal.view, np.int64), f(self._slot_circle.view),
                        float(self.spacing), f(world.bounds), float(rr), float(KAPPA), MIN_PER_CIRCLE, MAX_PER_CIRCLE,
                        WALL, keep, unsure)
        t, k = np.nonzero(unsure)
        if len(t):
            exact = compiled.segment_clearance(world, cc[t], cc[nbr[t, k]], rr)
            seg[t, k] = exact
            keep[t, k] = exact >= rr
        jit.mirror_flags(nbr, keep, seg)
        return True

    def _circle_samples(self, world: World, rows: np.ndarray,
                        local: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The outer-boundary samples of the circles ``rows`` of ``world``: points, slots and ordinals (``local``:
        the few circles of an update, whose burial the snapshot's centre cells decide when the kernels are on)."""
        rows = np.asarray(rows, dtype=np.int64)
        if len(rows) == 0:
            return np.zeros((0, 2)), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        grid = world.centre_grid if local and world.n_circles >= 2 else None
        if grid is not None:  # one compiled call: the samples, their burial and the workspace test
            ids = [world.ids[i] for i in rows.tolist()]
            return kernels.mesh().update_samples(
                world.circles, rows, np.array([self._slot[cid] for cid in ids], dtype=np.int64), circle_phases(ids),
                float(self.spacing), world.bounds.copy(), *grid.args)
        pts, which = circle_samples(world.circles[rows], [world.ids[i] for i in rows], self.spacing)
        first = np.searchsorted(which, np.arange(len(rows)))
        ordinal = np.arange(len(which)) - first[which]
        keep = on_outer_boundary(world, pts, rows[which]) & inside_workspace(world, pts)
        slots = np.array([self._slot[world.ids[i]] for i in rows], dtype=np.int64)
        return pts[keep], slots[which[keep]], ordinal[keep]

    @staticmethod
    def _vertex_clearance(world: World, cc: np.ndarray) -> np.ndarray:
        """Exact clearance of Voronoi vertices to circles and walls (-inf where not finite)."""
        ok = np.isfinite(cc).all(axis=1)
        out = np.full(len(cc), -np.inf)
        if ok.any():
            p = cc[ok]
            xmin, ymin, xmax, ymax = world.bounds
            wall = np.minimum.reduce([p[:, 0] - xmin, xmax - p[:, 0], p[:, 1] - ymin, ymax - p[:, 1]])
            # No point is deeper than r_max inside a circle: beyond that far out of the bounds the wall decides.
            near = np.flatnonzero(wall > -world.r_max) if world.n_circles else np.zeros(0, dtype=np.int64)
            wall[near] = np.minimum(compiled.point_clearance(world, p[near]), wall[near])
            out[ok] = wall
        return out

    # --- edge flags ---------------------------------------------------------------------------------------
    def _far_along_boundary(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Whether the Voronoi edge between samples ``p`` and ``q`` can be part of the medial axis: they are on
        different obstacles, or on one obstacle but farther apart along its boundary than ``KAPPA`` times
        their distance (two walls of a room or a corridor facing each other). Neighbouring samples of one
        smooth boundary are not: their edge is a sampling artefact.

        The distance along the boundary is estimated from the two samples and their circles alone: the arc on
        one circle (from the sample ordinals), the path through an intersection point of two circles, or the
        path through the corner of the workspace's edges; samples of circles that do not intersect count as
        far apart (kept; the clearance checks decide). So the flag of an edge depends on its two samples'
        circles only, and an incremental update, which replaces every sample of a changed circle, gives
        the same flags as a rebuild. Keeping too much is safe (every kept edge is checked exactly), dropping
        an edge of a corridor is what made rooms unreachable.
        """
        pts, owner, ordinal = self._mesh.pts.view, self._mesh.owner.view, self._mesh.ordinal.view
        op, oq = owner[p], owner[q]
        a, b = pts[p], pts[q]
        chord = np.hypot(*(a - b).T)
        along = np.full(len(p), np.inf)
        # One circle: the arc between the samples (their ordinals count the samples around it).
        same = np.flatnonzero((op == oq) & (op >= 0))
        if len(same):
            r = self._slot_circle.view[op[same], 2]
            n = samples_per_circle(r, self.spacing)
            k = np.abs(ordinal[p[same]] - ordinal[q[same]]) % n
            along[same] = r * 2 * np.pi * np.minimum(k, n - k) / n
        # Two circles: through the nearer of their intersection points (none: far apart).
        two = np.flatnonzero((op != oq) & (op >= 0) & (oq >= 0))
        if len(two):
            c1, c2 = self._slot_circle.view[op[two]], self._slot_circle.view[oq[two]]
            d_vec = c2[:, :2] - c1[:, :2]
            d = np.hypot(*d_vec.T)
            meet = np.flatnonzero((d <= c1[:, 2] + c2[:, 2]) & (d > np.abs(c1[:, 2] - c2[:, 2])))
            if len(meet):
                r1, r2, dm = c1[meet, 2], c2[meet, 2], d[meet]
                x = (dm**2 + r1**2 - r2**2) / (2 * dm)
                h = np.sqrt(np.maximum(r1**2 - x**2, 0.0))
                u = d_vec[meet] / dm[:, None]
                base = c1[meet, :2] + x[:, None] * u
                normal = np.column_stack((-u[:, 1], u[:, 0])) * h[:, None]
                pa, pb = a[two[meet]], b[two[meet]]
                via = [np.hypot(*(pa - X).T) + np.hypot(*(X - pb).T) for X in (base + normal, base - normal)]
                along[two[meet]] = np.minimum(*via)
        # Two workspace-edge samples: the same side, or through the corner of two adjacent sides.
        walls = np.flatnonzero((op == WALL) & (oq == WALL))
        if len(walls):
            xmin, ymin, xmax, ymax = self.world.bounds
            def side(z: np.ndarray) -> np.ndarray:
                return np.argmin(np.abs(np.column_stack((z[:, 0] - xmin, z[:, 1] - ymin, xmax - z[:, 0],
                                                         ymax - z[:, 1]))), axis=1)
            sa, sb = side(a[walls]), side(b[walls])
            corner_x = np.where((sa == 0) | (sb == 0), xmin, xmax)
            corner_y = np.where((sa == 1) | (sb == 1), ymin, ymax)
            corner = np.column_stack((corner_x, corner_y))
            through = np.hypot(*(a[walls] - corner).T) + np.hypot(*(corner - b[walls]).T)
            opposite = (sa - sb) % 4 == 2
            along[walls] = np.where(sa == sb, chord[walls], np.where(opposite, np.inf, through))
        return along > KAPPA * chord

    def _refresh_slots(self, tris: np.ndarray, recheck_segments: bool = False) -> None:
        """Recompute the kept flag of the three edges of ``tris`` (and of the same edges seen from the other side)."""
        tris = np.unique(tris)
        if len(tris) == 0:
            return
        rr = self.world.robot_radius
        tri, nbr = self._mesh.tri.view, self._mesh.nbr.view
        t = np.repeat(tris, 3)
        k = np.tile(np.arange(3), len(tris))
        n = nbr[t, k]
        p, q = tri[t, (k + 1) % 3], tri[t, (k + 2) % 3]
        alive, vclear = self._mesh.alive.view, self._vclear.view
        ok = (n >= 0) & alive[t]
        n_safe = np.maximum(n, 0)
        # A vertex's clearance includes the walls (and is -inf if not finite): >= rr also means in the bounds.
        ok &= alive[n_safe] & (vclear[t] >= rr) & (vclear[n_safe] >= rr)
        todo = np.flatnonzero(ok)
        ok[todo] = self._far_along_boundary(p[todo], q[todo])
        cc = self._mesh.cc.view
        # Clearance is 1-Lipschitz along an edge: its ends bound it; check exactly only where they don't.
        length = np.hypot(*(cc[t] - cc[n_safe]).T)
        lower = 0.5 * (vclear[t] + vclear[n_safe] - length)
        seg = self._seg_clear.view
        unsure = np.flatnonzero(ok & (lower < rr))
        if len(unsure):
            cached = seg[t[unsure], k[unsure]]
            todo = unsure[np.isnan(cached) | recheck_segments]
            if len(todo):
                exact = self.world.segment_clearance(cc[t[todo]], cc[n[todo]])
                seg[t[todo], k[todo]] = exact
            ok[unsure] &= seg[t[unsure], k[unsure]] >= rr
        keep = self._keep.view
        keep[t, k] = ok
        # The same edge seen from the neighbour.
        back = np.flatnonzero(n >= 0)
        nb_t = n[back]
        nb_k = np.argmax(nbr[nb_t] == t[back, None], axis=1)
        keep[nb_t, nb_k] = ok[back]
        seg[nb_t, nb_k] = seg[t[back], k[back]]
        self._csr = None
        self._bridge = None
        self._edge_cache = None

    # --- incremental update -------------------------------------------------------------------------------
    def update(self, world: World, changed: Iterable[str]) -> UpdateStats:
        """Bring the graph to ``world``, in which the circles with ids ``changed`` were added, moved or removed.

        Only the triangles whose circumcircle a new sample enters, or that touch a removed sample, are
        re-triangulated; clearances and edge flags are refreshed where the changed circles can reach.
        """
        t0 = time.perf_counter()
        stats = UpdateStats()
        changed = list(dict.fromkeys(changed))
        old = self.world
        if world.robot_radius != old.robot_radius or (world.bounds is not old.bounds
                                                       and not np.array_equal(world.bounds, old.bounds)):
            raise ValueError("an update keeps the bounds and the robot radius")
        old_index, new_index = old.index, world.index
        old_disks = [old.circles[old_index[c]] for c in changed if c in old_index]
        new_rows = [new_index[c] for c in changed if c in new_index]
        # Circles whose buried samples may change: those overlapping a changed circle, before or after.
        old_rows = [old_index[c] for c in changed if c in old_index]
        touched_ids = {old.ids[k] for k in old.overlapping(np.array(old_rows, dtype=np.int64)).tolist()} \
            if old_rows else set()  # (an add has no old rows, a removal no new ones)
        if new_rows:
            touched_ids |= {world.ids[k] for k in world.overlapping(np.array(new_rows, dtype=np.int64)).tolist()}
        touched_ids -= set(changed)
        self.world = world
        for cid in changed:
            if cid in new_index and cid not in self._slot:
                self._slot[cid] = len(self._slot_ids)
                self._slot_ids.append(cid)
                self._slot_circle.append(np.zeros((1, 3)))
        for cid in changed:
            if cid in new_index:
                self._slot_circle.view[self._slot[cid]] = world.circles[new_index[cid]]
        # Changed circles lose all their samples; their neighbours only those whose burial changed. The samples
        # of all of them come from one call (one search for the circles that bury them).
        removed = [self._samples_of.pop(c) for c in changed if c in self._samples_of]
        rows = [new_index[c] for c in changed if c in new_index and not world.redundant[new_index[c]]]
        near = [(cid, new_index[cid]) for cid in touched_ids if cid in new_index]
        rows += [row for _, row in near if not world.redundant[row]]
        pts, owner, ordinal = self._circle_samples(world, np.array(rows, dtype=np.int64), local=True)
        fresh_mask = np.ones(len(owner), dtype=bool)  # a changed circle's samples are all new
        for cid, _ in near:
            slot = self._slot[cid]
            sel = np.flatnonzero(owner == slot)
            want_ord = ordinal[sel]
            have = self._samples_of.get(cid, np.zeros(0, dtype=np.int64))
            have_ord = self._mesh.ordinal.view[have]
            # Ordinals count a circle's samples (at most MAX_PER_CIRCLE): membership by a lookup table.
            wanted, had = np.zeros(MAX_PER_CIRCLE + 1, dtype=bool), np.zeros(MAX_PER_CIRCLE + 1, dtype=bool)
            wanted[want_ord], had[have_ord] = True, True
            still = wanted[have_ord]
            removed.append(have[~still])
            self._samples_of[cid] = have[still]
            fresh_mask[sel[had[want_ord]]] = False
        removed_idx = np.concatenate(removed) if removed else np.zeros(0, dtype=np.int64)
        if near:
            new_pts, new_owner, new_ord = pts[fresh_mask], owner[fresh_mask], ordinal[fresh_mask]
        else:
            new_pts, new_owner, new_ord = pts, owner, ordinal
        stats.removed_samples, stats.added_samples = len(removed_idx), len(new_pts)
        fresh = new_tris = np.zeros(0, dtype=np.int64)
        if len(removed_idx) or len(new_pts):
            done = self._replace_samples(removed_idx, new_pts, new_owner, new_ord, world, stats)
            if done is None:  # the local triangulation did not tile the cavity: rebuild (counted, rare)
                self._build(world)
                stats.rebuilt = True
                stats.update_ms = (time.perf_counter() - t0) * 1e3
                return stats
            fresh, new_tris = done
        jit = kernels.mesh()
        if jit is None:
            self._refresh_near(world, old_disks, new_rows, new_tris, fresh)
        else:
            self._refresh_near_jit(jit, world, np.array(old_disks, dtype=float).reshape(-1, 3),
                                   np.array(world.circles[new_rows], dtype=float).reshape(-1, 3), new_tris, fresh)
        stats.update_ms = (time.perf_counter() - t0) * 1e3
        return stats

    def _refresh_near(self, world: World, old_disks: list[np.ndarray], new_rows: list[int],
                      touched_tris: np.ndarray, fresh_tris: np.ndarray) -> None:
        """Refresh vertex clearances and edge flags near the changed circles and of ``touched_tris``; the
        clearance of ``fresh_tris`` (the triangles the replacement appended) is computed here."""
        cc, vclear, side = self._mesh.cc.view, self._vclear.view, self._side.view
        rr = world.robot_radius
        # The new triangles (at the end) have no clearance yet: it is computed below, in one call with the
        # vertices a removed circle was nearest to.
        first_new = int(fresh_tris.min()) if len(fresh_tris) else len(vclear)
        # How far a circle can matter: to a vertex it is (or becomes) nearest to, or to an edge it may cut.
        far = max(self._bound(vclear[:first_new], 0), rr + self._bound(side, 1))
        touched = [touched_tris]
        exact = [fresh_tris]
        for x, y, r in old_disks:  # removed or moved away: clearance may grow where this circle was nearest
            tris = self._window(x, y, r + far)
            tris = tris[tris < first_new]
            d = np.hypot(cc[tris, 0] - x, cc[tris, 1] - y) - r
            was_nearest = tris[d <= vclear[tris] + 1e-9 * (np.abs(vclear[tris]) + rr)]
            exact.append(was_nearest)
            near = tris[d < rr + side[tris]]
            self._seg_clear.view[near] = np.nan
            touched += [was_nearest, near]
        redo = np.concatenate(exact)
        if len(redo):
            vclear[redo] = self._vertex_clearance(world, cc[redo])
            grown = vclear[redo][np.isfinite(vclear[redo])]  # a clearance may grow past the running bound
            if len(grown):
                self._running[0] = max(self._bound(vclear, 0), float(grown.max()))
        for i in new_rows:  # added or moved here: clearance shrinks near it, edges near it need a new check
            x, y, r = world.circles[i]
            tris = self._window(x, y, r + far)
            d = np.hypot(cc[tris, 0] - x, cc[tris, 1] - y) - r
            closer = d < vclear[tris]
            vclear[tris[closer]] = d[closer]
            near = tris[d < rr + side[tris]]
            self._seg_clear.view[near] = np.nan
            touched += [tris[closer], near]
        jit = kernels.mesh()
        if jit is None:
            self._refresh_slots(np.concatenate(touched))
        else:
            self._refresh_slots_jit(jit, np.concatenate(touched))

    def _refresh_near_jit(self, jit, world: World, old_disks: np.ndarray, new_disks: np.ndarray,  # noqa: ANN001
                          touched_tris: np.ndarray, fresh_tris: np.ndarray) -> None:
        """``_refresh_near`` and the edge flags in one compiled call (``kernels_mesh.refresh_near``: the same
        windows, tests and flags; a test compares the graphs with rebuilt ones); the windows search the sorted
        cell index and pass over the triangles newer than it. Step by step where the call cannot finish."""
        cc, vclear, side, alive = self._mesh.cc.view, self._vclear.view, self._side.view, self._mesh.alive.view
        seg, mesh = self._seg_clear.view, self._mesh
        rr = world.robot_radius
        first_new = int(fresh_tris[0]) if len(fresh_tris) else len(vclear)  # they are a range, appended last
        grid = world.centre_grid
        if grid is None or not hasattr(self, "_cell") or not (len(old_disks) or len(new_disks)):
            far = max(self._bound(vclear[:first_new], 0), rr + self._bound(side, 1))
            if len(old_disks) or len(new_disks):
                self._window_index(max(old_disks[:, 2].max(initial=-np.inf),
                                       new_disks[:, 2].max(initial=-np.inf)) + far)
            return self._refresh_near_steps(jit, world, old_disks, new_disks, touched_tris, fresh_tris, far, first_new)
        self._window_index(0.0)  # its cell size was chosen at the first window
        (x0, y0), ny, nx = self._grid
        bounds = self._bounds_arg
        status, far, tris, ok, unsure, need = jit.refresh_near(
            old_disks, new_disks, self._running, self._running_n, first_new, fresh_tris, touched_tris, cc, alive,
            vclear, side, seg, rr,
            self._xorder, self._xsorted, float(x0), float(y0), float(self._cell), ny, nx, self._xindex_n, bounds,
            *grid.args, _MAX_RINGS, mesh.tri.view, mesh.nbr.view, mesh.pts.view, mesh.owner.view, mesh.ordinal.view,
            kernels.arg(self._slot_circle.view), float(self.spacing), KAPPA, self._keep.view, _BRUTE_PAIRS)
        if status == jit.RINGS_UNSURE:  # the running bounds are up to date, nothing else was written but seg
            return self._refresh_near_steps(jit, world, old_disks, new_disks, touched_tris, fresh_tris, far, first_new)
        if status == jit.SEGMENTS_LEFT:
            t, k = tris[need // 3], need % 3
            seg[t, k] = world.segment_clearance(cc[t], cc[mesh.nbr.view[t, k]])
            jit.set_edge_flags(tris, mesh.nbr.view, ok, unsure, seg, self._keep.view, rr)
        self._csr = None
        self._bridge = None
        self._edge_cache = None

    def _refresh_near_steps(self, jit, world: World, old_disks: np.ndarray, new_disks: np.ndarray,  # noqa: ANN001
                            touched_tris: np.ndarray, fresh_tris: np.ndarray, far: float, first_new: int) -> None:
        """``_refresh_near_jit`` call by call (``near_removed``, the world's clearance, ``near_added``, edge flags):
        where the snapshot has no centre cells, or they could not decide a clearance."""
        cc, vclear, side, alive = self._mesh.cc.view, self._vclear.view, self._side.view, self._mesh.alive.view
        seg = self._seg_clear.view
        rr = world.robot_radius
        (x0, y0), ny, nx = self._grid if hasattr(self, "_grid") else ((0.0, 0.0), 1, 1)
        index = (self._xorder, self._xsorted, float(x0), float(y0), float(self._cell), ny, nx, self._xindex_n) \
            if hasattr(self, "_xorder") else None
        touched = [touched_tris]
        redo = fresh_tris
        if len(old_disks):
            was_nearest, near = jit.near_removed(old_disks, far, first_new, cc, alive, vclear, side, seg, rr, *index)
            redo = np.concatenate([fresh_tris, was_nearest])
            touched.append(near)
        if len(redo):
            vclear[redo] = self._vertex_clearance(world, cc[redo])
            grown = vclear[redo][np.isfinite(vclear[redo])]  # a clearance may grow past the running bound
            if len(grown):
                self._running[0] = max(self._bound(vclear, 0), float(grown.max()))
        if len(new_disks):
            touched.append(jit.near_added(new_disks, far, cc, alive, vclear, side, seg, rr, *index))
        self._refresh_slots_jit(jit, np.concatenate(touched))

    def _refresh_slots_jit(self, jit, tris: np.ndarray) -> None:  # noqa: ANN001
        """``_refresh_slots`` with the compiled edge flags (``kernels_mesh.edge_flags``; the same flags, a test
        compares them): two passes around the exact segment checks, which stay ``World.segment_clearance``."""
        tris = np.unique(tris)
        if len(tris) == 0:
            return
        rr = self.world.robot_radius
        mesh, seg, f = self._mesh, self._seg_clear.view, kernels.arg
        nbr, cc = mesh.nbr.view, mesh.cc.view
        ok, unsure, need = jit.edge_flags(tris, mesh.tri.view, nbr, mesh.alive.view, self._vclear.view, cc, seg,
                                          mesh.pts.view, mesh.owner.view, mesh.ordinal.view,
                                          f(self._slot_circle.view), float(self.spacing), f(self.world.bounds),
                                          rr, KAPPA, False)
        if len(need):
            t, k = tris[need // 3], need % 3
            seg[t, k] = self._segment_clearance(cc[t], cc[nbr[t, k]])
        jit.set_edge_flags(tris, nbr, ok, unsure, seg, self._keep.view, rr)
        self._csr = None
        self._bridge = None
        self._edge_cache = None

    def _segment_clearance(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """``World.segment_clearance`` of the few edges an update must check exactly: one compiled pass over every
        circle where that is cheaper than the tree searches (``kernels_mesh.segment_clearance``)."""
        world, jit = self.world, kernels.mesh()
        grid = world.centre_grid
        if jit is None or grid is None or len(grid.cx) * len(a) > _BRUTE_PAIRS:
            return world.segment_clearance(a, b)
        out = np.empty(len(a))
        jit.segment_clearance(kernels.arg(a), kernels.arg(b), grid.cx, grid.cy, grid.cr, out)
        return out

    def _bound(self, values: np.ndarray, k: int) -> float:
        """A running upper bound of the finite ``values`` (k = 0: vertex clearances, 1: longest sides), refreshed
        on growth (``kernels_mesh.refresh_near`` keeps the same two bounds)."""
        seen = int(self._running_n[k])
        if seen < len(values):
            fresh = values[seen:]
            fresh = fresh[np.isfinite(fresh)]
            if len(fresh):
                self._running[k] = max(self._running[k], float(fresh.max()))
            self._running_n[k] = len(values)
        return float(self._running[k])

    def _window(self, x: float, y: float, radius: float) -> np.ndarray:
        """Live triangles whose circumcentre lies in the square of half-side ``radius`` around (x, y).

        Triangles are indexed by the grid cell of their circumcentre (cells of half the first window's size,
        numbered column by column, so a window is a few ranges of cell numbers): one sorted index built once
        and again when a fifth of the triangles are newer, and a second, small one into which each update
        inserts its own.
        """
        cc, alive = self._mesh.cc.view, self._mesh.alive.view
        n = len(cc)
        self._window_index(radius)
        if self._rindex_n < n:  # the newer triangles go into the second, small sorted index
            fresh = np.arange(self._rindex_n, n)
            key = self._cell_key(cc[fresh])
            order = np.argsort(key, kind="stable")
            at = np.searchsorted(self._rsorted, key[order], side="right")
            self._rorder = np.insert(self._rorder, at, fresh[order])
            self._rsorted = np.insert(self._rsorted, at, key[order])
            self._rindex_n = n
        (x0, y0), ny, nx = self._grid
        cell = self._cell

        def index(v: float, lo: float, n: int) -> int:
            return min(max(math.floor((v - lo) / cell), 0), n - 1) if math.isfinite(v) else (0 if v < 0 else n - 1)

        ix0, ix1 = index(x - radius, x0, nx), index(x + radius, x0, nx)
        iy0, iy1 = index(y - radius, y0, ny), index(y + radius, y0, ny)
        cols = np.arange(ix0, ix1 + 1) * ny
        parts = []
        for order, keys in ((self._xorder, self._xsorted), (self._rorder, self._rsorted)):
            lo = np.searchsorted(keys, cols + iy0, side="left")
            hi = np.searchsorted(keys, cols + iy1, side="right")
            parts += [order[a:b] for a, b in zip(lo.tolist(), hi.tolist(), strict=True) if b > a]
        cand = np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)
        with np.errstate(invalid="ignore"):
            ok = alive[cand] & (np.abs(cc[cand, 1] - y) <= radius) & (np.abs(cc[cand, 0] - x) <= radius)
        return cand[ok]

    def _window_index(self, radius: float) -> None:
        """The sorted cell index of the circumcentres (``_window``), built at the first window (cells of half its
        size) and again when a fifth of the triangles are newer than it; with the kernels on, the newer ones
        are merged into it (and the dead dropped) once they are a twentieth."""
        n = self._mesh.cc.n
        jit = kernels.mesh()
        grow = 1.05 if jit is not None else 1.2  # compiled, a rebuild is one pass: newer triangles are scanned
        if getattr(self, "_xindex_n", 0) * grow < n or not hasattr(self, "_xorder"):
            if not hasattr(self, "_cell"):
                lo, hi = self.world.bounds[:2], self.world.bounds[2:]
                self._cell = max(0.5 * radius, float((hi - lo).max()) / 4096)
                size = np.ceil((hi - lo) / self._cell).astype(int) + 1
                self._grid = (lo, int(size[1]), int(size[0]))
            (x0, y0), ny, nx = self._grid
            mesh = self._mesh
            if jit is not None and hasattr(self, "_xorder"):  # the newer triangles merged in, the dead dropped
                self._xorder, self._xsorted = jit.merge_cell_index(self._xorder, self._xsorted, mesh.cc.view,
                                                                   mesh.alive.view, self._xindex_n, float(x0),
                                                                   float(y0), float(self._cell), ny, nx)
            elif jit is not None and nx * ny <= 8 * n + 4096:  # a counting sort: the same stable order
                self._xorder, self._xsorted = jit.cell_index(mesh.cc.view, float(x0), float(y0), float(self._cell),
                                                             ny, nx)
            else:
                key = self._cell_key(self._mesh.cc.view)
                self._xorder = np.argsort(key, kind="stable")
                self._xsorted = key[self._xorder]
            self._xindex_n = self._rindex_n = n
            self._rorder, self._rsorted = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)

    def _cell_key(self, p: np.ndarray) -> np.ndarray:
        """Grid cell number (column-major) of points, outside ones in the border cells; not finite: past all."""
        (x0, y0), ny, nx = self._grid
        finite = np.isfinite(p).all(axis=1)
        q = np.where(finite[:, None], p, 0.0)
        ix = np.clip(np.floor((q[:, 0] - x0) / self._cell), 0, nx - 1).astype(np.int64)
        iy = np.clip(np.floor((q[:, 1] - y0) / self._cell), 0, ny - 1).astype(np.int64)
        return np.where(finite, ix * ny + iy, nx * ny)

    def _replace_samples(self, removed: np.ndarray, new_pts: np.ndarray, new_owner: np.ndarray,
                         new_ord: np.ndarray, world: World,
                         stats: UpdateStats) -> tuple[np.ndarray, np.ndarray] | None:
        """Re-triangulate the cavity and extend the per-triangle data (the new triangles' clearance is left to
        ``_refresh_near``); returns the new triangles, and those with their outside neighbours, or None when
        the triangulation could not be updated locally."""
        done = self._mesh.replace(removed, new_pts, new_owner, new_ord)
        if done is None:
            return None
        stats.cavity_triangles = len(done.cavity)
        # The new samples come circle by circle: one run of slots each (else, by slot).
        cuts = (np.flatnonzero(new_owner[1:] != new_owner[:-1]) + 1).tolist()
        first, last = ([0, *cuts], [*cuts, len(new_owner)]) if len(new_owner) else ([], [])
        slots = new_owner[first].tolist()
        runs = zip(slots, first, last, strict=True) if len(set(slots)) == len(slots) else \
            ((slot, None, None) for slot in np.unique(new_owner).tolist())
        for slot, a, b in runs:
            cid = self._slot_ids[slot]
            mine = done.new_points[a:b] if a is not None else done.new_points[new_owner == slot]
            have = self._samples_of.get(cid)
            self._samples_of[cid] = mine if have is None else np.concatenate([have, mine])
        n = len(done.new_triangles)
        touched = np.concatenate([done.new_triangles, done.outer])
        jit = kernels.mesh()
        if jit is None:
            self._keep.view[done.cavity] = False
            self._vclear.extend(np.nan, n)  # computed by ``_refresh_near`` with the others that change
            self._keep.extend(False, n)
            self._seg_clear.extend(np.nan, n)
            self._side.extend(0.0, n)
            self._update_sides(touched)
        else:  # the same rows and lengths in one compiled call (a test compares ``edge_sides`` with the reference)
            first, rows = self._keep.n, (self._keep, self._vclear, self._seg_clear, self._side)
            for b in rows:
                if b.n + n > len(b.data):
                    b.reserve(n)
            jit.extend_graph(self._keep.data, self._vclear.data, self._seg_clear.data, self._side.data, first, n,
                             done.cavity, touched, self._mesh.nbr.view, self._mesh.cc.view, self._bounds_arg,
                             float(self.world.robot_radius))
            for b in rows:
                b.n += n
        return done.new_triangles, touched

    def _longest_side(self) -> np.ndarray:
        """Longest Voronoi edge at every vertex: how far a changed circle can reach an edge from it."""
        return self._side.view

    def _update_sides(self, tris: np.ndarray) -> None:
        """Longest side of each triangle's Voronoi edges that could ever be kept: both ends in the workspace
        (an edge to a vertex outside it never leaves the robot room, whatever changes)."""
        nbr, cc = self._mesh.nbr.view, self._mesh.cc.view
        mine = np.nan_to_num(cc[tris], nan=np.inf)
        other = np.nan_to_num(cc[np.maximum(nbr[tris], 0)], nan=np.inf)
        inside_mine = self.world.inside_bounds(mine)
        inside_other = self.world.inside_bounds(other.reshape(-1, 2)).reshape(len(tris), 3)
        with np.errstate(invalid="ignore"):
            length = np.hypot(other[..., 0] - mine[:, None, 0], other[..., 1] - mine[:, None, 1])
        usable = (nbr[tris] >= 0) & inside_mine[:, None] & inside_other
        self._side.view[tris] = np.where(usable, length, 0.0).max(axis=1)

    # --- the graph for searching and drawing ----------------------------------------------------------------
    @property
    def vertices(self) -> np.ndarray:
        return self._mesh.cc.view

    @property
    def clearance(self) -> np.ndarray:
        return self._vclear.view

    @property
    def edges(self) -> np.ndarray:
        """(E, 2) kept edges as vertex (triangle) index pairs, each once."""
        return self.edge_lengths()[0]

    def edge_lengths(self) -> tuple[np.ndarray, np.ndarray]:
        """The kept edges (as ``edges``) and their lengths, cached until the next change (a warm query ranks
        every edge)."""
        if self._edge_cache is None:
            keep, nbr = self._keep.view, self._mesh.nbr.view
            t, k = np.nonzero(keep)
            n = nbr[t, k]
            once = t < n
            e = np.column_stack((t[once], n[once]))
            cc = self._mesh.cc.view
            self._edge_cache = (e, np.hypot(*(cc[e[:, 0]] - cc[e[:, 1]]).T))
        return self._edge_cache

    def segments(self) -> np.ndarray:
        """(E, 2, 2) edge end points, for drawing."""
        e = self.edges
        return np.stack([self.vertices[e[:, 0]], self.vertices[e[:, 1]]], axis=1)

    def used_vertices(self) -> np.ndarray:
        """Vertices with a kept edge (cached, read-only, until the next change)."""
        return self._used()[0]

    def _used(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The used vertices and their x and y as contiguous arrays: a join measures its distance to each."""
        if getattr(self, "_used_cache", None) is None or self._used_cache[3] is not self._edge_cache:
            used = np.flatnonzero(self._keep.view.any(axis=1))
            used.setflags(write=False)
            xy = self._mesh.cc.view[used]
            self._used_cache = (used, np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1]),
                                self.edge_lengths())
        return self._used_cache[:3]

    def _used_near(self, point: np.ndarray, first: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``_used`` cut to the vertices within a radius of ``point`` (``spatial.PointBuckets``, kept for
        ``_used``'s arrays), in the same order, for a graph of at least ``_NEAR_FROM`` used vertices; the radius
        doubles until more than ``4 first`` are inside. Whatever the nearest ``first`` of all the vertices are
        (and any tied with the last), they are inside: the radius's disk holds more than ``first`` vertices, so
        the ``first``-th nearest is no farther. The join's first batch takes the same path on the cut as on all
        (more than ``4 first`` vertices), so it finds the same vertices, order and clearances. None below the
        size, or where the radius outgrows the graph."""
        used, xs, ys = self._used()
        if len(used) < _NEAR_FROM or first < 1:
            return None
        held = getattr(self, "_near_buckets", None)
        if held is None or held[0] is not xs:  # the buckets of these very arrays, built on the first large join
            held = self._near_buckets = (xs, PointBuckets.build(xs, ys))
        buckets = held[1]
        radius = 2.0 * buckets.cell
        reach = float(np.hypot(*(buckets.cell * np.array(buckets.shape))))
        while radius <= reach:
            sub = buckets.within(xs, ys, float(point[0]), float(point[1]), radius)
            if len(sub) > 4 * first:
                return used[sub], xs[sub], ys[sub]
            radius *= 2.0
        return None

    def _base_csr(self) -> tuple[np.ndarray, np.ndarray]:
        """Adjacency in CSR form with a fixed stride of three (a triangle has three sides); unused sides are
        self-loops, which no shortest path takes. Cached until the next change."""
        if self._csr is None:
            self._csr = self._make_csr()
        return self._csr

    def _make_csr(self) -> tuple[np.ndarray, np.ndarray]:
        keep, nbr, cc = self._keep.view, self._mesh.nbr.view, self._mesh.cc.view
        jit = compiled.active()
        if jit is None:
            return stride3_adjacency(keep, nbr, cc)
        # after every update the first route search builds it: the numpy pass took 2-4 ms at 200 circles
        idx, w = np.empty(3 * len(keep), dtype=np.int32), np.empty(3 * len(keep))
        jit.stride3_adjacency(keep, nbr, cc, idx, w)
        return idx, w

    def _augmented(self, anchors: list[tuple[np.ndarray, np.ndarray]],
                   bridges: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> csr_matrix:
        """The graph plus one extra vertex per anchor (start, goal) joined to its visible vertices, and the
        ``bridges`` (both ways) when given."""
        idx, w = self._base_csr()
        n = len(self._keep.view)
        counts = [len(a) for a, _ in anchors]
        indptr = np.concatenate([np.arange(0, 3 * n + 1, 3, dtype=np.int32),
                                 (3 * n + np.cumsum(counts)).astype(np.int32)])
        indices = np.concatenate([idx] + [a.astype(np.int32) for a, _ in anchors])
        data = np.concatenate([w] + [d for _, d in anchors])
        m = n + len(anchors)
        if bridges is None or len(bridges[0]) == 0:
            return csr_matrix((data, indices, indptr), shape=(m, m))
        # With bridges: the kept edges, the anchors and the bridges both ways, parallel edges cut to the shortest.
        t, k = np.nonzero(self._keep.view)
        u, v, length = bridges
        rows = np.concatenate([t, *(np.full(len(a), n + j) for j, (a, _) in enumerate(anchors)), u, v])
        cols = np.concatenate([self._mesh.nbr.view[t, k], *(a for a, _ in anchors), v, u])
        data = np.concatenate([w.reshape(n, 3)[t, k], *(d for _, d in anchors), length, length])
        order = np.lexsort((data, cols, rows))
        rows, cols, data = rows[order], cols[order], data[order]
        first = np.r_[True, (rows[1:] != rows[:-1]) | (cols[1:] != cols[:-1])]
        rows, cols, data = rows[first], cols[first], data[first]
        indptr = np.searchsorted(rows, np.arange(m + 1)).astype(np.int32)
        return csr_matrix((data, cols.astype(np.int32), indptr), shape=(m, m))

    def visible_vertices(self, point: np.ndarray, pool: np.ndarray | None = None,
                         first: int = 16, near: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Vertices of ``pool`` (default: the graph's) joined to ``point`` by a collision-free segment, nearest
        first, with distances: the visible ones among the ``first`` nearest, further ones (4x as many each
        time) only while none is visible. On a large graph the first batch is taken among the vertices near
        ``point`` (``_used_near``: the same vertices, order and clearances); ``near=False``: among all."""
        subset = False
        if pool is None:
            found = self._used_near(point, first) if near else None
            used, xs, ys = found if found is not None else self._used()
            subset = found is not None
            decided = self._visible_jit(used, xs, ys, point, first)
            if decided is not None:  # (the same first batch: ``_used_near`` holds it, as for the steps below)
                return decided
        else:
            used, xs, ys = pool, self.vertices[pool, 0], self.vertices[pool, 1]
        if len(used) == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        order, near = self._nearest_sight(xs, ys, point, first) if pool is None else (None, None)
        if order is None:
            order = self._nearest_jit(xs, ys, point, first) if pool is None else None
        if order is None:
            d2 = (xs - point[0]) ** 2 + (ys - point[1]) ** 2  # squared: the order, without a root per vertex
            order = _nearest_first(d2, first)
        k = first
        tried = 0
        while tried < len(order):
            batch = order[tried:k]
            rr = self.world.robot_radius
            ends = self.vertices[used[batch]]
            if tried == 0 and near is not None:  # the first batch's clearances came with its vertices
                clear = near
            else:
                clear = compiled.segment_clearance(self.world, np.repeat(point[None], len(batch), 0), ends, rr)
            ok = clear >= rr
            if ok.any():
                return used[batch[ok]], np.hypot(*(ends[ok] - point).T)
            if subset:  # the first batch hidden: the further ones among all the vertices
                return self.visible_vertices(point, None, first, near=False)
            if tried == 0 and len(order) < len(xs):
                d2 = (xs - point[0]) ** 2 + (ys - point[1]) ** 2
                order = np.argsort(d2)  # the first few were hidden: all in order (rare)
            tried, k = k, min(k * 4, len(order))
            if tried >= 1024:
                break
        return np.zeros(0, dtype=np.int64), np.zeros(0)

    def _visible_jit(self, used: np.ndarray, xs: np.ndarray, ys: np.ndarray, point: np.ndarray,
                     first: int) -> tuple[np.ndarray, np.ndarray] | None:
        """``visible_vertices`` where its first batch decides, in one compiled call (``kernels_routes.nearest_visible``:
        ``_nearest_sight``'s vertices and clearances, the visible ones kept; their distances by the same ``np.hypot``
        of the same offsets); None where the steps have more to do (as ``_nearest_sight``'s None, a segment beyond
        the grid, nothing in sight among the first)."""
        jit = compiled.routes()
        world = self.world
        rr = world.robot_radius
        if jit is None or first < 1 or len(xs) <= 4 * first or world.n_circles == 0 or \
                4 * rr not in world.__dict__.get("_grids", {}):  # (as ``_nearest_sight``)
            return None
        grid = world.neighbor_grid(4 * rr)
        ids, off = np.empty(first, dtype=np.int64), np.empty((first, 2))
        count = jit.nearest_visible(xs, ys, used, float(point[0]), float(point[1]), int(first), float(rr),
                                    *_grid_arguments(grid), ids, off)
        if count <= 0:
            return None
        return ids[:count], np.hypot(*off[:count].T)

    def _nearest_sight(self, xs: np.ndarray, ys: np.ndarray, point: np.ndarray,
                       first: int) -> tuple[np.ndarray | None, np.ndarray | None]:
        """``_nearest_jit`` and ``compiled.segment_clearance`` of the segments from ``point`` to those vertices, in
        one compiled call (``kernels_routes.nearest_sight``: the same order and clearances; the grid's undecided
        segments measured exactly here, as there); (None, None) where that call does not apply (kernels off, few
        vertices, ties at the ``first``-th, no circles or no candidate grid built yet): the separate steps."""
        jit = compiled.routes()
        world = self.world
        rr = world.robot_radius
        if jit is None or first < 1 or len(xs) <= 4 * first or world.n_circles == 0 or \
                4 * rr not in world.__dict__.get("_grids", {}):  # (``compiled._grid``: built, so it is taken)
            return None, None
        grid = world.neighbor_grid(4 * rr)
        order, clear, inside = np.empty(first, dtype=np.int64), np.empty(first), np.empty(first, dtype=np.bool_)
        count = jit.nearest_sight(xs, ys, float(point[0]), float(point[1]), int(first), order,
                                  *_grid_arguments(grid)[:8], clear, inside)
        if count <= 0:
            return None, None
        order, clear, inside = order[:count], clear[:count], inside[:count]
        margin = grid.margin
        unsure = np.flatnonzero(~inside | ((clear >= margin) & (rr >= margin)))
        if len(unsure):  # as ``compiled.segment_clearance``: beyond the grid, exact
            ends = np.column_stack((xs[order[unsure]], ys[order[unsure]]))
            clear[unsure] = world.segment_clearance(np.repeat(point[None], len(unsure), 0), ends)
        return order, clear

    @staticmethod
    def _nearest_jit(xs: np.ndarray, ys: np.ndarray, point: np.ndarray, first: int) -> np.ndarray | None:
        """``_nearest_first`` of the squared distances in one compiled pass (no array per vertex); None with the
        kernels off, for few vertices, or where more than ``first`` tie at the boundary."""
        jit = compiled.routes()
        if jit is None or first < 1 or len(xs) <= 4 * first:
            return None
        out = np.empty(first, dtype=np.int64)
        count = jit.nearest_first(xs, ys, float(point[0]), float(point[1]), int(first), out)
        return out[:count] if count > 0 else None

    def join(self, point: np.ndarray, pool: np.ndarray | None = None,
             first: int = 16) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """How ``point`` joins the graph: vertices, path lengths to them, and the points between (the lead).

        Straight segments first; when no vertex is in sight (a pocket whose nearest vertices are hidden),
        the point retracts onto the medial axis (``retract``), and the retraction point's visible vertices
        are joined through it.
        """
        idx, d = self.visible_vertices(point, pool, first)
        if len(idx):
            return idx, d, np.zeros((0, 2))
        lead = retract(self.world, point)
        if lead is None:
            return idx, d, np.zeros((0, 2))
        idx, d = self.visible_vertices(lead, pool, first)
        return idx, d + float(np.hypot(*(lead - point))), lead[None]

    def shortest_paths(self, start: np.ndarray, goal: np.ndarray, stretch: float | None = None,
                       best_only: bool = False) -> RouteSearch | None:
        """Dijkstra from the start and from the goal over the graph (None when either cannot join it).

        When the graph does not join them, the search is repeated on the graph bridged through its tight
        spots (``_bridges``), so that "no route" is only answered where the free space is really cut. With
        ``stretch`` the trees are exact only out to ``stretch`` times the shortest route's length (farther
        vertices count as unreached): all that routes up to that stretch need, and the search then grows with
        the route instead of the world. ``best_only``: only the shortest route will be asked for (the compiled
        search then leaves the goal's tree out; ``widen`` adds it).
        """
        found = self._search(start, goal, bridged=False, stretch=stretch, best_only=best_only)
        if found is None or not np.isfinite(found.length):
            again = self._search(start, goal, bridged=True, stretch=stretch)
            if again is not None and np.isfinite(again.length):
                return again
        return found

    def _search(self, start: np.ndarray, goal: np.ndarray, bridged: bool,
                stretch: float | None = None, best_only: bool = False) -> RouteSearch | None:
        # The bridged search joins more vertices: the nearest visible ones may lie on a dead-end piece.
        pool, first = (self._free_vertices(), _ANCHORS) if bridged else (None, 16)
        s_idx, s_d, s_lead = self.join(start, pool, first)
        g_idx, g_d, g_lead = self.join(goal, pool, first)
        if len(s_idx) == 0 or len(g_idx) == 0:
            return None
        n = len(self._keep.view)
        jit = compiled.routes()
        if jit is not None and not bridged:  # the compiled search on the adjacency prepared once per graph
            return self._search_jit(jit, start, goal, (s_idx, s_d, s_lead), (g_idx, g_d, g_lead), stretch, best_only)
        graph = self._augmented([(s_idx, s_d), (g_idx, g_d)], self._bridges() if bridged else None)
        dist, pred = _trees(graph, n, g_idx, g_d, stretch, float(np.hypot(*(goal - start))))
        total = dist[0][g_idx] + g_d
        best = int(np.argmin(total))
        return RouteSearch(self, start, goal, dist[0], pred[0], dist[1], pred[1], n, int(g_idx[best]),
                           float(total[best]), s_lead, g_lead)

    def widen(self, search: RouteSearch, stretch: float | None) -> RouteSearch:
        """The compiled ``search`` again, exact out to ``stretch`` (its joins kept): a route search that asked
        for the first few classes within a small stretch and did not find them all there."""
        return self._search_jit(compiled.routes(), search.start, search.goal, *search.joins, stretch)

    def _search_jit(self, jit, start: np.ndarray, goal: np.ndarray,  # noqa: ANN001 - kernels_routes
                    s_join: tuple[np.ndarray, ...], g_join: tuple[np.ndarray, ...],
                    stretch: float | None, best_only: bool = False) -> RouteSearch | None:
        trees = self._trees_jit(jit, start, goal, s_join[:2], g_join[:2], stretch, best_only)
        if trees is None:  # the compiled heap was full (vertices searched again): scipy's search
            graph = self._augmented([s_join[:2], g_join[:2]])
            n = len(self._keep.view)
            dist, pred = _trees(graph, n, g_join[0], g_join[1], stretch, float(np.hypot(*(goal - start))))
            total = dist[0][g_join[0]] + g_join[1]
            best = int(np.argmin(total))
            return RouteSearch(self, start, goal, dist[0], pred[0], dist[1], pred[1], n, int(g_join[0][best]),
                               float(total[best]), s_join[2], g_join[2])
        dist, pred, settled = trees
        g_idx, g_d = g_join[:2]
        total = dist[0][g_idx] + g_d
        best = int(np.argmin(total))
        return RouteSearch(self, start, goal, dist[0], pred[0], dist[1], pred[1], len(self._keep.view),
                           int(g_idx[best]), float(total[best]), s_join[2], g_join[2], settled, stretch,
                           (s_join, g_join), not best_only)

    def adjacency(self) -> tuple[np.ndarray, np.ndarray]:
        """The graph's stride-3 adjacency (``_base_csr``: vertex v's neighbours at ``3 v .. 3 v + 2``, self-loops
        where a side has no edge) and its edge lengths, cached until the next change."""
        return self._base_csr()

    def _trees_jit(self, jit, start: np.ndarray, goal: np.ndarray,  # noqa: ANN001 - kernels_routes
                   s_join: tuple[np.ndarray, np.ndarray], g_join: tuple[np.ndarray, np.ndarray],
                   stretch: float | None, best_only: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``_trees`` without bridges in compiled code (``kernels_routes.search_tree``): no matrix per query, and
        with ``stretch`` an A* cut to the ellipse that routes up to that stretch can pass (the same routes);
        ``best_only``: the start's tree alone (the goal's unreached). None where the compiled heap was full."""
        idx, w = self._base_csr()
        n = len(self._keep.view)
        f = kernels.arg
        cc = f(self.vertices)
        (s_idx, s_d), (g_idx, g_d) = ((f(i, np.int64), f(d)) for i, d in (s_join, g_join))
        guided = stretch is not None and float(np.hypot(*(goal - start))) > 0
        factor = float(stretch) if guided else 0.0
        dist, pred = np.empty((2, n + 2)), np.empty((2, n + 2), dtype=np.int64)  # kept by the RouteSearch
        settled = np.empty((2, n), dtype=np.int64)
        none = np.zeros(0)
        count, _ = jit.search_tree_in(idx, w, n, n, s_idx, s_d, g_idx, g_d, cc, float(goal[0]), float(goal[1]),
                                      guided, none, factor, np.inf, dist[0], pred[0], settled[0],
                                      *_search_workspace(jit, n, len(s_idx)))
        if count < 0:
            return None
        if best_only:
            dist[1], pred[1] = np.inf, jit.NO_PRED
            return dist, pred, settled[0, :count]
        length = float(np.min(dist[0][g_idx] + g_d))
        bound = factor * length * (1 + jit.BOUND_SLACK) if guided and np.isfinite(length) else np.inf
        # Bounded, the goal's tree is guided by the start's (exact where routes up to the stretch pass): it
        # searches just those vertices, and the ranking takes the edges at them.
        guide = dist[0] if np.isfinite(bound) else none
        count, _ = jit.search_tree_in(idx, w, n, n + 1, g_idx, g_d, s_idx, s_d, cc, float(start[0]),
                                      float(start[1]), np.isfinite(bound), guide, factor, bound, dist[1], pred[1],
                                      settled[1], *_search_workspace(jit, n, len(g_idx)))
        if count < 0:
            return None
        return dist, pred, settled[1, :count]

    def _free_vertices(self) -> np.ndarray:
        """Live vertices that leave the robot room, in an edge or not."""
        return np.flatnonzero(self._mesh.alive.view & (self._vclear.view >= self.world.robot_radius))

    def _bridges(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Extra edges between free vertices less than ``_BRIDGE`` sample spacings apart whose segment passes
        the exact check: where a passage is barely wider than the robot, the Voronoi edges of the samples
        swerve closer than the robot radius to a wall and the graph falls apart, though the vertices
        around them leave room. Built only when a search fails; cached until the next change."""
        if self._bridge is None:
            free = self._free_vertices()
            cc, vclear, rr = self.vertices, self._vclear.view, self.world.robot_radius
            pairs = cKDTree(cc[free]).query_pairs(_BRIDGE * self.spacing, output_type="ndarray") if len(free) \
                else np.zeros((0, 2), dtype=np.int64)
            u, v = free[pairs[:, 0]], free[pairs[:, 1]]
            length = np.hypot(*(cc[u] - cc[v]).T)
            ok = 0.5 * (vclear[u] + vclear[v] - length) >= rr  # 1-Lipschitz: surely free
            unsure = np.flatnonzero(~ok)
            if len(unsure):
                ok[unsure] = compiled.segment_clearance(self.world, cc[u[unsure]], cc[v[unsure]], rr) >= rr
            self._bridge = (u[ok], v[ok], length[ok])
        return self._bridge

    def route(self, start: np.ndarray, goal: np.ndarray) -> Route | None:
        """Shortest collision-free route start -> graph -> goal, or None when there is none."""
        start, goal = np.asarray(start, float), np.asarray(goal, float)
        rr = self.world.robot_radius
        if compiled.segment_clearance(self.world, start[None], goal[None], rr)[0] >= rr:
            return Route(np.stack([start, goal]), self.world.clearance(np.stack([start, goal])))
        search = self.shortest_paths(start, goal, stretch=1.0)
        if search is None or not np.isfinite(search.length):
            return None
        return search.route_through(None)


@dataclass
class RouteSearch:
    """Shortest-path trees from start and goal; any edge (u, v) gives the route start~u, v~goal."""

    graph: VoronoiGraph
    start: np.ndarray
    goal: np.ndarray
    dist_s: np.ndarray  # from the start, over vertex indices (the start itself is index n)
    pred_s: np.ndarray
    dist_g: np.ndarray  # from the goal (index n + 1)
    pred_g: np.ndarray
    n: int
    goal_entry: int  # the graph vertex the shortest route leaves the graph from
    length: float  # of the shortest route
    start_lead: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # start -> these -> graph
    goal_lead: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # graph -> these -> goal
    settled: np.ndarray | None = None  # the compiled search's reached vertices of the goal's tree (start's: best_only)
    stretch: float | None = None  # the compiled search's: its trees are exact for routes up to this stretch
    joins: tuple = ()  # the compiled search's joins of start and goal (``widen`` keeps them)
    goal_tree: bool = True  # False: a compiled search for the shortest route only (dist_g, pred_g unreached)
    _ends: np.ndarray | None = field(default=None, repr=False)  # clearance at the start, goal and their leads

    def _walk(self, pred: np.ndarray, node: int, root: int) -> list[int]:
        """Vertices from ``node`` up the tree to (and without) ``root``."""
        chain = [node]
        while True:
            nxt = int(pred[chain[-1]])
            if nxt == root:
                return chain
            if nxt < 0:
                raise ValueError("vertex not reached by the search")
            chain.append(nxt)

    def nodes_through(self, edge: tuple[int, int] | None) -> list[int]:
        """Graph vertices of the route start ~ u, (u, v), v ~ goal over the trees, any doubling back cut out;
        ``None``: the shortest route."""
        if edge is None:
            return self._walk(self.pred_s, self.goal_entry, self.n)[::-1]
        u, v = edge
        return _without_loops(self._walk(self.pred_s, u, self.n)[::-1] + self._walk(self.pred_g, v, self.n + 1))

    def route_of(self, nodes: list[int]) -> Route:
        """The polyline start, vertices ``nodes``, goal."""
        idx = np.array(nodes, dtype=np.int64)
        g = self.graph
        head = np.concatenate([self.start[None], self.start_lead])
        tail = np.concatenate([self.goal_lead[::-1], self.goal[None]])
        pts = np.concatenate([head, g.vertices[idx], tail])
        if self._ends is None:  # the same for every route of the search
            self._ends = compiled.point_clearance(g.world, np.concatenate([head, tail]))
        ends = self._ends
        return Route(pts, np.concatenate([ends[:len(head)], g.clearance[idx], ends[len(head):]]))

    def route_through(self, edge: tuple[int, int] | None) -> Route:
        """The route over ``edge`` (see ``nodes_through``)."""
        return self.route_of(self.nodes_through(edge))


_WORKSPACE = threading.local()


def _search_workspace(jit, n: int, sources: int) -> tuple[np.ndarray, ...]:  # noqa: ANN001 - kernels_routes
    """The compiled search's working arrays for ``n`` vertices and ``sources`` source edges (``search_tree_in``:
    the heap exactly ``heap_capacity`` long), views of buffers kept per thread and grown as needed: a warm query
    on a large graph spent a tenth of its route search in the page faults of fresh ones (planning threads each
    have their own)."""
    cap = int(jit.heap_capacity(n, sources))
    held = getattr(_WORKSPACE, "arrays", None)
    if held is None or len(held[0]) < n or len(held[3]) < cap:
        size, heap = max(n, 0 if held is None else len(held[0])), max(cap, 0 if held is None else len(held[3]))
        held = (np.empty(size, dtype=np.bool_), np.empty(size, dtype=np.bool_), np.empty(size), np.empty(heap),
                np.empty(heap), np.empty(heap, dtype=np.int64))
        _WORKSPACE.arrays = held
    return held[0][:n], held[1][:n], held[2][:n], held[3][:cap], held[4][:cap], held[5][:cap]


_NEAR_FROM = 16384
"""Used vertices from which a join looks for its nearest ones in buckets (``_used_near``) instead of all of them:
below, the pass over all costs less than the lookup (a few microseconds per thousand vertices)."""
_FIRST_GUESS = 1.5  # the first bounded search assumes the route at most this many times the straight distance


def _trees(graph: csr_matrix, n: int, g_idx: np.ndarray, g_d: np.ndarray, stretch: float | None,
           straight: float) -> tuple[np.ndarray, np.ndarray]:
    """Dijkstra from the start (row ``n``) and the goal (``n + 1``), exact out to ``stretch`` times the shortest
    route's length L (all of it without ``stretch``). L is not known before: the first search stops at
    ``stretch * _FIRST_GUESS`` times the straight distance; if L turns out longer, once more out to
    ``stretch * L``, or unbounded when the goal was not reached. Every vertex within the bound has its exact
    distance and tree predecessor, so every route up to that stretch is the same as from unbounded trees."""
    def run(limit: float) -> tuple[np.ndarray, np.ndarray, float]:
        dist, pred = dijkstra(graph, directed=True, indices=[n, n + 1], return_predecessors=True, limit=limit)
        return dist, pred, float(np.min(dist[0][g_idx] + g_d))

    if stretch is not None and straight > 0:
        limit = stretch * _FIRST_GUESS * straight
        dist, pred, length = run(limit)
        if np.isfinite(length) and stretch * length <= limit:
            return dist, pred
        if np.isfinite(length):
            dist, pred, length = run(stretch * length * (1 + 1e-12))
            return dist, pred
    dist, pred, _ = run(np.inf)
    return dist, pred


def _nearest_first(dist: np.ndarray, k: int) -> np.ndarray:
    """Indices of the ``k`` smallest ``dist`` (and any tied with the k-th), nearest first: what the start of
    ``np.argsort(dist)`` gives, without sorting the whole graph for the first batch of a join."""
    if len(dist) <= 4 * k:
        return np.argsort(dist)
    near = np.flatnonzero(dist <= np.partition(dist, k - 1)[k - 1])
    return near[np.argsort(dist[near])]


def stride3_adjacency(keep: np.ndarray, nbr: np.ndarray, cc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The graph's adjacency with a fixed stride of three (triangle t's sides at ``3 t .. 3 t + 2``): the neighbour
    and the distance between circumcentres where the side is an edge, else t itself and 1 (a self-loop, which no
    shortest path takes). The reference of ``kernels_roadmap.stride3_adjacency``."""
    n = len(keep)
    own = np.repeat(np.arange(n), 3).reshape(n, 3)
    idx = np.where(keep, nbr, own)
    other = cc[np.maximum(nbr, 0)]
    w = np.hypot(other[..., 0] - cc[:, None, 0], other[..., 1] - cc[:, None, 1])
    w = np.where(keep, w, 1.0)
    return idx.ravel().astype(np.int32), w.ravel()  # scipy's index type: no conversion per query


def build_graph(world: World, spacing: float | None = None) -> VoronoiGraph:
    """The Voronoi graph of ``world`` built from scratch."""
    return VoronoiGraph(world, spacing)


def _without_loops(nodes: list[int]) -> list[int]:
    """The node sequence with every revisit cut out (a route that doubles back becomes simple)."""
    out: list[int] = []
    seen: dict[int, int] = {}
    for v in nodes:
        if v in seen:
            cut = seen[v]
            for x in out[cut + 1:]:
                del seen[x]
            del out[cut + 1:]
        else:
            seen[v] = len(out)
            out.append(v)
    return out


def retract(world: World, point: np.ndarray) -> np.ndarray | None:
    """The point's retraction onto the medial axis of the free space: along the ray away from its nearest
    obstacle (circle or workspace edge) clearance grows as fast as the distance travelled, until another
    obstacle is as near; that first point is in closed form per circle (``|w + t u| - r = d0 + t``) and per
    edge. The segment from ``point`` to it keeps at least the point's own clearance; it is checked exactly
    anyway. None when the point has no free direction or the segment fails the check.
    """
    point = np.asarray(point, float)
    xmin, ymin, xmax, ymax = world.bounds
    walls = np.array([point[0] - xmin, xmax - point[0], point[1] - ymin, ymax - point[1]])
    normals = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])  # into the workspace
    c = world.circles
    circle_d = np.hypot(*(c[:, :2] - point).T) - c[:, 2] if len(c) else np.zeros(0)
    j = int(np.argmin(circle_d)) if len(c) else -1
    if j >= 0 and circle_d[j] <= walls.min():
        d0 = float(circle_d[j])
        away = point - c[j, :2]
        norm = float(np.hypot(*away))
        if norm == 0.0:
            return None
        u = away / norm
        others = np.arange(len(c)) != j
        wall_skip = -1
    else:
        wall_skip = int(np.argmin(walls))
        d0 = float(walls[wall_skip])
        u = normals[wall_skip]
        others = np.ones(len(c), dtype=bool)
    t = np.inf
    if others.any():
        w = point - c[others, :2]
        reach = d0 + c[others, 2]
        den = 2.0 * (reach - w @ u)
        with np.errstate(divide="ignore", invalid="ignore"):
            tc = ((w**2).sum(1) - reach**2) / den
        good = (den > 0) & (tc > 0)
        if good.any():
            t = float(tc[good].min())
    for k in range(4):
        if k == wall_skip:
            continue
        rate = 1.0 - float(normals[k] @ u)  # the gap to edge k closes at this rate
        if rate > 0 and walls[k] > d0:
            t = min(t, float((walls[k] - d0) / rate))
    if not np.isfinite(t) or t <= 0:
        return None
    lead = point + t * u
    if world.segment_clearance(point[None], lead[None])[0] < world.robot_radius or not world.inside_bounds(lead)[0]:
        return None
    return lead

