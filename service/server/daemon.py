"""The ``splinenav serve`` daemon: one zenoh session serving one or more maps.

Zenoh callbacks only decode, record and enqueue; each map's worker thread plans and publishes. A refused
message is answered (query error reply) or published on ``splinenav/<map>/errors`` with a code, and never
reaches the world. Every input is recorded when received, the worker records which input it applied
(``AppliedInput``) before the outputs it caused, so a replay can feed the same inputs in the same order.
"""

from __future__ import annotations

import contextlib
import gc
import itertools
import logging
import signal
import threading
import time
import traceback
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh
from pydantic import BaseModel

from planner_core import kernels
from planner_core.world.obstacles import World
from schemas import (
    AppliedInput,
    CancelGoal,
    DeferredReplan,
    ErrorCode,
    Goal,
    IterationMessage,
    ObstacleUpdate,
    PathUpdate,
    PlanRequest,
    PoseUpdate,
    RadiusClaim,
    RobotAlive,
    RobotGone,
    Scenario,
    ServiceLimits,
)
from schemas.wire import InputKind
from service.recording.recorder import Recorder, recording_path
from service.recording.restore import History, find_history
from service.server.engine import Emitted, MapEngine, PlanSnapshot, Preempted
from service.server.scheduler import PlanPool, Stopping
from service.server.worker import Job, Worker
from service.wire.codec import WireError, decode, encode
from service.wire.keys import MapKeys
from service.wire.presence import DEFAULT_GRACE_S, MapPresence
from service.wire.zconfig import DEFAULT_ENDPOINT, make_config

log = logging.getLogger("splinenav.daemon")
JSON = zenoh.Encoding.APPLICATION_JSON

INPUT_MODELS: dict[InputKind, type[BaseModel]] = {
    InputKind.OBSTACLES: ObstacleUpdate, InputKind.GOAL: Goal, InputKind.POSE: PoseUpdate, InputKind.PLAN: PlanRequest,
    InputKind.CANCEL: CancelGoal}
ROBOT_INPUTS = (InputKind.GOAL, InputKind.POSE, InputKind.CANCEL)
SNAPSHOT_WAIT_S = 60.0
"""How long a planning job waits for the world lane to copy its graph (it runs one job, then this: a safety net)."""


@dataclass
class MapSpec:
    """A map's name and its initial world."""

    name: str
    scenario: Scenario


@dataclass
class DaemonConfig:
    maps: list[MapSpec]
    listen: list[str] = field(default_factory=lambda: [DEFAULT_ENDPOINT])
    connect: list[str] = field(default_factory=list)
    zenoh_config: Path | None = None
    mode: str = "peer"
    scouting: bool | None = None
    record: Path | None = None  # a directory (one file per run, named by time) or an explicit .mcap file
    rerun: str = "off"
    limits: ServiceLimits = field(default_factory=ServiceLimits)
    restore: bool = True  # with a recording directory: start from the history in its newest recording
    defer_replans: bool = True  # obstacle updates only check and quick-switch; optimisation runs in the background
    checkpoint_after_s: float = 2.0  # worker seconds on state inputs between two MapCheckpoints (0: never)
    rotate_bytes: int | None = None  # start a new recording segment after this many bytes (None: never)
    rotate_s: float | None = None  # ... or after this many seconds
    keep_segments: int | None = None  # delete older segments (but the first) beyond this many (None: keep all)
    foxglove: bool = True  # Foxglove view channels in the recording (service.views.foxglove)
    liveliness_grace_s: float = DEFAULT_GRACE_S  # a robot whose token is gone this long is dropped (RobotGone)
    ros2: bool = False  # ROS 2 robots through zenoh-bridge-ros2dds (service.server.ros2)
    ros2_prefix: str = ""
    plan_threads: int = 1  # planning jobs (plan queries, goals' first paths) computing at once (server.scheduler)
    argv: list[str] | None = None  # the command line, for the recording's metadata (default: sys.argv)


class MapService:
    """One map on the session: its keys, engine, worker and the callbacks that feed them."""

    def __init__(self, daemon: Daemon, spec: MapSpec) -> None:
        self.daemon = daemon
        self.keys = MapKeys(spec.name)
        self.limits = daemon.config.limits
        self.engine = MapEngine(spec.name, World.from_scenario(spec.scenario), self.limits,
                                on_iteration=self._on_iteration, defer_replans=daemon.config.defer_replans)
        self.worker = Worker(spec.name, self._handle, self._on_drop, self.limits.queue_size)
        # plan queries and goals' first paths beside the world lane, on snapshots it takes (MapEngine.take_snapshot)
        self.queries = PlanPool(f"{spec.name}", self._handle_planning, self._on_drop, self.limits.queue_size,
                                slots=daemon.config.plan_threads, estimate=_work_estimate,
                                hold=self.worker.world_update_pending)
        # a goal's first path (milliseconds) goes before background replans, which would share the interpreter
        self.worker.replans_wait = lambda: self.queries.holds(InputKind.GOAL)
        self._goal_rx: dict[str, int] = {}  # each robot's newest goal, cancel or drop, by receive number
        self._planning: dict[str, int] = {}  # robots whose goal is in the planning pool
        self._held_poses: dict[str, Job] = {}  # a pose sent after such a goal waits for it (world lane only)
        self._last_replan: dict[str, float] = {}  # worker thread only
        self._work_since_checkpoint = 0.0  # worker thread only
        self.checkpoint_due = False  # a new recording segment: checkpoint after the next state input
        self._declared: list[Any] = []
        self.presence: MapPresence | None = None
        self.expected_tokens: set[str] = set()  # after a restart: restored robots that held a liveliness token
        self.ros2: Any = None

    # --- zenoh side (callbacks: never plan here) ---------------------------------------------------------
    def declare(self, session: zenoh.Session) -> None:
        k = self.keys
        self._declared = [
            session.declare_subscriber(k.obstacles, lambda s: self._on_sample(InputKind.OBSTACLES, s)),
            session.declare_subscriber(k.goals, lambda s: self._on_sample(InputKind.GOAL, s)),
            session.declare_subscriber(k.poses, lambda s: self._on_sample(InputKind.POSE, s)),
            session.declare_subscriber(k.cancels, lambda s: self._on_sample(InputKind.CANCEL, s)),
            session.declare_queryable(k.plan, self._on_plan_query),
            session.declare_queryable(k.status, self._on_status_query),
            session.declare_queryable(k.paths, self._on_path_query),
        ]
        cfg = self.daemon.config
        self.presence = MapPresence(session, k.map, cfg.liveliness_grace_s, self._on_robot_gone,
                                    on_change=self._on_token, expect=self.expected_tokens)
        if cfg.ros2:
            from service.server.ros2 import MapRos2

            self.ros2 = MapRos2(session, k.map, self.accept, lambda exc, key: self._refuse(exc, key),
                                known=lambda robot: self.engine.last_path(robot) is not None,
                                prefix=cfg.ros2_prefix, max_payload_bytes=self.limits.max_payload_bytes)

    def undeclare(self) -> None:
        for extra in (self.presence, self.ros2):
            if extra is not None:
                extra.close()
        for entity in self._declared:
            with contextlib.suppress(Exception):  # a closing session may have dropped it already
                entity.undeclare()
        self._declared = []

    def _on_sample(self, kind: InputKind, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        try:
            robot = self.keys.robot_of(key) if kind in ROBOT_INPUTS else None
        except ValueError as exc:
            return self._refuse(WireError(ErrorCode.INVALID_MESSAGE, str(exc)), key)
        try:
            message = decode(INPUT_MODELS[kind], sample.payload.to_bytes(), self.limits)
        except WireError as exc:
            return self._refuse(exc, key)
        self.accept(kind, robot, message, key)
        return None

    def accept(self, kind: InputKind, robot: str | None, message: BaseModel, key: str | None = None) -> None:
        """A decoded input into the worker (JSON from zenoh, or a ROS 2 message as the same model): recorded
        on the robot's JSON key, so that a replay does not care where it came from."""
        kind = InputKind(kind)
        if key is None:
            key = {InputKind.GOAL: self.keys.goal, InputKind.POSE: self.keys.pose,
                   InputKind.CANCEL: self.keys.cancel}[kind](robot) if kind != InputKind.OBSTACLES \
                else self.keys.obstacles  # type: ignore[arg-type]
        if kind == InputKind.GOAL and self._off_lane(message):  # its first path is computed beside the world lane
            self._enqueue(Job(kind, message, key=key, robot=robot), self.queries)
            return
        goal_like = kind in (InputKind.GOAL, InputKind.CANCEL)  # a cancel replaces a pending goal
        self._enqueue(Job(kind, message, coalesce=(kind, robot) if kind == InputKind.POSE else
                          (InputKind.GOAL, robot) if goal_like else None,
                          clears=((InputKind.POSE, robot),) if goal_like else (),
                          key=key, robot=robot, urgent=kind == InputKind.OBSTACLES, preempts=goal_like))

    def wait_idle(self, timeout: float = 60.0) -> bool:
        """The world lane and the planning pool both idle at once (a planning job hands a goal back to the lane)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for lane in (self.worker, self.queries, self.worker):
                if not lane.wait_idle(max(0.0, deadline - time.monotonic())):
                    return False
            if not self.queries.depth and self.worker.wait_idle(0):
                return True
        return False

    def _on_token(self, robot: str, alive: bool) -> None:
        self.daemon.record(self.keys.alive(robot), RobotAlive(robot_id=robot, alive=alive))

    def expect_tokens(self, history: History) -> None:
        """After a restore: the restored robots that held a token in the run before must show it again within
        the grace period, or be dropped (their client may have died while no daemon ran). Recorded again, so
        that a later restart from this run knows them too."""
        from service.recording.restore import tracked_robots

        with_goal = {r.robot_id for r in self.engine.status().robots}
        self.expected_tokens = tracked_robots(history.file, self.keys.map) & with_goal
        for robot in sorted(self.expected_tokens):
            self.daemon.record(self.keys.alive(robot), RobotAlive(robot_id=robot, alive=False))

    def _on_robot_gone(self, robot: str) -> None:
        """Liveliness: the robot's token has been gone for the grace period; dropping it is an input."""
        message = RobotGone(robot_id=robot, grace_s=self.daemon.config.liveliness_grace_s)
        self._enqueue(Job(InputKind.DROP, message, clears=((InputKind.POSE, robot), (InputKind.GOAL, robot)),
                          key=self.keys.gone(robot), robot=robot))

    def _on_path_query(self, query: zenoh.Query) -> None:
        """A late follower asks for a robot's current path (``robots/<id>/path``, or ``robots/*/path`` for all)."""
        try:
            robot = self.keys.robot_of(str(query.key_expr))
        except ValueError:
            robot = None
        for status in self.engine.status().robots:
            if robot is not None and status.robot_id != robot:
                continue
            last = self.engine.last_path(status.robot_id)
            if last is not None:
                query.reply(self.keys.path(status.robot_id), encode(last), encoding=JSON)
        query.drop()

    def _on_plan_query(self, query: zenoh.Query) -> None:
        key = str(query.key_expr)
        payload = query.payload.to_bytes() if query.payload is not None else b""
        try:
            request = decode(PlanRequest, payload, self.limits)
        except WireError as exc:
            self._refuse(exc, key, query=query)
            return
        self._enqueue(Job(InputKind.PLAN, request, key=key, robot=None, query=query), self.queries)

    def _on_status_query(self, query: zenoh.Query) -> None:
        lane, pool = self.worker.stats(), self.queries.stats()
        load = {**lane, "busy": lane["busy"] + pool["busy"], "plan_turns_handed": pool["preempted"],
                "plan_queries_pending": self.queries.depth}
        status = self.engine.status(self.worker.depth + self.queries.depth, load)
        query.reply(self.keys.status, encode(status), encoding=JSON)
        query.drop()
        self.daemon.record(self.keys.status, status)

    def _off_lane(self, message: Goal) -> bool:
        """Whether a goal's first path is computed in the planning pool: in defer mode, for a robot radius the map
        keeps already (a new radius takes a slot, a state change: the world lane does that one as before)."""
        return self.engine.defer_replans and self.engine.radius_kept(message.robot_radius)

    def _enqueue(self, job: Job, lane: Worker | PlanPool | None = None) -> None:
        rx = self.daemon.next_rx()
        job.rx = rx
        self.daemon.record(self.keys.input(job.kind), job.payload, sequence=rx)
        if job.kind in (InputKind.GOAL, InputKind.CANCEL, InputKind.DROP):
            self._goal_rx[job.robot] = rx  # in the order received: a goal taken later checks it is still the newest
            if job.kind == InputKind.GOAL and lane is self.queries:
                self._planning[job.robot] = rx
        if not (lane or self.worker).submit(job):
            self._record_applied(job, "rejected")
            lane = "world updates" if job.urgent else "planning jobs" if lane is self.queries else "inputs"
            self._refuse(WireError(ErrorCode.BUSY, f"map {self.keys.map!r} has {self.limits.queue_size} pending "
                                   f"{lane} (the limit); try again later", seq=getattr(job.payload, "seq", None),
                                   request_id=getattr(job.payload, "request_id", None)),
                         job.key, rx=rx, query=job.query)

    def _refuse(self, exc: WireError, key: str, *, rx: int | None = None, query: zenoh.Query | None = None) -> None:
        """Tell the sender (error reply) or everyone (``errors`` topic); record it; the world stays as it is."""
        message = exc.to_message(key, rx)
        self.engine.count_error()
        log.info("refused on %s: %s %s %s", key, message.code, message.message, "; ".join(message.details))
        if query is not None:
            query.reply_err(encode(message), encoding=JSON)
            query.drop()
        else:
            self.daemon.put(self.keys.errors, message)
        self.daemon.record(self.keys.errors, message, sequence=rx or 0)

    # --- worker side ---------------------------------------------------------------------------------------
    def _record_applied(self, job: Job, outcome: str, revision: int | None = None) -> None:
        self.daemon.record(self.keys.applied, AppliedInput(
            map=self.keys.map, rx=job.rx, topic=job.key, kind=job.kind,  # type: ignore[arg-type]
            robot_id=job.robot, outcome=outcome, revision=revision))  # type: ignore[arg-type]

    def _on_drop(self, job: Job, why: str) -> None:
        if job.kind == InputKind.SNAPSHOT:  # not an input: the planning job waiting for it gives up
            job.payload[1].set_exception(WireError(ErrorCode.BUSY, "the daemon is shutting down"))
            return
        if job.kind == InputKind.CHECKPOINT:
            return
        self._record_applied(job, "superseded")
        query = job.query
        if query is not None:  # only at shutdown: queries are never coalesced
            self._refuse(WireError(ErrorCode.BUSY, "the daemon is shutting down"), job.key,
                         rx=job.rx, query=query)

    def restore(self, history: History) -> None:
        """Start from the crashed run's newest checkpoint, if any (recorded again, ``restored``), then re-run
        the inputs it applied after it through the worker path (recorded again, nothing published: the session
        is not open yet), so the world, the robots' goals and this run's recording continue it."""
        if history.checkpoint is not None:
            self.engine = MapEngine.from_checkpoint(history.checkpoint, self.limits, on_iteration=self._on_iteration)
            self.daemon.record(self.keys.checkpoint, self.engine.checkpoint(restored=True))
        for applied, message in history.inputs:
            rx = self.daemon.next_rx()
            self.daemon.record(self.keys.input(applied.kind), message, sequence=rx)
            self._handle(Job(applied.kind, message, key=applied.topic, robot=applied.robot_id, rx=rx,
                             revision=applied.revision), schedule=False)
        self.engine.paths_in_force()  # every path checked in the world it restored (here: no worker runs yet)
        self._schedule_replans(self.engine.pending())  # what the crashed run had not got round to

    def publish_paths(self) -> None:
        """Every robot's current path again (after a restore: the robots get their paths without asking). Only
        read here (the worker may run already): each was checked in the world restored, and every input since
        keeps the robot's last path valid or replaces it."""
        for robot in self.engine.status().robots:
            last = self.engine.last_path(robot.robot_id)
            if last is not None:
                self.daemon.put(self.keys.path(robot.robot_id), last)

    def _schedule_replans(self, robots: list[str]) -> None:
        """A replan job per robot: at once when the robot drives an unoptimised path or has none; a
        reconsideration (is another class cheaper now?) not sooner than ``reconsider_period_s`` after the
        robot's last replan, so a stream of obstacle moves does not keep the worker optimising."""
        now = time.monotonic()
        for rid in robots:
            ready = now if self.engine.pending_is_urgent(rid) else \
                self._last_replan.get(rid, float("-inf")) + self.limits.reconsider_period_s
            self.worker.submit_replan(Job(InputKind.REPLAN, None, coalesce=(InputKind.REPLAN, rid), ready=ready,
                                          key=self.keys.replan(rid), robot=rid))

    def _count_applied(self, seconds: float) -> None:
        """After ``checkpoint_after_s`` seconds of worker time on inputs that change the map, its whole state
        goes into the recording (flushed): a restart then re-runs about that much work, not the whole run."""
        self._work_since_checkpoint += seconds
        if self._work_since_checkpoint >= self.daemon.config.checkpoint_after_s or self.checkpoint_due:
            self._checkpoint()

    def _checkpoint(self) -> None:
        if self.daemon.config.checkpoint_after_s > 0 and self.daemon.recorder is not None:
            self._work_since_checkpoint, self.checkpoint_due = 0.0, False
            self.daemon.record(self.keys.checkpoint, self.engine.checkpoint())
            self.daemon.flush()

    def checkpoint_soon(self) -> None:
        """A new recording segment needs this map's state in it: after the next state input, or (an idle or
        only queried map) as a background job of the world lane."""
        self.checkpoint_due = True
        self.worker.submit_replan(Job(InputKind.CHECKPOINT, None, coalesce=InputKind.CHECKPOINT,
                                      key=self.keys.checkpoint))

    def _handle(self, job: Job, schedule: bool = True) -> None:
        t0 = time.perf_counter()
        if job.kind == InputKind.REPLAN and job.payload is None and schedule:
            self._run_replan(job, t0)
            return
        if job.kind == InputKind.SNAPSHOT:
            radius, future = job.payload
            future.set_result(self.engine.take_snapshot(radius))
            return
        if job.kind == InputKind.CHECKPOINT:
            if self.checkpoint_due:  # not taken after a state input meanwhile
                self._checkpoint()
            return
        if job.kind == InputKind.POSE and schedule and self._planning.get(job.robot, job.rx) < job.rx:
            self._hold_pose(job)  # it follows a goal still being planned: it goes after that goal
            return
        if job.kind == InputKind.GOAL and self._planning.get(job.robot) == job.rx:
            del self._planning[job.robot]  # back from the planning pool: a pose sent after it may go now
            try:
                self._handle(job, schedule)
            finally:
                self._release_pose(job.robot)
            return
        if job.kind == InputKind.GOAL and schedule and self._goal_rx.get(job.robot, job.rx) != job.rx:
            self._record_applied(job, "superseded")  # a newer goal, a cancel or a drop came while it was planned
            return
        if job.kind == InputKind.CANCEL and schedule and self.engine.last_path(job.robot) is None \
                and self._planning.get(job.robot, job.rx) < job.rx:
            self._record_applied(job, "superseded")  # it cancels a first goal still being planned: nothing to forget
            return
        if job.kind == InputKind.GOAL and job.revision is not None and job.revision < self.engine.checkpoint_revision:
            job.first, job.revision = None, None  # planned before the newest checkpoint: a restart from it could not
            # plan on that world again (its plans keeper starts there), so the lane plans it, as a restart will
        # a goal or a pose may compute a first path here: it stops for a world update (and runs again after it), so
        # it is recorded once it has run, before its path is published (as replans are)
        stoppable = schedule and job.kind in (InputKind.GOAL, InputKind.POSE)
        if not stoppable:
            self._applied(job)
        query, key, rx = job.query, job.key, job.rx
        try:
            emitted = self.engine.run(job.kind, job.payload, job.robot,
                                      early=lambda update, outcome: self._emit_path(update, outcome),
                                      at_revision=job.revision, first=job.first or None,
                                      interrupt=self.worker.world_update_pending if stoppable else None)
        except Preempted:
            self.worker.requeue(job)
            return
        except WireError as exc:
            if stoppable:
                self._applied(job)
            for update, outcome in exc.paths:  # a rolled-back world keeper re-planned every robot
                self._emit_path(update, outcome)
            self._refuse(exc, key, rx=rx, query=query)
            if exc.paths and schedule:
                self._schedule_replans(self.engine.pending())  # their optimisation, as after any goal
            return
        except Exception as exc:  # never let a bug stop the map's worker
            if stoppable:
                self._applied(job)
            log.error("internal error on %s: %s", key, traceback.format_exc())
            self._refuse(WireError(ErrorCode.INTERNAL_ERROR, f"{type(exc).__name__}: {exc}"), key, rx=rx,
                         query=query)
            return
        if stoppable:
            self._applied(job)
        self._emit(job, emitted)
        if schedule:
            self._schedule_replans(emitted.pending)
            if job.kind != InputKind.PLAN:
                self._count_applied(time.perf_counter() - t0)

    def _hold_pose(self, job: Job) -> None:
        older = self._held_poses.get(job.robot)
        if older is not None:
            self._record_applied(older, "superseded")
        self._held_poses[job.robot] = job
        if job.robot not in self._planning:  # the goal came back (or was refused) meanwhile
            self._release_pose(job.robot)

    def _release_pose(self, robot: str | None) -> None:
        held = self._held_poses.pop(robot, None)  # type: ignore[arg-type]
        if held is not None:
            self.worker.requeue(held)

    def _applied(self, job: Job) -> None:
        """Record that the world lane applied ``job`` (a goal with the revision its first path was computed on),
        flushed before any client can see its effect (``service.recording.restore``)."""
        self._record_applied(job, "applied", job.revision if job.kind == InputKind.GOAL else None)
        self.daemon.flush()

    def _handle_planning(self, job: Job, checkpoint: Callable[[], None]) -> None:
        """A job of the planning pool (``service.server.scheduler``): a plan query, or a goal's first path. Both plan
        on a snapshot of the newest world the world lane took (``_snapshot``: a world update never waits for
        them) and call ``checkpoint`` at their pause points (where they wait while a world update runs, and hand
        their turn to a job that has had less time)."""
        if job.kind == InputKind.GOAL:
            self._first_path(job, checkpoint)
            return
        engine, query, key, rx = self.engine, job.query, job.key, job.rx
        started = []

        def start(revision: int) -> None:  # recorded before planning, with the revision planned on (replay)
            started.append(revision)
            self._record_applied(job, "applied", revision)

        try:
            emitted = engine.plan(job.payload, on_claim=self._record_claim, pause=checkpoint, snapshot=self._snapshot,
                                  on_start=start)
        except Stopping:
            raise  # the pool answers it (BUSY: shutting down)
        except WireError as exc:
            if not started:
                self._record_applied(job, "applied", engine.revision)
            self._refuse(exc, key, rx=rx, query=query)
            return
        except Exception as exc:  # never let a bug stop the planning pool
            if not started:
                self._record_applied(job, "applied", engine.revision)
            log.error("internal error on %s: %s", key, traceback.format_exc())
            self._refuse(WireError(ErrorCode.INTERNAL_ERROR, f"{type(exc).__name__}: {exc}"), key, rx=rx,
                         query=query)
            return
        self._emit(job, emitted)

    def _first_path(self, job: Job, checkpoint: Callable[[], None]) -> None:
        """A goal's first path on a snapshot, handed back to the world lane, which takes it only if the exact check
        passes in the world of then (``MapEngine.goal``); if it cannot be computed here, the lane computes it."""
        first, revision = None, None
        try:
            snap = self._snapshot(job.payload.robot_radius, stale_ok=True)

            def interrupt() -> bool:
                checkpoint()
                return False

            first, revision = self.engine.first_path_on(snap, job.payload, interrupt), snap.revision
        except Stopping:
            raise
        except Exception as exc:  # the world lane plans it instead (and refuses what it must)
            log.info("first path of %s not computed off the lane: %s", job.robot, exc)
        adopt = Job(InputKind.GOAL, job.payload, coalesce=("first path", job.robot),
                    clears=((InputKind.POSE, job.robot),), key=job.key, robot=job.robot, rx=job.rx, preempts=True,
                    first=first if first is not None else False, revision=revision)  # False: the lane computes it
        if not self.worker.submit(adopt):
            self._planning.pop(job.robot, None)  # type: ignore[arg-type]
            self._release_pose(job.robot)
            self._busy(job, "inputs")

    def _snapshot(self, radius: float | None, stale_ok: bool = False) -> PlanSnapshot:
        """The newest world and a copy of its graph: the one taken for this revision, else the world lane takes it
        (an urgent job: it runs after the running job and the world updates waiting). ``stale_ok`` (a goal's first
        path, which the world lane checks exactly in the world of then anyway): an older snapshot does, and a
        newer one is asked for without waiting for it."""
        snap = self.engine.snapshot_at_now(radius)
        if snap is not None:
            return snap
        future: Future[PlanSnapshot] = Future()
        older = self.engine.latest_snapshot(radius) if stale_ok else None
        job = Job(InputKind.SNAPSHOT, (radius, future), urgent=True)
        if not self.worker.submit(job) and older is None:
            raise WireError(ErrorCode.BUSY, f"map {self.keys.map!r} has {self.limits.queue_size} pending world "
                            "updates (the limit); try again later")
        return older if older is not None else future.result(SNAPSHOT_WAIT_S)

    def _busy(self, job: Job, lane: str) -> None:
        self._record_applied(job, "rejected")
        self._refuse(WireError(ErrorCode.BUSY, f"map {self.keys.map!r} has {self.limits.queue_size} pending {lane} "
                               "(the limit); try again later"), job.key, rx=job.rx, query=job.query)

    def _record_claim(self, radius: float) -> None:
        """A plan query took a robot-radius slot: a state input (``RadiusClaim``), recorded and flushed before the
        plan is answered, so a restart and a replay take the same slots."""
        rx = self.daemon.next_rx()
        self.daemon.record(self.keys.input("radius"), RadiusClaim(robot_radius=radius), sequence=rx)
        self._record_applied(Job(InputKind.RADIUS, None, rx=rx, key=self.keys.radius, robot=None), "applied")
        self.daemon.flush()

    def _run_replan(self, job: Job, t0: float) -> None:
        """A robot's pending replan, stopped (and asked again) as soon as a world update, a goal or a plan query
        waits; recorded as an input (``DeferredReplan``) once it has run, before its path is published, so the
        replay runs it at the same place among the inputs."""
        rid = job.robot
        message = DeferredReplan(robot_id=rid, revision=self.engine.revision)
        try:
            emitted = self.engine.replan(message, yield_to=self.worker.should_yield)
        except Preempted:
            self.worker.submit_replan(Job(InputKind.REPLAN, None, coalesce=job.coalesce, key=job.key, robot=job.robot,
                                          rx=job.rx))
            return
        except Exception:  # never let a bug stop the map's worker; the robot keeps its valid path
            log.error("replan of %s failed: %s", rid, traceback.format_exc())
            self._retry_replan(job)
            return
        self._last_replan[rid] = time.monotonic()
        job.payload, job.rx = message, self.daemon.next_rx()
        self.daemon.record(self.keys.input("replan"), message, sequence=job.rx)
        self._record_applied(job, "applied")
        self.daemon.flush()
        self._emit(job, emitted)
        self._schedule_replans(emitted.pending)  # what this replan left (a goal's refinement: reconsider)
        self._count_applied(time.perf_counter() - t0)

    def _retry_replan(self, job: Job) -> None:
        """A replan that raised keeps its place: still pending in the keeper, asked again after the reconsider
        period (not dropped, so a robot waiting on a retry is not left pathless; not at once, so a replan that
        always fails does not spin the worker)."""
        self.worker.submit_replan(Job(InputKind.REPLAN, None, coalesce=job.coalesce, key=job.key, robot=job.robot,
                                      rx=job.rx, ready=time.monotonic() + self.limits.reconsider_period_s))

    def _emit(self, job: Job, emitted: Emitted) -> None:
        views, k = self.daemon.views, self.keys
        if job.kind == InputKind.GOAL and views is not None:
            views.goal(k.map, job.robot, job.payload)
        if job.kind == InputKind.POSE and views is not None:
            views.pose(k.map, job.robot, job.payload.pose)
        if job.kind == InputKind.DROP and views is not None:
            views.dropped(k.map, job.robot)
        if emitted.world_changed and views is not None:
            views.world(k.map, self.engine.world, self.engine.graph)
        for update, outcome in emitted.paths:
            self._emit_path(update, outcome)
        if emitted.reply is not None:
            reply, outcome = emitted.reply
            query = job.query
            query.reply(k.plan, encode(reply), encoding=JSON)
            query.drop()
            self.daemon.record(k.plan_reply, reply)
            if views is not None:
                views.reply(reply, outcome)

    def _emit_path(self, update: PathUpdate, outcome: Any) -> None:
        """Publish, record and draw one path update (also called mid-update for a quick class switch)."""
        key = self.keys.path(update.robot_id)
        self.daemon.put(key, update)
        self.daemon.record(key, update)
        if self.ros2 is not None:
            self.ros2.path(update)
        if self.daemon.views is not None:
            self.daemon.views.path(update, outcome)

    def _on_iteration(self, message: IterationMessage) -> None:
        self.daemon.record(self.keys.iterations, message)
        if self.daemon.views is not None:
            self.daemon.views.iteration(message)


class Daemon:
    """The session, the recorder, the views and the maps; ``start()`` then ``close()``."""

    def __init__(self, config: DaemonConfig) -> None:
        self.config = config
        self.session: zenoh.Session | None = None
        self.recorder: Recorder | None = None
        self.views: Any = None
        self.maps: dict[str, MapService] = {}
        self._rx = itertools.count(1)
        self.restored: dict[str, History] = {}
        self._closed = False

    @property
    def recording(self) -> Path | None:
        return self.recorder.path if self.recorder is not None else None

    def _checkpoint_topics(self) -> set[str]:
        """What a segment must hold for a restart to start from it: every map's checkpoint."""
        return {m.keys.checkpoint for m in self.maps.values()} or {"(no map yet)"}

    def _on_rotate(self, segment: Path) -> None:
        """A new segment: each map checkpoints in it soon, so that a restart (and a replay of a run whose older
        segments were deleted) can start in this segment."""
        for m in list(self.maps.values()):
            m.checkpoint_soon()

    def next_rx(self) -> int:
        return next(self._rx)

    def record(self, topic: str, message: BaseModel, *, sequence: int = 0) -> None:
        if self.recorder is not None:
            self.recorder.write(topic, message, sequence=sequence)

    def flush(self) -> None:
        if self.recorder is not None:
            self.recorder.flush()

    def put(self, key: str, message: BaseModel) -> None:
        if self.session is not None and not self._closed:
            self.session.put(key, encode(message), encoding=JSON)

    def start(self) -> Daemon:
        cfg = self.config
        if not cfg.maps:
            raise ValueError("the daemon needs at least one map")
        names = [m.name for m in cfg.maps]
        if len(set(names)) != len(names):
            raise ValueError(f"map names must be unique, got {names}")
        restore_from = None
        if cfg.record is not None:
            path = cfg.record if cfg.record.suffix == ".mcap" else recording_path(cfg.record)
            restore_from = cfg.record if cfg.restore and cfg.record.suffix != ".mcap" else None
            self.recorder = Recorder(path, rotate_bytes=cfg.rotate_bytes, rotate_s=cfg.rotate_s,
                                     keep_segments=cfg.keep_segments, restorable=self._checkpoint_topics,
                                     on_rotate=self._on_rotate)
        self._open_views()
        try:
            for spec in cfg.maps:
                mapsvc = MapService(self, spec)
                self.maps[spec.name] = mapsvc
                snapshot = mapsvc.engine.snapshot()
                history = None
                if restore_from is not None and self.recorder is not None:
                    history = find_history(restore_from, snapshot, exclude=self.recorder.path)
                self.record(mapsvc.keys.world, snapshot.model_copy(
                    update={"restored": len(history.inputs) if history else 0,
                            "from_checkpoint": history is not None and history.checkpoint is not None}))
                if history is not None:
                    mapsvc.restore(history)
                    mapsvc.expect_tokens(history)
                    self.restored[spec.name] = history
                mapsvc.engine.plan_on_snapshots()  # from now on the planning pool plans on the world lane's snapshots
                if self.views is not None:
                    self.views.world(spec.name, mapsvc.engine.world, mapsvc.engine.graph)
            conf = make_config(mode=cfg.mode, listen=cfg.listen, connect=cfg.connect,
                               config_file=cfg.zenoh_config, scouting=cfg.scouting)
            self.session = zenoh.open(conf)
            for mapsvc in self.maps.values():
                mapsvc.declare(self.session)
            self.flush()
            for name in self.restored:
                self.maps[name].publish_paths()
        except BaseException:
            self.close()
            raise
        return self

    def _open_views(self) -> None:
        """rerun (``--rerun``) and Foxglove's channels in the recording; the run's metadata record."""
        from service.views.rerun_log import combine, open_views

        cfg, fox = self.config, None
        if self.recorder is not None:
            from service.views.foxglove import FoxgloveViews, map_summary, recording_metadata

            self.recorder.add_metadata("splinenav", recording_metadata(
                {m.name: map_summary(World.from_scenario(m.scenario)) for m in cfg.maps}, cfg.limits, argv=cfg.argv,
                extra={"defer_replans": cfg.defer_replans, "checkpoint_after_s": cfg.checkpoint_after_s,
                       "liveliness_grace_s": cfg.liveliness_grace_s, "ros2": cfg.ros2, "foxglove": cfg.foxglove}))
            if cfg.foxglove:
                recorder = self.recorder
                fox = FoxgloveViews(lambda topic, name, schema, data, t: recorder.write_json(
                    topic, name, schema, data, log_time_ns=t))
        self.views = combine(open_views(cfg.rerun, maps=[m.name for m in cfg.maps]) if cfg.rerun != "off" else None,
                             fox)

    def wait_idle(self, timeout: float = 60.0) -> bool:
        """Every map's queue empty and its worker idle (for the demo and tests)."""
        deadline = time.monotonic() + timeout
        return all(m.wait_idle(max(0.0, deadline - time.monotonic())) for m in self.maps.values())

    def close(self) -> None:
        """Stop taking input, stop the workers, close the session, then the recording and the views."""
        if self._closed:
            return
        for mapsvc in self.maps.values():
            mapsvc.undeclare()
        for mapsvc in self.maps.values():
            mapsvc.queries.stop()  # first: a planning job may wait for the world lane, never the other way round
            mapsvc.worker.stop()
        self._closed = True
        if self.session is not None:
            self.session.close()
        if self.views is not None:
            self.views.close()  # first: the Foxglove views write their last graph into the recording
        if self.recorder is not None:
            self.recorder.close()

    def __enter__(self) -> Daemon:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


def _file_state(history: History) -> str:
    """How the restored run's files ended: damaged (corruption, what was lost) is not a crash's cut."""
    segments = f", {len(history.files)} segments" if len(history.files) > 1 else ""
    if history.read_from:
        segments += f" (read from segment {history.read_from})"
    if history.damage:
        return f"{segments}; {history.damage}"
    return f"{segments}, truncated file" if history.truncated else segments


def serve(config: DaemonConfig, announce: Callable[[str], None] = print) -> int:
    """Run until SIGINT or SIGTERM; the main thread only waits (signals are not delivered inside zenoh calls)."""
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        kernels.warm_up()  # load the compiled planner kernels before "ready": the first plan does not wait for them
        with Daemon(config) as daemon:
            maps = ", ".join(f"{name} ({s.engine.world.n_circles} circles, {s.engine.keeper_name} world)"
                             for name, s in daemon.maps.items())
            for name, history in daemon.restored.items():
                status = daemon.maps[name].engine.status()
                since = f"a checkpoint at revision {history.checkpoint.revision} and " if history.checkpoint else ""
                announce(f"splinenav serve: map {name} restored from {history.file} "
                         f"({since}{len(history.inputs)} inputs{_file_state(history)}): "
                         f"revision {status.revision}, {status.circles} circles, {len(status.robots)} robot(s)")
            where = ", ".join(config.listen or []) or "config file endpoints"
            settle_heap()
            announce(f"splinenav serve: ready; maps {maps}; listening on {where}; "
                     f"recording {daemon.recording or 'off'}")
            while not stop.wait(0.5):
                pass
            announce("splinenav serve: stopping")
        announce("splinenav serve: stopped")
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


def settle_heap() -> int:
    """Collect once, then move every object alive to the collector's permanent generation (``gc.freeze``);
    returns how many objects it holds.

    The modules, kernels, schemas and graphs of start-up live as long as the process, yet every full collection
    scanned them all: under ``bench load`` (32 robots) those passes took 60-160 ms, with every thread stopped,
    and they were the quick switch's p99. Frozen, they are never scanned again (full passes then take 1-2 ms).
    """
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def _work_estimate(job: Job) -> float:
    """How much work a planning job's parameters allow (relative units: the pool admits cheap ones first when it
    is full): a first path is a route search; a plan query optimises ``homotopies`` classes of up to
    ``max_knots`` iterations, each of up to ``max_nm_iterations`` simplex steps with the paper's optimisers."""
    if job.kind != InputKind.PLAN:
        return 1.0
    p = job.payload.params
    steps = p.max_nm_iterations / 50.0 if p.optimizer not in ("gradient", "newton") else 4.0
    return 1.0 + p.homotopies * p.max_knots * steps
