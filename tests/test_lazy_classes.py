"""Lazy classes are a heuristic (planner.LAZY_CLASS_MARGIN): their answer is checked against optimising every
class in full, on the given scenes, and the cut must actually save work somewhere."""

from __future__ import annotations

import numpy as np
import pytest

from planner_core import kernels, planner
from planner_core.planner import plan
from planner_core.roadmap.voronoi import build_graph
from planner_core.world.obstacles import World
from schemas import PlannerParams

SCENES = ("paper_fig1_compound", "paper_fig5_concave", "corridor_safety", "dynamic_block", "trap_u", "forest_200")


def _lazy_and_full(sc, monkeypatch):  # noqa: ANN001, ANN202 - a scenario, pytest's monkeypatch
    """The scene planned with lazy classes, then with every class optimised in full (the oracle)."""
    world = World.from_scenario(sc)
    graph = build_graph(world)
    lazy = plan(world, sc.start, sc.goal, sc.params, graph=graph)
    monkeypatch.setattr(planner, "LAZY_CLASS_MARGIN", np.inf)
    return lazy, plan(world, sc.start, sc.goal, sc.params, graph=graph)


@pytest.mark.parametrize("name", SCENES)
def test_lazy_classes_choose_as_well_as_every_class_in_full(load, monkeypatch, name):
    lazy, full = _lazy_and_full(load(name), monkeypatch)
    assert lazy.status is full.status
    assert len(lazy.candidates) == len(full.candidates)
    assert all(c.valid for c in lazy.candidates) == all(c.valid for c in full.candidates)
    assert lazy.cost.total <= full.cost.total * (1 + 1e-9)
    assert lazy.homotopy == full.homotopy
    assert lazy.evaluations <= full.evaluations


def test_lazy_classes_save_evaluations(load, monkeypatch):
    """The cut is real: on corridor_safety (a far worse second and third class) it skips their refinement."""
    sc = load("corridor_safety")
    world = World.from_scenario(sc)
    graph = build_graph(world)
    lazy = plan(world, sc.start, sc.goal, sc.params, graph=graph)
    monkeypatch.setattr(planner, "LAZY_CLASS_MARGIN", np.inf)
    full = plan(world, sc.start, sc.goal, sc.params, graph=graph)
    assert lazy.evaluations < 0.8 * full.evaluations
    assert any(c.iterations == 1 for c in lazy.candidates)


def test_nelder_mead_is_never_lazy(load):
    """The paper's optimiser runs every class in full, as before."""
    sc = load("corridor_safety")
    params = sc.params.model_copy(update={"optimizer": "nelder-mead", "max_knots": 3})
    out = plan(World.from_scenario(sc), sc.start, sc.goal, params)
    assert all(c.iterations >= 2 for c in out.candidates if c.valid)


@pytest.mark.parametrize("name", ("forest_200", "forest_1000"))
def test_lazy_classes_choose_as_every_class_in_full_on_forests(load, monkeypatch, compiled, name):
    """The forests (with the kernels on, as the benchmarks run them, and off): the chosen path is the one of
    optimising every class in full, point for point, for fewer evaluations, and the first class refined past
    its first iteration is the chosen one (the order by the first iteration's F; by the first spline's F it was
    tried last on both)."""
    lazy, full = _lazy_and_full(load(name), monkeypatch)
    assert lazy.status is full.status
    assert lazy.homotopy == full.homotopy
    assert np.array_equal(lazy.path, full.path)
    assert lazy.evaluations < 0.9 * full.evaluations
    refined = [r.candidate for r in lazy.history if r.iteration == 2]
    assert refined and refined[0] == lazy.chosen


def test_every_class_keeps_its_own_iterations(load, monkeypatch):
    """Breadth-first classes interleave their records, not their work: each class's iterations (via points and
    F) are those of the class optimised alone (K = 1 on its route is the first class; the seeds' order is the
    routes'), and its records come in iteration order."""
    sc = load("forest_200")
    world = World.from_scenario(sc)
    graph = build_graph(world)
    out = plan(world, sc.start, sc.goal, sc.params, graph=graph)
    alone = plan(world, sc.start, sc.goal, sc.params.model_copy(update={"homotopies": 1}), graph=graph)
    mine = [r for r in out.history if r.candidate == 0]
    assert [r.iteration for r in mine] == list(range(1, len(mine) + 1))
    assert len(mine) <= len(alone.history)
    for a, b in zip(mine, alone.history, strict=False):
        assert np.array_equal(a.via_points, b.via_points)
        assert a.terms.total == b.terms.total
    for c in set(r.candidate for r in out.history):
        its = [r.iteration for r in out.history if r.candidate == c]
        assert its == sorted(its)


def test_a_class_without_a_collision_free_first_iteration_is_refined(load):
    """Cut after an infeasible first iteration, a class would need the dense retry from its route (more work, a
    worse spline): corridor_safety's second class is refined instead, far behind as its first F is (with the
    kernels on, as the benchmarks run: the numpy optimiser's first iteration of that class ends feasible)."""
    assert kernels.warm_up()
    sc = load("corridor_safety")
    out = plan(World.from_scenario(sc), sc.start, sc.goal, sc.params)
    firsts = {}
    for r in out.history:
        firsts.setdefault(r.candidate, r)
    blocked = [c for c, r in firsts.items() if not r.feasible]
    assert blocked
    for c in blocked:
        assert firsts[c].terms.total > out.cost.total * (1 + planner.LAZY_CLASS_MARGIN)  # the margin alone would cut
        assert out.candidates[c].iterations > 1
        assert "along the route" not in out.candidates[c].message
        assert out.candidates[c].valid


def _strip_lazy_and_full(length: float, monkeypatch):  # noqa: ANN001, ANN202 - pytest's monkeypatch
    """A forest strip of ``bench scaling`` planned at K=3 with the kernels on, lazily and with every class in full."""
    from service.bench.scaling import strip_world

    assert kernels.warm_up()
    world, start, goal = strip_world(length)
    graph = build_graph(world)
    params = PlannerParams(homotopies=3)
    lazy = plan(world, start, goal, params, graph=graph)
    monkeypatch.setattr(planner, "LAZY_CLASS_MARGIN", np.inf)
    return lazy, plan(world, start, goal, params, graph=graph)


def test_a_class_behind_whose_splines_stay_blocked_goes_to_the_dense_retry(monkeypatch):
    """On a 200-long forest strip the third class is far behind and its splines stay blocked: it gets
    ``BLOCKED_EXTRA`` more iterations than the first, then the dense retry from its route. Refined through every
    knot iteration (every class in full, the oracle) it ends in the same retry with the same path, for several
    times the evaluations; the chosen path is the same too."""
    lazy, full = _strip_lazy_and_full(200.0, monkeypatch)
    assert np.array_equal(lazy.path, full.path)
    retried = [i for i, c in enumerate(lazy.candidates) if "along the route" in c.message]
    assert retried
    for i in retried:
        mine, oracle = lazy.candidates[i], full.candidates[i]
        assert np.array_equal(mine.path, oracle.path) and "along the route" in oracle.message
        assert mine.iterations < oracle.iterations and mine.evaluations < 0.5 * oracle.evaluations


def test_a_class_behind_whose_splines_clear_later_is_refined_in_full(monkeypatch):
    """On a 400-long strip the class that ends best starts far behind with a blocked first spline and clears by
    its third iteration: it is refined in full, and the chosen path is the one of every class in full (the
    oracle); a class cut at its first blocked iteration would have taken the dense retry, a worse spline."""
    lazy, full = _strip_lazy_and_full(400.0, monkeypatch)
    assert lazy.chosen == full.chosen and np.array_equal(lazy.path, full.path)
    firsts = {}
    for r in lazy.history:
        firsts.setdefault(r.candidate, r)
    assert not firsts[lazy.chosen].feasible and "along the route" not in lazy.candidates[lazy.chosen].message
