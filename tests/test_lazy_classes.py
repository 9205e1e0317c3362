"""Lazy classes are a heuristic (planner.LAZY_CLASS_MARGIN): their answer is checked against optimising every
class in full, on the given scenes, and the cut must actually save work somewhere."""

from __future__ import annotations

import numpy as np
import pytest

from planner_core import planner
from planner_core.planner import plan
from planner_core.roadmap.voronoi import build_graph
from planner_core.world.obstacles import World

SCENES = ("paper_fig1_compound", "paper_fig5_concave", "corridor_safety", "dynamic_block", "trap_u", "forest_200")


@pytest.mark.parametrize("name", SCENES)
def test_lazy_classes_choose_as_well_as_every_class_in_full(load, monkeypatch, name):
    sc = load(name)
    world = World.from_scenario(sc)
    graph = build_graph(world)
    lazy = plan(world, sc.start, sc.goal, sc.params, graph=graph)
    monkeypatch.setattr(planner, "LAZY_CLASS_MARGIN", np.inf)
    full = plan(world, sc.start, sc.goal, sc.params, graph=graph)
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
