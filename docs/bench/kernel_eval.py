"""CPU time of one evaluation of the compiled cost kernel (F and its gradient), on the real inputs of a warm
smart plan (K=1), so two trees can be compared.

    PYTHONPATH=. python docs/bench/kernel_eval.py [--calls N] [--repeat R] SCENE.json [SCENE.json ...]

One warm plan per scene records every ``kernels_jit.spline_lbfgs`` call (its arguments and the optimiser's
state on entry). Then, per scene:

- ``kernel``: ``cost_kernel`` with the gradient, called N times in a row by a compiled loop (no Python
  dispatch in the time) on the knot values of each recorded basis; time per call over all bases.
- ``kept``: the same with the workspace (and, since session 5, the basis's layout, ``cost_layout``) made once
  before the loop, as the optimiser keeps them: ``cost_eval`` alone.
- ``lbfgs``: every recorded ``spline_lbfgs`` call replayed from its recorded state (the same iterates as in
  the plan), time per cost evaluation, the L-BFGS steps included: what the optimiser costs per evaluation.

CPU time of this thread (``time.thread_time``); each figure is the median of R runs, printed with its min and
max. Also the samples per evaluation and ns per sample. The cost kernel's public signature is what is timed
(``cost_kernel``, which since session 4 allocates its workspace on each call; ``spline_lbfgs`` keeps one per
call), so the same script runs on a tree before and after a kernel change. The machine is shared: run the two
trees interleaved (before, after, before, after) and compare medians.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from numba import njit

from planner_core import kernels
from planner_core.planner import plan
from planner_core.roadmap.voronoi import build_graph
from planner_core.world.obstacles import World
from service.scenes import read_scenario, with_overrides

N_HEAD = 5  # cost_kernel's arguments before the knot values (piece, coef, slopes, band, wt)


def record(path: str) -> list[tuple]:
    """The arguments of every ``spline_lbfgs`` call of one warm smart plan at K=1 (state copied on entry)."""
    sc = read_scenario(path)
    params = with_overrides(sc.params, method="smart").model_copy(update={"homotopies": 1})
    world = World.from_scenario(sc)
    s, g = np.asarray(sc.start, float), np.asarray(sc.goal, float)
    graph = build_graph(world)
    plan(world, s, g, params, graph=graph)  # warm: the caches of the plan itself
    jit = kernels.active()
    inner = jit.spline_lbfgs
    calls: list[tuple] = []

    def spy(*a):  # noqa: ANN001, ANN202
        calls.append(tuple(x.copy() if isinstance(x, np.ndarray) else x for x in a))
        return inner(*a)

    jit.spline_lbfgs = spy
    try:
        plan(world, s, g, params, graph=graph)
    finally:
        jit.spline_lbfgs = inner
    return calls


def make_loop(kernel):  # noqa: ANN001, ANN201
    """A compiled loop of ``n`` calls of ``kernel`` (the Python call's overhead out of the time)."""

    @njit(nogil=True)
    def loop(n, piece, coef, slopes, band, wt, y, origin, cell, nx, ny, table, cx, cy, cr, inv_inf, cap,  # noqa: ANN001, ANN202
             bounds, rr, l0, g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin, out, grad):
        for _ in range(n):
            kernel(piece, coef, slopes, band, wt, y, origin, cell, nx, ny, table, cx, cy, cr, inv_inf, cap,
                   bounds, rr, l0, g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin, True, out, grad)

    return loop


def split(call: tuple) -> tuple[tuple, np.ndarray, tuple, tuple]:
    """A ``spline_lbfgs`` call's arguments as (cost kernel head, base knot values, cost kernel tail, rest)."""
    head = call[:N_HEAD]
    base = call[N_HEAD]
    tail = call[N_HEAD + 2:N_HEAD + 2 + 23]
    rest = call[N_HEAD + 2 + 23:]
    return head, base, tail, rest


def make_kept_loop(jit):  # noqa: ANN001, ANN201
    """A compiled loop of ``n`` calls of ``cost_eval`` in one workspace (and layout, where the tree has it)."""
    eval_ = jit.cost_eval
    workspace = jit.cost_workspace
    layout = getattr(jit, "cost_layout", None)
    if layout is None:  # before session 5: (work, knot, near), no layout
        @njit(nogil=True)
        def loop(n, piece, coef, slopes, band, wt, y, origin, cell, nx, ny, table, cx, cy, cr, inv_inf, cap,  # noqa: ANN001, ANN202
                 bounds, rr, l0, g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin, out, grad):
            work, knot, near = workspace(len(piece), y.shape[0], table.shape[1])
            for _ in range(n):
                eval_(piece, coef, slopes, band, wt, y, origin, cell, nx, ny, table, cx, cy, cr, inv_inf, cap,
                      bounds, rr, l0, g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin, True, out, grad,
                      work, knot, near)
        return loop

    @njit(nogil=True)
    def loop(n, piece, coef, slopes, band, wt, y, origin, cell, nx, ny, table, cx, cy, cr, inv_inf, cap,  # noqa: ANN001, ANN202, F811
             bounds, rr, l0, g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin, out, grad):
        work, knot, near, kv = workspace(len(piece), y.shape[0], table.shape[1])
        coef_t, starts = layout(piece, coef, y.shape[0])
        for _ in range(n):
            eval_(piece, coef, slopes, band, wt, y, origin, cell, nx, ny, table, cx, cy, cr, inv_inf, cap,
                  bounds, rr, l0, g1, g2, g3, g4, alpha, paper, steep, beta, bweight, bmargin, True, out, grad,
                  work, knot, near, kv, coef_t, starts)
    return loop


def kernel_time(loop, calls: list[tuple], n: int) -> float:  # noqa: ANN001
    """Seconds per cost kernel call, over the distinct bases of ``calls`` (each ``n`` times)."""
    seen: set[tuple] = set()
    total, count = 0.0, 0
    for call in calls:
        head, base, tail, _ = split(call)
        key = (len(head[0]), len(base), float(head[1].sum()))
        if key in seen:
            continue
        seen.add(key)
        out = np.empty(8)
        grad = np.empty_like(base)
        t = time.thread_time()
        loop(n, *head, base, *tail, out, grad)
        total += time.thread_time() - t
        count += n
    return total / count


def lbfgs_time(jit, calls: list[tuple]) -> tuple[float, int]:  # noqa: ANN001
    """Seconds per evaluation of the replayed ``spline_lbfgs`` calls, and the evaluations replayed."""
    total, evals = 0.0, 0
    e = jit.LBI_EVALS
    for call in calls:
        args = tuple(x.copy() if isinstance(x, np.ndarray) else x for x in call)
        ist = args[N_HEAD + 2 + 23 + 4]  # (after the cost's tail: vec, s_mem, y_mem, rho, ist)
        before = int(ist[e])
        t = time.thread_time()
        jit.spline_lbfgs(*args)
        total += time.thread_time() - t
        evals += int(ist[e]) - before
    return total / max(evals, 1), evals


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("scenes", nargs="+")
    ap.add_argument("--calls", type=int, default=2000, help="kernel calls per basis and run")
    ap.add_argument("--repeat", type=int, default=5, help="runs; the median is printed")
    a = ap.parse_args()
    kernels.warm_up()
    jit = kernels.active()
    loop = make_loop(jit.cost_kernel)
    kept_loop = make_kept_loop(jit)
    for path in a.scenes:
        calls = record(path)
        name = path.split("/")[-1].removesuffix(".json")
        if not calls:
            print(f"{name:14s} no optimiser calls")
            continue
        head, base, tail, _ = split(calls[-1])
        loop(1, *head, base, *tail, np.empty(8), np.empty_like(base))  # compile for these types
        kept_loop(1, *head, base, *tail, np.empty(8), np.empty_like(base))
        samples = [len(split(c)[0][0]) for c in calls]
        bases = len({(len(split(c)[0][0]), len(split(c)[1]), float(split(c)[0][1].sum())) for c in calls})
        ker = [kernel_time(loop, calls, max(1, a.calls // bases)) for _ in range(a.repeat)]
        kept = [kernel_time(kept_loop, calls, max(1, a.calls // bases)) for _ in range(a.repeat)]
        lb = [lbfgs_time(jit, calls) for _ in range(a.repeat)]
        evals = lb[0][1]
        lbt = [x[0] for x in lb]
        mean_s = statistics.mean(samples)
        mk, ml = statistics.median(ker) * 1e6, statistics.median(lbt) * 1e6
        mkept = statistics.median(kept) * 1e6
        print(f"{name:14s} kernel {mk:6.2f} us/eval ({min(ker) * 1e6:6.2f}-{max(ker) * 1e6:6.2f}) "
              f"{mk * 1e3 / mean_s:5.1f} ns/sample   kept {mkept:6.2f} us/eval   "
              f"lbfgs {ml:6.2f} us/eval ({min(lbt) * 1e6:6.2f}-"
              f"{max(lbt) * 1e6:6.2f}, {evals} evals)   {bases} bases, {mean_s:.0f} samples", flush=True)


if __name__ == "__main__":
    main()
