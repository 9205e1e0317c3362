"""A stricter digest than ``warm_overhead.py``'s: every field of warm smart plans' answers bit for bit (paths, via
points, first polylines, cost terms, lengths, clearances, counts, messages, classes, and every iteration record of
the history), for K = 1 and 3, so two trees can be compared for bit-identical results.

    PYTHONPATH=. python docs/bench/session5/exact_digest.py [--optimizer NAME] SCENE.json [SCENE.json ...]
"""

from __future__ import annotations

import hashlib
import sys

import numpy as np

from planner_core import kernels
from planner_core.planner import plan
from planner_core.roadmap.voronoi import build_graph
from planner_core.world.obstacles import World
from service.scenes import read_scenario, with_overrides


def _arr(h, a) -> None:  # noqa: ANN001
    a = np.ascontiguousarray(np.asarray(a, dtype=float))
    h.update(repr(a.shape).encode())
    h.update(a.tobytes())


def _num(h, x) -> None:  # noqa: ANN001
    h.update(b"N" if x is None else np.float64(x).tobytes())


def _terms(h, t) -> None:  # noqa: ANN001
    if t is None:
        h.update(b"none")
        return
    for name in ("T", "R", "L", "A", "total"):
        _num(h, getattr(t, name))


def digest(out) -> str:  # noqa: ANN001 - PlanOutcome
    h = hashlib.sha1()
    h.update(f"{out.status} {out.message} {out.homotopy} {out.chosen} {out.iterations} {out.evaluations}".encode())
    for a in (out.path, out.via_points, out.initial_path):
        _arr(h, a)
    _terms(h, out.cost)
    _num(h, out.length)
    _num(h, out.min_clearance)
    for c in out.candidates:
        h.update(f"{c.homotopy} {c.valid} {c.iterations} {c.evaluations} {c.message} {c.timed_out}".encode())
        for a in (c.path, c.via_points, c.initial_path):
            _arr(h, a)
        _terms(h, c.cost)
        _num(h, c.length)
        _num(h, c.min_clearance)
    for r in out.history:
        h.update(f"{r.iteration} {r.evaluations} {r.feasible} {r.candidate}".encode())
        _arr(h, r.via_points)
        _arr(h, r.path)
        _num(h, r.min_clearance)
        for v in (r.terms.T, r.terms.R, r.terms.L, r.terms.A, r.terms.total, r.terms.barrier, r.terms.length,
                  r.terms.min_clearance):
            _num(h, v)
    return h.hexdigest()[:16]


def main(files: list[str]) -> None:
    optimizer = None
    if files[:1] == ["--optimizer"]:  # another optimiser than the scenes' own (newton, window, nelder-mead)
        optimizer, files = files[1], files[2:]
    kernels.warm_up()
    for f in files:
        sc = read_scenario(f)
        params = with_overrides(sc.params, method="smart")
        if optimizer is not None:
            params = params.model_copy(update={"optimizer": optimizer})
        world = World.from_scenario(sc)
        s, g = np.asarray(sc.start, float), np.asarray(sc.goal, float)
        graph = build_graph(world)
        name = f.split("/")[-1].removesuffix(".json")
        for k in (1, 3):
            p = params.model_copy(update={"homotopies": k})
            first = digest(plan(world, s, g, p, graph=graph))
            again = digest(plan(world, s, g, p, graph=graph))  # warm: the same answer again
            print(f"{name:20s} K={k} {first} {'' if again == first else 'WARM DIFFERS ' + again}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
