"""Timings that the test suite does not assert (no wall-clock asserts in tests), measured here instead
(``python -m service.bench.timing``): how far a plan runs past its ``time_budget_s`` on a 1000-circle forest.
"""

from __future__ import annotations

import argparse

from planner_core.planner import plan
from schemas import PlannerParams
from service.bench import emit_rows, standalone
from service.bench.far_circle import forest


def budget_overrun(budgets: tuple[float, ...] = (0.1, 0.3, 1.0), repeat: int = 3) -> list[dict]:
    world = forest()
    rows = []
    for budget in budgets:
        for _ in range(repeat):
            out = plan(world, (3.0, 3.0), (297.0, 297.0), PlannerParams(time_budget_s=budget, max_knots=64,
                                                                      max_nm_iterations=100000))
            rows.append({"budget_s": budget, "status": str(out.status), "time_ms": round(out.time_ms, 1),
                         "over_budget_ms": round(out.time_ms - 1e3 * budget, 1)})
    return rows


def _arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("--repeat", type=int, default=3)
    return p


def add_parser(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """``splinenav bench timing`` (also ``python -m service.bench.timing``); prints JSON lines."""
    p = sub.add_parser("timing", parents=[common], help="how far past its time budget a plan runs", description=__doc__)
    _arguments(p).set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    rows = budget_overrun(repeat=args.repeat)
    return emit_rows(args, rows)


def main(argv: list[str] | None = None) -> int:
    return standalone(_arguments, _run, __doc__, argv)


if __name__ == "__main__":
    raise SystemExit(main())
