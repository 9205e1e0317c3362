"""Warm K=3 / K=1 plans and OMPL RRTConnect + simplifyMax in CPU time (``time.thread_time``), interleaved in one
process: medians and ratios. On a shared machine the wall-clock ratios of ``splinenav bench peers`` moved by 2x
between runs; the CPU time of the planning thread does not count the time other processes hold the core.

    PYTHONPATH=. python docs/bench/warm_cpu_ratio.py REPEAT SCENE.json [SCENE.json ...]
"""

from __future__ import annotations

import statistics
import sys
import time
import types

import numpy as np

from planner_core import kernels
from planner_core.planner import plan
from planner_core.roadmap.voronoi import build_graph
from planner_core.world.obstacles import World
from service.bench import peers
from service.scenes import read_scenario, with_overrides


def cpu_ms(fn, *args, **kwargs) -> float:  # noqa: ANN001
    t0 = time.thread_time()
    fn(*args, **kwargs)
    return (time.thread_time() - t0) * 1e3


def main(repeat: int, files: list[str]) -> None:
    kernels.warm_up()
    peers.time = types.SimpleNamespace(perf_counter=time.thread_time)  # OMPL's own timed region, in CPU time
    for f in files:
        sc = read_scenario(f)
        params = with_overrides(sc.params, method="smart")
        one = params.model_copy(update={"homotopies": 1})
        world = World.from_scenario(sc)
        s, g = np.asarray(sc.start, float), np.asarray(sc.goal, float)
        graph = build_graph(world)
        plan(world, s, g, params, graph=graph)
        k3, k1, om = [], [], []
        for i in range(repeat):
            k3.append(cpu_ms(plan, world, s, g, params, graph=graph))
            k1.append(cpu_ms(plan, world, s, g, one, graph=graph))
            om.append(peers.run_ompl(world, s, g, "ompl-rrtconnect", i, 10.0).time_ms)
        m3, m1, mo = statistics.median(k3), statistics.median(k1), statistics.median(om)
        name = f.split("/")[-1].removesuffix(".json")
        print(f"{name:14s} warm K=3 {m3:7.1f} ms ({m3 / mo:.2f}x)  K=1 {m1:6.1f} ms ({m1 / mo:.2f}x, "
              f"{1e3 / m1:.0f} plans/s)  OMPL {mo:6.1f} ms", flush=True)


if __name__ == "__main__":
    main(int(sys.argv[1]), sys.argv[2:])
