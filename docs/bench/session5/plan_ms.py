"""Median thread-CPU time of warm smart plans, K = 1 and 3, as one JSON line (for interleaving two trees).

    PYTHONPATH=<tree> python docs/bench/session5/plan_ms.py PLANS SCENE.json [SCENE.json ...]
"""

from __future__ import annotations

import json
import statistics
import sys
import time

import numpy as np

from planner_core import kernels
from planner_core.planner import plan
from planner_core.roadmap.voronoi import build_graph
from planner_core.world.obstacles import World
from service.scenes import read_scenario, with_overrides


def main(n: int, files: list[str]) -> None:
    kernels.warm_up()
    out = {}
    for f in files:
        sc = read_scenario(f)
        world = World.from_scenario(sc)
        s, g = np.asarray(sc.start, float), np.asarray(sc.goal, float)
        graph = build_graph(world)
        for k in (1, 3):
            params = with_overrides(sc.params, method="smart").model_copy(update={"homotopies": k})
            plan(world, s, g, params, graph=graph)
            times = []
            for _ in range(n):
                t = time.thread_time_ns()
                plan(world, s, g, params, graph=graph)
                times.append(time.thread_time_ns() - t)
            out[f"{f.split('/')[-1].removesuffix('.json')} K={k}"] = statistics.median(times) / 1e6
    print(json.dumps(out))


if __name__ == "__main__":
    main(int(sys.argv[1]), sys.argv[2:])
