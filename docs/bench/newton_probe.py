"""Warm plans with the gradient and the Newton optimiser against OMPL RRTConnect + simplifyMax, in CPU time of
the planning thread (``time.thread_time``), interleaved in one process: medians, evaluations, iterations, every
class's F, the chosen path's length over the exact optimum and its exact clearance (docs/performance.md,
"Newton optimiser").

    PYTHONPATH=. python docs/bench/newton_probe.py REPEAT SCENE.json [SCENE.json ...]
"""

from __future__ import annotations

import statistics
import sys
import time
import types

import numpy as np

from planner_core import kernels
from planner_core.optima import shortest_path
from planner_core.planner import plan
from planner_core.roadmap.voronoi import build_graph
from planner_core.world.obstacles import World
from service.bench import peers
from service.scenes import read_scenario, with_overrides

OPTIMIZERS = ("gradient", "newton")


def cpu_ms(fn, *args, **kwargs):  # noqa: ANN001, ANN201
    t0 = time.thread_time()
    out = fn(*args, **kwargs)
    return (time.thread_time() - t0) * 1e3, out


def main(repeat: int, files: list[str]) -> None:
    kernels.warm_up()
    peers.time = types.SimpleNamespace(perf_counter=time.thread_time)  # OMPL's own timed region, in CPU time
    for f in files:
        sc = read_scenario(f)
        world = World.from_scenario(sc)
        s, g = np.asarray(sc.start, float), np.asarray(sc.goal, float)
        graph = build_graph(world)
        best = shortest_path(world, s, g)
        optimum = best.length if best is not None else np.nan
        params = {(o, k): with_overrides(sc.params, method="smart", optimizer=o).model_copy(update={"homotopies": k})
                  for o in OPTIMIZERS for k in (3, 1)}
        times = {key: [] for key in params}
        results = {key: plan(world, s, g, p, graph=graph) for key, p in params.items()}
        om = []
        for i in range(repeat):
            for key, p in params.items():
                times[key].append(cpu_ms(plan, world, s, g, p, graph=graph)[0])
            om.append(peers.run_ompl(world, s, g, "ompl-rrtconnect", i, 10.0).time_ms)
        mo = statistics.median(om)
        name = f.split("/")[-1].removesuffix(".json")
        print(f"{name}: OMPL RRTConnect {mo:.1f} ms CPU", flush=True)
        for (o, k), out in results.items():
            r = out.to_result()
            t = statistics.median(times[(o, k)])
            classes = " ".join(f"{c.cost.total:.5f}/{c.iterations}/{c.evaluations}" for c in r.candidates if c.cost)
            length = f"{r.length / optimum:.4f}" if r.length else "-"
            clear = f"{r.min_clearance:.5f}" if r.min_clearance is not None else "-"
            print(f"  {o:8s} K={k} {t:7.2f} ms ({t / mo:.2f}x) {r.status.value} ev={r.evaluations} it={r.iterations} "
                  f"len/opt={length} clear={clear} F(class)/it/ev: {classes}", flush=True)


if __name__ == "__main__":
    main(int(sys.argv[1]), sys.argv[2:])
