"""``splinenav plan`` on a scene with events: the result gains one repaired plan per event."""

from __future__ import annotations

import json

import numpy as np

from planner_core.world.obstacles import World
from schemas import load_scenario
from service.cli.main import main
from tests.conftest import scenario_path
from tests.exact import assert_valid_path


def test_plan_with_events_lists_a_replan_per_event(capsys):
    path = scenario_path("dynamic_block")
    code = main(["plan", str(path), "--json", "--homotopies", "3"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    sc = load_scenario(path)
    assert len(out["replans"]) == len(sc.events) == 5
    assert len(out["candidates"]) == 3 and out["chosen"] is not None
    circles = {str(i): c for i, c in enumerate(sc.circles)}
    previous = np.array(out["path"])
    switched_any = False
    for event, step in zip(sc.events, out["replans"], strict=True):
        for key in ("event", "status", "path", "homotopy", "switched", "time_ms"):
            assert key in step
        assert step["event"]["id"] == event.id and step["event"]["op"] == event.op
        if event.op == "remove":
            del circles[event.id]
        else:
            circles[event.id] = event.circle
        world = World(np.array(list(circles.values())), sc.bounds, sc.robot_radius, tuple(circles))
        assert step["status"] == "OK"
        assert_valid_path(step["path"], world.circles, sc.bounds, sc.robot_radius, sc.start, sc.goal)
        blocked = world.segment_clearance(previous[:-1], previous[1:]).min() < sc.robot_radius
        if blocked:
            assert step["switched"] is True
            switched_any = True
        previous = np.array(step["path"])
    assert switched_any
