"""The living world's compiled update passes (``kernels_mesh``: centre cells, samples, circumcircles, segment
clearance, the refresh near the changed circles) against brute force and their numpy references."""

from __future__ import annotations

import numpy as np
import pytest

from planner_core import kernels
from planner_core.living import LivingWorld
from planner_core.roadmap import sampling, triangulation, voronoi
from planner_core.roadmap.voronoi import VoronoiGraph, build_graph
from planner_core.world.geometry import point_segment_distance
from planner_core.world.obstacles import World
from planner_core.world.spatial import CentreGrid
from schemas import AddCircle, MoveCircle, RemoveCircle


@pytest.fixture
def jit():
    """The compiled kernels on (the process is left as it was found)."""
    was_on = kernels.active() is not None
    assert kernels.warm_up()
    yield kernels.mesh()
    if not was_on:
        kernels.disable()


def _world(scale: float, seed: int, huge: bool = True) -> World:
    """A forest with overlapping, contained and duplicate circles, and (``huge``) one circle far larger than
    the rest, whose reach makes the centre cells give way to a pass over every circle."""
    rng = np.random.default_rng(seed)
    n = 150
    c = np.column_stack((rng.uniform(0, 100, (n, 2)), rng.uniform(0.3, 3.0, n)))
    c[10:20, :2] = c[:10, :2] + rng.normal(0, 1.0, (10, 2))  # overlapping pairs
    c[20:25] = c[:5] * [1, 1, 0.5]  # contained
    c[25:28] = c[:3]  # duplicates
    if huge:
        c[28] = [50, 50, 30]
    return World(c * scale, np.array([0, 0, 100, 100]) * scale, 0.5 * scale)


def _brute_gap(world: World, p: np.ndarray) -> np.ndarray:
    c = world.circles
    return np.hypot(p[:, None, 0] - c[None, :, 0], p[:, None, 1] - c[None, :, 1]) - c[None, :, 2]


@pytest.mark.parametrize("scale", [0.01, 1.0, 1e5])
@pytest.mark.parametrize("huge", [False, True])
def test_centre_cells_answer_as_brute_force(jit, scale, huge):
    """Nearest circles, circles near a point and buried samples by the centre cells, against every circle."""
    world = _world(scale, 1, huge)
    grid = world.centre_grid
    assert isinstance(grid, CentreGrid)
    rng = np.random.default_rng(2)
    p = rng.uniform(-20, 120, (300, 2)) * scale  # inside and outside the bounds
    gap = _brute_gap(world, p)
    out, sure = np.empty(len(p)), np.empty(len(p), dtype=np.bool_)
    jit.ring_clearance(p, *grid.args, 24, out, sure)
    assert sure.mean() > 0.5
    np.testing.assert_array_equal(out[sure], gap.min(axis=1)[sure])  # the same distances: the same bits
    assert np.all(out >= gap.min(axis=1))  # an unsure answer is an upper bound (the caller asks the world)
    reach = rng.uniform(0, 5, len(p)) * scale
    a, b = jit.disk_pairs(p, reach, *grid.args)
    want = set(zip(*np.nonzero(gap <= reach[:, None]), strict=True))
    assert set(zip(a.tolist(), b.tolist(), strict=True)) == {(int(x), int(y)) for x, y in want}
    assert len(want) > 50
    # Samples on the circles: buried by another circle or not (``sampling._buried`` is the reference).
    rows = rng.integers(world.n_circles, size=400)
    ang = rng.uniform(0, 2 * np.pi, len(rows))
    s = world.circles[rows, :2] + world.circles[rows, 2:3] * np.column_stack((np.cos(ang), np.sin(ang)))
    got = np.empty(len(s), dtype=np.bool_)
    jit.buried_samples(s, rows, *grid.args, got)
    np.testing.assert_array_equal(got, sampling._buried(world, s, rows))
    assert got.any() and not got.all()


@pytest.mark.parametrize("scale", [0.01, 1.0, 1e5])
def test_edited_centre_cells_are_the_counting_sort_and_answer_as_brute_force(jit, scale):
    """A snapshot's centre cells patched from its parent's (``CentreGrid.edit``, as the living world's edits make
    them: adds, moves, swap-removes) hold the rows a counting sort of the new centres on the same cells gives,
    in the same order, and answer as every circle does; a centre outside the cells, or many edits, rebuild."""
    rng = np.random.default_rng(4)
    world = _world(scale, 1, False)
    living = LivingWorld(world)
    _ = living.world.centre_grid
    patched = rebuilt = 0
    for step in range(90):
        w = living.world
        kind = ("add", "move", "remove")[step % 3]
        ids = [cid for cid in w.ids if cid.startswith("n")]
        circle = (*rng.uniform(-5 if step % 10 == 0 else 5, 95, 2) * scale, float(rng.uniform(0.5, 3) * scale))
        if kind == "add" or not ids:  # now and then outside the cells (the bounds): a rebuild
            op = AddCircle(op="add", id=f"n{step}", circle=circle)
        elif kind == "move":
            op = MoveCircle(op="move", id=ids[-1], circle=circle)
        else:
            op = RemoveCircle(op="remove", id=ids[0])
        living.apply([op])
        new = living.world
        grid = new.centre_grid  # the update asked for it: patched from the world before, or built
        start, items = jit.centre_cells(new.circles[:, 0].copy(), new.circles[:, 1].copy(), grid.x0, grid.y0,
                                        grid.cell, grid.nx, grid.ny)
        np.testing.assert_array_equal(grid.start, start)
        np.testing.assert_array_equal(grid.items, items)
        np.testing.assert_array_equal(np.column_stack((grid.cx, grid.cy, grid.cr)), new.circles)
        assert grid.r_max == new.circles[:, 2].max()
        patched += grid.edits > 0
        rebuilt += grid.edits == 0
        p = rng.uniform(-20, 120, (60, 2)) * scale
        out, sure = np.empty(len(p)), np.empty(len(p), dtype=np.bool_)
        jit.ring_clearance(p, *grid.args, 24, out, sure)
        np.testing.assert_array_equal(out[sure], _brute_gap(new, p).min(axis=1)[sure])
        reach = rng.uniform(0, 5, len(p)) * scale
        a, b = jit.disk_pairs(p, reach, *grid.args)
        want = set(zip(*np.nonzero(_brute_gap(new, p) <= reach[:, None]), strict=True))
        assert set(zip(a.tolist(), b.tolist(), strict=True)) == {(int(x), int(y)) for x, y in want}
    assert patched > 40 and rebuilt > 0


@pytest.mark.parametrize("scale", [0.01, 1.0, 1e5])
def test_vertex_clearance_and_segments_against_their_references(jit, scale):
    world = _world(scale, 3)
    grid = world.centre_grid
    rng = np.random.default_rng(4)
    p = rng.uniform(-40, 140, (300, 2)) * scale
    p[:3] = [np.nan, np.inf], [np.inf, np.inf], [-np.inf, 0.0]  # circumcentres of flat triangles
    want = VoronoiGraph._vertex_clearance(world, p)
    for rings in (24, 0):  # enough rings for every point; none beyond the point's own cell: many unsure
        out, sure = np.empty(len(p)), np.empty(len(p), dtype=np.bool_)
        jit.vertex_clearance(p, world.bounds.copy(), *grid.args, rings, out, sure)
        assert np.all(out[:3] == -np.inf)
        np.testing.assert_allclose(out[sure], want[sure], rtol=1e-12, atol=1e-12 * scale)
        assert np.all(out[~sure] >= want[~sure] - 1e-12 * scale)  # an upper bound: the caller asks the world
        assert sure.all() if rings else not sure.all()
    a, b = p[3:103], p[3:103] + rng.normal(0, 3, (100, 2)) * scale
    seg = np.empty(len(a))
    jit.segment_clearance(a, b, grid.cx, grid.cy, grid.cr, seg)
    brute = np.min([point_segment_distance(np.tile(c[:2], (len(a), 1)), a, b) - c[2] for c in world.circles], axis=0)
    np.testing.assert_allclose(seg, brute, rtol=1e-12, atol=1e-12 * scale)


@pytest.mark.parametrize("scale", [0.01, 1.0, 1e5])
def test_update_samples_are_the_reference_samples_to_the_bit(jit, scale):
    """The compiled samples of a few circles: ``circle_samples`` then ``on_outer_boundary`` and
    ``inside_workspace`` (the build's numpy path), the same points to the last bit."""
    world = _world(scale, 5)
    graph = VoronoiGraph.__new__(VoronoiGraph)  # only the slots and the spacing are needed
    graph.spacing = sampling.sample_spacing(world)
    graph._slot = {cid: i for i, cid in enumerate(world.ids)}
    rows = np.array([0, 3, 10, 12, 20, 25, 28, 140], dtype=np.int64)
    got = graph._circle_samples(world, rows, local=True)
    kernels.disable()  # the reference: numpy and the trees
    try:
        want = graph._circle_samples(world, rows, local=True)
    finally:
        kernels.enable()
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)
    assert 0 < len(want[0]) < sampling.samples_per_circle(world.circles[rows, 2], graph.spacing).sum()


def test_compiled_circumcircles_are_the_reference_to_the_bit(jit):
    rng = np.random.default_rng(6)
    for scale in (0.01, 1.0, 1e5):
        p = rng.uniform(0, 100, (60, 2)) * scale
        p[:3] = [[0, 0], [1, 1], [2, 2]]  # a flat triangle: no finite circumcircle
        tris = np.array([rng.permutation(60)[:3] for _ in range(200)] + [[2, 0, 1]], dtype=np.int64)
        cc, cr2 = np.empty((len(tris), 2)), np.empty(len(tris))
        jit.circumcircles(p, tris, cc, cr2)
        want_cc, want_cr2 = triangulation.circumcircles(p, tris)
        np.testing.assert_array_equal(cc, want_cc)
        np.testing.assert_array_equal(cr2, want_cr2)
        assert not np.isfinite(cc[-1]).all()


def test_overlapping_rows_compiled_as_the_reference(jit):
    world = _world(1.0, 7)
    rows = np.array([0, 1, 5, 28], dtype=np.int64)
    got = world.overlapping(rows)
    kernels.disable()
    try:
        want = world.overlapping(rows)
    finally:
        kernels.enable()
    np.testing.assert_array_equal(got, want)
    assert len(want)


@pytest.mark.parametrize("fallback", ["rings", "segments"])
def test_refresh_fallbacks_keep_the_graph_equal_to_a_rebuilt_one(jit, load, monkeypatch, fallback):
    """The one-call refresh gives way where it cannot finish: clearances its centre cells cannot decide (the
    step by step path) and segment checks above its pair budget (the world's exact check); the graph still
    equals one built from scratch."""
    if fallback == "rings":
        monkeypatch.setattr(voronoi, "_MAX_RINGS", 0)
    else:
        monkeypatch.setattr(voronoi, "_BRUTE_PAIRS", 0)
    calls = []
    real = voronoi.VoronoiGraph._refresh_near_steps

    def steps(self, *args):  # noqa: ANN001, ANN202
        calls.append(1)
        return real(self, *args)

    monkeypatch.setattr(voronoi.VoronoiGraph, "_refresh_near_steps", steps)
    segments = []
    real_seg = World.segment_clearance

    def seg(self, a, b):  # noqa: ANN001, ANN202
        segments.append(len(a))
        return real_seg(self, a, b)

    monkeypatch.setattr(World, "segment_clearance", seg)
    sc = load("forest_200")
    lw = LivingWorld(World.from_scenario(sc))
    rng = np.random.default_rng(8)
    lo, hi = np.array(sc.bounds[:2]), np.array(sc.bounds[2:])
    for step in range(12):
        kind = ("add", "move", "remove")[step % 3]
        if kind == "add":
            op = AddCircle(op="add", id=f"x{step}", circle=(*rng.uniform(lo, hi), rng.uniform(0.5, 2.0)))
            last = op.id
        elif kind == "move":
            op = MoveCircle(op="move", id=last, circle=(*rng.uniform(lo, hi), rng.uniform(0.5, 2.0)))
        else:
            op = RemoveCircle(op="remove", id=last)
        assert not lw.apply([op]).rebuilt
        fresh = build_graph(lw.world, spacing=lw.graph.spacing)
        want = set(map(tuple, np.round(np.sort(fresh.segments(), axis=1).reshape(-1, 4) * 1e9).astype(np.int64)))
        got = set(map(tuple, np.round(np.sort(lw.graph.segments(), axis=1).reshape(-1, 4) * 1e9).astype(np.int64)))
        assert got == want
    if fallback == "rings":
        assert len(calls) >= 10  # the step by step path ran
    else:
        # the world measured the segments the call left (the first update, which sizes the window index's
        # cells, goes step by step)
        assert len(calls) <= 1 and sum(segments) > 0


def _scaled(sc, scale: float) -> World:
    c = np.asarray(sc.circles, dtype=float) * scale
    return World(c, np.asarray(sc.bounds, dtype=float) * scale, sc.robot_radius * scale, tuple(sc.circle_ids))


@pytest.mark.parametrize("scale", [0.01, 1e5])
def test_compiled_updates_equal_a_rebuild_at_other_scales(jit, load, scale):
    """Adds on top of circles (overlapping, inside), moves and removes with the kernels on, at the scales the
    scenes range over: after every step the graph's edges equal a graph built from scratch."""
    sc = load("forest_200")
    lw = LivingWorld(_scaled(sc, scale))
    rng = np.random.default_rng(9)
    lo, hi = np.array(sc.bounds[:2]) * scale, np.array(sc.bounds[2:]) * scale
    for step in range(15):
        kind = ("add", "move", "remove")[step % 3]
        if kind == "add":
            x, y, r = lw.world.circles[rng.integers(lw.world.n_circles)]
            circle = (x + 0.5 * r, y, r * rng.uniform(0.3, 1.5)) if step % 2 else (*rng.uniform(lo, hi), r)
            op, last = AddCircle(op="add", id=f"x{step}", circle=circle), f"x{step}"
        elif kind == "move":
            op = MoveCircle(op="move", id=last, circle=(*rng.uniform(lo, hi), rng.uniform(0.5, 2.0) * scale))
        else:
            op = RemoveCircle(op="remove", id=last)
        assert not lw.apply([op]).rebuilt
        fresh = build_graph(lw.world, spacing=lw.graph.spacing)
        unit = scale * 1e-9
        want = set(map(tuple, np.round(np.sort(fresh.segments(), axis=1).reshape(-1, 4) / unit).astype(np.int64)))
        got = set(map(tuple, np.round(np.sort(lw.graph.segments(), axis=1).reshape(-1, 4) / unit).astype(np.int64)))
        assert got == want


def test_compiled_cell_index_is_the_stable_argsort(jit):
    """The window index by a counting sort: the order of ``np.argsort(_cell_key(cc), kind="stable")``, with
    points outside the grid in its border cells and circumcentres that are not finite past every cell."""
    rng = np.random.default_rng(10)
    graph = VoronoiGraph.__new__(VoronoiGraph)
    for scale in (0.01, 1.0, 1e5):
        cc = rng.uniform(-20, 120, (5000, 2)) * scale
        cc[::97] = np.nan
        cc[::89, 0] = np.inf
        graph._cell, graph._grid = 3.0 * scale, (np.zeros(2), 34, 34)
        key = graph._cell_key(cc)
        order, keys = jit.cell_index(cc, 0.0, 0.0, 3.0 * scale, 34, 34)
        np.testing.assert_array_equal(order, np.argsort(key, kind="stable"))
        np.testing.assert_array_equal(keys, key[order])


def test_merged_cell_index_keeps_the_live_order(jit):
    """Newer triangles merged into the index (the dead dropped) give the live triangles in the order of the
    index built from scratch."""
    rng = np.random.default_rng(11)
    cc = rng.uniform(-20, 120, (6000, 2))
    cc[::97] = np.nan
    alive = rng.random(len(cc)) < 0.7
    order, keys = jit.cell_index(cc[:4000], 0.0, 0.0, 3.0, 34, 34)
    got_order, got_keys = jit.merge_cell_index(order, keys, cc, alive, 4000, 0.0, 0.0, 3.0, 34, 34)
    full_order, full_keys = jit.cell_index(cc, 0.0, 0.0, 3.0, 34, 34)
    live = alive[full_order]
    np.testing.assert_array_equal(got_order, full_order[live])
    np.testing.assert_array_equal(got_keys, full_keys[live])
