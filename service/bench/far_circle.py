"""One far, large circle must not slow every clearance search (``python -m service.bench.far_circle``).

A seeded 1000-circle forest (r 0.5-2.5 in 300 x 300, robot radius 0.5, like ``forest_1000``), with and
without a circle ``[-100, -100, 100]`` outside the workspace that touches nothing. Timed: a plan with the
default parameters, an obstacle update (one circle moved, two robots with paths, deferred replans, as the
daemon runs it), building the world (compound obstacles included), and exact clearance / segment checks;
each the fastest of ``--repeat`` runs (5 for the update). ``python service/bench/far_circle.py`` with another
checkout first on PYTHONPATH measures that one's planner_core the same way.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from planner_core.living import LivingWorld
from planner_core.planner import plan
from planner_core.world.obstacles import World
from schemas import MoveCircle
from service.bench import emit_rows, standalone

FAR = (-100.0, -100.0, 100.0)


def forest(seed: int = 7, n: int = 1000, far: bool = False) -> World:
    rng = np.random.default_rng(seed)
    xy = rng.uniform(5, 295, (n, 2))
    keep = (np.hypot(*(xy - 3.0).T) > 8) & (np.hypot(*(xy - 297.0).T) > 8)  # start and goal free
    circles = np.column_stack((xy[keep], rng.uniform(0.5, 2.5, int(keep.sum()))))
    if far:
        circles = np.vstack([circles, FAR])
    return World(circles, np.array([0.0, 0.0, 300.0, 300.0]), 0.5)


def _ms(f, repeat: int) -> float:  # noqa: ANN001 - a callable
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        times.append((time.perf_counter() - t0) * 1e3)
    return min(times)  # the machine is shared: the fastest run is the least disturbed one


def measure(far: bool, repeat: int = 3) -> dict[str, float]:
    world = forest(far=far)
    rng = np.random.default_rng(1)
    pts = rng.uniform(0, 300, (20000, 2))
    a, b = rng.uniform(0, 300, (2000, 2)), rng.uniform(0, 300, (2000, 2))
    out = {"circles": world.n_circles,
           "world_build_ms": _ms(lambda: World(world.circles, world.bounds, 0.5).labels, repeat),
           "clearance_20k_points_ms": _ms(lambda: world.clearance(pts), repeat),
           "segment_clearance_2k_ms": _ms(lambda: world.segment_clearance(a, b), repeat),
           "plan_ms": _ms(lambda: plan(world, (3.0, 3.0), (297.0, 297.0)), repeat)}
    living = LivingWorld(world)
    living.set_goal("a", (3.0, 3.0), (297.0, 297.0), defer=True)
    living.set_goal("b", (3.0, 297.0), (297.0, 3.0), defer=True)
    ids = list(world.ids[:20])
    moves = iter(range(10**6))

    def update() -> None:
        k = next(moves)
        cid = ids[k % len(ids)]
        x, y, r = world.circles[world.index[cid]]
        living.apply([MoveCircle(op="move", id=cid, circle=(x + 0.1 * (k % 2), y, r))], defer=True)

    out["update_ms"] = _ms(update, 5 * repeat)
    return out


def _arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("--repeat", type=int, default=3)
    return p


def add_parser(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """``splinenav bench far-circle`` (also ``python -m service.bench.far_circle``); prints JSON lines."""
    p = sub.add_parser("far-circle", parents=[common], help="plans and updates with and without one far huge circle",
                       description=__doc__)
    _arguments(p).set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    rows = [{"far_circle": far, **measure(far, args.repeat)} for far in (False, True)]
    return emit_rows(args, rows)


def main(argv: list[str] | None = None) -> int:
    return standalone(_arguments, _run, __doc__, argv)


if __name__ == "__main__":
    raise SystemExit(main())
