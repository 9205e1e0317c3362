"""H6's probe: per scene, a warm plan's cost evaluations (deterministic) and quality at K=3 and K=1, then times.

    PYTHONPATH=<tree> python docs/bench/session4/h6_probe.py [--policy NAME] [--times N] SCENE.json ...

Quality as the peers table: the K=3 plan's status, length (the table divides it by the optimum), exact
clearance above the robot radius (check_path). ``--policy``, ``--frame``, ``--maxiter``, ``--insert-*`` set the
switches of h6-experiments.patch (applied to main at fa29c52); ``--margin`` sets ``planner.LAZY_CLASS_MARGIN``;
``--optimizer`` and ``--max-knots`` the params.
"""

import argparse
import statistics
import time

import numpy as np

from planner_core import kernels
from planner_core.optimisation import optimizer as opt
from planner_core.planner import plan
from planner_core.roadmap.voronoi import build_graph
from planner_core.world.geometry import polyline_length
from planner_core.world.obstacles import World
from planner_core.world.safety import check_path
from service.scenes import read_scenario, with_overrides

ap = argparse.ArgumentParser()
ap.add_argument("scenes", nargs="+")
ap.add_argument("--policy", default=None)
ap.add_argument("--times", type=int, default=0)
ap.add_argument("--detail", action="store_true")
ap.add_argument("--frame", type=float, default=None)
ap.add_argument("--frame-maxiter", type=int, default=60)
ap.add_argument("--margin", type=float, default=None)
ap.add_argument("--maxiter", type=int, default=None)
ap.add_argument("--optimizer", default=None)
ap.add_argument("--max-knots", type=int, default=None)
ap.add_argument("--insert-maxiter", type=int, default=60)
ap.add_argument("--insert-ftol", type=float, default=1e-6)
a = ap.parse_args()
if a.policy is not None:
    opt.KNOT_POLICY = a.policy
    opt.INSERT_MAXITER, opt.INSERT_FTOL = a.insert_maxiter, a.insert_ftol
if a.maxiter is not None:
    opt.GRAD_MAXITER = a.maxiter
if a.frame is not None:
    opt.FRAME_TANGENT, opt.FRAME_MAXITER = a.frame, a.frame_maxiter
if a.margin is not None:
    import planner_core.planner as planner_module
    planner_module.LAZY_CLASS_MARGIN = a.margin
kernels.warm_up()
tot = {3: 0, 1: 0}
for f in a.scenes:
    sc = read_scenario(f)
    world = World.from_scenario(sc)
    s, g = np.asarray(sc.start, float), np.asarray(sc.goal, float)
    p = with_overrides(sc.params, method="smart")
    if a.optimizer:
        p = p.model_copy(update={"optimizer": a.optimizer})
    if a.max_knots:
        p = p.model_copy(update={"max_knots": a.max_knots})
    graph = build_graph(world)
    row = [f.split("/")[-1].removesuffix(".json")]
    for k in (3, 1):
        pk = p.model_copy(update={"homotopies": k})
        out = plan(world, s, g, pk, graph=graph)
        tot[k] += out.evaluations
        if k == 3:
            if len(out.path):
                lr = polyline_length(out.path)
                clr = check_path(world, out.path).min_clearance
                row += [out.status.value, f"{lr:.4f}", f"{clr:.4g}", f"F={out.cost.total:.5f}" if out.cost else "-"]
            else:
                row += [out.status.value, "-", "-", "-"]
            if a.detail:
                for r in out.history:
                    print("   hist", r.candidate, r.iteration, len(r.via_points), f"F={r.terms.total:.5f}",
                          f"R+L={r.terms.R + r.terms.L:.5f}", r.evaluations, f"clr={r.min_clearance:.4f}", r.feasible)
                for c in out.candidates:
                    print("   cand", c.iterations, c.evaluations, c.valid, c.cost.total if c.cost else None,
                          c.min_clearance, c.message[:40])
        row.append(f"evals K={k} {out.evaluations} it {out.iterations}")
    if a.times:
        ts = {3: [], 1: []}
        cpu = {3: [], 1: []}
        for _ in range(a.times):
            for k in (3, 1):
                pk = p.model_copy(update={"homotopies": k})
                t0, c0 = time.perf_counter(), time.process_time()
                plan(world, s, g, pk, graph=graph)
                ts[k].append((time.perf_counter() - t0) * 1e3)
                cpu[k].append((time.process_time() - c0) * 1e3)
        row += [f"K3 {statistics.median(ts[3]):.2f} ms (cpu {statistics.median(cpu[3]):.2f})",
                f"K1 {statistics.median(ts[1]):.2f} ms (cpu {statistics.median(cpu[1]):.2f})"]
    print("  ".join(row), flush=True)
print("total evals K=3", tot[3], "K=1", tot[1])
