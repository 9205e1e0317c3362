"""Where a warm plan's time goes: 20 warm plans under cProfile, each category's cumulative time as a share of
``planner.plan``'s (kernels on).

    PYTHONPATH=. python docs/bench/profile_shares.py SCENE.json K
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

CATEGORIES = {
    "optimiser (compiled L-BFGS + cost kernel)": lambda k: k[2] == "_compiled_lbfgs",
    "spline bases + dense polylines": lambda k: (k[2] == "create" and "spline.py" in k[0]) or k[2] == "dense_polyline",
    "distinct_routes": lambda k: k[2] == "distinct_routes",
    "exact checks": lambda k: k[2] in ("check_path", "_check_iteration"),
    "line of sight": lambda k: k[2] == "line_of_sight_via_points",
    "homotopy_class": lambda k: k[2] == "homotopy_class",
    "first-spline F (lazy order)": lambda k: k[2] == "_first_spline_cost",
}


def main(path: str, k: int) -> None:
    kernels.warm_up()
    sc = read_scenario(path)
    params = with_overrides(sc.params, method="smart").model_copy(update={"homotopies": k})
    world = World.from_scenario(sc)
    s, g = np.asarray(sc.start, float), np.asarray(sc.goal, float)
    graph = build_graph(world)
    out = plan(world, s, g, params, graph=graph)
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(20):
        plan(world, s, g, params, graph=graph)
    prof.disable()
    stats = pstats.Stats(prof).stats

    def cum(pred) -> float:  # noqa: ANN001
        return sum(v[3] for key, v in stats.items() if pred(key))

    total = cum(lambda key: key[2] == "plan" and key[0].endswith("planner.py"))
    shares = ", ".join(f"{name} {100 * cum(pred) / total:.0f} %" for name, pred in CATEGORIES.items())
    print(f"{path.split('/')[-1]} K={k} evals {out.evaluations}: {shares}")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
