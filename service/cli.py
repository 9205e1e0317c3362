"""The ``splinenav`` command: argument parsing only; the work lives in the service modules."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

from pydantic import BaseModel

EXIT_OK, EXIT_NOT_OK, EXIT_INPUT = 0, 1, 2
"""0: the plan is OK; 1: another planning status; 2: unreadable or invalid input."""


def _csv(text: str) -> list[str]:
    return [part.strip() for part in text.split(",") if part.strip()]


def cmd_plan(args: argparse.Namespace) -> int:
    from schemas import PlanStatus
    from service.report import summary
    from service.scenes import read_scenario, solve, with_overrides

    scenario = read_scenario(args.scene)
    params = with_overrides(
        scenario.params, method=args.method, optimizer=args.optimizer, alpha=args.alpha, weights=args.weights
    )
    world, outcome = solve(scenario, params)
    result = outcome.to_result()
    name = scenario.name or Path(args.scene).stem
    text = result.model_dump_json(indent=2)
    if args.out:
        Path(args.out).write_text(text + "\n", encoding="utf-8")
    if args.plot:
        from service.plot import plot_outcome

        plot_outcome(world, outcome, args.plot, title=name,
                     start=scenario.start, goal=scenario.goal)
    print(text if args.json else summary(result, name))
    return EXIT_OK if result.status == PlanStatus.OK else EXIT_NOT_OK


def cmd_bench(args: argparse.Namespace) -> int:
    from service.bench import format_table, run_bench
    from service.scenes import InputError, scene_files

    if args.repeat < 1:
        raise InputError(f"--repeat must be >= 1, got {args.repeat}")
    methods, optimizers = _csv(args.methods), _csv(args.optimizers)
    for name, given, allowed in (("--methods", methods, METHODS), ("--optimizers", optimizers, OPTIMIZERS)):
        unknown = [v for v in given if v not in allowed]
        if unknown or not given:
            raise InputError(f"{name}: expected a comma list of {', '.join(allowed)}, got {','.join(given) or '-'}")
    rows = run_bench(scene_files(args.paths), methods, optimizers, args.repeat)
    print(format_table(rows, args.repeat), end="")
    if args.json:
        Path(args.json).write_text(json.dumps([r.as_json() for r in rows], indent=2) + "\n", encoding="utf-8")
    return EXIT_OK


def cmd_demo(args: argparse.Namespace) -> int:
    """Until the daemon exists: plan the bundled world with both methods and draw both figures."""
    from schemas import PlanStatus, load_scenario
    from service.plot import plot_outcome
    from service.report import summary
    from service.scenes import solve, with_overrides

    with resources.as_file(resources.files("service") / "data" / "demo_world.json") as path:
        scenario = load_scenario(path)
    out_dir = Path(args.out_dir)
    status = {}
    for method in ("original", "smart"):
        params = with_overrides(scenario.params, method=method)
        world, outcome = solve(scenario, params)
        figure = plot_outcome(world, outcome, out_dir / f"demo-{method}.png", title=scenario.name,
                              start=scenario.start, goal=scenario.goal)
        print(summary(outcome.to_result(), scenario.name))
        print(f"  figure {figure}")
        status[method] = outcome.status
    return EXIT_OK if status["smart"] == PlanStatus.OK else EXIT_NOT_OK


def cmd_schemas(args: argparse.Namespace) -> int:
    """JSON Schema of every exported pydantic model, for clients in other languages."""
    import schemas

    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    for name in schemas.__all__:
        model = getattr(schemas, name)
        if isinstance(model, type) and issubclass(model, BaseModel):
            (out_dir / f"{name}.json").write_text(json.dumps(model.model_json_schema(), indent=2) + "\n")
            print(out_dir / f"{name}.json")
    return EXIT_OK


METHODS = ("smart", "original")
OPTIMIZERS = ("nelder-mead", "window")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="splinenav", description="Spline path planning among circular obstacles.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("plan", help="plan one scenario file")
    p.add_argument("scene", help="scenario JSON file; its params are the defaults")
    p.add_argument("--method", choices=METHODS, help="initial spline: smart (Voronoi) or original (straight line)")
    p.add_argument("--optimizer", choices=OPTIMIZERS, help="via-point optimisation")
    p.add_argument("--alpha", metavar="DIST", help="desired obstacle distance for the safety term, or 'none'")
    p.add_argument("--weights", metavar="G1,G2,G3,G4", help="cost weights of T, R, L, A")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--out", metavar="FILE", help="write the result JSON to FILE")
    p.add_argument("--plot", metavar="FIG.png", help="draw the plan")
    p.set_defaults(func=cmd_plan)

    b = sub.add_parser("bench", help="time the planner on scenario files")
    b.add_argument("paths", nargs="+", metavar="DIR-OR-FILE", help="scenario files, or directories of them")
    b.add_argument("--methods", default="original,smart", help="comma list (default: original,smart)")
    b.add_argument("--optimizers", default="nelder-mead", help="comma list (default: nelder-mead)")
    b.add_argument("--repeat", type=int, default=3, help="cold plans per scene and method (default: 3)")
    b.add_argument("--json", metavar="OUT.json", help="write the rows as JSON")
    b.set_defaults(func=cmd_bench)

    d = sub.add_parser("demo", help="plan the bundled demo world with both methods and draw them")
    d.add_argument("--out-dir", default="recordings", help="where the figures go (default: recordings)")
    d.set_defaults(func=cmd_demo)

    s = sub.add_parser("schemas", help="write the JSON Schema of every message model")
    s.add_argument("--out", required=True, metavar="DIR", help="output directory")
    s.set_defaults(func=cmd_schemas)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from service.scenes import InputError

    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except InputError as exc:
        print(f"splinenav {args.command}: {exc}", file=sys.stderr)
        return EXIT_INPUT


if __name__ == "__main__":
    sys.exit(main())
