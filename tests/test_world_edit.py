"""An edited world (``World.edited``: shared trees, patched indexes) answers as a world built from scratch, and
its spatial queries as brute force."""

from __future__ import annotations

import numpy as np
import pytest

from planner_core.world import obstacles
from planner_core.world.geometry import point_segment_distance
from planner_core.world.obstacles import World


class _Table:
    """Circles by id as the living world keeps them: a removal moves the last row into the gap."""

    def __init__(self, circles: np.ndarray) -> None:
        self.ids = [f"c{i}" for i in range(len(circles))]
        self.rows = circles.copy()
        self.next = len(circles)
        self.touched: set[int] = set()  # rows written since the last snapshot

    def step(self, rng: np.random.Generator, scale: float) -> None:
        kind = rng.choice(["add", "move", "remove", "swap"]) if len(self.ids) > 2 else "add"
        if kind == "add":
            r = rng.uniform(0.2, 3.0) * scale
            if rng.random() < 0.3 and len(self.ids):  # on top of another one: overlapping, inside, a duplicate
                x, y, r0 = self.rows[rng.integers(len(self.ids))]
                r = r0 if rng.random() < 0.3 else r
                x, y = (x, y) if rng.random() < 0.5 else (x + rng.normal(0, r0), y + rng.normal(0, r0))
            else:
                x, y = rng.uniform(0, 100 * scale, 2)
            self.touched.add(len(self.ids))
            self.ids.append(f"n{self.next}")
            self.next += 1
            self.rows = np.vstack([self.rows, [[x, y, r]]])
        elif kind == "move":
            i = rng.integers(len(self.ids))
            self.touched.add(int(i))
            self.rows[i, :2] += rng.normal(0, 2 * scale, 2)
            if rng.random() < 0.3:
                self.rows[i, 2] *= rng.uniform(0.5, 4.0)  # sometimes into another radius bucket
        elif kind == "remove":
            i, last = rng.integers(len(self.ids)), len(self.ids) - 1
            self.touched |= {int(i), last}
            self.ids[i], self.rows[i] = self.ids[last], self.rows[last]
            self.ids.pop()
            self.rows = self.rows[:last]
        else:  # two rows trade places: the same circles, other rows
            i, j = rng.choice(len(self.ids), 2, replace=False)
            self.touched |= {int(i), int(j)}
            self.ids[i], self.ids[j] = self.ids[j], self.ids[i]
            self.rows[[i, j]] = self.rows[[j, i]]


def _brute_clearance(circles: np.ndarray, p: np.ndarray) -> np.ndarray:
    if len(circles) == 0:
        return np.full(len(p), np.inf)
    return (np.hypot(p[:, None, 0] - circles[None, :, 0], p[:, None, 1] - circles[None, :, 1])
            - circles[None, :, 2]).min(axis=1)


def _brute_segments(circles: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.full(len(a), np.inf)
    for x, y, r in circles:
        out = np.minimum(out, point_segment_distance(np.tile([x, y], (len(a), 1)), a, b) - r)
    return out


def _pairs(world: World) -> set[tuple[int, int]]:
    i, j, _ = world._overlaps
    return set(zip(i.tolist(), j.tolist(), strict=True))


def _assert_same_grid(got, want, n: int) -> None:
    """The same cells, the same candidates in the same order (the dummy, row ``n``, pads; widths may differ)."""
    assert got.shape == want.shape and got.cell == want.cell
    np.testing.assert_array_equal(got.circles, want.circles)
    width = max(got.table.shape[1], want.table.shape[1])

    def padded(t: np.ndarray) -> np.ndarray:
        return np.concatenate([t, np.full((len(t), width - t.shape[1]), n)], axis=1)

    np.testing.assert_array_equal(padded(got.table), padded(want.table))


def _use_everything(world: World) -> None:
    """Ask for every derived index, so that the next edit has something to patch."""
    _ = world.index, world.labels, world.redundant, world.buckets


@pytest.mark.parametrize("scale", [0.01, 1.0, 1e5])
@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("hint", [False, True], ids=["compared", "rows-given"])
def test_edited_worlds_answer_as_rebuilt_ones_and_as_brute_force(scale, seed, hint, monkeypatch, compiled):
    """Edits as the living world makes them (adds, moves, swap-removes, rows trading places), with the changed
    rows found by comparison or given by the table; with the kernels on and off (the rebuilt world, built
    from scratch by the trees, is the oracle either way)."""
    rng = np.random.default_rng(seed)
    n = 60
    circles = np.column_stack((rng.uniform(0, 100, (n, 2)), rng.uniform(0.5, 4.0, n))) * scale
    circles[:5, 2] *= 20  # a few large circles: a second radius bucket
    table = _Table(circles)
    world = World(table.rows.copy(), (0, 0, 100 * scale, 100 * scale), 0.5 * scale, tuple(table.ids))
    _use_everything(world)
    shared_trees = 0
    patched: list[bool] = []
    real_edit = obstacles.edit_grid

    def counting(*args):  # noqa: ANN202
        got = real_edit(*args)
        patched.append(got is not None)
        return got

    monkeypatch.setattr(obstacles, "edit_grid", counting)
    for step in range(120):
        for _ in range(1 if step % 17 else 40):  # now and then a big batch: the trees are rebuilt
            table.step(rng, scale)
        edited = world.edited(table.rows.copy(), tuple(table.ids), sorted(table.touched) if hint else None)
        table.touched = set()
        fresh = World(table.rows.copy(), world.bounds, world.robot_radius, tuple(table.ids))
        shared_trees += "buckets" in edited.__dict__
        assert edited.index == fresh.index
        assert _pairs(edited) == _pairs(fresh)
        np.testing.assert_array_equal(edited.labels, fresh.labels)
        np.testing.assert_array_equal(edited.redundant, fresh.redundant)
        # Spatial queries against brute force (their own tolerance: rounding of the scene's scale).
        pts = rng.uniform(-5, 105, (40, 2)) * scale
        tol = 1e-9 * scale * 100
        np.testing.assert_allclose(edited.clearance(pts), _brute_clearance(edited.circles, pts), rtol=0, atol=tol)
        a, b = pts[:20], pts[20:] * 0.2 + pts[:20] * 0.8
        np.testing.assert_allclose(edited.segment_clearance(a, b), _brute_segments(edited.circles, a, b),
                                   rtol=0, atol=tol)
        reach = rng.uniform(0, 5, len(pts)) * scale
        p, c = edited.near_circles(pts, reach)
        gap = (np.hypot(pts[:, None, 0] - edited.circles[None, :, 0], pts[:, None, 1] - edited.circles[None, :, 1])
               - edited.circles[None, :, 2])
        want = set(zip(*np.nonzero(gap <= reach[:, None]), strict=True))
        assert set(zip(p.tolist(), c.tolist(), strict=True)) == {(int(x), int(y)) for x, y in want}
        if step % 3 == 0:  # the candidate grids, patched from an ancestor's (not every world asks for one)
            for margin in (4 * edited.robot_radius, 9 * edited.robot_radius):
                _assert_same_grid(edited.neighbor_grid(margin), fresh.neighbor_grid(margin), edited.n_circles)
        world = edited
        _use_everything(world)
    assert shared_trees > 60  # the point of it: most edits share the trees of the world before
    assert sum(patched) > 10  # moves keep the grid's cell size: those grids were patched, not built


def test_changed_rows_without_an_edit_are_found_by_comparison():
    a = World(np.array([[1.0, 1.0, 1.0], [5.0, 5.0, 1.0], [9.0, 9.0, 1.0]]), (0, 0, 10, 10), 0.1, ("a", "b", "c"))
    b = World(np.array([[1.0, 1.0, 1.0], [9.0, 9.0, 1.0]]), (0, 0, 10, 10), 0.1, ("a", "c"))
    old, new = a.changed_rows(b)
    assert old.tolist() == [1, 2] and new.tolist() == [1]
    old, new = a.changed_rows(a.edited(a.circles, a.ids))
    assert old.tolist() == [] and new.tolist() == []


def test_an_edit_down_to_no_circles_and_back():
    """The living world may lose every circle and get new ones: each step answers as a world built anew."""
    world = World(np.array([[10.0, 5.0, 1.5], [4.0, 2.0, 0.6], [15.0, 8.0, 0.6]]), (0, 0, 20, 10), 0.3, ("a", "b", "c"))
    _use_everything(world)
    pts = np.array([[1.0, 1.0], [10.0, 9.0], [5.0, 5.0]])
    for circles, ids in ((np.zeros((0, 3)), ()), (np.array([[10.0, 5.0, 1.0]]), ("x",)),
                         (np.array([[10.0, 5.0, 1.0], [10.5, 5.0, 1.0]]), ("x", "y"))):
        edited = world.edited(circles, ids, list(range(max(world.n_circles, len(ids)))))
        fresh = World(circles, world.bounds, world.robot_radius, ids)
        np.testing.assert_array_equal(edited.clearance(pts), fresh.clearance(pts))
        np.testing.assert_array_equal(edited.segment_clearance(pts, pts[::-1]), fresh.segment_clearance(pts, pts[::-1]))
        np.testing.assert_array_equal(edited.labels, fresh.labels)
        np.testing.assert_array_equal(edited.redundant, fresh.redundant)
        assert edited.index == fresh.index
        world = edited
        _use_everything(world)


def test_an_edited_id_index_is_a_dict_of_the_ids_and_refuses_a_duplicate():
    """``IdIndex`` (an ancestor's dict and the ids changed since) answers as a dict built from the ids, through
    a chain of edits long enough to be flattened, and an edit that puts one id in two rows is refused."""
    rng = np.random.default_rng(3)
    n = 40
    circles = np.column_stack((rng.uniform(0, 100, (n, 2)), rng.uniform(0.5, 2.0, n)))
    table = _Table(circles)
    world = World(table.rows.copy(), (0, 0, 100, 100), 0.5, tuple(table.ids))
    _use_everything(world)
    kinds = set()
    for _ in range(80):
        table.step(rng, 1.0)
        world = world.edited(table.rows.copy(), tuple(table.ids), sorted(table.touched))
        table.touched = set()
        index = world.index
        kinds.add(type(index).__name__)
        want = {cid: i for i, cid in enumerate(world.ids)}
        assert dict(index) == want and len(index) == len(want) and index == want
        gone = "never-an-id"
        assert gone not in index and index.get(gone) is None and index.get(gone, -7) == -7
        with pytest.raises(KeyError):
            _ = index[gone]
        assert all(index[cid] == i and cid in index for cid, i in want.items())
    assert kinds == {"IdIndex", "dict"}  # overlays, and now and then flattened
    ids = list(world.ids)
    ids[0] = ids[1]  # one id in two rows
    with pytest.raises(ValueError, match="unique"):
        world.edited(world.circles.copy(), tuple(ids), [0])
