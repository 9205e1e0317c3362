"""cProfile of warm smart plans (kernels on): per plan, the cumulative time of the functions around the compiled
optimiser (``kernels_jit.spline_lbfgs``), for comparing two trees.

    PYTHONPATH=. python docs/bench/warm_profile.py SCENE.json K PLANS
"""

from __future__ import annotations

import cProfile
import pstats
import sys

import numpy as np

from planner_core import kernels
from planner_core.planner import plan
from planner_core.roadmap.voronoi import build_graph
from planner_core.world.obstacles import World
from service.scenes import read_scenario, with_overrides

NAMES = ["plan", "spline_lbfgs", "distinct_routes", "shortest_paths", "_ranked_edges", "join", "SplineBasis.create",
         "slope_matrix", "dense_polyline", "_check_iteration", "_endpoint_status", "terms", "homotopy_class",
         "line_of_sight_via_points", "check_path", "_first_spline_cost", "arg"]


def main(path: str, k: int, n: int) -> None:
    kernels.warm_up()
    sc = read_scenario(path)
    params = with_overrides(sc.params, method="smart").model_copy(update={"homotopies": k})
    world = World.from_scenario(sc)
    s, g = np.asarray(sc.start, float), np.asarray(sc.goal, float)
    graph = build_graph(world)
    plan(world, s, g, params, graph=graph)
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(n):
        plan(world, s, g, params, graph=graph)
    prof.disable()
    stats = pstats.Stats(prof).stats
    rows = {}
    for (file, _, func), (_, calls, _, cum, _) in stats.items():
        qual = func
        if func == "create" and file.endswith("spline.py"):
            qual = "SplineBasis.create"
        if func == "arg" and not file.endswith("kernels.py"):
            continue
        if func == "plan" and not file.endswith("planner.py"):
            continue
        if qual in NAMES:
            old = rows.get(qual, (0, 0.0))
            rows[qual] = (old[0] + calls, old[1] + cum)
    name = path.split("/")[-1].removesuffix(".json")
    print(f"{name} K={k}, {n} warm plans, cProfile (per plan: ms cumulative, calls)")
    for qual in NAMES:
        calls, cum = rows.get(qual, (0, 0.0))
        print(f"  {qual:26s} {cum / n * 1e3:7.3f} ms  {calls / n:7.1f} calls")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]))
