"""Human-readable text for plan results (the JSON form is the pydantic model itself)."""

from __future__ import annotations

import math

from schemas import PlanResult


def fmt_number(value: float | None, digits: int = 4) -> str:
    """Numbers for tables: ``-`` when there is none, so missing values never look like zeros."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if math.isinf(value):
        return "inf"
    return f"{value:.{digits}g}"


def summary(result: PlanResult, name: str = "") -> str:
    """A few lines a person reads after ``splinenav plan`` without ``--json``."""
    head = f"{name}: " if name else ""
    lines = [
        f"{head}{result.status.value} ({result.method}) - {result.message}",
        f"  length {fmt_number(result.length)}   min clearance {fmt_number(result.min_clearance)}",
        f"  iterations {result.iterations}   evaluations {result.evaluations}   time {result.time_ms:.1f} ms",
    ]
    return "\n".join(lines)
