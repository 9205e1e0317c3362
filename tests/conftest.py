"""Shared fixtures: the given scenarios (read-only data beside the repository)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
SCENARIOS = ROOT.parent / "shared" / "scenarios"


def scenario_path(name: str) -> Path:
    path = SCENARIOS / f"{name}.json"
    if not path.exists():
        pytest.skip(f"scenario {name} not found in {SCENARIOS}")
    return path


@pytest.fixture
def load():
    from schemas import load_scenario

    return lambda name: load_scenario(scenario_path(name))
