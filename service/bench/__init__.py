"""Benchmarks, apart from the product: methods, OMPL peers, dynamic updates, service, load, hostile clients,
recordings, a far circle, time budgets. Each module adds its own ``splinenav bench NAME`` sub-command."""

from __future__ import annotations

import argparse
import importlib

BENCHMARKS = ("methods", "compare", "dynamic", "throughput", "load", "hostile", "recorder", "far_circle", "timing")
"""The modules with a sub-command, in the order ``splinenav bench --help`` lists them."""


def add_parsers(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Every benchmark's sub-command; ``common`` holds the output options (``--json``, ``--out``). Imported only
    when the command is ``bench``: the benchmarks pull in zenoh, OMPL and the planner."""
    for name in BENCHMARKS:
        importlib.import_module(f"service.bench.{name}").add_parser(sub, common)
