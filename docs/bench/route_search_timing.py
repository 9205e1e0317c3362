"""The route search of a warm query alone (``homotopy.distinct_routes`` and the via points' line of sight on its
routes), kernels on: the smallest and the median wall time of 21 calls, for comparing two trees.

    PYTHONPATH=. python docs/bench/route_search_timing.py SCENE.json [SCENE.json ...]
"""

from __future__ import annotations

import statistics
import sys
import time

import numpy as np

from planner_core import kernels
from planner_core.roadmap.homotopy import distinct_routes
from planner_core.roadmap.via_points import line_of_sight_via_points
from planner_core.roadmap.voronoi import build_graph
from planner_core.world.obstacles import World
from service.scenes import read_scenario


def timed(fn) -> tuple[float, float]:  # noqa: ANN001
    fn()
    ts = []
    for _ in range(21):
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) * 1e3)
    return min(ts), statistics.median(ts)


def main(files: list[str]) -> None:
    kernels.warm_up()
    for f in files:
        sc = read_scenario(f)
        world = World.from_scenario(sc)
        s, g = np.asarray(sc.start, float), np.asarray(sc.goal, float)
        graph = build_graph(world)
        name = f.split("/")[-1].removesuffix(".json")
        for k in (1, 3):
            routes = distinct_routes(graph, s, g, k)
            lo, med = timed(lambda graph=graph, s=s, g=g, k=k: distinct_routes(graph, s, g, k))
            sight = timed(lambda world=world, routes=routes: [
                line_of_sight_via_points(world, r.route.points, r.route.clearance) for r in routes])
            print(f"{name:12s} K={k} distinct_routes {lo:6.3f} ms (median {med:6.3f})  line of sight of its "
                  f"{len(routes)} route(s) {sight[0]:6.3f} ms (median {sight[1]:6.3f})", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
