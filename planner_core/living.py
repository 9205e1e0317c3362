"""The living world: obstacles that change by id, a Voronoi graph kept up to date, and robots whose paths
are repaired after every change.

One ``LivingWorld`` per map. An update batch (add / move / remove circles by id) is validated whole, applied
to the circle table, and passed to the Voronoi graph of every robot radius in use, which re-triangulates only
the cavity the changed circles can affect. Then every robot with an active goal is re-checked exactly:
- still valid: it keeps its path and class, unless a replan (after removals or moves, which can open a
  better class) finds a class cheaper by more than the hysteresis margin: no oscillation between near-equal
  classes;
- blocked: it switches at once to the best still-valid candidate of another class from its last plan (an
  exact check per candidate, no optimisation; else a via-point polyline of a new Voronoi route), then the
  optimiser refines that class (the other classes are optimised again at the next full replan);
- nothing valid: NO_VALID_PATH, retried after every later update, so the plan comes back by itself.

With ``apply(..., defer=True)`` (the daemon's mode) a batch does only what cannot wait: the exact check of
every path and the quick switch of the blocked ones. What needs the optimiser (refining a switched class,
reconsidering classes after a removal, retrying a robot without a path) is left as the robot's
``pending`` replan, run later by ``run_pending``. A robot has at most one pending replan, and it always
works on the newest world, so a burst of updates costs one optimisation per robot, not one per update.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from planner_core import kernels
from planner_core.optimisation.optimizer import Interrupt, Observer
from planner_core.planner import Candidate, PlanOutcome, first_path, plan, refine
from planner_core.roadmap.homotopy import HomotopyClass, References, distinct_routes, homotopy_class, same_class
from planner_core.roadmap.via_points import line_of_sight_via_points
from planner_core.roadmap.voronoi import VoronoiGraph
from planner_core.world.geometry import nearest_on_path
from planner_core.world.obstacles import World
from planner_core.world.safety import check_path, paths_clear_of
from schemas import AddCircle, MoveCircle, PlannerParams, PlanStatus, RemoveCircle
from schemas.scenario import check_ids

ObstacleOp = AddCircle | MoveCircle | RemoveCircle
_EMPTY = np.zeros((0, 2))


@dataclass
class Repair:
    """A robot's plan after a goal, a pose update or a world update."""

    robot_id: str
    status: PlanStatus
    message: str
    path: np.ndarray
    homotopy: HomotopyClass
    switched: bool
    revision: int
    time_ms: float
    reason: str  # "goal", "pose", "update"
    outcome: PlanOutcome | None = None
    switch_ms: float | None = None  # blocked -> first valid path of another class
    refine_ms: float | None = None  # blocked -> refined (optimised) path
    changed: bool = True  # whether the path differs from the one before
    refining: bool = False  # a quick switch whose refinement is pending (defer mode)


@dataclass
class PendingReplan:
    """Optimiser work an obstacle batch left for later (``apply(defer=True)``).

    refine: optimise the class of the quick switch from ``via``; goal: the same for a goal's (or an off-path
    pose's) first path, then a reconsideration of all classes; reconsider: a full plan after a removal or
    move, adopted only when cheaper by the hysteresis margin; retry: a full plan for a robot without a path.
    """

    kind: Literal["refine", "goal", "reconsider", "retry"]
    via: np.ndarray = field(default_factory=lambda: _EMPTY.copy())
    switched: bool = False  # the quick switch changed class: its refinement reports the switch too


_RANK = {"reconsider": 0, "refine": 1, "goal": 1, "retry": 2}
"""When two batches leave work for one robot, the larger kind wins: a robot on a quick switch's polyline is
refined (one class) before anything else; a reconsideration (all classes) asked meanwhile waits for the next
move; a retry (no path) covers both."""


@dataclass
class RobotGoal:
    """An active goal: where the robot is, where it goes, and its current plan."""

    robot_id: str
    start: np.ndarray
    goal: np.ndarray
    robot_radius: float
    params: PlannerParams
    path: np.ndarray = field(default_factory=lambda: _EMPTY.copy())
    status: PlanStatus = PlanStatus.NO_VALID_PATH
    homotopy: HomotopyClass = ()
    cost: float = np.inf
    candidates: list[Candidate] = field(default_factory=list)
    last: Repair | None = None
    pending: PendingReplan | None = None


@dataclass
class UpdateReport:
    """What one obstacle batch did."""

    revision: int
    update_ms: float  # circle table, world snapshots and incremental graph updates
    repairs: list[Repair]
    rebuilt: bool = False  # a graph fell back to a full rebuild
    pending: list[str] = field(default_factory=list)  # robots with a pending replan after it (defer mode)


@dataclass
class _Layer:
    """The world and its Voronoi graph for one robot radius."""

    world: World
    graph: VoronoiGraph


class LivingWorld:
    """A map that changes: circles by id, incremental Voronoi graphs, and robots whose paths are kept valid."""

    def __init__(self, world: World) -> None:
        self._table = _CircleTable(list(world.ids), world.circles.copy())
        self._bounds = world.bounds.copy()
        self.default_radius = world.robot_radius
        self._layers: dict[float, _Layer] = {world.robot_radius: _Layer(world, VoronoiGraph(world))}
        _ = world.index  # what the first update's snapshot patches instead of building
        self.revision = 0
        self.robots: dict[str, RobotGoal] = {}
        self._interrupt: Interrupt | None = None  # set while run_pending runs: asked before every cost evaluation

    # --- the world ----------------------------------------------------------------------------------------
    @property
    def world(self) -> World:
        return self._layers[self.default_radius].world

    @property
    def graph(self) -> VoronoiGraph:
        return self._layers[self.default_radius].graph

    def layer(self, robot_radius: float | None) -> _Layer:
        """World and graph for a robot radius (built once, then kept up to date)."""
        rr = self._key(robot_radius)
        if rr not in self._layers:
            world = self._snapshot(rr)
            self._layers[rr] = _Layer(world, VoronoiGraph(world))
        return self._layers[rr]

    def _key(self, robot_radius: float | None) -> float:
        return self.default_radius if robot_radius is None else float(robot_radius)

    def _snapshot(self, robot_radius: float) -> World:
        return World(self._table.rows.copy(), self._bounds, robot_radius, tuple(self._table.ids))

    def validate(self, ops: Sequence[ObstacleOp]) -> None:
        """Raise ValueError naming the first op that cannot apply (unknown id, duplicate add); no change."""
        known = self._table.row_of  # only the ids the ops name matter: no set of the whole table per batch
        check_ids({op.id for op in ops if op.id in known}, ops)

    def apply(self, ops: Sequence[ObstacleOp], *, observer: Observer | None = None,
              on_switch: Callable[[Repair], None] | None = None, defer: bool = False) -> UpdateReport:
        """Apply a batch of circle changes, update the graphs locally and repair every robot's path.

        ``on_switch`` is called with the quick class switch of a blocked robot before its refinement runs,
        so that a server can publish the first valid path at once. With ``defer`` the refinement (and every
        other optimisation) is left pending for ``run_pending``; the quick switch is the robot's repair, and goes
        to ``on_switch`` as soon as it is found (before the other robots are checked).
        """
        self.validate(ops)
        t0 = time.perf_counter()
        changed: list[str] = []
        for op in ops:
            if op.op == "remove":
                self._table.remove(op.id)
            else:
                self._table.put(op.id, np.asarray(op.circle, dtype=float))
            changed.append(op.id)
        rebuilt = False
        touched = self._table.take_touched()
        for layer in self._layers.values():
            # Derived from the world before: its trees shared, its indexes patched where rows changed.
            world = layer.world.edited(self._table.rows.copy(), tuple(self._table.ids), touched)
            stats = layer.graph.update(world, changed)
            layer.world = world
            rebuilt |= stats.rebuilt
        update_ms = (time.perf_counter() - t0) * 1e3
        self.revision += 1
        may_open = any(op.op != "add" for op in ops)
        moved = np.asarray([op.circle for op in ops if op.op != "remove"], dtype=float).reshape(-1, 3)
        refs: dict[float, References] = {}  # once per batch and radius, for the robots that have one

        def refs_of(rr: float) -> References:
            if rr not in refs:
                refs[rr] = References.of(self._layers[rr].world)
            return refs[rr]

        robots = list(self.robots.values())
        # Which paths the batch blocked, for every robot in one exact pass; the blocked ones are checked and
        # switched first, so that a quick switch never waits for the bookkeeping of robots that keep their path.
        clear = paths_clear_of([r.path for r in robots], np.array([r.robot_radius for r in robots]), moved)
        repairs: list[Repair | None] = [None] * len(robots)
        for i in [*np.flatnonzero(~clear), *np.flatnonzero(clear)]:
            robot = robots[i]
            repair = self._check_after_update(robot, may_open, bool(clear[i]), refs_of(self._key(robot.robot_radius)))
            if defer and repair.refining and on_switch is not None:
                on_switch(repair)
            repairs[i] = repair
        if not defer:  # one policy: the same check, then each robot's pending replan at once
            repairs = [self._finish_now(repair, observer, on_switch) for repair in repairs]
        pending = [rid for rid, robot in self.robots.items() if robot.pending is not None]
        return UpdateReport(self.revision, update_ms, repairs, rebuilt, pending)

    def run_pending(self, robot_id: str, observer: Observer | None = None,
                    interrupt: Interrupt | None = None) -> Repair | None:
        """Run the robot's pending replan on the current world (None: nothing pending, or no such robot).

        An exception out of it (``interrupt``, asked before every cost evaluation, raises
        ``optimize.Interrupted`` to yield to more urgent work; an observer may raise too) changes nothing but
        the time spent: the robot keeps its path and its pending replan.
        """
        robot = self.robots.get(robot_id)
        if robot is None or robot.pending is None:
            return None
        pending, robot.pending = robot.pending, None
        self._interrupt = interrupt
        try:
            return self._run(robot, pending, observer)
        except BaseException:  # stopped (optimize.Interrupted) or failed: the replan stays pending, then re-raise
            robot.pending = pending
            raise
        finally:
            self._interrupt = None

    def _finish_now(self, first: Repair, observer: Observer | None,
                    on_switch: Callable[[Repair], None] | None) -> Repair:
        """Without ``defer``: the pending replan an update left (refine a quick switch, reconsider, retry) runs at
        once; a quick switch goes to ``on_switch`` first, so that a server can publish it before the refinement.
        The repair is the final one, timed from the update (``switch_ms``: the quick switch, ``refine_ms``)."""
        if self.robots[first.robot_id].pending is None:
            return first
        if first.refining and on_switch is not None:
            on_switch(first)
        final = self.run_pending(first.robot_id, observer)
        if final is None:
            return first
        final.reason = "update"
        final.time_ms += first.time_ms
        if first.refining:
            final.switch_ms, final.refine_ms = first.switch_ms, final.time_ms
            final.switched |= first.switched
        return final

    def _run(self, robot: RobotGoal, pending: PendingReplan, observer: Observer | None) -> Repair:
        t0 = time.perf_counter()
        world = self.layer(robot.robot_radius).world
        valid = len(robot.path) > 0 and check_path(world, robot.path, robot.start, robot.goal).valid
        if pending.kind == "retry" or not valid:
            return self._replan(robot, "update", t0, observer)
        if pending.kind == "reconsider":
            return self._reconsider(robot, t0, observer)
        via = _ahead(pending.via, robot.path, robot.start)
        outcome = refine(world, robot.start, robot.goal, robot.path, robot.params, via=via, observer=observer,
                         interrupt=self._interrupt)
        robot.candidates += outcome.candidates
        repair = self._adopt(robot, outcome, "refine", t0)
        repair.refine_ms = repair.time_ms
        repair.switched |= pending.switched  # as without defer: switched against the path before the update
        if pending.kind == "goal" and robot.params.homotopies > 1 and repair.status is PlanStatus.OK:
            self._leave(robot, "reconsider")  # the first path's class is optimised; now compare all classes
        return repair

    # --- planning -----------------------------------------------------------------------------------------
    def plan(self, start, goal, params: PlannerParams | None = None, robot_radius: float | None = None,  # noqa: ANN001
             observer: Observer | None = None, interrupt: Interrupt | None = None) -> PlanOutcome:
        """A one-off plan on the warm graph (no graph is built or rebuilt); ``interrupt`` (or, within
        ``run_pending``, its own) is asked before every cost evaluation."""
        layer = self.layer(robot_radius)
        return plan(layer.world, start, goal, params, observer=observer, graph=layer.graph,
                    interrupt=interrupt or self._interrupt)

    def set_goal(self, robot_id: str, start, goal, robot_radius: float | None = None,  # noqa: ANN001
                 params: PlannerParams | None = None, observer: Observer | None = None,
                 defer: bool = False, first: PlanOutcome | None = None, interrupt: Interrupt | None = None) -> Repair:
        """Start (or replace) a robot's goal and plan it.

        With ``defer`` nothing is optimised now, whatever the request's parameters: the robot gets the via-point
        polyline of the shortest Voronoi route (``first_path``, exactly checked) and the optimisation is left
        pending (``goal``: refine that class, then compare all ``params.homotopies`` classes, switching only
        when another is cheaper by the hysteresis margin), where it yields to world updates. ``first`` is such a
        first path computed elsewhere (on an earlier world): taken only if the exact check passes in this world.
        ``interrupt`` is asked between the steps of a first path computed here; ``optimize.Interrupted`` out of it
        leaves the robot as it was (its earlier goal, or none).
        """
        robot = RobotGoal(robot_id, np.asarray(start, float).reshape(2), np.asarray(goal, float).reshape(2),
                          self.default_radius if robot_radius is None else float(robot_radius),
                          params or PlannerParams())
        previous = self.robots.get(robot_id)
        self.robots[robot_id] = robot
        t0 = time.perf_counter()
        if not defer:
            return self._replan(robot, "goal", t0, observer)
        try:
            return self._quick_plan(robot, "goal", t0, first, interrupt)
        except BaseException:  # stopped (optimize.Interrupted) or failed before any change to the robot was made
            if previous is None:
                del self.robots[robot_id]
            else:
                self.robots[robot_id] = previous
            raise

    def _quick_plan(self, robot: RobotGoal, reason: str, t0: float, first: PlanOutcome | None = None,
                    interrupt: Interrupt | None = None) -> Repair:
        """``defer`` mode: a first valid path without the optimiser; its optimisation left pending (smart: refine
        its class, then reconsider; original: a full plan). ``interrupt`` may stop it before it changes anything."""
        layer = self.layer(robot.robot_radius)
        outcome = _in_this_world(first, layer.world, robot)
        if outcome is None:
            outcome = first_path(layer.world, robot.start, robot.goal, robot.params, graph=layer.graph,
                                 interrupt=interrupt)
        robot.pending = None
        before = robot.path
        robot.status = outcome.status
        if outcome.ok and len(outcome.path):
            robot.path, robot.homotopy, robot.cost = outcome.path, outcome.homotopy, np.inf
            robot.candidates = [*(c for c in robot.candidates if c.valid and reason == "pose"), *outcome.candidates]
            if np.hypot(*(robot.goal - robot.start)) > 0:  # start == goal: the two-point path is final
                self._leave(robot, "goal" if robot.params.method == "smart" else "retry", outcome.via_points)
        else:
            robot.path, robot.cost, robot.homotopy = _EMPTY.copy(), np.inf, ()
        world = layer.world
        switched = (len(before) > 0 and len(robot.path) > 0 and np.allclose(before[0], robot.path[0])
                    and not same_class(robot.path, before, world.circles[:, :2]))
        return self._record(robot, Repair(robot.robot_id, outcome.status, outcome.message, robot.path,
                                          robot.homotopy, switched, self.revision, _ms(t0), reason, outcome,
                                          refining=robot.pending is not None))

    def clear_goal(self, robot_id: str) -> None:
        """Forget a robot's goal (KeyError if unknown)."""
        del self.robots[robot_id]

    def update_pose(self, robot_id: str, pose, observer: Observer | None = None,  # noqa: ANN001
                    defer: bool = False, interrupt: Interrupt | None = None) -> Repair:
        """The robot is at ``pose``: drop the part already driven, keep the rest if it is still valid (else a new
        plan; with ``defer`` a first path at once and the optimisation pending, as for a goal). ``interrupt`` as
        for ``set_goal``: stopped, the robot is as it was (at its earlier pose)."""
        robot = self.robots[robot_id]
        t0 = time.perf_counter()
        before = robot.start
        robot.start = np.asarray(pose, float).reshape(2)
        if len(robot.path):
            world = self.layer(robot.robot_radius).world
            rest = rejoin_valid(world, robot.path, robot.start)
            if rest is not None:
                robot.path = rest
                robot.homotopy = homotopy_class(rest, References.of(world))
                return self._record(robot, Repair(robot_id, PlanStatus.OK, "moved along the path", rest,
                                                  robot.homotopy, False, self.revision, _ms(t0), "pose"))
        if defer:
            try:
                return self._quick_plan(robot, "pose", t0, interrupt=interrupt)
            except BaseException:
                robot.start = before
                raise
        return self._replan(robot, "pose", t0, observer)

    # --- repairs ------------------------------------------------------------------------------------------
    @staticmethod
    def _leave(robot: RobotGoal, kind: Literal["refine", "goal", "reconsider", "retry"],
               via: np.ndarray | None = None, switched: bool = False) -> None:
        """Leave optimiser work for ``run_pending``; a larger kind replaces a smaller one."""
        if robot.pending is None or _RANK[kind] >= _RANK[robot.pending.kind]:
            robot.pending = PendingReplan(kind, _EMPTY.copy() if via is None else via, switched)

    def _check_after_update(self, robot: RobotGoal, may_open: bool, clear: bool, refs: References) -> Repair:
        """``defer`` mode: the exact check's answer, and a quick switch when blocked; optimisation is left pending.

        The robot's path was valid before the batch (every path it gets is checked), so ``clear``, its exact
        check against the circles the batch added or moved (``paths_clear_of``), is the exact check against the
        whole new world.
        """
        t0 = time.perf_counter()
        world = self.layer(robot.robot_radius).world
        if len(robot.path) == 0:
            self._leave(robot, "retry")
            return self._record(robot, Repair(robot.robot_id, robot.status, "no path yet: a replan is pending",
                                              robot.path, robot.homotopy, False, self.revision, _ms(t0), "update",
                                              changed=False))
        if clear:
            robot.homotopy, robot.status = homotopy_class(robot.path, refs), PlanStatus.OK
            if may_open:
                self._leave(robot, "reconsider")
            # no spare kept: the quick switch checks the candidates itself, and the pending reconsideration
            # of a deferred goal brings candidates of the other classes
            return self._record(robot, Repair(robot.robot_id, PlanStatus.OK, "path still valid", robot.path,
                                              robot.homotopy, False, self.revision, _ms(t0), "update",
                                              changed=False))
        return self._blocked(robot, world, refs, t0)

    def recheck(self, robot_id: str) -> Repair | None:
        """The exact check of the robot's path against the whole world now (a restored or republished path, which
        no batch checked); when blocked, a quick switch or no path, as after an update (None: still valid)."""
        robot = self.robots[robot_id]
        if len(robot.path) == 0:
            return None
        world = self.layer(robot.robot_radius).world
        if check_path(world, robot.path, robot.start, robot.goal).valid:
            return None
        return self._blocked(robot, world, References.of(world), time.perf_counter())

    def _blocked(self, robot: RobotGoal, world: World, refs: References, t0: float) -> Repair:
        """A robot whose path is blocked: a valid path of another class at once (its refinement left pending),
        else no path and a retry after every later update."""
        blocked, centres = robot.path, world.circles[:, :2]
        # a covered goal leaves no path of any class: no candidate checks and no route search to find that out
        goal_free = float(world.clearance(robot.goal[None])[0]) >= robot.robot_radius
        quick = self._quick_switch(robot, world, refs, blocked, or_any=True) if goal_free else None
        if quick is None:  # no route at all: the robot stops now; a retry after every later update
            robot.status, robot.path, robot.cost, robot.homotopy = PlanStatus.NO_VALID_PATH, _EMPTY.copy(), np.inf, ()
            self._leave(robot, "retry")
            return self._record(robot, Repair(robot.robot_id, PlanStatus.NO_VALID_PATH,
                                              "blocked, and no route of any class is free; retried after every "
                                              "update", robot.path, (), False, self.revision, _ms(t0), "update"))
        path, cls, via = quick
        robot.candidates = [c for c in robot.candidates if c.valid and not same_class(c.path, blocked, centres)]
        robot.status, robot.path, robot.homotopy, robot.cost = PlanStatus.OK, path, cls, np.inf
        switched = not same_class(path, blocked, centres)
        self._leave(robot, "refine", via, switched)
        repair = self._record(robot, Repair(robot.robot_id, PlanStatus.OK, "switched class: first valid path",
                                            path, cls, switched, self.revision, _ms(t0), "update", refining=True))
        repair.switch_ms = repair.time_ms
        return repair

    def _route_polyline(self, robot: RobotGoal, world: World, refs: References, avoid: np.ndarray | None,
                        or_any: bool = False) -> tuple[np.ndarray, HomotopyClass, np.ndarray] | None:
        """The via-point polyline (collision free by construction) of the shortest route that is not in the
        class of the path ``avoid`` (None: of any class); with ``or_any``, failing that, the shortest valid one of
        any class (from the same route search: a blocked robot's way out costs one search, not two)."""
        graph = self.layer(robot.robot_radius).graph
        fallback = None
        for found in distinct_routes(graph, robot.start, robot.goal, max(robot.params.homotopies, 2)):
            via = line_of_sight_via_points(world, found.route.points, found.route.clearance)
            path = np.concatenate([robot.start[None], via, robot.goal[None]])
            if not check_path(world, path, robot.start, robot.goal).valid:
                continue
            if avoid is None or not same_class(path, avoid, world.circles[:, :2]):
                return path, homotopy_class(path, refs), via
            fallback = fallback or (path, homotopy_class(path, refs), via)
        return fallback if or_any else None

    def _quick_switch(self, robot: RobotGoal, world: World, refs: References, blocked: np.ndarray,
                      or_any: bool = False) -> tuple[np.ndarray, HomotopyClass, np.ndarray] | None:
        """A valid path of another class than ``blocked`` without optimising, and via points to refine it
        from: the cheapest candidate of the last plan still valid from the robot's position (its via points
        ahead of the robot), else the via-point polyline of a route on the updated graph."""
        ranked = sorted((c for c in robot.candidates if c.valid),
                        key=lambda c: np.inf if c.cost is None else c.cost.total)
        for cand in ranked:
            path = rejoin(cand.path, robot.start)
            if path is None or not check_path(world, path, robot.start, robot.goal).valid:
                continue
            if not same_class(path, blocked, world.circles[:, :2]):
                return path, homotopy_class(path, refs), _ahead(cand.via_points, cand.path, robot.start)
        return self._route_polyline(robot, world, refs, blocked, or_any)

    def _reconsider(self, robot: RobotGoal, t0: float, observer: Observer | None) -> Repair:
        """A still-valid path after a removal or move: switch only to a class cheaper by the margin."""
        outcome = self.plan(robot.start, robot.goal, robot.params, robot.robot_radius, observer)
        robot.candidates = outcome.candidates
        keep = Repair(robot.robot_id, PlanStatus.OK, "path still valid", robot.path, robot.homotopy, False,
                      self.revision, _ms(t0), "update", outcome, changed=False)
        if not outcome.ok:
            return self._record(robot, keep)
        if outcome.homotopy == robot.homotopy:  # the same class, now optimised: better than an unrefined path
            if outcome.cost.total < robot.cost * (1 - robot.params.hysteresis):
                return self._adopt(robot, outcome, "update", t0)
            return self._record(robot, keep)
        same = [c.cost.total for c in outcome.candidates if c.valid and c.homotopy == robot.homotopy]
        current = min(same) if same else robot.cost
        if outcome.cost.total < current * (1 - robot.params.hysteresis):
            return self._adopt(robot, outcome, "update", t0)
        return self._record(robot, keep)

    def _replan(self, robot: RobotGoal, reason: str, t0: float, observer: Observer | None) -> Repair:
        robot.pending = None  # a full plan covers whatever was left for later
        outcome = self.plan(robot.start, robot.goal, robot.params, robot.robot_radius, observer)
        robot.candidates = outcome.candidates
        return self._adopt(robot, outcome, reason, t0)

    def _adopt(self, robot: RobotGoal, outcome: PlanOutcome, reason: str, t0: float) -> Repair:
        """Take ``outcome`` as the robot's plan; ``switched`` when both the old and the new path exist and
        pass some circle on different sides."""
        before = robot.path
        status, message, refining = outcome.status, outcome.message, False
        if len(outcome.path):  # OK, or TIMEOUT with the best valid path so far (exactly checked: drive it)
            robot.path, robot.homotopy, robot.cost = outcome.path, outcome.homotopy, outcome.cost.total
        else:  # no path: no class either
            robot.path, robot.cost, robot.homotopy = _EMPTY.copy(), np.inf, ()
        if status is PlanStatus.TIMEOUT:  # the budget ran out: try again later, never leave the robot without
            if len(robot.path):
                status, refining = PlanStatus.OK, True
                message += "; a replan is pending"
                self._leave(robot, "reconsider")
            else:
                self._leave(robot, "retry")
        robot.status = status
        world = self.layer(robot.robot_radius).world
        switched = (len(before) > 0 and len(robot.path) > 0 and np.allclose(before[0], robot.path[0])
                    and not same_class(robot.path, before, world.circles[:, :2]))
        return self._record(robot, Repair(robot.robot_id, status, message, robot.path, robot.homotopy, switched,
                                          self.revision, _ms(t0), reason, outcome, refining=refining))

    @staticmethod
    def _record(robot: RobotGoal, repair: Repair) -> Repair:
        robot.last = repair
        return repair


class _CircleTable:
    """Circles by id as one array (a removal moves the last row into the gap: no copy of the table)."""

    def __init__(self, ids: list[str], rows: np.ndarray) -> None:
        self.ids = ids
        self.rows = np.asarray(rows, dtype=float).reshape(-1, 3)
        self.row_of = {cid: i for i, cid in enumerate(ids)}
        self.touched: set[int] = set()  # rows written since the last ``take_touched``

    def take_touched(self) -> list[int]:
        """The rows written since the last call (what a world snapshot edited from the one before must look at)."""
        out, self.touched = sorted(self.touched), set()
        return out

    def put(self, cid: str, circle: np.ndarray) -> None:
        i = self.row_of.get(cid)
        if i is None:
            self.row_of[cid] = len(self.ids)
            self.touched.add(len(self.ids))
            self.ids.append(cid)
            self.rows = np.vstack([self.rows, circle[None]])
        else:
            self.touched.add(i)
            self.rows[i] = circle

    def remove(self, cid: str) -> None:
        i = self.row_of.pop(cid)
        last = len(self.ids) - 1
        self.touched |= {i, last}
        if i != last:
            moved = self.ids[last]
            self.ids[i], self.rows[i] = moved, self.rows[last]
            self.row_of[moved] = i
        self.ids.pop()
        self.rows = self.rows[:last]


def rejoin(path: np.ndarray, pose: np.ndarray) -> np.ndarray | None:
    """``path`` from the point nearest to ``pose`` on, starting at ``pose`` (the part driven is dropped)."""
    path = np.asarray(path, dtype=float)
    if len(path) < 2:
        return None
    return np.concatenate([pose[None], path[nearest_on_path(path, pose).segment + 1:]])


def rejoin_valid(world: World, path: np.ndarray, pose: np.ndarray) -> np.ndarray | None:
    """``rejoin(path, pose)`` when it is valid, for a ``path`` valid in ``world``: its tail is part of that path,
    so the exact check of the one new segment, pose to tail, decides (None: not valid, or no path)."""
    rest = rejoin(path, pose)
    if rest is None or not check_path(world, rest[:2]).valid:
        return None
    return rest


def _in_this_world(first: PlanOutcome | None, world: World, robot: RobotGoal) -> PlanOutcome | None:
    """A first path computed on another (earlier) world, if the exact check proves it valid in ``world`` for the
    robot's start and goal, with its class counted in ``world``; None: compute it here."""
    if first is None or not first.ok or len(first.path) < 2:
        return None
    path = first.path
    if not (np.array_equal(path[0], robot.start) and np.array_equal(path[-1], robot.goal)):
        return None
    check = check_path(world, path, robot.start, robot.goal)
    if not check.valid:
        return None
    cls = homotopy_class(path, References.of(world))
    cands = [Candidate(cls, True, c.path, c.via_points, c.initial_path, c.cost, c.length, check.min_clearance,
                       message=c.message) for c in first.candidates[:1]]
    return PlanOutcome(first.status, first.message, first.method, path=path, via_points=first.via_points,
                       initial_path=first.initial_path, length=first.length, min_clearance=check.min_clearance,
                       homotopy=cls, candidates=cands, chosen=0 if cands else None, time_ms=first.time_ms)


def _ahead(via: np.ndarray, path: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """The via points that lie ahead of ``pose`` along ``path``."""
    if len(via) == 0:
        return via
    here = nearest_on_path(path, pose).segment
    nearest = np.argmin(np.hypot(*(path[None, :, :] - via[:, None, :]).transpose(2, 0, 1)), axis=1)
    return via[nearest > here]


def _ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1e3


@kernels.on_warm_up
def warm_up() -> None:
    """Load the update's compiled passes (``kernels_mesh``: centre cells, edited overlaps and redundancy, the
    re-triangulation, the refresh near the changed circles) with the types a running update passes: a small
    living world takes a move (its first update, which goes step by step), an add on top of a circle, a move
    and a remove."""
    rng = np.random.default_rng(0)
    circles = np.column_stack((rng.uniform(2, 18, (12, 2)), rng.uniform(0.5, 1.5, 12)))
    living = LivingWorld(World(circles, np.array([0.0, 0.0, 20.0, 20.0]), 0.3))
    x, y, r = circles[0]
    living.apply([MoveCircle(op="move", id="1", circle=(5.0, 15.0, 1.0))])
    living.apply([AddCircle(op="add", id="warm", circle=(x + 0.5 * r, y, r))])
    living.apply([MoveCircle(op="move", id="warm", circle=(10.0, 10.0, 0.8))])
    living.apply([RemoveCircle(op="remove", id="warm")])
    graph = living.graph
    graph._segment_clearance(np.zeros((1, 2)), np.ones((1, 2)))  # the step by step refresh's exact check
    jit = kernels.mesh()
    if jit is not None and hasattr(graph, "_xorder"):  # the window index's merge (after a twentieth more triangles)
        (x0, y0), ny, nx = graph._grid
        jit.merge_cell_index(graph._xorder, graph._xsorted, graph._mesh.cc.view, graph._mesh.alive.view,
                             graph._xindex_n, float(x0), float(y0), float(graph._cell), ny, nx)
