"""CPU time per step of warm smart plans: each listed function wrapped with a thread-CPU-time timer (inclusive
time, median per plan), a lighter breakdown than cProfile, whose per-call cost inflates the many small steps.

    PYTHONPATH=. python docs/bench/warm_sections.py REPEAT K[,K...] SCENE.json [SCENE.json ...]

Each timer costs about a microsecond, so the figures are a little above a plan's own; compare trees with the same
script. Names missing in a tree are skipped.
"""

from __future__ import annotations

import importlib
import statistics
import sys
import time

import numpy as np

from planner_core import kernels
from planner_core.planner import plan
from planner_core.roadmap.voronoi import build_graph
from planner_core.world.obstacles import World
from service.scenes import read_scenario, with_overrides

STEPS = {
    "planner_core.planner": ["distinct_routes", "line_of_sight_via_points", "check_path", "homotopy_class", "_trivial",
                             "_first_spline_cost", "optimize_spline", "_choose", "_cost_terms", "optimise_candidate"],
    "planner_core.optimisation.optimizer": ["_iteration_basis", "_iteration_path", "_compiled_lbfgs",
                                            "reseed_equal_arc"],
    "planner_core.optimisation.spline": ["_solve_system"],
    "planner_core.roadmap.homotopy": ["_compiled_routes", "_best_nodes"],
    "planner_core.roadmap.compiled": ["segment_clearance", "point_clearance", "sight_walk"],
    "planner_core.kernels_plan": ["iteration_basis", "dense_check"],
    "planner_core.roadmap.kernels_routes": ["search_tree", "search_tree_in", "rank_edges", "select_routes",
                                            "nearest_sight", "loop_winding_banded"],
}
METHODS = {
    "planner_core.roadmap.voronoi:VoronoiGraph": ["shortest_paths", "join", "_trees_jit"],
    "planner_core.roadmap.voronoi:RouteSearch": ["route_of"],
    "planner_core.optimisation.cost:CostFunction": ["terms", "kernel_arguments"],
}

acc: dict[str, int] = {}


def _wrap(owner: object, name: str, label: str) -> None:
    fn = getattr(owner, name, None)
    if fn is None:
        return

    def timed(*a, **k):  # noqa: ANN002, ANN003, ANN202
        t = time.thread_time_ns()
        try:
            return fn(*a, **k)
        finally:
            acc[label] = acc.get(label, 0) + time.thread_time_ns() - t

    setattr(owner, name, timed)


def main(repeat: int, ks: list[int], files: list[str]) -> None:
    kernels.warm_up()
    jit = kernels.active()
    _wrap(jit, "spline_lbfgs", "kernels_jit.spline_lbfgs")
    _wrap(jit, "cost_kernel", "kernels_jit.cost_kernel")
    for mod, names in STEPS.items():
        m = importlib.import_module(mod)
        for n in names:
            _wrap(m, n, f"{mod.rsplit('.', 1)[-1]}.{n}")
    for where, names in METHODS.items():
        mod, cls = where.split(":")
        owner = getattr(importlib.import_module(mod), cls)
        for n in names:
            _wrap(owner, n, f"{cls}.{n}")
    for f in files:
        sc = read_scenario(f)
        params = with_overrides(sc.params, method="smart")
        world = World.from_scenario(sc)
        s, g = np.asarray(sc.start, float), np.asarray(sc.goal, float)
        graph = build_graph(world)
        for k in ks:
            p = params.model_copy(update={"homotopies": k})
            plan(world, s, g, p, graph=graph)
            rows: dict[str, list[int]] = {}
            total = []
            for _ in range(repeat):
                acc.clear()
                t = time.thread_time_ns()
                plan(world, s, g, p, graph=graph)
                total.append(time.thread_time_ns() - t)
                for label in set(acc) | set(rows):
                    rows.setdefault(label, []).append(acc.get(label, 0))
            name = f.split("/")[-1].removesuffix(".json")
            print(f"{name} K={k}: plan {statistics.median(total) / 1e6:.3f} ms (median of {repeat}), steps inclusive:")
            for label, vals in sorted(rows.items(), key=lambda kv: -statistics.median(kv[1])):
                print(f"   {label:36s} {statistics.median(vals) / 1e6:7.3f} ms")


if __name__ == "__main__":
    main(int(sys.argv[1]), [int(x) for x in sys.argv[2].split(",")], sys.argv[3:])
