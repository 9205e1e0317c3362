"""Scenario files in, validated planner inputs out: the one place that turns bad input into a readable reason."""

from __future__ import annotations

import time
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from planner_core.living import LivingWorld
from planner_core.planner import PlanOutcome, plan
from planner_core.world.obstacles import World
from schemas import CostWeights, PlannerParams, ReplanResult, Scenario, load_scenario
from schemas.common import describe_validation


class InputError(ValueError):
    """Input the user must fix (a file, a flag); its message is meant for stderr as it is."""


def read_scenario(path: str | Path) -> Scenario:
    """Load a scenario file, or raise InputError saying which file and which field is wrong."""
    try:
        return load_scenario(path)
    except ValidationError as exc:
        count = exc.error_count()
        raise InputError(f"{path}: invalid scenario ({count} error(s)):\n{describe_validation(exc)}") from exc
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: {exc}") from exc


def parse_alpha(text: str) -> float | None:
    """``--alpha`` takes a distance, or ``none``/``off`` to disable a scene's safety term."""
    if text.strip().lower() in {"none", "off"}:
        return None
    try:
        return float(text)
    except ValueError as exc:
        raise InputError(f"--alpha: expected a number or 'none', got {text!r}") from exc


def with_overrides(
    base: PlannerParams,
    *,
    method: str | None = None,
    optimizer: str | None = None,
    alpha: str | None = None,
    weights: str | None = None,
    homotopies: int | None = None,
) -> PlannerParams:
    """The scene's params with the command-line flags that were given on top, validated again."""
    data = base.model_dump()
    if method is not None:
        data["method"] = method
    if optimizer is not None:
        data["optimizer"] = optimizer
    if alpha is not None:
        data["alpha"] = parse_alpha(alpha)
    if homotopies is not None:
        data["homotopies"] = homotopies
    if weights is not None:
        try:
            data["weights"] = CostWeights.parse(weights).model_dump()
        except ValidationError as exc:
            raise InputError(f"--weights {weights!r}:\n{describe_validation(exc)}") from exc
        except ValueError as exc:
            raise InputError(f"--weights {weights!r}: {exc}") from exc
    try:
        return PlannerParams.model_validate(data)
    except ValidationError as exc:
        raise InputError(f"invalid planner parameters:\n{describe_validation(exc)}") from exc


def solve(scenario: Scenario, params: PlannerParams) -> tuple[World, PlanOutcome]:
    """Build the scene's world and plan its start-goal query (the initial plan, events are not applied)."""
    world = World.from_scenario(scenario)
    outcome = plan(world, np.asarray(scenario.start, float), np.asarray(scenario.goal, float), params)
    return world, outcome


def solve_with_events(scenario: Scenario, params: PlannerParams) -> tuple[World, PlanOutcome, list[ReplanResult]]:
    """The initial plan, then each event applied to a living world and the plan repaired after it."""
    world = World.from_scenario(scenario)
    living = LivingWorld(world)
    first = living.set_goal("robot", scenario.start, scenario.goal, scenario.robot_radius, params)
    replans = []
    for event in scenario.events:
        t0 = time.perf_counter()
        report = living.apply([event])
        (repair,) = report.repairs
        replans.append(ReplanResult(
            event=event.model_dump(), status=repair.status, message=repair.message,
            path=[tuple(p) for p in repair.path.tolist()], homotopy=list(repair.homotopy),
            switched=repair.switched, time_ms=(time.perf_counter() - t0) * 1e3, update_ms=report.update_ms,
            switch_ms=repair.switch_ms, refine_ms=repair.refine_ms,
        ))
    return world, first.outcome, replans


def scene_files(items: Iterable[str | Path]) -> list[Path]:
    """Expand directories into their ``*.json`` files (sorted); keep files as given."""
    files: list[Path] = []
    for item in items:
        path = Path(item)
        if path.is_dir():
            found = sorted(path.glob("*.json"))
            if not found:
                raise InputError(f"{path}: no *.json scenario files in this directory")
            files.extend(found)
        elif path.is_file():
            files.append(path)
        else:
            raise InputError(f"{path}: no such file or directory")
    return files


def bundled(name: str) -> Scenario:
    """A world that ships with the package (``service/data/<name>.json``: demo_world, demo_gaps)."""
    from importlib import resources

    with resources.as_file(resources.files("service") / "data" / f"{name}.json") as path:
        return load_scenario(path)


def comma_list(text: str) -> list[str]:
    """``a, b,c`` -> ``["a", "b", "c"]`` (empty parts dropped), for the commands' comma-list flags."""
    return [part.strip() for part in text.split(",") if part.strip()]


def require_positive(**flags: float) -> None:
    """InputError naming the first flag (``update_hz`` -> ``--update-hz``) whose value is not > 0."""
    for name, value in flags.items():
        if not value > 0:
            raise InputError(f"--{name.replace('_', '-')} must be > 0, got {value:g}")
