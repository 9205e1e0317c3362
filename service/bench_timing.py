"""Timings that the test suite does not assert (no wall-clock asserts in tests), measured here instead
(``python -m service.bench_timing``): how far a plan runs past its ``time_budget_s`` on a 1000-circle forest.
"""

from __future__ import annotations

import argparse
import json

from planner_core.planner import plan
from schemas import PlannerParams
from service.bench_far_circle import forest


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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    for row in budget_overrun(repeat=args.repeat):
        print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
