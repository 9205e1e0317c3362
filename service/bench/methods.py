"""``splinenav bench``: time the planner and the Voronoi graph build on scenario files.

This is the methods table (our methods and optimizers against each other); ``bench --peers`` compares with
other planners against exact references and lives in ``service.bench.compare``.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import get_args

import numpy as np
from tqdm import tqdm

from planner_core import kernels
from planner_core.planner import PlanOutcome, plan
from planner_core.roadmap.voronoi import build_graph
from planner_core.world.obstacles import World
from schemas import PlannerParams, Scenario
from schemas.params import Method, Optimizer
from service.scenes import InputError, comma_list, read_scenario, scene_files, with_overrides
from service.views.report import emit, fmt_number


@dataclass(frozen=True)
class BenchRow:
    """One scene x method x optimizer, over ``repeat`` cold plans (a fresh World each time)."""

    scene: str
    method: str
    optimizer: str
    status: str
    median_ms: float
    max_ms: float
    iterations: int
    evaluations: int
    length: float | None
    min_clearance: float | None
    graph_ms: float

    def as_json(self) -> dict:
        """Plain JSON values: non-finite numbers become null (JSON has no inf)."""
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in asdict(self).items()}


def _timed_plan(scenario: Scenario, params: PlannerParams) -> tuple[float, PlanOutcome]:
    world = World.from_scenario(scenario)  # outside the timer: building the world is not planning
    start, goal = np.asarray(scenario.start, float), np.asarray(scenario.goal, float)
    t0 = time.perf_counter()
    outcome = plan(world, start, goal, params)
    return (time.perf_counter() - t0) * 1e3, outcome


def graph_build_ms(scenario: Scenario, repeat: int, progress: tqdm | None = None) -> float:
    """Median wall-clock time of ``build_graph`` alone, each on a fresh World."""
    times = []
    for _ in range(repeat):
        world = World.from_scenario(scenario)
        t0 = time.perf_counter()
        build_graph(world)
        times.append((time.perf_counter() - t0) * 1e3)
        if progress is not None:
            progress.update()
    return statistics.median(times)


def bench_scene(
    name: str,
    scenario: Scenario,
    methods: Sequence[str],
    optimizers: Sequence[str],
    repeat: int,
    progress: tqdm | None = None,
    weights: str | None = None,
) -> list[BenchRow]:
    """All method x optimizer rows of one scene; the scene's own params are the base, ``weights`` on top."""
    graph_ms = graph_build_ms(scenario, repeat, progress)
    rows = []
    for method in methods:
        for optimizer in optimizers:
            params = with_overrides(scenario.params, method=method, optimizer=optimizer, weights=weights)
            runs = []
            for _ in range(repeat):
                runs.append(_timed_plan(scenario, params))
                if progress is not None:
                    progress.update()
            times = [ms for ms, _ in runs]
            first = runs[0][1]
            statuses = list(dict.fromkeys(o.status.value for _, o in runs))  # differing repeats are shown
            rows.append(
                BenchRow(
                    scene=name,
                    method=method,
                    optimizer=optimizer,
                    status="/".join(statuses),
                    median_ms=statistics.median(times),
                    max_ms=max(times),
                    iterations=int(first.iterations),
                    evaluations=int(first.evaluations),
                    length=None if first.length is None else float(first.length),
                    min_clearance=None if first.min_clearance is None else float(first.min_clearance),
                    graph_ms=graph_ms,
                )
            )
    return rows


def run_bench(
    files: Sequence[Path],
    methods: Sequence[str],
    optimizers: Sequence[str],
    repeat: int,
    weights: str | None = None,
) -> list[BenchRow]:
    """Every file is read (and validated) before the first timing, so a bad file fails fast. The compiled
    kernels are loaded first, as the daemon does at start: the times are a running planner's."""
    kernels.warm_up()
    scenes = [(f.stem, read_scenario(f)) for f in files]
    total = len(scenes) * repeat * (1 + len(methods) * len(optimizers))
    rows: list[BenchRow] = []
    # On stderr, and only on a terminal (disable=None): CI logs stay free of carriage-return noise.
    with tqdm(total=total, desc="bench", unit="run", leave=False, disable=None) as progress:
        for name, scenario in scenes:
            progress.set_postfix_str(name)
            rows += bench_scene(name, scenario, methods, optimizers, repeat, progress, weights)
    return rows


_COLUMNS = ("method", "optimizer", "status", "median_ms", "max_ms", "iterations", "evaluations", "length",
            "min_clearance")


def format_table(rows: Sequence[BenchRow], repeat: int) -> str:
    """A table per scene, headed by the scene's graph build time."""
    out: list[str] = []
    for scene in dict.fromkeys(r.scene for r in rows):
        group = [r for r in rows if r.scene == scene]
        cells = [[_cell(r, c) for c in _COLUMNS] for r in group]
        widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(_COLUMNS)]
        out.append(f"{scene}")
        out.append(f"  voronoi graph build: median {group[0].graph_ms:.1f} ms over {repeat} run(s)")
        for row in [list(_COLUMNS), *cells]:
            out.append("  " + "  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)).rstrip())
        out.append("")
    return "\n".join(out).rstrip() + "\n"


def _cell(row: BenchRow, column: str) -> str:
    value = getattr(row, column)
    if column in ("median_ms", "max_ms"):
        return f"{value:.1f}"
    if isinstance(value, float) or value is None:
        return fmt_number(value)
    return str(value)


def method_options(p: argparse.ArgumentParser, methods: str = "original,smart") -> None:
    """The planner options the planner benchmarks share (methods, peers)."""
    p.add_argument("--methods", default=methods, help=f"comma list of original, smart (default: {methods})")
    p.add_argument("--repeat", type=int, default=3, help="cold plans per scene and method (default: 3)")
    p.add_argument("--weights", metavar="G1,G2,G3,G4", help="cost weights of T, R, L, A for our planners")


def checked_methods(args: argparse.Namespace) -> list[str]:
    """``--methods`` as a list, and ``--repeat`` and ``--weights`` checked before any timing (InputError)."""
    if args.repeat < 1:
        raise InputError(f"--repeat must be >= 1, got {args.repeat}")
    methods = comma_list(args.methods)
    unknown = [m for m in methods if m not in get_args(Method)]
    if unknown or not methods:
        raise InputError(f"--methods: expected a comma list of {', '.join(get_args(Method))}, "
                         f"got {','.join(methods) or '-'}")
    if args.weights is not None:
        with_overrides(PlannerParams(), weights=args.weights)  # a bad --weights fails before any timing
    return methods


def add_parser(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """``splinenav bench methods``."""
    p = sub.add_parser("methods", parents=[common], help="the methods and optimisers on scenario files",
                       description="Cold plans of every scene with every method and optimiser: time, iterations, "
                                   "evaluations, length, clearance.")
    p.add_argument("paths", nargs="+", metavar="DIR-OR-FILE", help="scenario files, or directories of them")
    method_options(p)
    p.add_argument("--optimizers", default="gradient,nelder-mead",
                   help="comma list of nelder-mead, window, gradient (default: gradient,nelder-mead)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    methods = checked_methods(args)
    optimizers = comma_list(args.optimizers)
    unknown = [o for o in optimizers if o not in get_args(Optimizer)]
    if unknown or not optimizers:
        raise InputError(f"--optimizers: expected a comma list of {', '.join(get_args(Optimizer))}, "
                         f"got {','.join(optimizers) or '-'}")
    rows = run_bench(scene_files(args.paths), methods, optimizers, args.repeat, weights=args.weights)
    emit(args, [r.as_json() for r in rows], format_table(rows, args.repeat))
    return 0
