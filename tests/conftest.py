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


def pytest_sessionstart(session: pytest.Session) -> None:
    """Compile the kernels into numba's on-disk cache once, before any test: on a fresh clone the first compile
    takes some 20 s, which a daemon test's start (it warms the kernels up before it is ready) must not wait
    for. The process is left with the kernels off, as every test expects to find it."""
    from planner_core import kernels

    kernels.warm_up()
    kernels.disable()


@pytest.fixture
def load():
    from schemas import load_scenario

    return lambda name: load_scenario(scenario_path(name))


@pytest.fixture(autouse=True)
def _kernels_as_found():
    """The compiled kernels are switched on per process, and benchmarks run in-process turn them on: each test
    leaves them as it found them, so no result depends on which tests ran before (tests/test_kernels.py turns
    them on for itself)."""
    from planner_core import kernels

    was_on = kernels.active() is not None
    yield
    if not was_on:
        kernels.disable()


@pytest.fixture(params=[False, True], ids=["numpy", "compiled"])
def compiled(request):
    """Run a test twice: with the numpy references and with the compiled kernels (True); the process is left as
    it was found."""
    from planner_core import kernels

    was_on = kernels.active() is not None
    if request.param:
        assert kernels.warm_up()
    else:
        kernels.disable()
    yield request.param
    if was_on:
        kernels.enable()
    else:
        kernels.disable()


@pytest.fixture
def kernels_on():
    """The compiled kernels on for a test (``pytestmark = pytest.mark.usefixtures("kernels_on")``);
    ``_kernels_as_found`` turns them off again after it."""
    from planner_core import kernels

    assert kernels.warm_up(), "numba is a dependency: the compiled kernels must load"
