"""``splinenav bench peers``: our planners against OMPL on the same scenes, measured against exact references.

Every scene gets two references from ``planner_core.optima``: the exact shortest path (``optimum_length``;
every length is reported as a ratio to it) and the largest achievable minimum clearance (``max_clearance``,
the Voronoi graph's bottleneck). Every path of every planner goes through the same exact check
(``planner_core.world.safety.check_path``); a run succeeds only with the right outcome for the scene: an exactly
valid path where one exists, a "no path" answer where none does, the occupied status where the start or goal
is occupied.

Times: ``cold_ms`` is a query on a fresh ``World`` (ours: building the Voronoi graph included), ``warm_ms`` a
query on a world whose graph is already built (``plan(..., graph=...)``), the way a running service answers.
OMPL builds nothing that survives a query, so its warm time is its cold time. All are medians over the runs.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from planner_core import kernels
from planner_core.optima import max_clearance, shortest_path
from planner_core.planner import PlanOutcome, plan
from planner_core.roadmap.voronoi import build_graph
from planner_core.world.geometry import polyline_length
from planner_core.world.obstacles import World
from planner_core.world.safety import check_path
from schemas import PlannerParams, PlanStatus, Scenario
from service.bench.methods import checked_methods, method_options
from service.bench.path_metrics import max_curvature
from service.scenes import InputError, read_scenario, scene_files, with_overrides
from service.views.report import emit, fmt_number, human_stream

OURS = {"smart": "splinenav-smart", "original": "splinenav-original"}


@dataclass(frozen=True)
class SceneReference:
    """What the best possible planner would achieve on one scene, and what the right outcome is."""

    expect: str  # path | no_path | start_occupied | goal_occupied
    optimum_length: float | None
    optimum_path: np.ndarray | None
    max_clearance: float | None
    clearance_path: np.ndarray | None
    time_ms: float


@dataclass
class Run:
    """One query of one planner: outcome class, path (empty if none), time, and for us the spline facts."""

    outcome: str  # path | no_path | start_occupied | goal_occupied | invalid_path
    path: np.ndarray
    time_ms: float
    warm_ms: float
    spline: bool = False
    classes: int | None = None
    status: str = ""
    warm1_ms: float | None = None  # ours, smart: a warm plan with K = 1


@dataclass
class CompareRow:
    """One scene x planner over ``runs`` runs; medians over the successful runs for the path measures."""

    scene: str
    planner: str
    expect: str
    runs: int
    success: float
    statuses: str
    cold_ms: float
    warm_ms: float
    length_ratio: float | None
    min_clearance: float | None
    max_curvature: float | None
    curvature_continuous: bool | None
    classes: int | None
    optimum_length: float | None
    max_clearance: float | None
    example_path: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 2)))
    warm1_ms: float | None = None  # smart: median warm plan with K = 1
    plans_per_s: float | None = None  # smart: 1000 / warm1_ms, one planner on one core

    def as_json(self) -> dict:
        """Plain JSON values (no numpy, no non-finite numbers); the drawn path is left out."""
        out = {}
        for key, value in asdict(self).items():
            if key == "example_path":
                continue
            if isinstance(value, float | np.floating):
                value = float(value) if np.isfinite(value) else None
            out[key] = value
        return out


# --- references ---------------------------------------------------------------------------------------------
def expected_outcome(world: World, scenario: Scenario, optimum: float | None) -> str:
    """The scene's declared expectation, else what the exact reference says."""
    if scenario.expect is not None:
        return scenario.expect
    for point, name in ((scenario.start, "start_occupied"), (scenario.goal, "goal_occupied")):
        p = np.asarray(point, float)
        if not world.inside_bounds(p)[0] or world.clearance(p[None])[0] < world.robot_radius:
            return name
    return "path" if optimum is not None else "no_path"


def scene_reference(scenario: Scenario) -> SceneReference:
    world = World.from_scenario(scenario)
    start, goal = np.asarray(scenario.start, float), np.asarray(scenario.goal, float)
    t0 = time.perf_counter()
    best = shortest_path(world, start, goal)
    widest = max_clearance(world, start, goal) if best is not None else None
    ms = (time.perf_counter() - t0) * 1e3
    return SceneReference(
        expect=expected_outcome(world, scenario, None if best is None else best.length),
        optimum_length=None if best is None else best.length,
        optimum_path=None if best is None else best.path,
        max_clearance=None if widest is None else widest.clearance,
        clearance_path=None if widest is None else widest.path,
        time_ms=ms,
    )


# --- runs ---------------------------------------------------------------------------------------------------
_OUR_OUTCOME = {PlanStatus.NO_VALID_PATH: "no_path", PlanStatus.START_OCCUPIED: "start_occupied",
                PlanStatus.GOAL_OCCUPIED: "goal_occupied", PlanStatus.START_OUTSIDE_BOUNDS: "start_occupied",
                PlanStatus.GOAL_OUTSIDE_BOUNDS: "goal_occupied"}
_OMPL_OUTCOME = {"INVALID_START": "start_occupied", "INVALID_GOAL": "goal_occupied"}


def _judge_path(world: World, path: np.ndarray, start: np.ndarray, goal: np.ndarray) -> str:
    return "path" if len(path) >= 2 and check_path(world, path, start, goal).valid else "invalid_path"


def _our_outcome(world: World, outcome: PlanOutcome, start: np.ndarray, goal: np.ndarray) -> str:
    if len(outcome.path):  # OK, or a TIMEOUT with the best path so far: judged by the exact check alone
        return _judge_path(world, outcome.path, start, goal)
    return _OUR_OUTCOME.get(outcome.status, "no_answer")


def _is_spline(outcome: PlanOutcome) -> bool:
    """A sampled spline has many more points than knots; the smart method's fallback is the bare polyline."""
    return len(outcome.path) > len(outcome.via_points) + 2


def run_ours(scenario: Scenario, params: PlannerParams) -> Run:
    """A cold query on a fresh world (judged), then the same query warm, with the graph already built (timed;
    a warm answer that differs from the cold one shows in the status column)."""
    world = World.from_scenario(scenario)
    start, goal = np.asarray(scenario.start, float), np.asarray(scenario.goal, float)
    t0 = time.perf_counter()
    cold = plan(world, start, goal, params)
    cold_ms = (time.perf_counter() - t0) * 1e3
    warm_ms, status = cold_ms, cold.status.value  # the original method builds nothing a query could reuse
    warm1_ms = None
    if params.method == "smart":
        graph = cold.graph if cold.graph is not None else build_graph(world)
        t0 = time.perf_counter()
        warm = plan(world, start, goal, params, graph=graph)
        warm_ms = (time.perf_counter() - t0) * 1e3
        if warm.status is not cold.status:
            status = f"{cold.status.value}(warm {warm.status.value})"
        one = params.model_copy(update={"homotopies": 1})
        t0 = time.perf_counter()
        plan(world, start, goal, one, graph=graph)
        warm1_ms = (time.perf_counter() - t0) * 1e3
    # Homotopy classes the planner optimised (``candidates`` once the planner keeps several), 0 without a path.
    classes = (len(getattr(cold, "candidates", None) or ()) or 1) if len(cold.path) else 0
    return Run(_our_outcome(world, cold, start, goal), cold.path, cold_ms, warm_ms, _is_spline(cold), classes,
               status, warm1_ms)


def run_peer(scenario: Scenario, planner: str, seed: int, budget_s: float) -> Run:
    from service.bench.peers import run_ompl

    world = World.from_scenario(scenario)
    start, goal = np.asarray(scenario.start, float), np.asarray(scenario.goal, float)
    r = run_ompl(world, start, goal, planner, seed, budget_s)
    status = r.status.upper().replace(" ", "_")
    outcome = _judge_path(world, r.path, start, goal) if len(r.path) else _OMPL_OUTCOME.get(status, "no_path")
    return Run(outcome, r.path, r.time_ms, r.time_ms, False, None, status)


def summarise(scene: str, planner: str, ref: SceneReference, runs: Sequence[Run], world: World,
              ours: bool) -> CompareRow:
    good = [r for r in runs if r.outcome == ref.expect]
    paths = [r for r in good if r.outcome == "path"]

    def median(values: list[float]) -> float | None:
        return float(statistics.median(values)) if values else None

    lengths = [polyline_length(r.path) / ref.optimum_length for r in paths if ref.optimum_length]
    clear = [check_path(world, r.path).min_clearance for r in paths]
    curv = [max_curvature(r.path, world.robot_radius) for r in paths]
    classes = [r.classes for r in runs if r.classes is not None]
    warm1 = median([r.warm1_ms for r in runs if r.warm1_ms is not None])
    return CompareRow(
        scene=scene, planner=planner, expect=ref.expect, runs=len(runs), success=len(good) / len(runs),
        statuses="/".join(dict.fromkeys(r.status for r in runs)),
        cold_ms=float(statistics.median(r.time_ms for r in runs)),
        warm_ms=float(statistics.median(r.warm_ms for r in runs)),
        length_ratio=median(lengths), min_clearance=median(clear), max_curvature=median(curv),
        curvature_continuous=(all(r.spline for r in paths) if ours else False) if paths else None,
        classes=int(statistics.median(classes)) if classes else None,
        optimum_length=ref.optimum_length, max_clearance=ref.max_clearance,
        example_path=paths[0].path if paths else np.zeros((0, 2)),
        warm1_ms=warm1, plans_per_s=1e3 / warm1 if warm1 else None,
    )


@dataclass
class SceneResult:
    """All rows of one scene, with what the figure needs."""

    name: str
    scenario: Scenario
    reference: SceneReference
    rows: list[CompareRow]


def compare_scene(name: str, scenario: Scenario, methods: Sequence[str], peers: str, repeat: int,
                  weights: str | None = None, tick: Callable[[], None] = lambda: None,
                  peer_planners: Sequence[str] | None = None, peer_budget_s: float | None = None) -> SceneResult:
    """Every planner ``repeat`` times on one scene; OMPL seeds are 1..repeat, the same for every scene
    (``peer_planners``: a subset of OMPL's, ``peer_budget_s``: their budget instead of the scene's)."""
    ref = scene_reference(scenario)
    world = World.from_scenario(scenario)
    rows = []
    for method in methods:
        params = with_overrides(scenario.params, method=method, weights=weights)
        runs = []
        for _ in range(repeat):
            runs.append(run_ours(scenario, params))
            tick()
        rows.append(summarise(name, OURS[method], ref, runs, world, ours=True))
    if peers == "ompl":
        from service.bench.peers import PLANNERS

        for planner in PLANNERS if peer_planners is None else peer_planners:
            runs = []
            budget = scenario.params.time_budget_s if peer_budget_s is None else peer_budget_s
            for seed in range(1, repeat + 1):
                runs.append(run_peer(scenario, planner, seed, budget))
                tick()
            rows.append(summarise(name, planner, ref, runs, world, ours=False))
    return SceneResult(name, scenario, ref, rows)


def run_comparison(files: Sequence[Path], methods: Sequence[str], peers: str, repeat: int,
                   weights: str | None = None) -> list[SceneResult]:
    """Every file is read (and validated) first, so a bad file fails before the first timing. The compiled
    kernels are loaded first too, as the daemon does at start: the times are a running planner's."""
    kernels.warm_up()
    if peers == "ompl":
        from service.bench.peers import load_ompl

        load_ompl()  # fail fast with the install hint
    scenes = [(f.stem, read_scenario(f)) for f in files]
    per_scene = repeat * (len(methods) + (2 if peers == "ompl" else 0))
    results = []
    with tqdm(total=len(scenes) * per_scene, desc="bench", unit="run", leave=False, disable=None) as progress:
        for name, scenario in scenes:
            progress.set_postfix_str(name)
            results.append(compare_scene(name, scenario, methods, peers, repeat, weights, lambda: progress.update()))
    return results


# --- the generated family ----------------------------------------------------------------------------------
GENERATED_PEERS = ("ompl-rrtconnect",)
GENERATED_PEER_BUDGET_S = 2.0
"""OMPL's budget per generated world: RRTConnect spends all of it where there is no path (many of them)."""


def generated_scenes(count: int, seed: int = 0) -> list[tuple[str, Scenario]]:
    """The ``count`` worlds of ``service.bench.worlds.suite`` (buildings, corridors, spirals at three scales)."""
    from service.bench.worlds import suite

    return [(d["name"], Scenario.model_validate(d)) for d in suite(count, seed)]


def run_generated(count: int, methods: Sequence[str], peers: str, repeat: int, seed: int = 0,
                  weights: str | None = None) -> list[SceneResult]:
    """Our methods (and OMPL RRTConnect) on the generated worlds; the right outcome is the exact reference's."""
    if peers == "ompl":
        from service.bench.peers import load_ompl

        load_ompl()
    scenes = generated_scenes(count, seed)
    per_scene = repeat * (len(methods) + (len(GENERATED_PEERS) if peers == "ompl" else 0))
    results = []
    with tqdm(total=len(scenes) * per_scene, desc="bench", unit="run", leave=False, disable=None) as progress:
        for name, scenario in scenes:
            progress.set_postfix_str(name)
            results.append(compare_scene(name, scenario, methods, peers, repeat, weights, lambda: progress.update(),
                                         GENERATED_PEERS, GENERATED_PEER_BUDGET_S))
    return results


@dataclass(frozen=True)
class FamilyRow:
    """One world family x planner over the generated worlds."""

    family: str
    planner: str
    worlds: int
    with_path: int  # worlds where the reference finds a path
    success: float  # fraction of worlds with the right outcome
    smooth: float | None  # fraction of the right path answers that are curvature continuous (ours)
    median_ms: float
    max_ms: float
    length_ratio: float | None  # median over the right path answers
    min_clearance: float | None  # median over the right path answers, above the robot radius, in robot radii


def family_of(name: str) -> str:
    """``building_3_x0.01`` -> ``building``; ``l_corridor_7_x1`` -> ``l_corridor``."""
    return name.rsplit("_", 2)[0]


def summarise_families(results: Sequence[SceneResult]) -> list[FamilyRow]:
    """Per family and planner: success against the reference, smooth fraction, times, lengths, clearances;
    and an ``all`` row per planner."""
    groups: dict[tuple[str, str], list[tuple[SceneResult, CompareRow]]] = {}
    for res in results:
        for row in res.rows:
            for fam in (family_of(res.name), "all"):
                groups.setdefault((fam, row.planner), []).append((res, row))
    out = []
    for (fam, planner), items in groups.items():
        rows = [r for _, r in items]
        good_paths = [r for r in rows if r.expect == "path" and r.success > 0]
        ratios = [r.length_ratio for r in good_paths if r.length_ratio is not None]
        clear = [r.min_clearance / res.scenario.robot_radius for res, r in items
                 if r.expect == "path" and r.success > 0 and r.min_clearance is not None]
        smooth = [bool(r.curvature_continuous) for r in good_paths]
        ours = planner.startswith("splinenav")
        out.append(FamilyRow(
            family=fam, planner=planner, worlds=len(rows), with_path=sum(r.expect == "path" for r in rows),
            success=float(np.mean([r.success for r in rows])),
            smooth=(float(np.mean(smooth)) if smooth else None) if ours else None,
            median_ms=float(statistics.median(r.cold_ms for r in rows)), max_ms=float(max(r.cold_ms for r in rows)),
            length_ratio=float(statistics.median(ratios)) if ratios else None,
            min_clearance=float(statistics.median(clear)) if clear else None))
    order = {f: i for i, f in enumerate(dict.fromkeys([family_of(r.name) for r in results] + ["all"]))}
    return sorted(out, key=lambda r: (order[r.family], r.planner))


def format_families(rows: Sequence[FamilyRow], repeat: int, count: int, seed: int) -> str:
    """The family table: one line per family x planner."""
    heads = ("family", "planner", "worlds", "with path", "success", "smooth", "median ms", "max ms", "len/opt",
             "clear/rr")
    cells = [[r.family, r.planner, str(r.worlds), str(r.with_path), f"{r.success:.3f}",
              "-" if r.smooth is None else f"{r.smooth:.3f}", f"{r.median_ms:.1f}", f"{r.max_ms:.1f}",
              "-" if r.length_ratio is None else f"{r.length_ratio:.3f}", fmt_number(r.min_clearance)] for r in rows]
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(heads)]
    out = [f"generated worlds: {count} (seed {seed}; buildings, serpentines, L corridors, spirals, buildings in "
           f"forests; scales 0.01, 1, 1000), {repeat} run(s) each"]
    for row in [list(heads), *cells]:
        out.append("  " + "  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)).rstrip())
    out.append("success: right outcome against the exact reference (tangent graph of planner_core.optima: an "
               "exactly valid path where it finds one, 'no path' where it finds none);")
    out.append(f"smooth: curvature-continuous share of our right path answers (else the via-point polyline); "
               f"OMPL RRTConnect + simplifyMax with a {GENERATED_PEER_BUDGET_S:g} s budget per world; ms: cold "
               "query (graph build included); clear/rr: median exact clearance above the robot radius, in robot radii.")
    return "\n".join(out) + "\n"


# --- the table -----------------------------------------------------------------------------------------------
_COLUMNS = (("planner", "planner"), ("success", "success"), ("cold_ms", "cold ms"), ("warm_ms", "warm ms"),
            ("warm1_ms", "warm K=1 ms"), ("plans_per_s", "plans/s K=1"),
            ("length_ratio", "len/opt"), ("min_clearance", "min clear"), ("max_curvature", "max curv"),
            ("curvature_continuous", "C2"), ("classes", "classes"), ("statuses", "status"))


def _cell(row: CompareRow, key: str) -> str:
    value = getattr(row, key)
    if value is None:
        return "-"
    if key in ("cold_ms", "warm_ms", "warm1_ms"):
        return f"{value:.1f}"
    if key == "plans_per_s":
        return f"{value:.0f}"
    if key == "success":
        return f"{value:.2f}"
    if key == "length_ratio":
        return f"{value:.3f}"
    if key == "curvature_continuous":
        return "yes" if value else "no"
    if isinstance(value, float):
        return fmt_number(value)
    return str(value)


def format_comparison(results: Sequence[SceneResult], repeat: int) -> str:
    """A table per scene, headed by its references."""
    out: list[str] = []
    for res in results:
        ref = res.reference
        out.append(f"{res.name}  (expect {ref.expect}; optimum length {fmt_number(ref.optimum_length, 6)}, "
                   f"max clearance {fmt_number(ref.max_clearance)}; references {ref.time_ms:.0f} ms; "
                   f"{repeat} run(s) each)")
        cells = [[_cell(r, key) for key, _ in _COLUMNS] for r in res.rows]
        heads = [head for _, head in _COLUMNS]
        widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(heads)]
        for row in [heads, *cells]:
            out.append("  " + "  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)).rstrip())
        out.append("")
    out.append("success: fraction of runs with the scene's right outcome (an exactly valid path, or the right "
               "'no path' status); len/opt: length / exact shortest path;")
    out.append("min clear: exact clearance above the robot radius; max curv: largest turning within one robot "
               "radius of arc, divided by it (1/units); C2: curvature continuous.")
    out.append("warm K=1 ms: a warm plan (graph built) optimising one class; plans/s K=1: 1000 / that, one planner "
               "on one core. Times are a running planner's (compiled kernels loaded before timing).")
    return "\n".join(out) + "\n"


def plot_results(results: Sequence[SceneResult], out_dir: Path) -> list[Path]:
    """One figure per scene: every planner's first successful path, the shortest path and the widest route."""
    from service.views.plot import plot_paths

    figures = []
    for res in results:
        sc = res.scenario
        figures.append(plot_paths(
            World.from_scenario(sc), {r.planner: r.example_path for r in res.rows}, out_dir / f"{res.name}.png",
            title=f"{res.name} (expect {res.reference.expect})", start=sc.start, goal=sc.goal,
            shortest=res.reference.optimum_path, widest=res.reference.clearance_path,
        ))
    return figures


def add_parser(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """``splinenav bench peers``."""
    p = sub.add_parser("peers", parents=[common], help="ours against OMPL and the exact optima",
                       description="Our methods and OMPL RRTConnect / RRT* on scenario files (or the generated "
                                   "indoor worlds), every path judged by the same exact check against the exact "
                                   "shortest path and the widest route.")
    p.add_argument("paths", nargs="*", metavar="DIR-OR-FILE", help="scenario files, or directories of them")
    method_options(p)
    p.add_argument("--peers", choices=("ompl", "none"), default="ompl",
                   help="the other planners (ompl: needs the 'bench' extra; none: ours only)")
    p.add_argument("--plot", metavar="DIR", help="one figure of every planner's path per scene")
    p.add_argument("--generated", type=int, metavar="N",
                   help="N generated indoor worlds (buildings, corridors, spirals; service.bench.worlds) instead of "
                        "files, smart method only unless --methods")
    p.add_argument("--seed", type=int, default=0, help="--generated: seed of the first world (0)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from service.bench.peers import PeerUnavailable

    if args.generated is not None:
        return _run_generated(args)
    if not args.paths:
        raise InputError("give scenario files or directories, or --generated N")
    methods = checked_methods(args)
    try:
        results = run_comparison(scene_files(args.paths), methods, args.peers, args.repeat, weights=args.weights)
    except PeerUnavailable as exc:
        raise InputError(str(exc)) from exc
    emit(args, [row.as_json() for res in results for row in res.rows], format_comparison(results, args.repeat))
    if args.plot:
        for figure in plot_results(results, Path(args.plot)):
            print(f"figure {figure}", file=human_stream(args))
    return 0


def _run_generated(args: argparse.Namespace) -> int:
    """The generated indoor worlds against the exact reference, OMPL beside."""
    from service.bench.peers import PeerUnavailable

    if args.generated < 1:
        raise InputError(f"--generated must be >= 1, got {args.generated}")
    if args.methods == "original,smart":  # the family is about the smart method unless asked
        args.methods = "smart"
    methods = checked_methods(args)
    try:
        results = run_generated(args.generated, methods, args.peers, args.repeat, args.seed, args.weights)
    except PeerUnavailable as exc:
        raise InputError(str(exc)) from exc
    rows = summarise_families(results)
    data = {"families": [asdict(r) for r in rows], "worlds": [row.as_json() for res in results for row in res.rows]}
    emit(args, data, format_families(rows, args.repeat, args.generated, args.seed))
    return 0
