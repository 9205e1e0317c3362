"""Human-readable text for plan results (the JSON form is the pydantic model itself), and the one output habit
of every command: ``--out FILE`` writes the JSON, ``--json`` prints it, otherwise a person's summary."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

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
        f"  iterations {result.iterations}   evaluations {result.evaluations} (all classes)   "
        f"time {result.time_ms:.1f} ms",
    ]
    valid = [c for c in result.candidates if c.valid]
    if len(result.candidates) > 1:
        lines.append(f"  homotopy classes: {len(valid)} valid of {len(result.candidates)} candidates, "
                     f"chose #{result.chosen}")
    for k, r in enumerate(result.replans, 1):
        event = f"{r.event.get('op')} {r.event.get('id')}"
        switch = f"  switch {r.switch_ms:.1f} ms" if r.switch_ms is not None else ""
        lines.append(f"  event {k} ({event}): {r.status.value}{' - switched class' if r.switched else ''}"
                     f"  {r.time_ms:.1f} ms{switch}")
    return "\n".join(lines)


def add_output_options(parser: argparse.ArgumentParser, what: str = "the result") -> None:
    """``--json`` and ``--out FILE``, the same on every command."""
    parser.add_argument("--json", action="store_true", help=f"print {what} as JSON instead of the summary")
    parser.add_argument("--out", metavar="FILE", help=f"write {what} as JSON to FILE")


def emit(args: argparse.Namespace, data: object, human: str) -> None:
    """``--out FILE`` writes the JSON, ``--json`` prints it, and without ``--json`` a person's summary is printed
    (on stdout; a command whose stdout is JSON prints nothing else)."""
    emit_json(data, Path(args.out) if getattr(args, "out", None) else None, getattr(args, "json", False))
    if not getattr(args, "json", False) and human:
        print(human, end="" if human.endswith("\n") else "\n")


def emit_json(data: object, out: Path | None, show: bool) -> None:
    """The JSON half of ``emit``, for commands that print their human lines as they go: write it to ``out``
    and print it when ``show``."""
    text = data if isinstance(data, str) else json.dumps(data, indent=2)
    if out is not None:
        out.write_text(text + "\n", encoding="utf-8")
    if show:
        print(text)


def human_stream(args: argparse.Namespace) -> object:
    """Where tables and progress lines go: stderr when stdout carries the JSON (``--json``)."""
    return sys.stderr if getattr(args, "json", False) else sys.stdout
