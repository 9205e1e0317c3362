"""World: compound obstacles, redundant circles, holes, exact clearance and segment checks."""

from __future__ import annotations

import numpy as np
import pytest

from planner_core.world.obstacles import World
from tests.exact import min_segment_circle_clearance

BOUNDS = (0.0, 0.0, 20.0, 20.0)


def test_intersecting_circles_form_one_compound_obstacle():
    w = World(np.array([[5, 5, 1], [6.5, 5, 1], [15, 15, 1], [8, 5, 1]]), BOUNDS, 0.2)
    assert w.labels[0] == w.labels[1] == w.labels[3]
    assert w.labels[2] != w.labels[0]
    assert w.n_compound == 2


def test_contained_and_duplicate_circles_are_redundant():
    w = World(np.array([[5, 5, 2], [5.5, 5, 0.5], [10, 10, 1], [10, 10, 1]]), BOUNDS, 0.2)
    assert w.redundant.tolist() == [False, True, False, True]
    assert w.n_compound == 2


def test_ring_encloses_a_hole():
    angles = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    ring = np.column_stack((10 + 5 * np.cos(angles), 10 + 5 * np.sin(angles), np.full(16, 1.2)))
    w = World(ring, BOUNDS, 0.2)
    assert w.n_compound == 1
    (poly,) = w.compound_polygons()
    assert len(poly.interiors) == 1


@pytest.mark.parametrize("scale", [0.01, 1.0, 1000.0])
def test_clearance_and_segment_clearance_match_brute_force(scale):
    rng = np.random.default_rng(3)
    circles = np.column_stack((rng.uniform(0, 100, (300, 2)), rng.uniform(0.2, 3.0, 300))) * scale
    w = World(circles, np.array([0, 0, 100, 100]) * scale, 0.5 * scale)
    p = rng.uniform(0, 100 * scale, (500, 2))
    q = p + rng.normal(0, 10 * scale, (500, 2))
    brute = (np.hypot(*(p[:, None, :] - circles[None, :, :2]).transpose(2, 0, 1)) - circles[:, 2]).min(axis=1)
    np.testing.assert_allclose(w.clearance(p), brute, rtol=1e-12, atol=1e-12 * scale)
    seg = w.segment_clearance(p, q)
    for i in range(0, 500, 25):
        expected = min_segment_circle_clearance(np.stack([p[i], q[i]]), circles)
        assert seg[i] == pytest.approx(expected, rel=1e-12, abs=1e-12 * scale)


def test_world_rejects_bad_input():
    with pytest.raises(ValueError, match="radius"):
        World(np.array([[1, 1, -1]]), BOUNDS, 0.5)
    with pytest.raises(ValueError, match="finite"):
        World(np.array([[np.nan, 1, 1]]), BOUNDS, 0.5)
    with pytest.raises(ValueError, match="bounds"):
        World(np.zeros((0, 3)), (1, 0, 0, 1), 0.5)
    with pytest.raises(ValueError, match="ids"):
        World(np.array([[1, 1, 1], [3, 3, 1]]), BOUNDS, 0.5, ("a", "a"))


def test_empty_world_has_infinite_clearance():
    w = World(np.zeros((0, 3)), BOUNDS, 0.5)
    assert np.isinf(w.clearance(np.array([[1.0, 1.0]]))).all()
    assert np.isinf(w.segment_clearance(np.array([[1.0, 1.0]]), np.array([[2.0, 2.0]]))).all()


def test_path_position_against_brute_force() -> None:
    """The path follower's place on a polyline: nearest point and arc length against dense sampling."""
    from planner_core.world.geometry import nearest_on_path, point_at_arc

    rng = np.random.default_rng(7)
    for scale in (0.01, 1.0, 1e4):
        path = np.cumsum(rng.normal(size=(6, 2)), axis=0) * scale
        lengths = np.hypot(*np.diff(path, axis=0).T)
        cum = np.concatenate([[0.0], np.cumsum(lengths)])
        # dense samples of the path, the brute-force oracle
        ts = np.linspace(0.0, 1.0, 2001)
        dense = np.concatenate([path[i] + ts[:, None] * (path[i + 1] - path[i]) for i in range(len(path) - 1)])
        for _ in range(20):
            p = path.mean(axis=0) + rng.normal(size=2) * scale * 2
            pos = nearest_on_path(path, p)
            j = int(np.argmin(np.hypot(*(dense - p).T)))
            step = lengths.max() / 2000
            assert np.hypot(*(pos.point - p)) <= np.hypot(*(dense[j] - p)) + 1e-12 * scale
            assert np.hypot(*(pos.point - p)) >= np.hypot(*(dense[j] - p)) - step
            back = point_at_arc(path, pos.s)
            assert np.allclose(back, pos.point, atol=1e-9 * scale)
        assert np.allclose(point_at_arc(path, -1.0), path[0]) and np.allclose(point_at_arc(path, cum[-1] * 2), path[-1])


@pytest.mark.parametrize("scale", [2.0**-7, 1.0, 2.0**17])
def test_paths_clear_of_agrees_with_brute_force_and_a_touching_circle(scale: float, compiled: bool) -> None:
    """The one-pass check of many robots' paths against the circles a batch moved: a robot is clear exactly when
    the brute-force clearance of ``tests.exact`` is at least its radius (random paths of several lengths, one
    robot without a path, radii of two sizes); and a circle at exactly the robot's radius from a segment
    (closed form, dyadic numbers) is clear, one a hair closer is not."""
    from planner_core.world.safety import paths_clear_of

    rng = np.random.default_rng(5)
    paths = [scale * np.cumsum(rng.normal(0, 3, (n, 2)), axis=0) for n in (2, 5, 40, 300, 7)] + [np.zeros((0, 2))]
    radii = scale * np.array([0.5, 0.5, 1.0, 0.5, 1.0, 0.5])
    circles = np.column_stack([scale * rng.uniform(-20, 20, (6, 2)), scale * rng.uniform(0.5, 3, 6)])
    got = paths_clear_of(paths, radii, circles)
    want = [len(p) < 2 or min_segment_circle_clearance(p, circles) - r >= 0 for p, r in zip(paths, radii, strict=True)]
    assert got.tolist() == want and not all(want) and any(want[:-1])
    segment = scale * np.array([[0.0, 0.0], [8.0, 0.0]])
    rr, r = 0.5 * scale, 1.25 * scale
    touching = np.array([[4.0 * scale, r + rr, r]])
    closer = np.array([[4.0 * scale, np.nextafter(r + rr, 0.0), r]])
    assert paths_clear_of([segment, segment], np.array([rr, rr]), touching).tolist() == [True, True]
    assert paths_clear_of([segment], np.array([rr]), closer).tolist() == [False]
    assert paths_clear_of([segment], np.array([rr]), np.zeros((0, 3))).tolist() == [True]
