"""One map's state machine: wire messages in, wire messages out, no I/O and no threads.

The daemon's worker and the replay both drive a ``MapEngine`` with the same inputs in the same order, so a
recording can be checked against a fresh engine. The world keeper is the living world of ``planner_core``
(incremental graph, homotopy-aware repairs).
"""

from __future__ import annotations

import copy
import logging
import statistics
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from planner_core import kernels
from planner_core.living import LivingWorld, PendingReplan, Repair, RobotGoal
from planner_core.optimisation.optimizer import Interrupted, IterationRecord
from planner_core.planner import Candidate, PlanOutcome, first_path
from planner_core.planner import plan as plan_on
from planner_core.roadmap.voronoi import VoronoiGraph
from planner_core.world.obstacles import World
from schemas import (
    CancelGoal,
    CostTerms,
    DeferredReplan,
    ErrorCode,
    Goal,
    IterationMessage,
    MapCheckpoint,
    MapSnapshot,
    ObstacleUpdate,
    PathUpdate,
    PlanReply,
    PlanRequest,
    PlanStatus,
    PoseUpdate,
    RobotState,
    RobotStatus,
    ServiceLimits,
    StatusReply,
    Timings,
)
from schemas.wire import InputKind
from service.wire.codec import WireError

log = logging.getLogger("splinenav.engine")

MIN_RADIUS = 1e-6
"""Smallest robot or circle radius, in workspace diagonals. The graph samples boundaries about two robot radii
apart and small circles finer: a robot radius of 1e-300 broke the sampling, and two coincident circles of
radius 1e-9 broke the graph's local update (found by tests/test_service_fuzz.py)."""

_ZERO_COST = CostTerms(T=0.0, R=0.0, L=0.0, A=0.0, total=0.0)


KEEPER = "living"
"""The world keeper's name in recordings (``MapWorld.engine``): the living world of ``planner_core``."""


def _points(a: Any) -> list[list[float]]:
    """Points as plain lists (``tolist`` is ten times faster than a tuple per row)."""
    return np.asarray(a, dtype=float).reshape(-1, 2).tolist() if a is not None else []


def _signature(h: Any) -> list[tuple[str, int]]:
    """A homotopy class as on the wire: (reference circle id, winding number) pairs."""
    return [(str(ref), int(m)) for ref, m in (h or ())]


def _array(points: list) -> np.ndarray:
    return np.asarray(points, dtype=float).reshape(-1, 2)


def _homotopy(signature: list) -> tuple[tuple[str, int], ...]:
    return tuple((str(ref), int(m)) for ref, m in signature)


def _cost(terms: Any) -> CostTerms | None:
    if terms is None or isinstance(terms, CostTerms):
        return terms
    return CostTerms(T=terms.T, R=terms.R, L=terms.L, A=terms.A, total=terms.total)


def _finite_or_none(value: Any) -> float | None:
    return float(value) if value is not None and np.isfinite(value) else None


class Preempted(Exception):  # noqa: N818 - a signal, not an error
    """A pending replan stopped for more urgent work; it is still pending and nothing changed."""


@dataclass(frozen=True)
class PlanSnapshot:
    """The world of one revision and a copy of its Voronoi graph for one robot radius, for planning off the world
    lane: nothing changes it, so any number of threads plan on it while the world lane moves on."""

    revision: int
    robot_radius: float
    world: World
    graph: VoronoiGraph


@dataclass
class _Robot:
    """A robot's wire record beside its state in the living world (``RobotGoal``: where it is, its goal, path,
    classes, pending replan): the goal message it sent and the last path update it was sent."""

    goal: Goal
    last: PathUpdate | None


@dataclass
class Emitted:
    """What one input produced: path updates and/or a plan reply, with the outcomes behind them (for views)."""

    paths: list[tuple[PathUpdate, PlanOutcome | None]] = field(default_factory=list)
    reply: tuple[PlanReply, PlanOutcome] | None = None
    world_changed: bool = False
    pending: list[str] = field(default_factory=list)  # robots left with a replan for later (defer mode)


class MapEngine:
    """The world keeper of one map plus the robots' goals, speaking wire models."""

    def __init__(self, name: str, world: World, limits: ServiceLimits | None = None, *,
                 on_iteration: Callable[[IterationMessage], None] | None = None,
                 defer_replans: bool = True) -> None:
        self.name = name
        self.defer_replans = defer_replans
        self.limits = limits or ServiceLimits()
        self.on_iteration = on_iteration
        self.keeper, self.keeper_name = LivingWorld(world), KEEPER
        self._radii: set[float] = {float(world.robot_radius)}  # the keeper builds a graph for each, kept forever
        self._robots: dict[str, _Robot] = {}
        self._path_seq = 0
        self._iter_seq = 0
        self._lock = threading.Lock()  # counters and radius slots: plan queries run on their own thread
        self._plans, self._plans_at = LivingWorld(world), int(self.keeper.revision)
        self._batches: deque[tuple[int, list]] = deque()  # applied batches the plans' keeper has not seen yet
        self._newest: tuple[int, World] | None = None  # the world of the newest logged batch
        self._follow = True  # log applied batches for the plans keeper (off in a daemon: it plans on snapshots)
        self.checkpoint_revision = -1  # the revision of the newest checkpoint made or restored
        self._snapshots: dict[float, PlanSnapshot] = {}
        self._plan_ms: deque[float] = deque(maxlen=512)
        self._update_ms: deque[float] = deque(maxlen=512)
        self._counts = {"plans": 0, "updates": 0, "path_updates": 0, "errors": 0, "replans": 0}
        self._started = time.monotonic()
        self._status = self._make_status()

    # --- the world ----------------------------------------------------------------------------------------
    @property
    def world(self) -> World:
        return self.keeper.world

    @property
    def graph(self) -> Any:
        return self.keeper.graph

    @property
    def revision(self) -> int:
        return int(self.keeper.revision)

    def snapshot(self) -> MapSnapshot:
        w = self.world
        return MapSnapshot(map=self.name, revision=self.revision, bounds=tuple(w.bounds.tolist()),
                           robot_radius=w.robot_radius, circles=[tuple(c) for c in w.circles.tolist()],
                           ids=list(w.ids), engine=self.keeper_name, limits=self.limits,
                           defer_replans=self.defer_replans, kernels=kernels.active() is not None)

    # --- inputs -------------------------------------------------------------------------------------------
    def obstacles(self, update: ObstacleUpdate,
                  early: Callable[[PathUpdate, PlanOutcome | None], None] | None = None) -> Emitted:
        """Apply a batch all or nothing; robots whose path changed get path updates.

        A blocked robot's quick class switch (the living world's first valid path) goes to ``early`` at once,
        before its refinement is planned; the refined path follows in the result with reason ``refine``.
        With ``defer_replans`` the optimisation is left pending (``pending`` names the robots for ``replan``) and
        the quick switch (``refining``) goes to ``early`` as soon as it is found, before the other robots are
        checked (without ``early``: in the result). WireError leaves the world as it was (a path sent early
        is then replaced: see ``_restore``).
        """
        self._check_ops(update)
        switched_early: set[str] = set()

        def on_switch(repair: Repair) -> None:
            switched_early.add(repair.robot_id)
            if early is not None:
                early(*self._publish(repair, refining=True))

        before = self.world  # a snapshot: the keeper replaces its worlds, it does not change them
        try:
            report = self.keeper.apply(update.ops, observer=self._observer(f"update:{update.seq}"),
                                       on_switch=on_switch if early is not None or not self.defer_replans else None,
                                       defer=self.defer_replans)
        except Exception as exc:  # the keeper may be half updated: start again from the world before
            replanned = self._restore(before)
            error = WireError(ErrorCode.INTERNAL_ERROR, f"the update could not be applied ({type(exc).__name__}: "
                              f"{exc}); the world stays at revision {self.revision}, every robot re-planned on it",
                              seq=update.seq)
            error.paths = replanned  # published: a robot never drives a path the engine does not track
            raise error from exc
        if self._follow:
            with self._lock:
                self._batches.append((self.revision, list(update.ops)))
                self._newest = (self.revision, self.world)  # for a plans keeper that has to start again
        self._counts["updates"] += 1
        self._update_ms.append(float(report.update_ms))
        out = Emitted(world_changed=True, pending=list(report.pending))
        for repair in report.repairs:
            if not getattr(repair, "changed", True):
                self._still_valid(repair)
                continue
            if self.defer_replans and repair.robot_id in switched_early:
                continue  # published already: this quick switch is the robot's repair
            reason = "refine" if repair.robot_id in switched_early else None
            out.paths.append(self._publish(repair, reason, refining=repair.refining))
        self._refresh()
        return out

    def replan(self, message: DeferredReplan, yield_to: Callable[[], bool] | None = None) -> Emitted:
        """Run a robot's pending replan (defer mode); nothing when none is pending (a newer goal replaced it).

        ``yield_to`` is asked after every optimiser iteration; when it says True the replan stops with
        ``Preempted`` and nothing has changed (the daemon's worker uses it to put world updates first).
        """
        t0 = time.perf_counter()
        observe = self._observer(f"robot:{message.robot_id}")
        if yield_to is not None:
            def observe_or_yield(rec: IterationRecord, observe: Callable[[IterationRecord], None] = observe) -> None:
                observe(rec)
                if yield_to():  # the core's own signal, as scipy's callbacks raise StopIteration
                    raise Interrupted
            observe = observe_or_yield
        try:
            repair = self.keeper.run_pending(message.robot_id, observer=observe, interrupt=yield_to)
        except Interrupted as exc:  # before a cost evaluation: the replan is still pending, nothing changed
            raise Preempted(message.robot_id) from exc
        out = Emitted()
        if repair is None:
            return out
        self._plan_ms.append((time.perf_counter() - t0) * 1e3)
        self._counts["replans"] += 1
        if repair.changed:
            out.paths.append(self._publish(repair))
        robot = self.keeper.robots.get(message.robot_id)
        if robot is not None and robot.pending is not None:  # e.g. a goal's refinement leaves a reconsideration
            out.pending.append(message.robot_id)
        self._refresh()
        return out

    # --- checkpoints ----------------------------------------------------------------------------------------
    def checkpoint(self, restored: bool = False) -> MapCheckpoint:
        """The whole state: world, every robot's goal, path, candidates and pending replan, the counters.

        JSON floats round-trip exactly, so an engine made from it (``from_checkpoint``) holds the same paths;
        its Voronoi graphs are built anew for the same world (the incremental graph equals a rebuilt one).
        """
        w = self.world
        self.checkpoint_revision = self.revision
        robots = []
        for rid, rg in self.keeper.robots.items():
            mine = self._robots.get(rid)
            if mine is None:
                continue
            pending = rg.pending
            robots.append(RobotState(
                robot_id=rid, goal_message=mine.goal, start=tuple(rg.start.tolist()),
                goal=tuple(rg.goal.tolist()), robot_radius=rg.robot_radius, params=rg.params, status=rg.status,
                path=_points(rg.path), homotopy=_signature(rg.homotopy),
                cost=float(rg.cost) if np.isfinite(rg.cost) else None,
                candidates=[c.to_result(spline=True) for c in rg.candidates],
                pending=pending.kind if pending is not None else None,
                pending_via=_points(pending.via) if pending is not None else [],
                pending_switched=bool(pending.switched) if pending is not None else False, last=mine.last))
        return MapCheckpoint(map=self.name, revision=self.revision, bounds=tuple(w.bounds.tolist()),
                             robot_radius=w.robot_radius, circles=[tuple(c) for c in w.circles.tolist()],
                             ids=list(w.ids), engine=self.keeper_name, defer_replans=self.defer_replans,
                             robot_radii=sorted(self._radii), robots=robots, path_seq=self._path_seq,
                             iteration_seq=self._iter_seq, restored=restored)

    @classmethod
    def from_checkpoint(cls, cp: MapCheckpoint, limits: ServiceLimits | None = None, *,
                        on_iteration: Callable[[IterationMessage], None] | None = None) -> MapEngine:
        """An engine in the state ``cp`` describes (see ``checkpoint``)."""
        engine = cls(cp.map, World.from_snapshot(cp), limits, on_iteration=on_iteration,
                     defer_replans=cp.defer_replans)
        engine.keeper.revision = engine._plans.revision = engine._plans_at = cp.revision
        engine.checkpoint_revision = cp.revision
        engine._radii |= set(cp.robot_radii)
        engine._path_seq, engine._iter_seq = cp.path_seq, cp.iteration_seq
        for r in cp.robots:
            rg = RobotGoal(r.robot_id, np.asarray(r.start, float), np.asarray(r.goal, float), r.robot_radius,
                           r.params, path=_array(r.path), status=r.status, homotopy=_homotopy(r.homotopy),
                           cost=np.inf if r.cost is None else r.cost,
                           candidates=[Candidate(_homotopy(c.homotopy), c.valid, _array(c.path),
                                                 _array(c.via_points), _array(c.initial_path), c.cost, c.length,
                                                 c.min_clearance, c.iterations, c.evaluations, c.message)
                                       for c in r.candidates])
            if r.pending is not None:
                rg.pending = PendingReplan(r.pending, _array(r.pending_via), r.pending_switched)
            engine.keeper.robots[r.robot_id] = rg
            engine._robots[r.robot_id] = _Robot(r.goal_message, r.last)
        engine.paths_in_force()  # a checkpoint's paths are not trusted: each is checked against its world
        return engine

    def pending_is_urgent(self, robot_id: str) -> bool:
        """Whether the robot's pending replan should run at once: it drives a quick switch's unoptimised path,
        or has no path (a reconsideration of a refined path can wait)."""
        robot = self.keeper.robots.get(robot_id)
        if robot is None or robot.pending is None or robot.status is PlanStatus.TIMEOUT:
            return False  # a plan that ran out of time is tried again after the period, not in a loop
        return robot.pending.kind != "reconsider" or not np.isfinite(robot.cost)

    def pending(self) -> list[str]:
        """Robots with a replan left for later (after a restore, the daemon schedules them again)."""
        return [rid for rid, robot in self.keeper.robots.items() if robot.pending is not None]

    def _restore(self, world: World) -> list[tuple[PathUpdate, PlanOutcome | None]]:
        """A fresh keeper on ``world`` at the same revision, every robot's goal planned again on it; returns the
        path updates to publish (every robot's: the paths it drove, quick switches sent during the failed batch
        included, may come from the world that was rolled back or from the keeper that failed).

        Without this, a batch that fails inside the keeper (a bug, or geometry the checks did not foresee)
        would leave its circle table and graphs out of step, and every later update would fail too.
        """
        old = self.keeper
        keeper = LivingWorld(world)
        keeper.revision = old.revision
        self.keeper = keeper
        self._snapshots = {}
        published = []
        for rid, robot in old.robots.items():
            repair = keeper.set_goal(rid, robot.start, robot.goal, robot.robot_radius, robot.params,
                                     defer=self.defer_replans)
            if rid in self._robots:
                published.append(self._publish(repair, "update", refining=repair.refining))
        self._refresh()
        return published

    def _still_valid(self, repair: Repair) -> None:
        """An update left the robot's path as it was, checked on this revision: its status says so."""
        robot = self._robots.get(repair.robot_id)
        if robot is not None and robot.last is not None and repair.status is PlanStatus.OK:
            robot.last = robot.last.model_copy(update={"status": PlanStatus.OK, "revision": int(repair.revision)})

    def paths_in_force(self) -> list[PathUpdate]:
        """Every robot's path as of now, for publishing again (a restart): each checked exactly against the world
        of now first; a blocked one is replaced (a quick switch, or no path and a retry)."""
        out = []
        for rid in list(self._robots):
            if rid in self.keeper.robots:
                repair = self.keeper.recheck(rid)
                if repair is not None:
                    self._publish(repair, "update", refining=repair.refining)
            last = self.last_path(rid)
            if last is not None:
                out.append(last)
        self._refresh()
        return out

    def goal(self, robot_id: str, message: Goal, at_revision: int | None = None,
             first: PlanOutcome | None = None, interrupt: Callable[[], bool] | None = None) -> Emitted:
        """A robot's new goal. In defer mode its first path is ``first`` when given (computed off the world lane on
        the world of ``at_revision``: the daemon's planning pool), else, with ``at_revision`` (a replay), computed
        on the plans keeper at that revision as the daemon did, else here; it is taken only when the exact check
        proves it valid in the world of now (``LivingWorld.set_goal``), and computed again here otherwise: that
        computation stops with ``Preempted`` when ``interrupt`` says so between its steps (nothing changed)."""
        if message.robot_id is not None and message.robot_id != robot_id:
            raise WireError(ErrorCode.ROBOT_ID_MISMATCH,
                            f"goal for robot {message.robot_id!r} sent on the key of robot {robot_id!r}")
        if robot_id not in self._robots and len(self._robots) >= self.limits.max_robots:
            raise WireError(ErrorCode.LIMIT_EXCEEDED, f"map {self.name!r} already has the maximum of "
                            f"{self.limits.max_robots} robots")
        self._check_points(message, ("start", "goal"))
        radius = self._check_radius(message.robot_radius)
        t0 = time.perf_counter()
        if first is None and at_revision is not None and self.defer_replans and self._follow:
            self.catch_up(at_revision)
            layer = self._plans.layer(radius)
            first = first_path(layer.world, message.start, message.goal, message.params, graph=layer.graph)
        try:
            repair = self.keeper.set_goal(robot_id, np.asarray(message.start, float), np.asarray(message.goal, float),
                                          float(radius), message.params, observer=self._observer(f"robot:{robot_id}"),
                                          defer=self.defer_replans, first=first, interrupt=interrupt)
        except Interrupted as exc:
            raise Preempted(robot_id) from exc
        self._plan_ms.append((time.perf_counter() - t0) * 1e3)
        self._counts["plans"] += 1
        self._robots[robot_id] = _Robot(message, None)
        waiting = self.keeper.robots[robot_id].pending is not None  # defer mode: the other classes, later
        out = Emitted(paths=[self._publish(repair)], pending=[robot_id] if waiting else [])
        self._refresh()
        return out

    def pose(self, robot_id: str, message: PoseUpdate, interrupt: Callable[[], bool] | None = None) -> Emitted:
        """The robot moved; a first path when its way back to its path is blocked (``Preempted`` when ``interrupt``
        stops that, nothing changed)."""
        if message.robot_id is not None and message.robot_id != robot_id:
            raise WireError(ErrorCode.ROBOT_ID_MISMATCH,
                            f"pose of robot {message.robot_id!r} sent on the key of robot {robot_id!r}")
        if robot_id not in self._robots:
            raise WireError(ErrorCode.UNKNOWN_ROBOT, f"robot {robot_id!r} has no goal on map {self.name!r}; "
                            "send a goal first")
        self._check_points(message, ("pose",))
        try:
            repair = self.keeper.update_pose(robot_id, np.asarray(message.pose, float),
                                             observer=self._observer(f"robot:{robot_id}"), defer=self.defer_replans,
                                             interrupt=interrupt)
        except Interrupted as exc:
            raise Preempted(robot_id) from exc
        except KeyError as exc:
            raise WireError(ErrorCode.UNKNOWN_ROBOT, f"robot {robot_id!r} is unknown") from exc
        out = Emitted()
        if repair is not None:
            out.paths.append(self._publish(repair))
        self._refresh()
        return out

    def cancel(self, robot_id: str, message: CancelGoal) -> Emitted:
        """Forget the robot's goal and free its slot; a last path update (no path, reason ``cancel``) tells it."""
        if message.robot_id is not None and message.robot_id != robot_id:
            raise WireError(ErrorCode.ROBOT_ID_MISMATCH,
                            f"cancel for robot {message.robot_id!r} sent on the key of robot {robot_id!r}")
        if robot_id not in self._robots:
            raise WireError(ErrorCode.UNKNOWN_ROBOT, f"robot {robot_id!r} has no goal on map {self.name!r}")
        return self._forget(robot_id, "goal cancelled: no path is kept for this robot, its slot is free")

    def _forget(self, robot_id: str, why: str) -> Emitted:
        """The one way a robot leaves (a cancel, or its liveliness token gone): goal and slot freed, and a last
        path update (no path, reason ``cancel``) so that whoever follows its path stops."""
        del self._robots[robot_id]
        if robot_id in self.keeper.robots:
            self.keeper.clear_goal(robot_id)
        self._path_seq += 1
        self._counts["path_updates"] += 1
        update = PathUpdate(map=self.name, robot_id=robot_id, status=PlanStatus.NO_VALID_PATH, message=why,
                            revision=self.revision, reason="cancel", seq=self._path_seq)
        self._refresh()
        return Emitted(paths=[(update, None)])

    def plan(self, request: PlanRequest, at_revision: int | None = None,
             on_claim: Callable[[float], None] | None = None, pause: Callable[[], None] | None = None,
             snapshot: Callable[[float], PlanSnapshot] | None = None,
             on_start: Callable[[int], None] | None = None) -> Emitted:
        """A one-off plan on the world of revision ``at_revision`` (default: the newest applied), on a keeper of
        its own that follows the applied batches: so plan queries run apart from the lane of world updates
        (the daemon's query thread) and a replay, given the recorded revision, plans on the same world.

        ``on_claim`` hears of a robot radius this request is the first to use (a state change: the daemon
        records it, restart and replay re-run it); ``pause`` is called before every cost evaluation (the daemon
        waits there while a world update runs, so the update has the interpreter to itself, and its scheduler
        hands the turn to other queries there). ``snapshot(radius)`` gives the world to plan on instead of the
        plans keeper (the daemon: a ``PlanSnapshot`` the world lane took); ``on_start`` hears the revision
        planned on before planning starts (the daemon records it).
        """
        context = f"plan:{request.request_id or ''}"
        self._check_points(request, ("start", "goal"), request.request_id)
        radius = self._check_radius(request.robot_radius, request.request_id, on_claim)
        if snapshot is not None:
            snap = snapshot(radius)
            world, graph, revision = snap.world, snap.graph, snap.revision
        else:
            revision = self.catch_up(at_revision)
            layer = self._plans.layer(radius)
            world, graph = layer.world, layer.graph
        if on_start is not None:
            on_start(revision)

        def paused() -> bool:
            pause()  # type: ignore[misc]
            return False

        outcome = plan_on(world, np.asarray(request.start, float), np.asarray(request.goal, float), request.params,
                          observer=self._observer(context), graph=graph,
                          interrupt=paused if pause is not None else None)
        with self._lock:
            self._plan_ms.append(float(outcome.time_ms))
            self._counts["plans"] += 1
        return Emitted(reply=(self.reply_of(outcome, request.request_id, revision), outcome))

    # --- planning off the world lane (the daemon's pool) --------------------------------------------------------
    def radius_kept(self, radius: float | None) -> bool:
        """Whether a request of this robot radius takes no new radius slot (so it changes no state)."""
        return radius is None or float(radius) in self._radii

    def snapshot_at_now(self, radius: float | None = None) -> PlanSnapshot | None:
        """The snapshot for ``radius`` if it is of the newest revision (a racy read, from any thread), else None."""
        snap = self._snapshots.get(float(self.world.robot_radius if radius is None else radius))
        return snap if snap is not None and snap.revision == self.revision else None

    def latest_snapshot(self, radius: float | None = None) -> PlanSnapshot | None:
        """The newest snapshot taken for ``radius``, of whatever revision (a racy read, from any thread)."""
        return self._snapshots.get(float(self.world.robot_radius if radius is None else radius))

    def take_snapshot(self, radius: float | None = None) -> PlanSnapshot:
        """World lane only: the newest world and a copy of its graph for ``radius`` (a few milliseconds on a
        thousand circles; kept until the next batch, so one copy serves every plan of a revision)."""
        rr = float(self.world.robot_radius if radius is None else radius)
        snap = self.snapshot_at_now(rr)
        if snap is None:
            layer = self.keeper.layer(rr)
            snap = PlanSnapshot(self.revision, rr, layer.world, copy.deepcopy(layer.graph))
            self._snapshots[rr] = snap
        return snap

    @staticmethod
    def first_path_on(snap: PlanSnapshot, message: Goal, interrupt: Callable[[], bool] | None = None) -> PlanOutcome:
        """A goal's first path on a snapshot (pure: any thread); ``goal(..., first=...)`` takes it in the world lane."""
        return first_path(snap.world, np.asarray(message.start, float), np.asarray(message.goal, float),
                          message.params, graph=snap.graph, interrupt=interrupt)

    def plan_on_snapshots(self) -> None:
        """Stop keeping the plans keeper (a daemon plans on snapshots; replay and restore use the keeper)."""
        with self._lock:
            self._follow = False
            self._batches.clear()

    def plan_revision(self) -> int:
        """The newest revision a plan query can be answered on (its batch is logged for the plans' keeper)."""
        with self._lock:
            return self._batches[-1][0] if self._batches else self._plans_at

    def backlog(self) -> int:
        """Applied batches the plans' keeper has not caught up with."""
        return len(self._batches)

    def catch_up(self, revision: int | None = None) -> int:
        """Bring the plans' keeper to ``revision`` (default: the newest), batch by batch as the world keeper
        applied them (so its graph is the same whenever it catches up); returns the revision it is at."""
        with self._lock:
            if revision is None:
                revision = self._batches[-1][0] if self._batches else self._plans_at
            todo = [(rev, ops) for rev, ops in self._batches if self._plans_at < rev <= revision]
        for rev, ops in todo:
            try:
                self._plans.apply(ops)
            except Exception:  # half updated: start again on the newest logged world (a jump ahead)
                log.exception("the plans keeper failed on revision %d; rebuilt on the newest world", rev)
                with self._lock:
                    newest, world = self._newest  # type: ignore[misc]
                    self._batches = deque(b for b in self._batches if b[0] > newest)
                self._plans, self._plans_at = LivingWorld(world), newest
                self._plans.revision = newest
                return newest
            self._plans.revision = rev
            with self._lock:
                self._plans_at = rev
                while self._batches and self._batches[0][0] <= rev:
                    self._batches.popleft()
        return self._plans_at

    def claim_radius(self, radius: float) -> None:
        """A robot radius a plan query was the first to use (re-run from a recording)."""
        self._check_radius(radius)

    def run(self, kind: InputKind, message: Any, robot: str | None,
            early: Callable[[PathUpdate, PlanOutcome | None], None] | None = None,
            at_revision: int | None = None, first: PlanOutcome | None = None,
            interrupt: Callable[[], bool] | None = None) -> Emitted:
        """Dispatch one decoded input by kind (the daemon's worker and the replay both come through here);
        ``at_revision``: the world revision a plan query was answered on, or a goal's first path computed on;
        ``first``: that first path (the daemon's pool computed it); ``interrupt``: may stop a goal's or a pose's
        first path computed here (``Preempted``: nothing changed; the daemon runs the input again after the
        world update)."""
        if kind == InputKind.OBSTACLES:
            return self.obstacles(message, early)
        if kind == InputKind.GOAL:
            return self.goal(robot, message, at_revision, first, interrupt)  # type: ignore[arg-type]
        if kind == InputKind.POSE:
            return self.pose(robot, message, interrupt)  # type: ignore[arg-type]
        if kind == InputKind.CANCEL:
            return self.cancel(robot, message)  # type: ignore[arg-type]
        if kind == InputKind.PLAN:
            return self.plan(message, at_revision)
        if kind == InputKind.RADIUS:
            self.claim_radius(message.robot_radius)
            return Emitted()
        if kind == InputKind.REPLAN:
            return self.replan(message)
        if kind == InputKind.DROP:
            return self.drop_robot(message.robot_id, missing_ok=True)
        raise ValueError(f"unknown input kind {kind!r}")

    def drop_robot(self, robot_id: str, missing_ok: bool = False) -> Emitted:
        """Forget a robot and its goal (its liveliness token went away): it no longer counts against
        ``max_robots`` and is no longer repaired. A robot without a goal is refused (UNKNOWN_ROBOT) unless
        ``missing_ok`` (a token of a robot that only followed paths, or one dropped twice)."""
        if robot_id not in self._robots:
            if missing_ok:
                return Emitted()
            raise WireError(ErrorCode.UNKNOWN_ROBOT, f"robot {robot_id!r} has no goal on map {self.name!r}")
        return self._forget(robot_id, "robot dropped: its liveliness token is gone; its goal and slot are freed")

    def last_path(self, robot_id: str) -> PathUpdate | None:
        """The robot's last published path update (None for a robot without a goal)."""
        robot = self._robots.get(robot_id)
        return robot.last if robot is not None else None

    def count_error(self) -> None:
        self._counts["errors"] += 1

    # --- outputs ------------------------------------------------------------------------------------------
    def reply_of(self, outcome: PlanOutcome, request_id: str | None, revision: int | None = None) -> PlanReply:
        """The wire reply of a plan: the outcome's ``PlanResult`` fields plus map, request id and revision."""
        return PlanReply.model_validate({**outcome.result_fields(), "map": self.name, "request_id": request_id,
                                         "revision": self.revision if revision is None else revision})

    def _publish(self, repair: Repair, reason: str | None = None,
                 refining: bool = False) -> tuple[PathUpdate, PlanOutcome | None]:
        self._path_seq += 1
        self._counts["path_updates"] += 1
        status = PlanStatus(repair.status)
        update = PathUpdate(map=self.name, robot_id=repair.robot_id, status=status, message=repair.message,
                            path=_points(repair.path) if status is PlanStatus.OK else [],
                            homotopy=_signature(repair.homotopy), switched=bool(repair.switched),
                            revision=int(repair.revision), reason=reason or repair.reason,
                            refining=refining or bool(getattr(repair, "refining", False)),
                            time_ms=float(repair.time_ms), seq=self._path_seq)
        robot = self._robots.get(repair.robot_id)
        if robot is not None:
            robot.last = update
        return update, repair.outcome

    def _observer(self, context: str) -> Callable[[IterationRecord], None]:
        """Turns the optimiser's records into IterationMessages, numbered per map (the views' sequence)."""

        def observe(rec: IterationRecord) -> None:
            with self._lock:
                self._iter_seq += 1
                seq = self._iter_seq
            if self.on_iteration is None:
                return
            terms = getattr(rec, "terms", None) or getattr(rec, "cost", None)
            self.on_iteration(IterationMessage(
                map=self.name, context=context, candidate=int(getattr(rec, "candidate", 0)), seq=seq,
                iteration=rec.iteration, via_points=_points(rec.via_points), path=_points(getattr(rec, "path", None)),
                cost=_cost(terms), evaluations=rec.evaluations, elapsed_s=rec.elapsed_s, feasible=bool(rec.feasible),
                min_clearance=_finite_or_none(rec.min_clearance)))

        return observe

    @property
    def _reach(self) -> float:
        return self.limits.max_reach * self.world.extent

    def _check_radius(self, radius: float | None, request_id: str | None = None,
                      on_claim: Callable[[float], None] | None = None) -> float:
        """A request's robot radius: in range, and one of at most ``max_robot_radii`` graphs."""
        if radius is None:
            return float(self.world.robot_radius)
        radius = float(radius)
        low, high = MIN_RADIUS * self.world.extent, self._reach
        if not low <= radius <= high:
            raise WireError(ErrorCode.INVALID_MESSAGE, f"robot_radius {radius:g} is outside [{low:g}, {high:g}] "
                            "(workspace diagonals times the limits)", [f"robot_radius: out of range: {radius!r}"],
                            request_id=request_id)
        with self._lock:  # goals (world lane) and plan queries (their own thread) both take slots
            if radius in self._radii:
                return radius
            if len(self._radii) >= self.limits.max_robot_radii:
                raise WireError(ErrorCode.LIMIT_EXCEEDED, f"map {self.name!r} already keeps graphs for "
                                f"{len(self._radii)} robot radii (limit {self.limits.max_robot_radii}); use one "
                                "of " + ", ".join(f"{r:g}" for r in sorted(self._radii)), request_id=request_id)
            self._radii.add(radius)
        if on_claim is not None:
            on_claim(radius)
        return radius

    def _check_points(self, message: Any, names: tuple[str, ...], request_id: str | None = None) -> None:
        """Points within ``max_reach`` diagonals of the bounds: nearer ones outside are a planning status
        (START_OUTSIDE_BOUNDS, ...); a pose of 1e300 broke the living world's path check."""
        xmin, ymin, xmax, ymax = self.world.bounds.tolist()
        reach = self._reach
        for name in names:
            x, y = getattr(message, name)
            if not (xmin - reach <= x <= xmax + reach and ymin - reach <= y <= ymax + reach):
                raise WireError(ErrorCode.INVALID_MESSAGE, f"{name} {[x, y]} is farther than "
                                f"{self.limits.max_reach:g} workspace diagonal(s) ({reach:g}) from the bounds",
                                [f"{name}: out of range: {[x, y]}"], request_id=request_id)

    def _check_circle(self, k: int, op: Any, seq: int) -> None:
        """A circle stays within ``max_reach`` diagonals of the bounds: 1e300 overflows the graph's arithmetic
        (and a failed rebuild would leave the keeper refusing every later update)."""
        x, y, r = op.circle
        xmin, ymin, xmax, ymax = self.world.bounds.tolist()
        reach = self._reach
        smallest = MIN_RADIUS * self.world.extent
        if not (xmin - reach <= x <= xmax + reach and ymin - reach <= y <= ymax + reach and smallest <= r <= reach):
            raise WireError(ErrorCode.INVALID_MESSAGE, f"ops[{k}]: circle {list(op.circle)} of id {op.id!r} is out "
                            f"of range: centre within {reach:g} of the bounds ({self.limits.max_reach:g} workspace "
                            f"diagonals), radius in [{smallest:g}, {reach:g}]",
                            [f"ops.{k}.circle: out of range: {list(op.circle)}"], seq=seq)

    def _check_ops(self, update: ObstacleUpdate) -> None:
        """Unknown and duplicate ids by name, circles in range, and the circle limit, before the keeper sees
        the batch."""
        ids = set(self.world.ids)
        for k, op in enumerate(update.ops):
            if op.op != "remove":
                self._check_circle(k, op, update.seq)
            if op.op == "add":
                if op.id in ids:
                    raise WireError(ErrorCode.DUPLICATE_ID, f"ops[{k}]: add of id {op.id!r}, which already exists",
                                    seq=update.seq)
                ids.add(op.id)
            elif op.id not in ids:
                raise WireError(ErrorCode.UNKNOWN_ID, f"ops[{k}]: {op.op} of unknown circle id {op.id!r}",
                                seq=update.seq)
            elif op.op == "remove":
                ids.discard(op.id)
        if len(ids) > self.limits.max_circles:
            raise WireError(ErrorCode.LIMIT_EXCEEDED, f"the update would leave {len(ids)} circles, more than the "
                            f"limit of {self.limits.max_circles}", seq=update.seq)

    # --- status -------------------------------------------------------------------------------------------
    def _where(self, robot_id: str, robot: _Robot) -> tuple[float, float]:
        """Where the robot is: its last pose, which the living world holds (the goal's start before any)."""
        state = self.keeper.robots.get(robot_id)
        return tuple(state.start.tolist()) if state is not None else tuple(robot.goal.start)  # type: ignore[return-value]

    def _make_status(self) -> StatusReply:
        """World and robots as of now; timings are added when asked (``status``)."""
        w = self.world
        robots = [RobotStatus(robot_id=rid, status=r.last.status, goal=r.goal.goal, pose=self._where(rid, r),
                              homotopy=r.last.homotopy, revision=r.last.revision, path_points=len(r.last.path))
                  for rid, r in sorted(self._robots.items()) if r.last is not None]
        return StatusReply(map=self.name, revision=self.revision, circles=w.n_circles,
                           bounds=tuple(w.bounds.tolist()), robot_radius=w.robot_radius, robots=robots,
                           engine=self.keeper_name)

    def _refresh(self) -> None:
        self._status = self._make_status()  # one reference swap: readable from other threads at any time

    def status(self, queue_depth: int = 0, load: dict[str, int | bool] | None = None) -> StatusReply:
        """The last consistent status (safe to call from a zenoh callback while the worker plans); ``load`` is
        the worker's counters (``Worker.stats``)."""
        plan_ms, update_ms = tuple(self._plan_ms), tuple(self._update_ms)  # C-level copies: atomic under the GIL
        timings = Timings(**self._counts, **(load or {}), queue_depth=queue_depth,
                          plan_ms_median=statistics.median(plan_ms) if plan_ms else None,
                          plan_ms_max=max(plan_ms) if plan_ms else None,
                          update_ms_median=statistics.median(update_ms) if update_ms else None,
                          update_ms_last=update_ms[-1] if update_ms else None)
        return self._status.model_copy(update={"timings": timings, "uptime_s": time.monotonic() - self._started})
