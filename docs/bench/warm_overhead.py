"""Warm smart plans: the median time per plan, the part spent in the compiled optimiser
(``kernels_jit.spline_lbfgs``) and the rest (the overhead around it), CPU time of this thread.

    PYTHONPATH=. python docs/bench/warm_overhead.py REPEAT SCENE.json [SCENE.json ...]

Also prints a digest of every answer (status, class, path to 9 digits), so two trees can be compared.
"""

from __future__ import annotations

import hashlib
import statistics
import sys
import time

import numpy as np

from planner_core import kernels
from planner_core.planner import plan
from planner_core.roadmap.voronoi import build_graph
from planner_core.world.obstacles import World
from service.scenes import read_scenario, with_overrides


def digest(out) -> str:  # noqa: ANN001 - PlanOutcome
    h = hashlib.sha1()
    h.update(f"{out.status} {out.homotopy} {out.chosen}".encode())
    h.update(np.round(out.path, 9).tobytes())
    for c in out.candidates:
        h.update(f"{c.homotopy} {c.valid} {c.iterations} {c.evaluations}".encode())
        h.update(np.round(c.path, 9).tobytes())
    return h.hexdigest()[:12]


def main(repeat: int, files: list[str]) -> None:
    kernels.warm_up()
    jit = kernels.active()
    inner = jit.spline_lbfgs
    spent = [0.0]

    def timed(*a):  # noqa: ANN001, ANN202
        t = time.thread_time()
        r = inner(*a)
        spent[0] += time.thread_time() - t
        return r

    jit.spline_lbfgs = timed
    for f in files:
        sc = read_scenario(f)
        params = with_overrides(sc.params, method="smart")
        world = World.from_scenario(sc)
        s, g = np.asarray(sc.start, float), np.asarray(sc.goal, float)
        graph = build_graph(world)
        name = f.split("/")[-1].removesuffix(".json")
        for k in (1, 3):
            p = params.model_copy(update={"homotopies": k})
            first = plan(world, s, g, p, graph=graph)
            tot, ker = [], []
            for _ in range(repeat):
                spent[0] = 0.0
                t = time.thread_time()
                out = plan(world, s, g, p, graph=graph)
                tot.append((time.thread_time() - t) * 1e3)
                ker.append(spent[0] * 1e3)
                assert digest(out) == digest(first)
            mt, mk = statistics.median(tot), statistics.median(ker)
            rest = [a - b for a, b in zip(tot, ker, strict=True)]
            over = statistics.median(rest)
            print(f"{name:14s} K={k} plan {mt:7.2f} ms  optimiser {mk:6.2f} ms  rest {over:6.2f} ms "
                  f"(min {min(rest):5.2f})  "
                  f"{first.status.value} evals {first.evaluations} digest {digest(first)}", flush=True)


if __name__ == "__main__":
    main(int(sys.argv[1]), sys.argv[2:])
