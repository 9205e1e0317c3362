"""The planner on the given scenes and on generated ones: right status, exactly valid paths, the paper's claims."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner_core.planner import plan
from planner_core.world.obstacles import World
from schemas import PlannerParams, PlanStatus
from tests.exact import assert_valid_path

EXPECTED = {
    "path": PlanStatus.OK,
    "no_path": PlanStatus.NO_VALID_PATH,
    "start_occupied": PlanStatus.START_OCCUPIED,
    "goal_occupied": PlanStatus.GOAL_OCCUPIED,
}
SCENES = ["corridor_safety", "dynamic_block", "forest_200", "forest_1000", "no_path_ring", "paper_fig1_compound",
          "paper_fig5_concave", "start_occupied", "trap_u", "wall_gap"]


def _plan(sc, **changes):
    params = sc.params.model_copy(update=changes)
    return plan(World.from_scenario(sc), sc.start, sc.goal, params)


@pytest.mark.parametrize("name", SCENES)
def test_smart_method_gets_the_expected_outcome(load, name):
    sc = load(name)
    out = _plan(sc)
    assert out.status == EXPECTED[sc.expect], out.message
    if out.ok:
        margin = assert_valid_path(out.path, sc.circles, sc.bounds, sc.robot_radius, sc.start, sc.goal)
        assert out.min_clearance == pytest.approx(margin, rel=1e-9, abs=1e-12 * sc.robot_radius)
        assert out.length == pytest.approx(np.hypot(*np.diff(out.path, axis=0).T).sum())
        assert out.cost is not None and out.cost.total > 0
        # A path dense enough to follow: no step longer than the robot's diameter.
        assert np.hypot(*np.diff(out.path, axis=0).T).max() <= 2 * sc.robot_radius
    else:
        assert len(out.path) == 0
        assert out.message


@pytest.mark.parametrize("name", ["paper_fig5_concave", "trap_u"])
def test_straight_line_start_is_trapped_where_the_voronoi_start_is_not(load, name):
    """The paper's claim, with the paper's optimiser (Nelder-Mead) and one class."""
    sc = load(name)
    original = _plan(sc, method="original", optimizer="nelder-mead", homotopies=1)
    smart = _plan(sc, method="smart", optimizer="nelder-mead", homotopies=1)
    assert smart.status is PlanStatus.OK
    assert_valid_path(smart.path, sc.circles, sc.bounds, sc.robot_radius, sc.start, sc.goal)
    assert original.status is not PlanStatus.OK or original.iterations >= 3 * smart.iterations
    assert smart.iterations <= 6


def test_safety_term_moves_the_path_away_from_obstacles(load):
    sc = load("corridor_safety")
    assert sc.params.alpha == 5.0
    with_a = _plan(sc)
    without_a = _plan(sc, alpha=None)
    assert with_a.ok and without_a.ok
    assert_valid_path(with_a.path, sc.circles, sc.bounds, sc.robot_radius, sc.start, sc.goal)
    assert with_a.min_clearance > without_a.min_clearance * 1.1
    assert with_a.cost.A > 0 and without_a.cost.A == 0


@pytest.mark.parametrize("name", ["paper_fig1_compound", "trap_u", "corridor_safety"])
def test_scaled_scenes_give_the_same_path_up_to_scale(load, name):
    """Nelder-Mead takes exactly the same steps at every scale; L-BFGS-B's line search may take one step
    more or less from rounding (and Newton's damping a rejection), so their paths are compared by distance,
    relative to the path's length."""
    sc = load(name)
    for optimizer in ("nelder-mead", "gradient", "newton"):
        base = _plan(sc, optimizer=optimizer)
        for factor in (1000.0, 0.01):
            out = _plan(sc.scaled(factor), optimizer=optimizer)
            assert out.status == base.status
            assert out.homotopy == base.homotopy
            assert out.length / factor == pytest.approx(base.length, rel=1e-4)
            assert out.cost.total == pytest.approx(base.cost.total, rel=1e-4)
            if optimizer == "nelder-mead":
                assert out.evaluations == base.evaluations
                np.testing.assert_allclose(out.path / factor, base.path, rtol=0, atol=1e-9 * base.length)
            else:
                gap = _max_distance_to_polyline(out.path / factor, base.path)
                assert gap <= 1e-3 * base.length


def _max_distance_to_polyline(points: np.ndarray, poly: np.ndarray) -> float:
    a, b = poly[:-1], poly[1:]
    ab = b - a
    ap = points[:, None, :] - a[None]
    t = np.clip((ap * ab).sum(-1) / np.maximum((ab**2).sum(-1), 1e-300), 0, 1)
    d = np.linalg.norm(ap - t[..., None] * ab, axis=-1)
    return float(d.min(axis=1).max())


def test_observer_sees_every_iteration(load):
    sc = load("paper_fig1_compound")
    seen = []
    out = plan(World.from_scenario(sc), sc.start, sc.goal, sc.params, observer=seen.append)
    assert len(seen) == out.iterations
    for c, cand in enumerate(out.candidates):
        mine = [r for r in seen if r.candidate == c]
        assert [r.iteration for r in mine] == list(range(1, cand.iterations + 1))
        assert all(b.evaluations > a.evaluations for a, b in zip(mine, mine[1:], strict=False))
        assert mine[-1].evaluations == cand.evaluations
    assert sum(c.evaluations for c in out.candidates) == out.evaluations
    assert all(b.elapsed_s >= a.elapsed_s for a, b in zip(seen, seen[1:], strict=False))
    # One knot more per iteration (in a class refined past its first iteration: lazy classes may stop there).
    full = next(c for c, cand in enumerate(out.candidates) if cand.iterations >= 2)
    first = [r for r in seen if r.candidate == full]
    assert len(first[1].via_points) == len(first[0].via_points) + 1
    assert {r.candidate for r in seen} == set(range(len(out.candidates)))
    assert all(np.isfinite([r.terms.T, r.terms.R, r.terms.L, r.terms.A, r.terms.total]).all() for r in seen)


def test_time_budget_gives_timeout_with_the_best_path_so_far(load):
    sc = load("forest_1000")
    out = _plan(sc, time_budget_s=1e-3)  # far below one optimiser iteration on 1000 circles
    assert out.status is PlanStatus.TIMEOUT  # how far past its budget it ran: service/bench/timing.py
    if len(out.path):
        assert_valid_path(out.path, sc.circles, sc.bounds, sc.robot_radius, sc.start, sc.goal)


def test_endpoint_statuses():
    w = World(np.array([[5.0, 5.0, 1.0]]), (0, 0, 10, 10), 0.5)
    assert plan(w, (5.0, 5.0), (9, 9)).status is PlanStatus.START_OCCUPIED
    assert plan(w, (1, 1), (5.0, 6.2)).status is PlanStatus.GOAL_OCCUPIED
    assert plan(w, (0.2, 1), (9, 9)).status is PlanStatus.START_OUTSIDE_BOUNDS
    assert plan(w, (1, 1), (12, 9)).status is PlanStatus.GOAL_OUTSIDE_BOUNDS
    assert plan(w, (np.nan, 1), (9, 9)).status is PlanStatus.INVALID_REQUEST
    same = plan(w, (1, 1), (1, 1))
    assert same.status is PlanStatus.OK and len(same.path) == 2


@pytest.mark.parametrize("optimizer", ["nelder-mead", "window", "gradient", "newton"])
def test_every_optimizer_gives_valid_smooth_paths(load, optimizer):
    for name in ("paper_fig1_compound", "forest_200"):
        sc = load(name)
        out = _plan(sc, optimizer=optimizer, homotopies=1)
        assert out.status is PlanStatus.OK
        assert_valid_path(out.path, sc.circles, sc.bounds, sc.robot_radius, sc.start, sc.goal)
        assert "smooth path" in out.message  # the spline itself, not the fallback polyline


@st.composite
def forests(draw):
    n = draw(st.integers(0, 60))
    size = draw(st.sampled_from([0.05, 1.0, 40.0]))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    circles = np.column_stack((rng.uniform(0, 20, (n, 2)), rng.uniform(0.2, 2.5, n))) * size
    start = rng.uniform(0, 20, 2) * size
    goal = rng.uniform(0, 20, 2) * size
    radius = draw(st.sampled_from([0.1, 0.3, 0.6])) * size
    method = draw(st.sampled_from(["smart", "original"]))
    return circles, (0.0, 0.0, 20.0 * size, 20.0 * size), radius, start, goal, method


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(forests())
def test_random_forests_never_give_an_invalid_ok(case):
    circles, bounds, radius, start, goal, method = case
    w = World(circles, bounds, radius)
    out = plan(w, start, goal, PlannerParams(method=method, max_knots=4, time_budget_s=5.0))
    assert out.status in set(PlanStatus)
    if out.status is PlanStatus.OK:
        assert_valid_path(out.path, circles, bounds, radius, start, goal)
    else:
        assert out.message
