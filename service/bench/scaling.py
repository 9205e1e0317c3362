"""How the warm query's time grows (``splinenav bench scaling``): with circles far from the route, and with
the route's length.

Issue 11 asks that a warm query's time grow with the route's length and turns, not with the world's circle
count. Two series, both forests at forest_200's density (200 circles per 100 x 100, r 0.5-2.5, robot 0.5):

- ``far``: the same 100 x 100 forest, start (2, 2), goal (98, 98), in a workspace 100 wide whose band
  y 100-150 is empty, and ``N`` more circles above y = 150 (a strip as long as N needs). The route and its
  neighbourhood are the same for every N; only the world grows.
- ``length``: a strip 100 wide and ``L`` long, start and goal 2 from its two ends: the route grows with L
  (and its turns with it), the density stays.

Each row: circles, graph vertices, the warm smart query (graph built, K = 3 and K = 1) median over
``--repeat`` runs, its path length, and for ``far`` the ratio to N = 0 and whether the path is the same.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from planner_core import kernels
from planner_core.planner import plan
from planner_core.roadmap.voronoi import build_graph
from planner_core.world.geometry import polyline_length
from planner_core.world.obstacles import World
from schemas import PlannerParams
from service.bench import emit_rows, standalone

DENSITY = 200 / 100.0**2  # circles per unit area, as forest_200
WIDTH = 100.0


def _circles(rng: np.random.Generator, n: int, y0: float, y1: float,
             keep_free: list[tuple[float, float]]) -> np.ndarray:
    """``n`` circles (r 0.5-2.5) in the band ``y0 <= y <= y1`` of the strip, none within 1.5 + r of a point of
    ``keep_free``."""
    out: list[np.ndarray] = []
    while sum(len(o) for o in out) < n:
        xy = np.column_stack((rng.uniform(0, WIDTH, 2 * n + 16), rng.uniform(y0, y1, 2 * n + 16)))
        r = rng.uniform(0.5, 2.5, len(xy))
        ok = np.ones(len(xy), bool)
        for p in keep_free:
            ok &= np.hypot(*(xy - p).T) > r + 1.5
        out.append(np.column_stack((xy[ok], r[ok])))
    return np.vstack(out)[:n] if n else np.zeros((0, 3))


def far_world(extra: int, seed: int = 200) -> tuple[World, np.ndarray, np.ndarray]:
    """The 100 x 100 forest with ``extra`` circles above y = 150 (none: the strip ends at y = 150)."""
    rng = np.random.default_rng(seed)
    start, goal = np.array([2.0, 2.0]), np.array([98.0, 98.0])
    near = _circles(rng, 200, 0.0, 100.0, [tuple(start), tuple(goal)])
    height = extra / (DENSITY * WIDTH)
    far = _circles(np.random.default_rng(seed + 1), extra, 150.0, 150.0 + height, [])
    top = 150.0 + max(height, 0.0)
    return World(np.vstack([near, far]), np.array([0.0, 0.0, WIDTH, top]), 0.5), start, goal


def strip_world(length: float, seed: int = 200) -> tuple[World, np.ndarray, np.ndarray]:
    """A forest strip ``WIDTH`` x ``length``, start and goal 2 from its ends."""
    start, goal = np.array([WIDTH / 2, 2.0]), np.array([WIDTH / 2, length - 2.0])
    n = int(round(DENSITY * WIDTH * length))
    circles = _circles(np.random.default_rng(seed), n, 0.0, length, [tuple(start), tuple(goal)])
    return World(circles, np.array([0.0, 0.0, WIDTH, length]), 0.5), start, goal


def warm_times(world: World, start: np.ndarray, goal: np.ndarray, repeat: int) -> dict:
    graph = build_graph(world)
    row: dict = {"circles": world.n_circles, "graph_vertices": len(graph.used_vertices()),
                 "graph_build_ms": round(graph.build_ms, 1)}
    for k in (3, 1):
        params = PlannerParams(homotopies=k)
        times, out = [], None
        for _ in range(repeat):
            t0 = time.perf_counter()
            out = plan(world, start, goal, params, graph=graph)
            times.append((time.perf_counter() - t0) * 1e3)
        row[f"warm_k{k}_ms"] = round(statistics.median(times), 2)
        row[f"status_k{k}"] = out.status.value
        if k == 3:
            row["path_length"] = round(polyline_length(out.path), 4) if len(out.path) else None
    return row


def run(series: str, sizes: list[float], repeat: int) -> list[dict]:
    kernels.warm_up()
    rows = []
    base = None
    for size in sizes:
        world, start, goal = far_world(int(size)) if series == "far" else strip_world(size)
        row = {"series": series, "size": size, **warm_times(world, start, goal, repeat)}
        if series == "far":
            base = base or row
            row["k3_vs_none"] = round(row["warm_k3_ms"] / base["warm_k3_ms"], 2)
            row["k1_vs_none"] = round(row["warm_k1_ms"] / base["warm_k1_ms"], 2)
            row["same_path"] = row["path_length"] == base["path_length"]
        rows.append(row)
    return rows


def _arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("--series", choices=("far", "length", "both"), default="both")
    p.add_argument("--far", default="0,800,3200,12800", help="extra far circles per row (0,800,3200,12800)")
    p.add_argument("--lengths", default="100,200,400,800", help="strip lengths per row (100,200,400,800)")
    p.add_argument("--repeat", type=int, default=5)
    return p


def add_parser(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """``splinenav bench scaling`` (also ``python -m service.bench.scaling``); prints JSON lines."""
    p = sub.add_parser("scaling", parents=[common], help="warm query time against far circles and route length",
                       description=__doc__)
    _arguments(p).set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    rows = []
    if args.series in ("far", "both"):
        rows += run("far", [float(x) for x in args.far.split(",")], args.repeat)
    if args.series in ("length", "both"):
        rows += run("length", [float(x) for x in args.lengths.split(",")], args.repeat)
    return emit_rows(args, rows)


def main(argv: list[str] | None = None) -> int:
    return standalone(_arguments, _run, __doc__, argv)


if __name__ == "__main__":
    raise SystemExit(main())
