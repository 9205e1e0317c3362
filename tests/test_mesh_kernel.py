"""The compiled local re-triangulation (``kernels_mesh``) against its references: its small Delaunay against
Qhull, and a triangulation replaced step by step with the kernel against the numpy reference and against a
Delaunay triangulation of the surviving samples built from scratch."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import Delaunay

from planner_core import kernels
from planner_core.roadmap.triangulation import QHULL_OPTIONS, Triangulation

pytestmark = pytest.mark.usefixtures("kernels_on")  # every test here runs with the compiled kernels on


def _triples(tri: np.ndarray) -> set[tuple[int, ...]]:
    return set(map(tuple, np.sort(tri, axis=1).tolist()))


@pytest.mark.parametrize("scale", [0.01, 1.0, 1e5])
@pytest.mark.parametrize("n", [3, 4, 10, 40, 150])
def test_local_delaunay_equals_qhull(scale, n):
    rng = np.random.default_rng(n)
    for _ in range(5):
        p = (rng.uniform(0, 1, (n, 2)) + [3.0, -7.0]) * scale
        ours = kernels.mesh().local_delaunay(p[:, 0].copy(), p[:, 1].copy())
        assert _triples(ours) == _triples(Delaunay(p, qhull_options=QHULL_OPTIONS).simplices)


def _mesh(rng: np.random.Generator, scale: float) -> tuple[np.ndarray, int]:
    """Random interior points inside a slightly irregular frame (the frame is never removed, as the walls)."""
    t = np.linspace(0, 1, 41)[:-1]
    wob = 1e-4 * ((np.arange(40) * 0.618) % 1.0)
    frame = np.concatenate([np.column_stack((t, -wob)), np.column_stack((1 + wob, t)),
                            np.column_stack((1 - t, 1 + wob)), np.column_stack((-wob, 1 - t))])
    inner = rng.uniform(0.02, 0.98, (300, 2))
    return np.concatenate([frame, inner]) * scale, len(frame)


def _live_triples(m: Triangulation) -> set[tuple[int, ...]]:
    return _triples(m.tri.view[m.alive.view])


def _assert_consistent(m: Triangulation) -> None:
    """Every live triangle's neighbours are live and name it back across the same side."""
    tri, nbr, alive = m.tri.view, m.nbr.view, m.alive.view
    for t in np.flatnonzero(alive):
        for k in range(3):
            o = nbr[t, k]
            if o < 0:
                continue
            assert alive[o]
            back = np.flatnonzero(nbr[o] == t)
            assert len(back) == 1
            assert {tri[t, (k + 1) % 3], tri[t, (k + 2) % 3]} == {tri[o, (back[0] + 1) % 3], tri[o, (back[0] + 2) % 3]}


@pytest.mark.parametrize("scale", [0.01, 1.0, 1e5])
def test_compiled_replacement_equals_the_reference_and_a_fresh_delaunay(scale, monkeypatch):
    rng = np.random.default_rng(11)
    pts, n_frame = _mesh(rng, scale)
    owner = np.zeros(len(pts), dtype=np.int64)
    ordinal = np.arange(len(pts), dtype=np.int64)
    fast, slow = Triangulation(pts, owner, ordinal), Triangulation(pts, owner, ordinal)
    live = list(range(n_frame, len(pts)))
    fell_back = []
    reference = Triangulation._replace_numpy

    def counting(self, *args):  # noqa: ANN001, ANN202
        if self is fast:
            fell_back.append(1)
        return reference(self, *args)

    monkeypatch.setattr(Triangulation, "_replace_numpy", counting)
    for step in range(60):
        # A "circle" moves: the samples near one spot leave, new ones come near another.
        here = fast.pts.view[live[rng.integers(len(live))]]
        near = [v for v in live if np.hypot(*(fast.pts.view[v] - here)) < 0.06 * scale]
        removed = np.array(near[: rng.integers(0, 12)], dtype=np.int64)
        centre = rng.uniform(0.1, 0.9, 2)
        angle = np.sort(rng.uniform(0, 2 * np.pi, rng.integers(0 if len(removed) else 1, 12)))
        radius = 0.04 * (1 + 1e-3 * rng.uniform(0, 1, len(angle)))  # jittered as the samples are: not co-circular
        new = (centre + radius[:, None] * np.column_stack((np.cos(angle), np.sin(angle)))) * scale
        args = (removed, new, np.zeros(len(new), dtype=np.int64), np.arange(len(new), dtype=np.int64) + 1000 * step)
        a = fast.replace(*args)
        kernels.disable()
        try:
            b = slow.replace(*args)
        finally:
            kernels.enable()
        assert (a is None) == (b is None)
        if a is None:
            continue
        live = [v for v in live if v not in set(removed.tolist())] + list(range(fast.pts.n - len(new), fast.pts.n))
        assert _live_triples(fast) == _live_triples(slow)
        keep = np.array(list(range(n_frame)) + live)
        fresh = Delaunay(fast.pts.view[keep], qhull_options=QHULL_OPTIONS).simplices
        assert _live_triples(fast) == _triples(keep[fresh])
        if step % 10 == 0:
            _assert_consistent(fast)
    assert len(fell_back) <= 3  # the kernel decides (nearly) every step itself


@pytest.mark.parametrize("family", ["forest_200", "building", "serpentine"])
def test_compiled_edge_flags_equal_the_reference(load, family):
    """The compiled two-pass edge flags against ``VoronoiGraph._refresh_slots``, and the compiled longest sides
    against ``_update_sides``, on every live triangle of a graph (obstacles of one circle, of touching circles,
    and the workspace's walls), from the same state."""
    import copy

    from planner_core.roadmap.voronoi import VoronoiGraph
    from planner_core.world.obstacles import World

    if family.startswith("forest"):
        world = World.from_scenario(load(family))
    else:
        from service.bench.worlds import generate

        sc = generate(family, 3)
        world = World(np.array(sc["circles"]), sc["bounds"], sc["robot_radius"])
    graph = VoronoiGraph(world)
    rng = np.random.default_rng(5)
    seg = graph._seg_clear.view
    seg[rng.random(seg.shape) < 0.5] = np.nan  # half the exact checks to be redone
    graph._keep.view[:] = rng.random(graph._keep.view.shape) < 0.5  # flags to be overwritten
    other = copy.deepcopy(graph)
    tris = np.flatnonzero(graph._mesh.alive.view)
    graph._refresh_slots(tris)
    other._refresh_slots_jit(kernels.mesh(), tris)
    np.testing.assert_array_equal(other._keep.view, graph._keep.view)
    # The same segment clearances to rounding: the compiled path measures a segment whole against every circle
    # (``VoronoiGraph._segment_clearance``), the reference in pieces through the trees.
    np.testing.assert_array_equal(np.isnan(other._seg_clear.view), np.isnan(graph._seg_clear.view))
    np.testing.assert_allclose(other._seg_clear.view, graph._seg_clear.view, rtol=1e-12,
                               atol=1e-12 * world.robot_radius)
    assert graph._keep.view.any()
    # The longest usable Voronoi edge per vertex (how far a changed circle can reach an edge from it).
    want = graph._side.view.copy()
    other._side.view[:] = -1.0
    kernels.mesh().edge_sides(tris, other._mesh.nbr.view, other._mesh.cc.view, world.bounds.copy(),
                              world.robot_radius, other._side.view)
    np.testing.assert_array_equal(other._side.view[tris], want[tris])
    assert (want[tris] > 0).any()
