"""The premise of ``bench scaling``: its far circles change the world, not the route's neighbourhood."""

from __future__ import annotations

import numpy as np

from service.bench.scaling import DENSITY, WIDTH, far_world, strip_world


def test_far_circles_leave_the_forest_around_the_route_as_it_was() -> None:
    base, start, goal = far_world(0)
    for extra in (50, 400):
        world, s, g = far_world(extra)
        assert np.array_equal(s, start) and np.array_equal(g, goal)
        assert world.n_circles == base.n_circles + extra
        near = world.circles[world.circles[:, 1] < 125]
        assert np.array_equal(near, base.circles)  # the same 200 circles, in the same order
        far = world.circles[world.circles[:, 1] >= 125]
        assert len(far) == extra and (far[:, 1] - far[:, 2] >= 150 - 2.5).all()
        assert (world.circles[:, 0] >= 0).all() and (world.circles[:, 0] <= WIDTH).all()


def test_a_strip_keeps_forest_200s_density_and_free_ends() -> None:
    for length in (100.0, 300.0):
        world, start, goal = strip_world(length)
        assert world.n_circles == round(DENSITY * WIDTH * length)
        c = world.circles
        for p in (start, goal):
            assert (np.hypot(c[:, 0] - p[0], c[:, 1] - p[1]) - c[:, 2] > 1.5).all()
