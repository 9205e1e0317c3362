"""Circles of very different radii (one huge far circle among small ones): the clearance queries, searched
radius bucket by radius bucket, equal brute force over every circle; compound obstacles too."""

from __future__ import annotations

import numpy as np
import pytest

from planner_core.world.obstacles import World
from tests.exact import min_segment_circle_clearance


def _worlds(scale: float, seed: int) -> list[World]:
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0, 100, (400, 2))
    small = np.column_stack((xy, rng.uniform(0.5, 2.5, 400)))
    spread = np.column_stack((rng.uniform(-50, 150, (300, 2)), 10 ** rng.uniform(-2, 2, 300)))  # 0.01 to 100
    worlds = []
    for circles in (small, np.vstack([small, [-100, -100, 100]]),  # the far circle of issue 12
                    np.vstack([small, [50, 50, 30], [120, 50, 25]]),  # large ones overlapping small ones
                    spread):
        worlds.append(World(circles * scale, np.array([0.0, 0.0, 100.0, 100.0]) * scale, 0.5 * scale))
    return worlds


def _brute_clearance(points: np.ndarray, circles: np.ndarray) -> np.ndarray:
    return (np.hypot(points[:, None, 0] - circles[None, :, 0], points[:, None, 1] - circles[None, :, 1])
            - circles[None, :, 2]).min(axis=1)


@pytest.mark.parametrize("scale", [0.01, 1.0, 1000.0])
@pytest.mark.parametrize("seed", [0, 1])
def test_clearance_and_segment_clearance_equal_brute_force(scale: float, seed: int) -> None:
    rng = np.random.default_rng(seed + 10)
    for w in _worlds(scale, seed):
        tol = 1e-9 * w.extent
        points = rng.uniform(-20, 120, (3000, 2)) * scale
        np.testing.assert_allclose(w.clearance(points), _brute_clearance(points, w.circles), rtol=0, atol=tol)
        a = rng.uniform(-10, 110, (150, 2)) * scale
        b = a + rng.normal(0, 30, (150, 2)) * scale
        got = w.segment_clearance(a, b)
        want = [min_segment_circle_clearance(np.array([p, q]), w.circles) for p, q in zip(a, b, strict=True)]
        np.testing.assert_allclose(got, want, rtol=0, atol=tol)


def test_a_far_circle_gets_its_own_bucket() -> None:
    plain, far, _, spread = _worlds(1.0, 0)
    assert len(plain.buckets) == 1 and len(far.buckets) == 2
    assert far.buckets[1].rows.tolist() == [far.n_circles - 1] and far.buckets[0].r_max < 2.5
    rows = np.sort(np.concatenate([b.rows for b in spread.buckets]))
    assert rows.tolist() == list(range(spread.n_circles))  # every circle in exactly one bucket
    for b in spread.buckets:
        r = spread.circles[b.rows, 2]
        assert r.max() <= 8 * r.min() and b.r_max == r.max()


@pytest.mark.parametrize("which", [1, 2, 3])
def test_compound_obstacles_and_near_circles_equal_brute_force(which: int) -> None:
    w = _worlds(1.0, 3)[which]
    c = w.circles
    d = np.hypot(c[:, None, 0] - c[None, :, 0], c[:, None, 1] - c[None, :, 1])
    touch = d <= c[:, None, 2] + c[None, :, 2]
    # connected components of the touch graph by repeated boolean matrix products (an independent method)
    reach = touch.copy()
    while True:
        more = (reach.astype(np.int64) @ reach.astype(np.int64)) > 0
        if (more == reach).all():
            break
        reach = more
    same = w.labels[:, None] == w.labels[None, :]
    assert (same == reach).all()
    other = ~np.eye(len(c), dtype=bool)
    dup = (d == 0) & (c[:, None, 2] == c[None, :, 2]) & other
    inside = (d + c[:, None, 2] <= c[None, :, 2]) & other & ~dup
    earlier = np.arange(len(c))[None, :] < np.arange(len(c))[:, None]
    assert (w.redundant == (inside | (dup & earlier)).any(axis=1)).all()  # a duplicate drops the later one
    rng = np.random.default_rng(4)
    points = rng.uniform(-10, 110, (500, 2))
    p, j = w.near_circles(points, 1.5)
    got = set(zip(p.tolist(), j.tolist(), strict=True))
    dist = np.hypot(points[:, None, 0] - c[None, :, 0], points[:, None, 1] - c[None, :, 1]) - c[None, :, 2]
    want = set(zip(*np.nonzero(dist <= 1.5), strict=True))
    assert got == {(int(a), int(b)) for a, b in want}
