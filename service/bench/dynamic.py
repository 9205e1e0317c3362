"""``splinenav bench dynamic``: the living world's costs: incremental updates, class switches, K classes.

For every scene, in one run:
- ``update_ms``: one circle added, moved or removed (cycling, fixed seed; ``--updates`` of them), median of the
  obstacle-table, world-snapshot and incremental Voronoi update, against ``rebuild_ms``, the median full graph
  build of every fourth of the same worlds (built after the updates); the summary line below the table gives
  the median, 90th percentile and mean update, the ratio, and issue 11's target (<= 1 ms and >= 50x a
  rebuild, at 1000 circles);
- ``switch_ms`` / ``refine_ms``: a circle dropped on the middle of the robot's current path, median time to
  the first valid path of another class and to the refined path (the blocking circle is removed again
  between runs);
- one row per K in ``ks``: a warm plan's time and the number of distinct valid classes it found.
"""

from __future__ import annotations

import argparse
import math
import statistics
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from planner_core import kernels
from planner_core.living import LivingWorld
from planner_core.roadmap.voronoi import VoronoiGraph
from planner_core.world.obstacles import World
from schemas import AddCircle, MoveCircle, PlannerParams, RemoveCircle
from service.scenes import InputError, read_scenario, scene_files
from service.views.report import emit


@dataclass(frozen=True)
class DynamicRow:
    scene: str
    k: int
    classes_found: int
    plan_ms: float  # warm plan with K classes
    update_ms: float
    rebuild_ms: float
    speedup: float  # rebuild_ms / update_ms
    switch_ms: float
    refine_ms: float
    switches: int  # blocked runs that switched class
    update_p90_ms: float
    update_mean_ms: float
    updates: int  # one-circle updates measured
    circles: int  # in the scene

    def as_json(self) -> dict:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in asdict(self).items()}


def _median(values: Sequence[float]) -> float:
    return statistics.median(values) if values else math.nan


@dataclass(frozen=True)
class UpdateTimes:
    """One-circle updates of a scene: their times, and full rebuilds of some of the same worlds."""

    updates: list[float]
    rebuilds: list[float]

    @property
    def median(self) -> float:
        return _median(self.updates)

    @property
    def p90(self) -> float:
        return float(np.percentile(self.updates, 90)) if self.updates else math.nan

    @property
    def mean(self) -> float:
        return statistics.fmean(self.updates) if self.updates else math.nan

    @property
    def rebuild(self) -> float:
        return _median(self.rebuilds)


def measure_updates(living: LivingWorld, count: int, rng: np.random.Generator, rebuild_every: int = 4) -> UpdateTimes:
    """Incremental one-circle updates (add, move, remove in turn) and full rebuilds of every
    ``rebuild_every``-th of the same worlds (at least three)."""
    world = living.world
    lo, hi = world.bounds[:2], world.bounds[2:]
    radii = world.circles[:, 2] if world.n_circles else np.array([world.robot_radius * 2])
    updates, rebuilds = [], []
    snapshots: list[tuple[np.ndarray, tuple[str, ...]]] = []
    added: list[str] = []
    for i in range(count):
        kind = ("add", "move", "remove")[i % 3]
        if kind == "add" or not added:
            cid = f"bench-{i}"
            op = AddCircle(op="add", id=cid, circle=(*rng.uniform(lo, hi), float(rng.choice(radii))))
            added.append(cid)
        elif kind == "move":
            op = MoveCircle(op="move", id=added[-1], circle=(*rng.uniform(lo, hi), float(rng.choice(radii))))
        else:
            op = RemoveCircle(op="remove", id=added.pop())
        updates.append(living.apply([op]).update_ms)
        if i % rebuild_every == 0 or count - i <= 3 - len(snapshots):
            w = living.world
            snapshots.append((w.circles.copy(), w.ids))
    # The rebuilds after the updates: a 100-200 ms build between two updates leaves the next one cold caches
    # (about 20 % slower at 1000 circles), which is the rebuild's cost, not the update's.
    for circles, ids in snapshots:  # from scratch: a fresh snapshot, none of its indexes computed yet
        fresh = World(circles, world.bounds, world.robot_radius, ids)
        rebuilds.append(VoronoiGraph(fresh, living.graph.spacing).build_ms)
    for cid in added:  # leave the world as it was
        living.apply([RemoveCircle(op="remove", id=cid)])
    return UpdateTimes(updates, rebuilds)


def measure_switches(living: LivingWorld, start: np.ndarray, goal: np.ndarray, params: PlannerParams,
                     repeat: int) -> tuple[float, float, int]:
    """Drop a circle on the current path (at several places along it), time the repair, remove it again."""
    rr = living.world.robot_radius
    switch, refine, switched = [], [], 0
    for i in range(repeat):
        first = living.set_goal("bench", start, goal, rr, params)
        if not len(first.path):
            break
        frac = 0.3 + 0.4 * (i / max(repeat - 1, 1))
        arc = np.concatenate([[0], np.cumsum(np.hypot(*np.diff(first.path, axis=0).T))])
        at = np.array([np.interp(frac * arc[-1], arc, first.path[:, 0]),
                       np.interp(frac * arc[-1], arc, first.path[:, 1])])
        clearance = float(living.world.clearance(at[None])[0])
        radius = max(min(clearance - rr * 0.5, 6 * rr), rr)  # blocks the path, does not swallow obstacles
        report = living.apply([AddCircle(op="add", id="bench-block", circle=(*at, radius))])
        repair = report.repairs[0]
        if repair.switch_ms is not None:
            switch.append(repair.switch_ms)
            refine.append(repair.refine_ms)
            switched += int(repair.switched)
        living.apply([RemoveCircle(op="remove", id="bench-block")])
    living.robots.pop("bench", None)
    return _median(switch), _median(refine), switched


def run_dynamic(paths: Sequence[Path], repeat: int, ks: Sequence[int] = (1, 3, 5),
                updates: int | None = None) -> list[DynamicRow]:
    kernels.warm_up()  # as the daemon does at start: the times are a running planner's
    rows: list[DynamicRow] = []
    rng = np.random.default_rng(0)
    for path in tqdm(paths, desc="bench --dynamic", unit="scene", disable=None):
        scenario = read_scenario(path)
        living = LivingWorld(World.from_scenario(scenario))
        start, goal = np.asarray(scenario.start, float), np.asarray(scenario.goal, float)
        times = measure_updates(living, updates or _default_updates(repeat), rng)
        update_ms, rebuild_ms = times.median, times.rebuild
        switch_ms, refine_ms, switches = measure_switches(living, start, goal, scenario.params, repeat)
        for k in ks:
            params = scenario.params.model_copy(update={"homotopies": k})
            plan_times, classes = [], 0
            for _ in range(repeat):
                out = living.plan(start, goal, params)
                plan_times.append(out.time_ms)
                classes = len({c.homotopy for c in out.candidates if c.valid})
            rows.append(DynamicRow(scenario.name or path.stem, k, classes, _median(plan_times), update_ms,
                                   rebuild_ms, rebuild_ms / update_ms if update_ms else math.nan, switch_ms,
                                   refine_ms, switches, times.p90, times.mean, len(times.updates),
                                   len(scenario.circles)))
    return rows


UPDATE_TARGET_MS, UPDATE_TARGET_RATIO = 1.0, 50.0
"""Issue 11's target for a one-circle update of the living world at 1000 circles."""


def _default_updates(repeat: int) -> int:
    return max(20 * repeat, 60)


def format_dynamic(rows: Sequence[DynamicRow], repeat: int) -> str:
    head = (f"{'scene':22s} {'K':>2s} {'classes':>7s} {'plan ms':>9s} {'update ms':>9s} {'rebuild ms':>10s} "
            f"{'speedup':>7s} {'switch ms':>9s} {'refine ms':>9s}")
    updates = rows[0].updates if rows else _default_updates(repeat)
    lines = [f"medians over {repeat} run(s) per scene (updates: {updates})", head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r.scene:22s} {r.k:2d} {r.classes_found:7d} {r.plan_ms:9.1f} {r.update_ms:9.2f} "
                     f"{r.rebuild_ms:10.1f} {r.speedup:6.1f}x {r.switch_ms:9.1f} {r.refine_ms:9.1f}")
    lines.append("")
    lines.append(f"one-circle updates (add, move, remove in turn): median / p90 / mean ms, ratio of the median "
                 f"rebuild; target <= {UPDATE_TARGET_MS:g} ms and >= {UPDATE_TARGET_RATIO:g}x at 1000 circles")
    for r in {row.scene: row for row in rows}.values():
        met = r.update_ms <= UPDATE_TARGET_MS and r.speedup >= UPDATE_TARGET_RATIO
        verdict = ("met" if met else "missed") if r.circles >= 1000 else "-"
        lines.append(f"{r.scene:22s} {r.circles:5d} circles {r.update_ms:6.2f} / {r.update_p90_ms:5.2f} / "
                     f"{r.update_mean_ms:5.2f} ms  rebuild {r.rebuild_ms:7.1f} ms {r.speedup:6.1f}x  {verdict}")
    return "\n".join(lines) + "\n"


def add_parser(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """``splinenav bench dynamic``."""
    p = sub.add_parser("dynamic", parents=[common], help="the living world: updates, class switches, K classes",
                       description="Incremental one-circle updates against rebuilds, blocked paths switched to "
                                   "another class and refined, warm plans with K = 1, 3, 5.")
    p.add_argument("paths", nargs="+", metavar="DIR-OR-FILE", help="scenario files, or directories of them")
    p.add_argument("--repeat", type=int, default=3, help="repetitions per measure (default: 3)")
    p.add_argument("--updates", type=int, default=None, metavar="N",
                   help="one-circle updates per scene (default: 20 x --repeat, at least 60)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if args.repeat < 1:
        raise InputError(f"--repeat must be >= 1, got {args.repeat}")
    if args.updates is not None and args.updates < 3:
        raise InputError(f"--updates must be >= 3, got {args.updates}")
    rows = run_dynamic(scene_files(args.paths), args.repeat, updates=args.updates)
    emit(args, [r.as_json() for r in rows], format_dynamic(rows, args.repeat))
    return 0
