"""H6's trace: F along every compiled L-BFGS run of a warm K=3 plan (iterations 0, 5, 10, ..., end).

    PYTHONPATH=<tree> python docs/bench/session4/h6_trace.py SCENE.json [K]
"""

import sys

import numpy as np

from planner_core import kernels
from planner_core.optimisation import optimizer as opt
from planner_core.planner import plan
from planner_core.roadmap.voronoi import build_graph
from planner_core.world.obstacles import World
from service.scenes import read_scenario, with_overrides

kernels.warm_up()
jit = kernels.active()
sc = read_scenario(sys.argv[1])
K = int(sys.argv[2]) if len(sys.argv) > 2 else 3
world = World.from_scenario(sc)
s, g = np.asarray(sc.start, float), np.asarray(sc.goal, float)
graph = build_graph(world)
p = with_overrides(sc.params, method="smart").model_copy(update={"homotopies": K})
orig = opt._compiled_lbfgs


def traced(cost, basis, points, sigma, maxiter, deadline, interrupt, ftol=1e-6):
    head, tail = cost.kernel_arguments(basis)
    base = kernels.arg(points)
    n = 2 * (len(points) - 2)
    vec = np.zeros((5, n))
    s_mem, y_mem, rho = np.zeros((10, n)), np.zeros((10, n)), np.zeros((2, 10))
    ist = np.zeros(10, dtype=np.int64)
    ist[jit.LBI_MAXITER], ist[jit.LBI_MAXLS] = maxiter, 20
    fst = np.zeros(17)
    fst[jit.LBF_FTOL], fst[jit.LBF_GTOL] = ftol, 1e-6
    fs, last = [], -1
    while True:
        st = jit.spline_lbfgs(*head, base, sigma, *tail, vec, s_mem, y_mem, rho, ist, fst, 1)
        if ist[jit.LBI_ITER] != last:
            last = ist[jit.LBI_ITER]
            y = base.copy()
            y[1:-1] += sigma * vec[jit.LB_X].reshape(-1, 2)
            t = cost.terms(basis, y)
            fs.append((float(fst[jit.LBF_F]), t.R + t.L))
        if st != jit.LB_RUNNING:
            break
    marks = [i for i in range(0, len(fs), 5)] + [len(fs) - 1]
    print(f"  n={n // 2:3d} st={st} it={len(fs) - 1:3d} ev={int(ist[jit.LBI_EVALS]):3d} F:",
          " ".join(f"{fs[i][0]:.5f}" for i in marks))
    print("                            R+L:", " ".join(f"{fs[i][1]:.4f}" for i in marks))
    y = base.copy()
    y[1:-1] += sigma * vec[jit.LB_X].reshape(-1, 2)
    return y, int(ist[jit.LBI_EVALS])


opt._compiled_lbfgs = traced
out = plan(world, s, g, p, graph=graph)
for r in out.history:
    print("hist", r.candidate, r.iteration, f"F={r.terms.total:.5f} R+L={r.terms.R + r.terms.L:.5f}",
          r.evaluations, f"clr={r.min_clearance:.4f}")
print("chosen", out.chosen, "evals", out.evaluations)
