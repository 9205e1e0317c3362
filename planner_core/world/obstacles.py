"""The world: circles grouped into compound obstacles, clearance queries and the exact segment check.

This is the validity checker of the planner (OMPL's state validity checker): every question "is the robot
safe here" goes through ``World``. A ``World`` is an immutable snapshot; a changed world is a new ``World``
(``edited``: derived from the one before, it shares that one's spatial index and patches its id index,
overlaps, compound labels and redundancy where rows differ, instead of rebuilding them).
"""

from __future__ import annotations

import math
import operator
import weakref
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from planner_core import kernels
from planner_core.world.geometry import point_segment_distance, split_long_segments
from planner_core.world.spatial import CentreGrid, NeighborGrid, edit_grid

_KNN = 8  # nearest centres looked at before the exact fallback of a clearance query
_BUCKET_RATIO = 8.0  # radii within this factor share a radius bucket
_LOOSE_MIN, _LOOSE_MAX = 16, 256  # circles an edited world searches by brute force before its index is rebuilt


def _loose_limit(n: int) -> int:
    """Changed circles an edited world searches by brute force (and rows its grids patch) before it rebuilds."""
    return min(max(int(2 * math.sqrt(n)), _LOOSE_MIN), _LOOSE_MAX)


@dataclass(frozen=True, eq=False)
class RadiusBucket:
    """Circles of similar radius (``rows`` of ``World.circles``) and their own index: a search among them
    reaches out by *their* largest radius, so one huge circle does not widen every search of the world.

    In an edited world the tree is the one of the world it was derived from: ``rows[i]`` is the row of tree
    point ``i`` now, or -1 where that circle changed or left (its new place is among ``World.loose``)."""

    rows: np.ndarray
    tree: cKDTree
    r_max: float


def _min_labels(n: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """The smallest node of each connected component of the graph on ``n`` nodes with edges ``i[k] - j[k]``:
    min-label propagation with pointer jumping, a few vectorised passes even for long chains."""
    label = np.arange(n)
    while True:
        low = np.minimum(label[i], label[j])
        new = label.copy()
        np.minimum.at(new, i, low)
        np.minimum.at(new, j, low)
        new = new[new]
        if np.array_equal(new, label):
            return label
        label = new


class IdIndex(Mapping[str, int]):
    """Row of every circle id of an edited world: an ancestor's dict, shared and never changed, and the ids that
    changed since (None: gone), so that an edit costs its few ids rather than a copy of every id (a cold copy
    of a thousand ids took a twentieth of a one-circle update); flattened into a new dict once the changes are
    many."""

    __slots__ = ("_base", "_over", "_n")

    def __init__(self, base: dict[str, int], over: dict[str, int | None], n: int) -> None:
        self._base, self._over, self._n = base, over, n

    @classmethod
    def edited(cls, index: Mapping[str, int], old_ids: Sequence[str], new_ids: Sequence[str], old_dirty: np.ndarray,
               new_dirty: np.ndarray, limit: int) -> Mapping[str, int]:
        """``index`` (of ``old_ids``) with the rows ``old_dirty`` gone and ``new_dirty`` (of ``new_ids``) in; a
        ValueError where an id would be in two rows."""
        if isinstance(index, IdIndex):
            base, over = index._base, dict(index._over)
        else:
            base, over = index, {}
        n = len(index)
        for r in old_dirty.tolist():
            cid = old_ids[r]
            row = over.get(cid, -1)
            if (base.get(cid) if row == -1 else row) == r:
                over[cid] = None
                n -= 1
        for r in new_dirty.tolist():
            cid = new_ids[r]
            row = over.get(cid, -1)
            if (base.get(cid) if row == -1 else row) is None:
                n += 1
            over[cid] = r
        if n != len(new_ids):
            raise ValueError("ids must be unique, one per circle")
        if len(over) <= limit:
            return cls(base, over, n)
        flat = dict(base)
        for cid, row in over.items():
            if row is None:
                flat.pop(cid, None)
            else:
                flat[cid] = row
        return flat

    def __getitem__(self, cid: str) -> int:
        row = self._over.get(cid, -1)
        if row == -1:
            return self._base[cid]
        if row is None:
            raise KeyError(cid)
        return row

    def get(self, cid: str, default: int | None = None) -> int | None:  # type: ignore[override]
        row = self._over.get(cid, -1)
        if row == -1:
            return self._base.get(cid, default)
        return default if row is None else row

    def __contains__(self, cid: object) -> bool:
        row = self._over.get(cid, -1)
        return cid in self._base if row == -1 else row is not None

    def __len__(self) -> int:
        return self._n

    def __iter__(self) -> Iterator[str]:
        over = self._over
        yield from (cid for cid in self._base if cid not in over)
        yield from (cid for cid, row in over.items() if row is not None)

    def __reduce__(self) -> tuple:
        return dict, (dict(self),)


@dataclass(frozen=True, eq=False)
class World:
    """Circles ``(x, y, r)`` in a workspace rectangle, for a disk robot of ``robot_radius``."""

    circles: np.ndarray
    bounds: np.ndarray
    robot_radius: float
    ids: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        circles = np.asarray(self.circles, dtype=float).reshape(-1, 3)
        bounds = np.asarray(self.bounds, dtype=float).reshape(4)
        if not np.all(np.isfinite(circles)) or not np.all(np.isfinite(bounds)):
            raise ValueError("circles and bounds must be finite")
        if np.any(circles[:, 2] <= 0):
            raise ValueError("every circle radius must be > 0")
        if not (bounds[0] < bounds[2] and bounds[1] < bounds[3]):
            raise ValueError("bounds must be [xmin, ymin, xmax, ymax] with xmin < xmax, ymin < ymax")
        if not (np.isfinite(self.robot_radius) and self.robot_radius > 0):
            raise ValueError("robot_radius must be a finite number > 0")
        ids = tuple(self.ids) if self.ids else tuple(str(i) for i in range(len(circles)))
        if len(ids) != len(circles) or len(set(ids)) != len(ids):
            raise ValueError("ids must be unique, one per circle")
        circles.setflags(write=False)
        bounds.setflags(write=False)
        object.__setattr__(self, "circles", circles)
        object.__setattr__(self, "bounds", bounds)
        object.__setattr__(self, "robot_radius", float(self.robot_radius))
        object.__setattr__(self, "ids", ids)

    @classmethod
    def from_scenario(cls, scenario) -> World:  # noqa: ANN001 - schemas.Scenario, kept loose to stay import-light
        return cls(np.asarray(scenario.circles, dtype=float).reshape(-1, 3), np.asarray(scenario.bounds),
                   scenario.robot_radius, tuple(scenario.circle_ids))

    @classmethod
    def from_snapshot(cls, snapshot) -> World:  # noqa: ANN001 - schemas.MapWorld (snapshot or checkpoint)
        """The world a recorded map snapshot or checkpoint describes: circles by id, bounds, robot radius."""
        return cls(np.asarray(snapshot.circles, dtype=float).reshape(-1, 3), np.asarray(snapshot.bounds, dtype=float),
                   snapshot.robot_radius, tuple(snapshot.ids))

    # --- sizes -------------------------------------------------------------------------------------------
    @property
    def n_circles(self) -> int:
        return len(self.circles)

    @cached_property
    def index(self) -> Mapping[str, int]:
        """Row of every circle id (a dict; in an edited world an ``IdIndex`` on an ancestor's dict)."""
        return {cid: i for i, cid in enumerate(self.ids)}

    @cached_property
    def extent(self) -> float:
        """Diagonal of the workspace: the scene's length scale."""
        return float(np.hypot(self.bounds[2] - self.bounds[0], self.bounds[3] - self.bounds[1]))

    @cached_property
    def r_max(self) -> float:
        return float(self.circles[:, 2].max()) if self.n_circles else 0.0

    @cached_property
    def tree(self) -> cKDTree:
        """Spatial index of the circle centres."""
        return cKDTree(self.circles[:, :2] if self.n_circles else np.zeros((0, 2)))

    @cached_property
    def buckets(self) -> tuple[RadiusBucket, ...]:
        """The circles split by radius, smallest first (each bucket's radii within a factor ``_BUCKET_RATIO``);
        usually one bucket (then its tree is ``tree``)."""
        n = self.n_circles
        if n == 0:
            return ()
        r = self.circles[:, 2]
        order = np.argsort(r, kind="stable")
        rs = r[order]
        cuts, lo = [], 0
        while lo < n:
            hi = int(np.searchsorted(rs, rs[lo] * _BUCKET_RATIO, side="right"))
            cuts.append((lo, hi))
            lo = hi
        if len(cuts) == 1:
            return (RadiusBucket(np.arange(n), self.tree, self.r_max),)
        return tuple(RadiusBucket(np.sort(order[a:b]), cKDTree(self.circles[np.sort(order[a:b]), :2]),
                                  float(rs[b - 1])) for a, b in cuts)

    @cached_property
    def loose(self) -> np.ndarray:
        """Rows in no bucket's tree (circles added or changed since the tree was built): searched by brute
        force. Empty in a world built from scratch."""
        return np.zeros(0, dtype=np.int64)

    @cached_property
    def _placed(self) -> np.ndarray:
        """(bucket, position in its tree) of every row, (-1, -1) for the loose ones: how ``edited`` finds a
        changed row's tree point without a search."""
        out = np.full((self.n_circles, 2), -1, dtype=np.int64)
        for k, bucket in enumerate(self.buckets):
            live = bucket.rows >= 0
            out[bucket.rows[live], 0] = k
            out[bucket.rows[live], 1] = np.flatnonzero(live)
        return out

    @property
    def centre_grid(self) -> CentreGrid | None:
        """The circles by the cell of their centre (``spatial.CentreGrid``, built once per snapshot), for the few
        questions an incremental update asks of each snapshot; None with the kernels off or without circles."""
        if kernels.mesh() is None or self.n_circles == 0:
            return None
        grid = self.__dict__.get("_centre_cells")  # cached by hand: asked several times per snapshot
        if grid is None:
            source = self.__dict__.pop("_centre_source", None)  # the grid of the world this was edited from
            if source is not None:
                grid = source[0].edit(self.circles, source[1], source[2])
            if grid is None:
                grid = CentreGrid.build(self.circles)
            self.__dict__["_centre_cells"] = grid
        return grid

    def near_circles(self, points: np.ndarray, reach: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pairs (point index, circle row) of every circle whose boundary is within ``reach`` of a point
        (``|p - c| - r <= reach``; a circle around the point counts), searched bucket by bucket."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        reach = np.broadcast_to(np.asarray(reach, dtype=float), (len(points),))
        ps, cs = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
        for bucket in self.buckets:
            near = bucket.tree.query_ball_point(points, reach + bucket.r_max, return_sorted=False)
            counts = np.fromiter(map(len, near), dtype=np.int64, count=len(near))
            p = np.repeat(np.arange(len(points)), counts)
            c = bucket.rows[np.fromiter((j for lst in near for j in lst), dtype=np.int64, count=int(counts.sum()))]
            live = c >= 0
            p, c = p[live], c[live]
            keep = np.hypot(*(points[p] - self.circles[c, :2]).T) - self.circles[c, 2] <= reach[p]
            ps.append(p[keep])
            cs.append(c[keep])
        loose = self.loose
        if len(loose) and len(points):
            c = self.circles[loose]
            gap = np.hypot(points[:, None, 0] - c[None, :, 0], points[:, None, 1] - c[None, :, 1]) - c[None, :, 2]
            p, j = np.nonzero(gap <= reach[:, None])
            ps.append(p)
            cs.append(loose[j])
        return np.concatenate(ps), np.concatenate(cs)

    def neighbor_grid(self, margin: float) -> NeighborGrid:
        """The cached candidate grid whose lists hold every circle within ``margin`` of a point (``spatial``)."""
        cache = self.__dict__.setdefault("_grids", {})
        if margin not in cache:
            source = self.__dict__.get("_grid_source")  # an ancestor's grids and the rows changed since
            grid = None
            if source is not None and margin in source[0]:
                grids, circles, dirty = source
                grid = edit_grid(grids[margin], circles, self.circles, np.array(sorted(dirty), dtype=np.int64),
                                 self.bounds, self.robot_radius)
            if grid is None:
                grid = NeighborGrid.build(self.circles, self.bounds, self.robot_radius, margin)
            cache[margin] = grid
        return cache[margin]

    # --- compound obstacles -------------------------------------------------------------------------------
    @cached_property
    def _overlaps(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pairs (i, j), i < j, of circles that intersect or touch, with their centre distance."""
        empty = np.zeros(0, dtype=np.int64)
        if self.n_circles < 2:
            return empty, empty, np.zeros(0)
        iis, jjs = [empty], [empty]
        buckets = self.buckets
        for k, low in enumerate(buckets):  # pairs within a bucket, and between it and each larger one
            pairs = low.tree.query_pairs(2 * low.r_max, output_type="ndarray")
            iis.append(low.rows[pairs[:, 0]])
            jjs.append(low.rows[pairs[:, 1]])
            for high in buckets[k + 1:]:
                m = low.tree.sparse_distance_matrix(high.tree, low.r_max + high.r_max, output_type="ndarray")
                iis.append(low.rows[m["i"]])
                jjs.append(high.rows[m["j"]])
        a, b = np.concatenate(iis), np.concatenate(jjs)
        i, j = np.minimum(a, b), np.maximum(a, b)
        d = np.hypot(*(self.circles[i, :2] - self.circles[j, :2]).T)
        touch = d <= self.circles[i, 2] + self.circles[j, 2]
        return i[touch], j[touch], d[touch]

    def overlapping(self, rows: np.ndarray) -> np.ndarray:
        """Rows of the circles that intersect or touch one of the circles ``rows`` (those themselves excluded)."""
        i, j, _ = self._overlaps
        jit = kernels.mesh()
        if jit is not None:
            return jit.overlapping(i, j, np.asarray(rows, dtype=np.int64), self.n_circles)
        mark = np.zeros(self.n_circles, dtype=bool)
        mark[np.asarray(rows, dtype=np.int64)] = True
        other = np.unique(np.concatenate([j[mark[i]], i[mark[j]]]))
        return other[~mark[other]]

    @cached_property
    def labels(self) -> np.ndarray:
        """Compound obstacle index of every circle (intersecting circles share one)."""
        n = self.n_circles
        i, j, _ = self._overlaps
        label = _min_labels(n, i, j)
        _, dense = np.unique(label, return_inverse=True)
        return dense.astype(np.int64)

    @property
    def n_compound(self) -> int:
        return int(self.labels.max()) + 1 if self.n_circles else 0

    @cached_property
    def redundant(self) -> np.ndarray:
        """Circles inside another circle (or duplicates of an earlier one): they add no boundary."""
        out = np.zeros(self.n_circles, dtype=bool)
        i, j, d = self._overlaps
        ri, rj = self.circles[i, 2], self.circles[j, 2]
        out[i[(d + ri <= rj) & ~((d == 0) & (ri == rj))]] = True  # i inside j
        out[j[(d + rj <= ri)]] = True  # j inside i (an exact duplicate drops the later one)
        return out

    def compound_obstacles(self) -> list[np.ndarray]:
        """Circle indices of each compound obstacle."""
        order = np.argsort(self.labels, kind="stable")
        cuts = np.flatnonzero(np.diff(self.labels[order])) + 1
        return np.split(order, cuts) if self.n_circles else []

    def compound_polygons(self, resolution: int = 32):  # noqa: ANN201 - shapely geometry
        """Shapely union per compound obstacle (its interiors are the enclosed holes); for figures and tests."""
        from shapely import Point as _P  # shapely is pure geometry: fine in the core
        from shapely import union_all

        polys = []
        for members in self.compound_obstacles():
            polys.append(union_all([_P(x, y).buffer(r, quad_segs=resolution) for x, y, r in self.circles[members]]))
        return polys

    # --- clearance ----------------------------------------------------------------------------------------
    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Exact ``min_c |p - c| - r_c`` for points (M, 2); ``inf`` without circles."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        best = np.full(len(points), np.inf)
        for bucket in self.buckets:
            best = self._bucket_clearance(bucket, points, best)
        loose = self.loose
        if len(loose) and len(points):
            c = self.circles[loose]
            gap = np.hypot(points[:, None, 0] - c[None, :, 0], points[:, None, 1] - c[None, :, 1]) - c[None, :, 2]
            best = np.minimum(best, gap.min(axis=1))
        return best

    def _bucket_clearance(self, bucket: RadiusBucket, points: np.ndarray, best: np.ndarray) -> np.ndarray:
        """``min(best, clearance to the bucket's circles)``, exact."""
        rows, n = bucket.rows, len(bucket.rows)
        k = min(_KNN, n)
        dist, idx = bucket.tree.query(points, k=k)
        dist, idx = dist.reshape(len(points), k), rows[idx.reshape(len(points), k)]
        gap = np.where(idx >= 0, dist - self.circles[idx, 2], np.inf)  # -1: a changed circle (``loose``)
        clear = np.minimum(gap.min(axis=1), best)
        # A circle of the bucket beyond its k nearest centres is at least dist[:, -1] - r_max away: exact unless
        # that could be smaller than what is known.
        unsure = np.flatnonzero(clear > dist[:, -1] - bucket.r_max) if k < n else np.zeros(0, int)
        for m in unsure:  # rare: many large circles around one point
            near = rows[bucket.tree.query_ball_point(points[m], clear[m] + bucket.r_max)]
            near = near[near >= 0]
            if len(near):
                clear[m] = min(clear[m], np.min(np.hypot(*(self.circles[near, :2] - points[m]).T)
                                                - self.circles[near, 2]))
        return clear

    def segment_clearance(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Exact minimum clearance along each segment ``a[i] - b[i]`` (segment-to-circle distance)."""
        a = np.asarray(a, dtype=float).reshape(-1, 2)
        b = np.asarray(b, dtype=float).reshape(-1, 2)
        out = np.full(len(a), np.inf)
        if self.n_circles == 0 or len(a) == 0:
            return out
        for bucket in self.buckets:  # pieces as long as the bucket's circles: its search stays local
            pa, pb, owner = split_long_segments(a, b, max(bucket.r_max, self.robot_radius) * 2)
            mid = 0.5 * (pa + pb)
            half = 0.5 * np.hypot(*(pb - pa).T)
            # The bucket's minimising circle lies within the bucket's clearance at mid of the piece: search that
            # far only (the minimum over the buckets is taken at the end).
            own = self._bucket_clearance(bucket, mid, np.full(len(mid), np.inf))
            if not np.isfinite(own).any():  # every circle of this bucket changed: they are all ``loose``
                continue
            reach = half + bucket.r_max + np.maximum(own, 0.0) * (1 + 1e-9) + 1e-12 * self.extent
            near = bucket.tree.query_ball_point(mid, np.minimum(reach, 4 * self.extent + bucket.r_max),
                                                return_sorted=False)
            counts = np.fromiter(map(len, near), dtype=np.int64, count=len(near))
            piece = np.repeat(np.arange(len(mid)), counts)
            circle = bucket.rows[np.fromiter((c for lst in near for c in lst), dtype=np.int64,
                                             count=int(counts.sum()))]
            live = circle >= 0
            piece, circle = piece[live], circle[live]
            dist = point_segment_distance(self.circles[circle, :2], pa[piece], pb[piece]) - self.circles[circle, 2]
            piece_clear = np.full(len(mid), np.inf)
            np.minimum.at(piece_clear, piece, dist)
            np.minimum.at(out, owner, piece_clear)
        loose = self.loose
        if len(loose):  # every segment against every loose circle
            seg = np.repeat(np.arange(len(a)), len(loose))
            c = self.circles[np.tile(loose, len(a))]
            out = np.minimum(out, (point_segment_distance(c[:, :2], a[seg], b[seg]) - c[:, 2])
                             .reshape(len(a), len(loose)).min(axis=1))
        return out

    def inside_bounds(self, points: np.ndarray) -> np.ndarray:
        """Whether points keep the robot's disk inside the workspace rectangle."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        rr = self.robot_radius
        b = self.bounds
        return (p[:, 0] >= b[0] + rr) & (p[:, 0] <= b[2] - rr) & (p[:, 1] >= b[1] + rr) & (p[:, 1] <= b[3] - rr)

    def with_circles(self, circles: np.ndarray, ids: Sequence[str]) -> World:
        """A new world with other circles and the same bounds and robot."""
        return World(np.asarray(circles, dtype=float).reshape(-1, 3), self.bounds, self.robot_radius, tuple(ids))

    # --- an edited world ----------------------------------------------------------------------------------
    def edited(self, circles: np.ndarray, ids: Sequence[str], rows: Sequence[int] | None = None) -> World:
        """The world with other circles (same bounds and robot), derived from this one: whatever this world has
        computed of its id index, spatial index (its trees are shared; changed circles are searched by brute
        force until there are too many), overlaps, compound labels and redundancy is patched around the rows
        that differ rather than rebuilt. The answers are those of a world built from scratch (tests compare).

        ``rows``: every row that may differ between the two (in either), from a caller that knows them (the
        living world's circle table); only those rows are validated and compared. Without it the rows that
        differ are found by one vectorised comparison and the whole new world is validated."""
        circles = np.asarray(circles, dtype=float).reshape(-1, 3)
        ids = tuple(ids)
        mine = self.__dict__
        if rows is None or "index" not in mine:
            new = World(circles, self.bounds, self.robot_radius, ids)
            old_dirty, new_dirty = self.changed_rows(new)
        else:
            n_old, n_new = self.n_circles, len(circles)
            m = min(n_old, n_new)
            hint = set(map(int, rows))  # a few rows: sets, not array unions
            old_dirty = np.array(sorted({r for r in hint if r < n_old} | set(range(m, n_old))), dtype=np.int64)
            new_dirty = np.array(sorted({r for r in hint if r < n_new} | set(range(m, n_new))), dtype=np.int64)
            new = self._derived(circles, ids, new_dirty)
        new.__dict__["_parent"] = (weakref.ref(self), old_dirty, new_dirty)
        theirs = new.__dict__
        if "index" in mine:
            theirs["index"] = IdIndex.edited(mine["index"], self.ids, new.ids, old_dirty, new_dirty,
                                             _loose_limit(new.n_circles))
        if "buckets" in mine:
            self._edit_buckets(new, old_dirty, new_dirty)
        if "_centre_cells" in mine:  # patched when ``new`` asks for it
            theirs["_centre_source"] = (mine["_centre_cells"], old_dirty, new_dirty)
        self._pass_grids(new, old_dirty, new_dirty)
        if "_overlaps" in mine:
            theirs["_overlaps"] = self._edit_overlaps(new, old_dirty, new_dirty)
            jit = kernels.mesh() if "redundant" in mine else None
            if jit is not None:  # the same flags in one compiled pass (a test compares edited worlds with rebuilt)
                oi, oj, _ = self._overlaps
                i, j, d = theirs["_overlaps"]
                theirs["redundant"] = jit.edit_redundant(self.redundant, oi, oj, old_dirty, i, j, d, new_dirty,
                                                         new.circles)
            if "labels" in mine:
                theirs["labels"] = self._edit_labels(new, old_dirty, new_dirty)
            if "redundant" in mine and "redundant" not in theirs:
                theirs["redundant"] = self._edit_redundant(new, old_dirty, new_dirty)
        return new

    def _pass_grids(self, new: World, old_dirty: np.ndarray, new_dirty: np.ndarray) -> None:
        """Let ``new`` patch this world's candidate grids when it needs one (``spatial.edit_grid``), instead of
        building it: the grids themselves are made on demand, and a chain of edits that needs none costs
        nothing but the union of the rows changed since the grids' world."""
        grids = self.__dict__.get("_grids")
        if grids:
            source = (dict(grids), self.circles, frozenset(old_dirty.tolist()) | frozenset(new_dirty.tolist()))
        else:
            source = self.__dict__.get("_grid_source")
            if source is None:
                return
            source = (source[0], source[1], source[2] | frozenset(old_dirty.tolist()) | frozenset(new_dirty.tolist()))
        if len(source[2]) <= _loose_limit(new.n_circles):  # the rows as a set: a few, joined at every edit
            new.__dict__["_grid_source"] = source

    def _derived(self, circles: np.ndarray, ids: tuple[str, ...], dirty: np.ndarray) -> World:
        """A world of ``circles`` and ``ids`` whose rows outside ``dirty`` are this world's (validated then):
        only the dirty rows are checked."""
        if len(ids) != len(circles):
            raise ValueError("ids must be unique, one per circle")
        c = circles[dirty].tolist()  # a few rows: plain floats
        if not all(map(math.isfinite, (v for row in c for v in row))):
            raise ValueError("circles and bounds must be finite")
        if any(row[2] <= 0 for row in c):
            raise ValueError("every circle radius must be > 0")
        circles.setflags(write=False)
        new = object.__new__(World)
        for name, value in (("circles", circles), ("bounds", self.bounds), ("robot_radius", self.robot_radius),
                            ("ids", ids)):
            object.__setattr__(new, name, value)
        if "extent" in self.__dict__:  # the same bounds
            new.__dict__["extent"] = self.__dict__["extent"]
        return new

    def changed_rows(self, other: World) -> tuple[np.ndarray, np.ndarray]:
        """Rows of this world and of ``other`` whose id or circle differ (a row beyond the other's length
        counts): every other row is the same in both. Known without a pass when ``other`` was edited from this."""
        parent = other.__dict__.get("_parent")
        if parent is not None and parent[0]() is self:
            return parent[1], parent[2]
        m = min(self.n_circles, other.n_circles)
        differ = (self.circles[:m] != other.circles[:m]).any(axis=1)
        differ |= np.fromiter(map(operator.ne, self.ids, other.ids), dtype=bool, count=m)
        diff = np.flatnonzero(differ)
        return (np.concatenate([diff, np.arange(m, self.n_circles)]),
                np.concatenate([diff, np.arange(m, other.n_circles)]))

    def _edit_buckets(self, new: World, old_dirty: np.ndarray, new_dirty: np.ndarray) -> None:
        """Share this world's trees with ``new``: tree points of changed rows go stale (-1), a row that only
        moved (the same id and circle in another row) keeps its point, and the rest of ``new_dirty`` is loose."""
        if new.n_circles == 0:  # nothing to search: ``new`` has no trees
            return
        placed = self._placed
        buckets = self.buckets
        stale = self.__dict__.get("_stale", 0)
        m = min(self.n_circles, new.n_circles)
        new_placed = np.empty((new.n_circles, 2), dtype=np.int64)
        new_placed[:m] = placed[:m]
        new_placed[new_dirty] = -1
        rows = [b.rows for b in buckets]  # copied where a row changes (the buckets of ``self`` stay as they are)
        copied = [False] * len(buckets)
        new_index = new.__dict__.get("index")
        for r in old_dirty.tolist():
            k, pos = placed[r].tolist()
            if k < 0:
                continue
            if not copied[k]:
                rows[k], copied[k] = rows[k].copy(), True
            nr = new_index.get(self.ids[r]) if new_index is not None else None
            if nr is not None and new.circles[nr].tolist() == self.circles[r].tolist():  # only its row changed
                rows[k][pos] = nr
                new_placed[nr] = k, pos
            else:
                rows[k][pos] = -1
                stale += 1
        dirty = set(new_dirty.tolist())
        loose = {r for r in self.loose.tolist() if r < new.n_circles and r not in dirty}
        loose.update(r for r in dirty if new_placed[r, 0] < 0)
        limit = _loose_limit(new.n_circles)
        if len(loose) > limit or stale > limit:  # too much brute force: ``new`` builds its own trees on demand
            return
        theirs = new.__dict__
        theirs["buckets"] = tuple(RadiusBucket(rk, b.tree, b.r_max) if c else b
                                  for rk, b, c in zip(rows, buckets, copied, strict=True))
        theirs["loose"] = np.array(sorted(loose), dtype=np.int64)
        theirs["_placed"] = new_placed
        theirs["_stale"] = stale

    def _edit_overlaps(self, new: World, old_dirty: np.ndarray,
                       new_dirty: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The overlap pairs of ``new``: this world's pairs between unchanged rows, and the pairs of the changed
        rows searched anew."""
        i, j, d = self._overlaps
        grid = new.centre_grid if len(new_dirty) else None
        if grid is not None:  # in one compiled pass: the same pairs, by the same tests
            return kernels.mesh().edit_overlaps(i, j, d, self.n_circles, old_dirty, new_dirty, new.circles,
                                                1e-12 * new.extent, *grid.args)
        gone = np.zeros(self.n_circles, dtype=bool)
        gone[old_dirty] = True
        keep = ~(gone[i] | gone[j])
        i, j, d = i[keep], j[keep], d[keep]
        if len(new_dirty) == 0 or new.n_circles < 2:
            return i, j, d
        c = new.circles
        # A little wider than touching, then the test of ``_overlaps`` itself: the same pairs to the last bit.
        p, q = new.near_circles(c[new_dirty, :2], c[new_dirty, 2] * (1 + 1e-9) + 1e-12 * new.extent)
        a, b = new_dirty[p], q
        fresh = a != b
        dirty = np.zeros(new.n_circles, dtype=bool)
        dirty[new_dirty] = True
        fresh &= ~dirty[b] | (a < b)  # a pair of two changed circles is found twice: once
        a, b = a[fresh], b[fresh]
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        dd = np.hypot(*(c[lo, :2] - c[hi, :2]).T)
        touch = dd <= c[lo, 2] + c[hi, 2]
        return np.concatenate([i, lo[touch]]), np.concatenate([j, hi[touch]]), np.concatenate([d, dd[touch]])

    def _edit_labels(self, new: World, old_dirty: np.ndarray, new_dirty: np.ndarray) -> np.ndarray:
        """Compound labels of ``new`` from this world's: a component that lost a circle is split into its
        circles and joined again over its pairs, together with the pairs of the changed circles; components
        are numbered by their smallest row, as ``labels`` numbers them."""
        old = self.labels
        n = new.n_circles
        if n == 0:
            return np.zeros(0, dtype=np.int64)
        m = min(self.n_circles, n)
        label = np.empty(n, dtype=np.int64)
        label[:m] = old[:m]
        broken = np.unique(old[old_dirty]) if len(old_dirty) else np.zeros(0, dtype=np.int64)
        loose = np.zeros(n, dtype=bool)
        loose[new_dirty] = True
        if len(broken):
            loose[:m] |= np.isin(old[:m], broken)
        rows = np.flatnonzero(loose)
        label[rows] = len(old) + 1 + rows  # a label of its own, beyond every old one
        i, j, _ = new._overlaps
        at = loose[i] | loose[j]
        u, v = label[i[at]], label[j[at]]
        if len(u):
            values, inv = np.unique(np.concatenate([u, v]), return_inverse=True)
            a, b = inv[: len(u)], inv[len(u):]
            comp = _min_labels(len(values), a, b)  # on the few labels involved
            remap = values[comp]
            pos = np.searchsorted(values, label)
            hit = (pos < len(values)) & (values[np.minimum(pos, len(values) - 1)] == label)
            label[hit] = remap[pos[hit]]
        # Number the components by their smallest row.
        _, inverse = np.unique(label, return_inverse=True)
        first = np.full(inverse.max() + 1, n, dtype=np.int64)
        np.minimum.at(first, inverse, np.arange(n))
        _, dense = np.unique(first[inverse], return_inverse=True)
        return dense.astype(np.int64)

    def _edit_redundant(self, new: World, old_dirty: np.ndarray, new_dirty: np.ndarray) -> np.ndarray:
        """Redundancy of ``new`` from this world's: recomputed for the changed rows and every row that shared
        a pair with one, before or after."""
        n, m = new.n_circles, min(self.n_circles, new.n_circles)
        out = np.zeros(n, dtype=bool)
        out[:m] = self.redundant[:m]
        oi, oj, _ = self._overlaps
        gone = np.zeros(self.n_circles, dtype=bool)
        gone[old_dirty] = True
        was = np.concatenate([oj[gone[oi]], oi[gone[oj]]])
        i, j, d = new._overlaps
        redo = np.zeros(n, dtype=bool)
        redo[new_dirty] = True
        redo[was[was < n]] = True
        redo |= np.bincount(np.concatenate([i[redo[j]], j[redo[i]]]), minlength=n)[:n] > 0
        out[redo] = False
        at = redo[i] | redo[j]
        i, j, d = i[at], j[at], d[at]
        ri, rj = new.circles[i, 2], new.circles[j, 2]
        inside_i = i[(d + ri <= rj) & ~((d == 0) & (ri == rj))]
        inside_j = j[d + rj <= ri]
        out[inside_i[redo[inside_i]]] = True
        out[inside_j[redo[inside_j]]] = True
        return out
