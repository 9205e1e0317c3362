"""OMPL on our scenes: the planners a robotics user would pick instead (optional extra ``bench``: ``ompl``).

The setup is the fairest one we know for OMPL in Python:
- a 2D ``RealVectorStateSpace`` whose bounds are the workspace shrunk by the robot radius;
- a validity check that is as cheap as a Python callback can be: circles hashed once into grid cells (a
  vectorised precomputation), so a state looks only at the few circles of its cell;
- OMPL's own discrete motion check at a resolution of ``RESOLUTION`` robot radii. Between two checked states
  at most ``delta`` apart a segment can dip into a circle of radius ``R`` by the sagitta of a chord of length
  ``delta``; requiring ``|p - c|^2 >= R^2 + delta^2 / 4`` at the states closes that gap exactly, so a path
  OMPL accepts never cuts through a circle (the extra margin is below 1 % of the robot radius). Every path is
  still judged by our exact check, and one that fails it counts as a failure.
- RRTConnect followed by ``PathSimplifier.simplifyMax`` (shortcuts, vertex reduction and B-spline smoothing),
  and RRT* with the path-length objective for a fixed budget. OMPL's RNG is seeded before every run.
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass

import numpy as np

from planner_core.world.obstacles import World

RESOLUTION = 0.5
"""Spacing of the states OMPL checks along a motion, in robot radii."""

PLANNERS = ("ompl-rrtconnect", "ompl-rrtstar")
RRTSTAR_BUDGET_S = 1.0


class PeerUnavailable(RuntimeError):
    """OMPL cannot be imported; the message says how to install it."""


def load_ompl():  # noqa: ANN201 - the three ompl modules
    """Import OMPL quietly, or raise PeerUnavailable with the install hint."""
    try:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou
    except ImportError as exc:  # the optional extra is not installed
        raise PeerUnavailable(f"OMPL is not importable ({exc}); install the extra: pip install -e '.[bench]'") from exc
    ou.setLogLevel(ou.LOG_NONE)  # OMPL logs every solve and re-seed on stderr
    return ob, og, ou


@dataclass(frozen=True)
class PeerRun:
    """One OMPL run: its path (empty when it found none), its status and the wall-clock time of the query."""

    planner: str
    path: np.ndarray
    status: str
    time_ms: float


class CircleChecker:
    """``is_valid(state)`` for OMPL: every circle's centre at least ``sqrt(R^2 + delta^2/4)`` away (R inflated).

    Circles are bucketed once into square cells; a state tests only its cell's list, in plain Python, which is
    several times faster per call than any numpy expression (a call costs microseconds, numpy's overhead alone
    more).
    """

    def __init__(self, world: World, delta: float) -> None:
        rr = world.robot_radius
        c = world.circles
        self.lo = world.bounds[:2].astype(float)
        reach = float(np.sqrt((world.r_max + rr) ** 2 + delta**2 / 4)) if len(c) else 1.0
        self.cell = max(reach, float(np.sqrt(np.prod(world.bounds[2:] - world.bounds[:2]) / 65536)))
        self.nx = int(np.ceil((world.bounds[2] - world.bounds[0]) / self.cell)) + 1
        self.ny = int(np.ceil((world.bounds[3] - world.bounds[1]) / self.cell)) + 1
        need = (c[:, 2] + rr) ** 2 + delta**2 / 4 if len(c) else np.zeros(0)
        cells: list[list[tuple[float, float, float]]] = [[] for _ in range(self.nx * self.ny)]
        if len(c):
            # A circle matters to every cell within `reach` of its centre: spread it over the 3x3 block.
            home = np.floor((c[:, :2] - self.lo) / self.cell).astype(int)
            for (x, y, _), (i, j), r2 in zip(c, home, need, strict=True):
                for di in (-1, 0, 1):
                    for dj in (-1, 0, 1):
                        a, b = i + di, j + dj
                        if 0 <= a < self.nx and 0 <= b < self.ny:
                            cells[a * self.ny + b].append((float(x), float(y), float(r2)))
        self.cells = [tuple(cell) for cell in cells]

    def __call__(self, state) -> bool:  # noqa: ANN001 - an OMPL state
        x, y = state[0], state[1]
        i = int((x - self.lo[0]) / self.cell)
        j = int((y - self.lo[1]) / self.cell)
        if not (0 <= i < self.nx and 0 <= j < self.ny):
            return False
        for cx, cy, r2 in self.cells[i * self.ny + j]:
            dx, dy = x - cx, y - cy
            if dx * dx + dy * dy < r2:
                return False
        return True


def run_ompl(world: World, start: np.ndarray, goal: np.ndarray, planner: str, seed: int,
             budget_s: float) -> PeerRun:
    """Plan with one OMPL planner; the time covers setup, solve and (RRTConnect) simplification."""
    ob, og, ou = load_ompl()
    if planner not in PLANNERS:
        raise ValueError(f"unknown OMPL planner {planner!r}; expected one of {', '.join(PLANNERS)}")
    rr = world.robot_radius
    delta = RESOLUTION * rr
    t0 = time.perf_counter()
    ou.RNG.setSeed(int(seed))
    space = ob.RealVectorStateSpace(2)
    bounds = ob.RealVectorBounds(2)
    b = world.bounds
    for k, (lo, hi) in enumerate(((b[0] + rr, b[2] - rr), (b[1] + rr, b[3] - rr))):
        bounds.setLow(k, float(lo))
        bounds.setHigh(k, float(hi))
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)
    checker = CircleChecker(world, delta)
    setup.setStateValidityChecker(checker)
    si = setup.getSpaceInformation()
    si.setStateValidityCheckingResolution(delta / space.getMaximumExtent())
    s, g = space.allocState(), space.allocState()
    for k in range(2):
        s[k], g[k] = float(start[k]), float(goal[k])
    setup.setStartAndGoalStates(s, g)
    if planner == "ompl-rrtconnect":
        setup.setPlanner(og.RRTConnect(si))
        limit = budget_s
    else:
        setup.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
        setup.setPlanner(og.RRTstar(si))
        limit = RRTSTAR_BUDGET_S
    status = setup.solve(float(limit))
    path = np.zeros((0, 2))
    name = status.asString() if hasattr(status, "asString") else str(status)
    if setup.haveExactSolutionPath():
        solution = setup.getSolutionPath()
        if planner == "ompl-rrtconnect":
            setup.getPathSimplifier().simplifyMax(solution)
        path = np.array([(st[0], st[1]) for st in solution.getStates()], dtype=float).reshape(-1, 2)
    elapsed = (time.perf_counter() - t0) * 1e3
    del setup, space, si, s, g
    gc.collect()  # OMPL's Python callbacks form reference cycles; collect them run by run
    return PeerRun(planner, path, name, elapsed)
