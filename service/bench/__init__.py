"""Benchmarks, apart from the product: methods, OMPL peers, dynamic updates, service, load, hostile clients,
recordings, a far circle, time budgets. Each module adds its own ``splinenav bench NAME`` sub-command."""

from __future__ import annotations

import argparse
import importlib
import json
from collections.abc import Callable, Sequence

from service.views.report import add_output_options, emit

BENCHMARKS = ("methods", "compare", "dynamic", "throughput", "load", "hostile", "recorder", "far_circle", "timing",
              "scaling")
"""The modules with a sub-command, in the order ``splinenav bench --help`` lists them."""


def add_parsers(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Every benchmark's sub-command; ``common`` holds the output options (``--json``, ``--out``). Imported only
    when the command is ``bench``: the benchmarks pull in zenoh, OMPL and the planner."""
    for name in BENCHMARKS:
        importlib.import_module(f"service.bench.{name}").add_parser(sub, common)


def emit_rows(args: argparse.Namespace, rows: list[dict]) -> int:
    """The small benchmarks' output: the rows as JSON (``--json``, ``--out``), else one JSON line per row."""
    emit(args, rows, "\n".join(json.dumps(r) for r in rows))
    return 0


def standalone(arguments: Callable[[argparse.ArgumentParser], argparse.ArgumentParser],
               run: Callable[[argparse.Namespace], int], doc: str | None, argv: Sequence[str] | None) -> int:
    """``python -m service.bench.NAME``: the same options and run as ``splinenav bench NAME``."""
    parser = arguments(argparse.ArgumentParser(description=doc))
    add_output_options(parser, "the rows")
    return run(parser.parse_args(argv))
