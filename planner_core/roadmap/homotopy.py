"""Homotopy classes: which side of each compound obstacle a path passes, and K routes of distinct classes.

A path's class is told by its winding angle around one reference point inside each compound obstacle (the
centre of its largest circle). Two paths with the same ends differ in winding angle by whole turns, so the
class is the vector of integers ``m_k = round((w_k - d_k) / 2 pi)``, with ``d_k`` the angle the straight
start-goal segment sweeps. Only non-zero entries are kept, named by the reference circle's id, which keeps
the signature short with hundreds of obstacles and stable when unrelated circles change. A valid path never
comes near a reference point (it stays a robot radius off the circle), so the sums are well conditioned;
unlike the complex H-signature nothing underflows.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from planner_core import kernels
from planner_core.roadmap import compiled
from planner_core.roadmap.voronoi import Route, RouteSearch, VoronoiGraph
from planner_core.world.obstacles import World

HomotopyClass = tuple[tuple[str, int], ...]
"""Sorted (reference circle id, winding number) pairs with a non-zero winding number."""

STRAIGHT: HomotopyClass = ()


@dataclass(frozen=True)
class References:
    """One reference point per compound obstacle, named by the id of the circle it is the centre of."""

    points: np.ndarray
    ids: tuple[str, ...]

    @cached_property
    def index(self) -> dict[str, int]:
        """Reference circle id -> its position."""
        return {ref: i for i, ref in enumerate(self.ids)}

    @cached_property
    def by_y(self) -> tuple[np.ndarray, np.ndarray]:
        """The points' y sorted and their order (the banded winding count)."""
        order = np.argsort(self.points[:, 1], kind="stable").astype(np.int64)
        return np.ascontiguousarray(self.points[order, 1]), order

    @classmethod
    def of(cls, world: World) -> References:
        """The world's reference points (cached per world snapshot: every query of a warm world asks)."""
        got = _REFERENCES.get(world)
        if got is None:
            got = _REFERENCES[world] = cls._of(world)
        return got

    @classmethod
    def _of(cls, world: World) -> References:
        if world.n_circles == 0:
            return cls(np.zeros((0, 2)), ())
        order = np.lexsort((np.arange(world.n_circles), -world.circles[:, 2], world.labels))
        first = order[np.r_[True, np.diff(world.labels[order]) != 0]]
        return cls(world.circles[first, :2].copy(), tuple(world.ids[i] for i in first))


_REFERENCES: weakref.WeakKeyDictionary[World, References] = weakref.WeakKeyDictionary()


def winding_numbers(path: np.ndarray, refs: References) -> np.ndarray:
    """Whole turns of ``path`` around each reference point, relative to the straight start-goal segment.

    That is the winding number of the closed loop path-then-segment-back, counted exactly by signed
    crossings of a ray from each point (integers, no angle sums to round).
    """
    path = np.asarray(path, dtype=float)
    if len(refs.ids) == 0 or len(path) < 2:
        return np.zeros(len(refs.ids), dtype=np.int64)
    loop = np.concatenate([path, path[:1]])
    jit = compiled.routes()
    if jit is not None:  # a dense path around many references: each segment against its y band only
        ys, order = refs.by_y
        out = np.empty(len(refs.ids), dtype=np.int64)
        jit.loop_winding_banded(loop, kernels.arg(refs.points), ys, order, out)
        return out
    return _loop_winding(loop, refs.points)


def same_class(a: np.ndarray, b: np.ndarray, points: np.ndarray) -> bool:
    """Whether two paths with the same ends pass every point in ``points`` on the same side: the loop
    ``a`` then ``b`` backwards winds around none of them.

    Given every circle centre, this needs no choice of reference points, so it also compares a path that a
    new obstacle now blocks (and that may run through it) with the path that replaces it.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if len(points) == 0:
        return True
    loop = np.concatenate([a, b[::-1], a[:1]])
    return not _loop_winding(loop, np.asarray(points, dtype=float)).any()


def _loop_winding(loop: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Winding number of the closed polyline ``loop`` (last point == first) around each of ``points``."""
    jit = kernels.active()
    if jit is not None:
        out = np.empty(len(points), dtype=np.int64)
        jit.loop_winding_kernel(kernels.arg(loop), kernels.arg(points), out)
        return out
    return _loop_winding_numpy(loop, points)


def _loop_winding_numpy(loop: np.ndarray, points: np.ndarray) -> np.ndarray:
    """The numpy reference of ``_loop_winding`` (the compiled kernel is tested against it)."""
    m = np.zeros(len(points), dtype=np.int64)
    lo, hi = loop.min(axis=0), loop.max(axis=0)
    inside = np.flatnonzero(((points >= lo) & (points <= hi)).all(axis=1))
    if len(inside) == 0:
        return m
    p = points[inside]
    a, b = loop[:-1], loop[1:]
    ay, by = a[:, 1, None], b[:, 1, None]
    py = p[None, :, 1]
    cross = (b[:, 0, None] - a[:, 0, None]) * (py - ay) - (p[None, :, 0] - a[:, 0, None]) * (by - ay)
    up = (ay <= py) & (by > py) & (cross > 0)
    down = (ay > py) & (by <= py) & (cross < 0)
    m[inside] = up.sum(axis=0) - down.sum(axis=0)
    return m


def homotopy_class(path: np.ndarray, refs: References) -> HomotopyClass:
    """The class signature of ``path``: its non-zero winding numbers by reference circle id."""
    return _class_of(winding_numbers(path, refs), refs)


def _class_of(m: np.ndarray, refs: References) -> HomotopyClass:
    """The class signature of the winding numbers ``m`` over all reference points."""
    nz = np.flatnonzero(m)
    return tuple(sorted((refs.ids[i], int(m[i])) for i in nz))


@dataclass(frozen=True)
class ClassRoute:
    """A route on the Voronoi graph and its homotopy class."""

    route: Route
    homotopy: HomotopyClass


class _LazyClassRoute(ClassRoute):
    """A ``ClassRoute`` whose class is counted when first asked: the one route of a single-class search, whose
    class nothing needs to tell apart (the planner classes the path it makes of it, not the route)."""

    def __init__(self, route: Route, refs: References) -> None:
        object.__setattr__(self, "route", route)
        object.__setattr__(self, "_refs", refs)

    @cached_property
    def homotopy(self) -> HomotopyClass:  # type: ignore[override] - the field, computed on demand
        return homotopy_class(self.route.points, self._refs)


def distinct_routes(graph: VoronoiGraph, start: np.ndarray, goal: np.ndarray, k: int, *,
                    max_stretch: float = 3.0, max_tries: int = 400,
                    ends_clearance: np.ndarray | None = None) -> list[ClassRoute]:
    """Up to ``k`` short routes of pairwise different homotopy classes, shortest first.

    Shortest-path trees from the start and from the goal give, for every graph edge (u, v), the shortest
    route through it: start ~ u, (u, v), v ~ goal. These are ranked by length, made simple, and kept when
    their class is new: two Dijkstra runs and a sort, instead of enumerating the many near-identical routes
    of one class that k-shortest-paths would list first. Routes longer than ``max_stretch`` times the
    shortest are not considered. ``ends_clearance``: the clearance of start and goal as
    ``compiled.point_clearance`` measures it, where the caller has it (the planner's endpoint check).
    """
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    refs = References.of(graph.world)
    out: list[ClassRoute] = []
    seen: set[HomotopyClass] = set()
    rr = graph.world.robot_radius
    if compiled.segment_free(graph.world, start, goal, rr):  # (the straight line: a pass that stops when blocked)
        ends = np.stack([start, goal])
        straight = Route(ends, compiled.point_clearance(graph.world, ends) if ends_clearance is None
                         else np.array(ends_clearance, dtype=float))
        out.append(ClassRoute(straight, STRAIGHT))
        seen.add(STRAIGHT)
    if len(out) >= k:
        return out[:k]
    jit = compiled.routes()
    # Compiled, the search first covers only the routes up to FIRST_STRETCH (only the shortest route when that is
    # all that is wanted), and widens to max_stretch when the classes wanted are not all among those.
    only_best = jit is not None and k - len(out) == 1
    first = max_stretch if jit is None else (1.0 if only_best else min(FIRST_STRETCH, max_stretch))
    search = graph.shortest_paths(start, goal, stretch=first, best_only=only_best)
    if search is not None and search.settled is None and first != max_stretch:
        search = graph.shortest_paths(start, goal, stretch=max_stretch)  # bridged: scipy's search, all of it
    if search is None or not np.isfinite(search.length):
        return out[:k]
    _known_ends(search, ends_clearance)
    best_nodes = _best_nodes(search)
    best = search.route_of(best_nodes)
    if not out and k == 1:  # the one route wanted, of any class: counted only if asked (the same class)
        return [_LazyClassRoute(best, refs)]
    best_class = homotopy_class(best.points, refs)
    if best_class not in seen and len(out) < k:
        out.append(ClassRoute(best, best_class))
        seen.add(best_class)
    if len(out) >= k:
        return out[:k]
    if search.settled is not None:
        for stretch in sorted({min(FIRST_STRETCH, max_stretch), max_stretch}):
            if not search.goal_tree or (search.stretch is not None and search.stretch < stretch):
                search = graph.widen(search, stretch)
                _known_ends(search, ends_clearance)
            if search.settled is None:
                break  # the compiled heap was full: scipy's search, all of it, below
            found, complete = _compiled_routes(jit, search, best_nodes, refs, out, k, max_stretch, max_tries)
            if complete or stretch >= max_stretch:
                out.extend(found)
                return out[:k]
        search = graph.shortest_paths(start, goal, stretch=max_stretch)
        _known_ends(search, ends_clearance)
    # Candidates are told apart by the loop they make with the shortest route: it is small for the many
    # near-copies, so their winding numbers are cheap; the full signature is computed for new classes only.
    seen_loops: set[HomotopyClass] = {()}
    through = _RouteNodes(search)
    loop_class = _LoopClass(search, best_nodes, refs)
    for edge in _ranked_edges(graph, search, max_stretch, max_tries):
        if len(out) >= k:
            break
        nodes = through(edge)
        loop = loop_class(nodes)
        if loop in seen_loops:
            continue
        seen_loops.add(loop)
        route = search.route_of(nodes)
        cls = homotopy_class(route.points, refs)
        if cls not in seen:
            seen.add(cls)
            out.append(ClassRoute(route, cls))
    return out[:k]


def _known_ends(search: RouteSearch | None, ends_clearance: np.ndarray | None) -> None:
    """Give ``search`` the clearance of its ends where the caller measured it and no lead lies between (its
    routes' first and last points are start and goal): ``route_of`` need not measure it again."""
    if search is not None and ends_clearance is not None and search._ends is None and len(search.start_lead) == 0 \
            and len(search.goal_lead) == 0:
        search._ends = np.array(ends_clearance, dtype=float)


FIRST_STRETCH = 1.05
"""The compiled route search first looks for the classes among routes up to this stretch of the shortest (on the
given forests the three classes' routes are within 1.012 of it), and only when they are not all there out to
``max_stretch``: its trees then cover an ellipse around start and goal instead of most of a forest."""


def _compiled_routes(jit, search: RouteSearch, best: list[int], refs: References,  # noqa: ANN001 - kernels_routes
                     found: list[ClassRoute], k: int, max_stretch: float,
                     max_tries: int) -> tuple[list[ClassRoute], bool]:
    """The loop of ``distinct_routes`` over the ranked edges in two compiled calls (``kernels_routes.rank_edges``
    over the searched vertices' edges, ``select_routes``: the same routes and classes, the kept ones' classes
    counted there on the same polylines as ``homotopy_class`` counts them); Python builds only the routes it keeps.
    Over a search exact up to ``search.stretch`` (below ``max_stretch``), the ranking is the full ranking's start,
    so the routes are final when all ``k`` were found or ``max_tries`` edges were ranked (``complete``)."""
    f = kernels.arg
    idx, w = search.graph.adjacency()
    dist_s, dist_g = f(search.dist_s), f(search.dist_g)
    cut = max_stretch if search.stretch is None else min(search.stretch, max_stretch)
    eu, ev = jit.rank_edges(idx, w, f(search.settled, np.int64), dist_g, dist_s, dist_g, float(search.length),
                            float(cut), int(max_tries))
    if len(eu) == 0:
        return [], False
    r = len(refs.ids)
    seen = np.zeros((len(found), r), dtype=np.int64)
    for i, c in enumerate(found):
        seen[i] = _dense(c.homotopy, refs)
    classes = np.zeros((max(k - len(found), 0), r), dtype=np.int64)  # the kept routes' classes, dense
    kept = jit.select_routes(eu, ev, f(search.pred_s, np.int64), f(search.pred_g, np.int64), int(search.n),
                             f(np.asarray(best, dtype=np.int64), np.int64), f(search.graph.vertices), f(search.start),
                             f(search.start_lead), f(search.goal_lead), f(search.goal), f(refs.points), *refs.by_y,
                             seen, k - len(found), classes)
    out = []
    through = _RouteNodes(search)
    for i, e in enumerate(kept.tolist()):
        if e < 0:  # a vertex the trees did not reach: the search's own error
            search.nodes_through((int(eu[-1 - e]), int(ev[-1 - e])))
            raise ValueError("vertex not reached by the search")
        route = search.route_of(through((int(eu[e]), int(ev[e]))))
        out.append(ClassRoute(route, _class_of(classes[i], refs)))  # the kernel's count of this polyline's class
    return out, len(found) + len(out) >= k or len(eu) >= max_tries


def _best_nodes(search: RouteSearch) -> list[int]:
    """``search.nodes_through(None)``: the shortest route's vertices, walked up the start's tree (compiled)."""
    jit = compiled.routes() if search.settled is not None else None
    if jit is None:
        return search.nodes_through(None)
    out = np.empty(search.n, dtype=np.int64)
    size = jit.walk_up(search.pred_s, int(search.goal_entry), int(search.n), out)
    return out[:size].tolist() if size >= 0 else search.nodes_through(None)


def _dense(cls: HomotopyClass, refs: References) -> np.ndarray:
    """A class signature as winding numbers over all reference points."""
    out = np.zeros(len(refs.ids), dtype=np.int64)
    if cls:
        where = refs.index
        for ref, m in cls:
            out[where[ref]] = m
    return out


class _RouteNodes:
    """``search.nodes_through(edge)`` for many edges: the compiled walk (``kernels_jit.route_nodes``) on arrays
    laid out once, instead of two Python tree walks and a loop removal per edge."""

    def __init__(self, search: RouteSearch) -> None:
        self.search = search
        self.jit = kernels.active()
        if self.jit is not None:
            self.pred_s = kernels.arg(search.pred_s, np.int64)
            self.pred_g = kernels.arg(search.pred_g, np.int64)
            self.pos = np.full(len(self.pred_s), -1, dtype=np.int64)
            self.buf = np.empty(len(self.pred_s), dtype=np.int64)

    def __call__(self, edge: tuple[int, int]) -> list[int]:
        if self.jit is None:
            return self.search.nodes_through(edge)
        size = self.jit.route_nodes(self.pred_s, self.pred_g, int(self.search.n), int(edge[0]), int(edge[1]),
                                   self.pos, self.buf)
        if size < 0:
            return self.search.nodes_through(edge)  # raises the search's own error for an unreached vertex
        return self.buf[:size].tolist()


class _LoopClass:
    """``_loop_class(search, nodes, best, refs)`` for many routes against one ``best``: one compiled call each
    (``kernels_roadmap.loop_turns``) with the arrays laid out once; the Python reference with kernels off."""

    def __init__(self, search: RouteSearch, best: list[int], refs: References) -> None:
        self.search, self.best, self.refs = search, best, refs
        self.jit = compiled.active()
        if self.jit is not None:
            f = kernels.arg
            self.best_arr = f(np.asarray(best, dtype=np.int64), np.int64)
            self.verts = f(search.graph.vertices)
            self.refs_pts = f(refs.points)
            self.out = np.empty(len(refs.ids), dtype=np.int64)
            self.ends = (*(float(v) for v in search.start), *(float(v) for v in search.goal))

    def __call__(self, nodes: list[int]) -> HomotopyClass:
        if self.jit is None or len(self.refs.ids) == 0:
            return _loop_class(self.search, nodes, self.best, self.refs)
        arr = kernels.arg(np.asarray(nodes, dtype=np.int64), np.int64)
        buf = np.empty((len(arr) + len(self.best_arr) + 5, 2))
        if not self.jit.loop_turns(arr, self.best_arr, self.verts, *self.ends, self.refs_pts, buf, self.out):
            return ()
        nz = np.flatnonzero(self.out)
        return tuple(sorted(zip((self.refs.ids[i] for i in nz), self.out[nz].tolist(), strict=True)))


def _loop_class(search: RouteSearch, nodes: list[int], best: list[int], refs: References) -> HomotopyClass:
    """Winding numbers of the closed loop ``nodes`` then ``best`` backwards, past their common ends."""
    if nodes == best:
        return ()
    start, goal = -1, -2
    a_full, b_full = [start, *nodes, goal], [start, *best, goal]
    shortest = min(len(a_full), len(b_full))
    i = 0
    while i < shortest - 1 and a_full[i] == b_full[i]:
        i += 1
    j = 0
    while j < shortest - i - 1 and a_full[-1 - j] == b_full[-1 - j]:
        j += 1
    a = a_full[i - 1: len(a_full) - j + 1]
    b = b_full[i - 1: len(b_full) - j + 1]
    verts = search.graph.vertices

    def coords(seq: list[int]) -> np.ndarray:
        idx = np.array(seq, dtype=np.int64)
        pts = verts[np.maximum(idx, 0)]
        pts[idx == start] = search.start
        pts[idx == goal] = search.goal
        return pts

    ids, turns = _closed_winding(np.concatenate([coords(a), coords(b[::-1])]), refs)
    return tuple(sorted(zip(ids, turns, strict=True)))


def _closed_winding(loop: np.ndarray, refs: References) -> tuple[list[str], list[int]]:
    """Non-zero winding numbers of the closed polyline ``loop`` (last point joined to the first)."""
    if len(refs.ids) == 0 or len(loop) < 3:
        return [], []
    turns = _loop_winding(np.concatenate([loop, loop[:1]]), refs.points)
    nz = np.flatnonzero(turns)
    return [refs.ids[i] for i in nz], [int(turns[i]) for i in nz]


def _ranked_edges(graph: VoronoiGraph, search: RouteSearch, max_stretch: float,
                  limit: int | None = None) -> list[tuple[int, int]]:
    """Graph edges (u, v) by the length of the shortest route through them, one per distinct length; the
    first ``limit`` of them (sorting only the shortest few times ``limit``: the same list as a full sort)."""
    e, w = graph.edge_lengths()
    if len(e) == 0:
        return []
    reached = np.isfinite(search.dist_s)
    if reached.sum() * 4 < len(reached):  # a bounded search: only edges at a reached vertex can have a cost
        near = np.flatnonzero(reached[e[:, 0]] | reached[e[:, 1]])  # (in their order: the same ranking)
        e, w = e[near], w[near]
    fwd = search.dist_s[e[:, 0]] + w + search.dist_g[e[:, 1]]
    bwd = search.dist_s[e[:, 1]] + w + search.dist_g[e[:, 0]]
    flip = bwd < fwd
    cost = np.where(flip, bwd, fwd)
    u = np.where(flip, e[:, 1], e[:, 0])
    v = np.where(flip, e[:, 0], e[:, 1])
    ok = np.isfinite(cost) & (cost <= max_stretch * search.length) & (cost > search.length * (1 + 1e-9))
    idx = np.flatnonzero(ok)
    if limit is not None and len(idx) > 4 * limit:
        # The edges up to the (4 limit)-th cost, in stable order, are the full stable sort's first ones.
        part = idx[cost[idx] <= np.partition(cost[idx], 4 * limit)[4 * limit]]
        first = _distinct(part[np.argsort(cost[part], kind="stable")], cost, search.length)
        if len(first) >= limit:
            return list(zip(u[first[:limit]].tolist(), v[first[:limit]].tolist(), strict=True))
    idx = _distinct(idx[np.argsort(cost[idx], kind="stable")], cost, search.length)[:limit]
    return list(zip(u[idx].tolist(), v[idx].tolist(), strict=True))


def _distinct(idx: np.ndarray, cost: np.ndarray, length: float) -> np.ndarray:
    """Edges whose best routes have the same length are almost always one route: keep the first of each."""
    if len(idx) == 0:
        return idx
    return idx[np.r_[True, np.diff(cost[idx]) > 1e-9 * length]]
