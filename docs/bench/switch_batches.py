"""Obstacle batches of the load bench's fleet, in process: 32 robots on ``bench_service.forest()``, six movers
at 4 units/s, a batch every 0.2 s, the living world in defer mode (the daemon's), every pending replan run
between batches. Prints each batch's CPU time and each quick switch's CPU time from its batch's start (this
thread's CPU clock: the figures do not depend on what else the machine runs).

    PYTHONPATH=. python docs/bench/switch_batches.py [BATCHES]
"""

from __future__ import annotations

import sys
import time

import numpy as np

from planner_core import kernels
from planner_core.living import LivingWorld
from planner_core.world.obstacles import World
from schemas import AddCircle, MoveCircle, PlannerParams
from service.bench.worlds import forest, free_points

ROBOTS, MOVERS, RADIUS, SPEED, PERIOD = 32, 6, 2.0, 4.0, 0.2


def main(batches: int) -> None:
    kernels.warm_up()
    sc = forest()
    rr, b = sc.robot_radius, np.asarray(sc.bounds, float)
    rng = np.random.default_rng(1)
    pool = free_points(sc, 3000, 1)
    pos = pool[rng.choice(len(pool), ROBOTS, replace=False)]
    keep_off = (RADIUS + rr) * 1.5
    lw = LivingWorld(World.from_scenario(sc))
    mrng = np.random.default_rng(1001)
    movers: list[np.ndarray] = []
    while len(movers) < MOVERS:
        p = mrng.uniform(b[:2] + RADIUS, b[2:] - RADIUS)
        if np.hypot(*(pos - p).T).min() > keep_off:
            movers.append(p)
    mpos = np.array(movers)
    angle = mrng.uniform(0, 2 * np.pi, MOVERS)
    mvel = SPEED * np.column_stack([np.cos(angle), np.sin(angle)])
    lw.apply([AddCircle(op="add", id=f"mover-{k}", circle=(float(x), float(y), RADIUS))
              for k, (x, y) in enumerate(mpos)], defer=True)
    for i in range(ROBOTS):
        far = pool[np.hypot(*(pool - pos[i]).T) > 30]
        lw.set_goal(f"r{i}", pos[i], far[rng.integers(len(far))], None, PlannerParams(), defer=True)
    for rid in list(lw.robots):
        lw.run_pending(rid)
    batch_ms: list[float] = []
    switch_ms: list[float] = []
    lo, hi = b[:2] + RADIUS, b[2:] - RADIUS
    for _ in range(batches):
        new = mpos + mvel * PERIOD
        below, above = new < lo, new > hi
        new = np.where(below, 2 * lo - new, np.where(above, 2 * hi - new, new))
        mvel = np.where(below | above, -mvel, mvel)
        d = np.hypot(new[:, None, 0] - pos[None, :, 0], new[:, None, 1] - pos[None, :, 1])
        skip = (d < keep_off).any(axis=1)
        new[skip], mvel[skip] = mpos[skip], -mvel[skip]
        mpos = new
        ops = [MoveCircle(op="move", id=f"mover-{k}", circle=(float(x), float(y), RADIUS)) for k, (x, y) in
               enumerate(new)]
        t0 = time.thread_time()
        report = lw.apply(ops, on_switch=lambda _r, t0=t0: switch_ms.append((time.thread_time() - t0) * 1e3),
                          defer=True)
        batch_ms.append((time.thread_time() - t0) * 1e3)
        for rid in report.pending:
            lw.run_pending(rid)
    for name, v in (("batch", batch_ms), ("quick switch from its batch's start", switch_ms)):
        a = np.asarray(v)
        print(f"{name}: {len(a)}, CPU ms p50 {np.percentile(a, 50):.1f} p99 {np.percentile(a, 99):.1f} "
              f"max {a.max():.1f}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 150)
