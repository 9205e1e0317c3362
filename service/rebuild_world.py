"""A stand-in for ``planner_core.living.LivingWorld``: the same contract, a full graph rebuild per update.

It exists so the service runs where the living world is not available; ``service.keeper`` prefers the real
one. Its replans are plain ``planner_core.planner.plan`` calls on the new world (no homotopy signatures).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from planner_core.optimize import Observer
from planner_core.planner import PlanOutcome, plan
from planner_core.safety import check_path
from planner_core.voronoi import VoronoiGraph, build_graph
from planner_core.world import World
from schemas import PlannerParams, PlanStatus

_EMPTY = np.zeros((0, 2))


@dataclass
class Repair:
    """A robot's new plan (the living world's Repair fields)."""

    robot_id: str
    status: PlanStatus
    message: str
    path: np.ndarray
    homotopy: tuple[float, ...]
    switched: bool
    revision: int
    time_ms: float
    outcome: PlanOutcome | None
    reason: str


@dataclass
class RobotGoal:
    robot_id: str
    start: np.ndarray
    goal: np.ndarray
    robot_radius: float
    params: PlannerParams
    repair: Repair


@dataclass
class UpdateReport:
    revision: int
    update_ms: float
    repairs: list[Repair] = field(default_factory=list)


def _with_radius(world: World, radius: float) -> World:
    if radius == world.robot_radius:
        return world
    return World(world.circles, world.bounds, radius, world.ids)


class RebuildWorld:
    """World + graph, rebuilt from scratch on every batch; robots re-checked and replanned when blocked."""

    def __init__(self, world: World) -> None:
        self.world = world
        self.revision = 0
        self.graph: VoronoiGraph = build_graph(world)
        self.robots: dict[str, RobotGoal] = {}

    # --- one-off plans --------------------------------------------------------------------------------------
    def plan(self, start, goal, params: PlannerParams, robot_radius: float | None = None,  # noqa: ANN001
             observer: Observer | None = None) -> PlanOutcome:
        radius = self.world.robot_radius if robot_radius is None else float(robot_radius)
        world = _with_radius(self.world, radius)
        graph = self.graph if world is self.world else None
        return plan(world, start, goal, params, observer=observer, graph=graph)

    def _repair(self, robot: RobotGoal, reason: str, observer: Observer | None) -> Repair:
        t0 = time.perf_counter()
        out = self.plan(robot.start, robot.goal, robot.params, robot.robot_radius, observer)
        before = robot.repair
        switched = (before is not None and before.status is PlanStatus.OK and out.ok
                    and tuple(before.homotopy) != tuple(out.homotopy))
        return Repair(robot.robot_id, out.status, out.message, out.path if out.ok else _EMPTY, tuple(out.homotopy),
                      switched, self.revision, (time.perf_counter() - t0) * 1e3, out, reason)

    # --- obstacles ------------------------------------------------------------------------------------------
    def apply(self, ops: Sequence, observer: Observer | None = None,  # noqa: ANN001
              on_switch: Callable[[Repair], None] | None = None) -> UpdateReport:
        """Apply a batch all or nothing; ValueError (world unchanged) on an unknown or duplicate id.

        ``on_switch`` is never called: without candidates kept per robot there is no quick switch here.
        """
        t0 = time.perf_counter()
        circles = {i: tuple(c) for i, c in zip(self.world.ids, self.world.circles.tolist(), strict=True)}
        for k, op in enumerate(ops):
            if op.op == "add":
                if op.id in circles:
                    raise ValueError(f"op {k}: add of id {op.id!r}, which already exists")
                circles[op.id] = tuple(op.circle)
            elif op.id not in circles:
                raise ValueError(f"op {k}: {op.op} of unknown id {op.id!r}")
            elif op.op == "move":
                circles[op.id] = tuple(op.circle)
            else:
                del circles[op.id]
        self.world = self.world.with_circles(np.array(list(circles.values()), float).reshape(-1, 3),
                                             list(circles))
        self.graph = build_graph(self.world)
        self.revision += 1
        update_ms = (time.perf_counter() - t0) * 1e3
        repairs = []
        for robot in self.robots.values():
            current = robot.repair
            if current.status is PlanStatus.OK and check_path(
                    _with_radius(self.world, robot.robot_radius), current.path, robot.start, robot.goal).valid:
                continue
            robot.repair = self._repair(robot, "update", observer)
            if robot.repair.status is not PlanStatus.OK and current.status is robot.repair.status:
                continue  # still no path: nothing new to say
            repairs.append(robot.repair)
        return UpdateReport(self.revision, update_ms, repairs)

    # --- robots ---------------------------------------------------------------------------------------------
    def set_goal(self, robot_id: str, start, goal, robot_radius: float, params: PlannerParams,  # noqa: ANN001
                 observer: Observer | None = None) -> Repair:
        robot = RobotGoal(robot_id, np.asarray(start, float), np.asarray(goal, float), float(robot_radius),
                          params, None)  # type: ignore[arg-type]
        robot.repair = self._repair(robot, "goal", observer)
        self.robots[robot_id] = robot
        return robot.repair

    def update_pose(self, robot_id: str, pose, observer: Observer | None = None) -> Repair | None:  # noqa: ANN001
        """Move the start to ``pose``: drop the driven part of the path, or replan when that is not valid."""
        robot = self.robots[robot_id]
        t0 = time.perf_counter()
        pose = np.asarray(pose, float)
        robot.start = pose
        path = robot.repair.path
        if robot.repair.status is PlanStatus.OK and len(path) >= 2:
            seg = _nearest_segment(path, pose)
            trimmed = np.concatenate([pose[None], path[seg + 1:]])
            world = _with_radius(self.world, robot.robot_radius)
            if len(trimmed) >= 2 and check_path(world, trimmed, pose, robot.goal).valid:
                old = robot.repair
                robot.repair = Repair(robot_id, PlanStatus.OK, "driven part dropped", trimmed, old.homotopy, False,
                                      self.revision, (time.perf_counter() - t0) * 1e3, old.outcome, "pose")
                return robot.repair
        robot.repair = self._repair(robot, "pose", observer)
        return robot.repair

    def clear_goal(self, robot_id: str) -> None:
        del self.robots[robot_id]


def _nearest_segment(path: np.ndarray, point: np.ndarray) -> int:
    """Index of the polyline segment closest to ``point``."""
    a, b = path[:-1], path[1:]
    d = b - a
    t = np.clip(((point - a) * d).sum(1) / np.maximum((d * d).sum(1), np.finfo(float).tiny), 0.0, 1.0)
    return int(np.argmin(np.hypot(*(a + t[:, None] * d - point).T)))
