"""``splinenav bench load``: the daemon under a fleet of robots and a steady stream of obstacle updates.

One run per fleet size (``--robots 1,8,32``), each against a fresh daemon (``splinenav serve --fresh``, a
temporary recording directory) on a free loopback port, plus an overload run (32 robots, ``--queue-size 16``,
poses and updates at 20 Hz) that shows how the daemon sheds load: BUSY refusals and per-robot coalescing,
with the queue staying within its limit.

The world is ``bench_service.forest()`` (200 circles, 100 x 100, robot radius 0.5) plus ``movers`` circles of
radius 2 (ids ``mover-<k>``), added by the first obstacle batch (revision 1: a scenario file numbers its
circles, so named movers need a batch). Two zenoh sessions in this process drive it, on the same 2-core
machine as the daemon (the client's own work competes with the daemon's: its CPU seconds are in the JSON):

- sensor: one ObstacleUpdate per tick at ``--update-hz`` with a ``move`` of every mover (straight lines
  bouncing off the bounds at ``MOVER_SPEED``). A mover never comes closer than ``(R + robot radius) * 1.5``
  to a simulated robot: such a move is skipped (the op keeps its position) and the mover turns round, so
  every batch holds every mover's absolute position;
- fleet: all N simulated robots, one subscriber on ``robots/*/path`` and one on ``errors``. A robot sends a
  goal from a random free start (legs longer than ``MIN_LEG``), waits for the path, drives it at ``--speed``
  (a 20 Hz simulation thread) and sends its pose at ``--pose-hz`` while it drives. A path update for it is
  followed from the point of the new path nearest to the robot (not OK: it stops and waits; after
  ``GIVE_UP_S`` it picks another goal). At the goal it sends a new one. A goal answered BUSY on ``errors``
  (the message's key is the goal's key) is counted as shed and sent again after ``BACKOFF_S``. A robot also
  holds still instead of driving into a mover's latest position (its repaired path is on the way);
- a status query once a second on the fleet's session (the queue depth).

Measured over ``--seconds`` after a warm-up in which every robot got its first path (the robots wait at
their starts until then, sending nothing but their first goal, so that the window starts alike for all), then
a drain of up to ``DRAIN_S`` seconds with nothing sent (until every goal and batch is answered and the queue
and the background replans are done):

- plan latency: goal publish -> the robot's first path update with reason ``goal`` after it (p50 / p99 /
  max); late = slower than ``--deadline-ms``; dropped = goals without a path or a BUSY at the end;
- repair latency: publish of the batch the daemon applied as revision r -> a path update with reason
  ``update`` and revision r (the quick class switch or a plain update); refined paths (``refine``) counted;
- shed: BUSY refusals by the kind of input (goal / pose / obstacles); batches sent against the daemon's final
  revision (one per applied batch, from 0) and the refused ones: every batch must be applied or refused;
- safety, by a brute-force check that shares no code with the daemon's (``service.bench.oracle``), on the world
  this process sent (the scenario plus the movers of each batch): every OK path against the world of the
  revision it names, and, after every revision, *every* robot's path then in force (its newest path update of
  that revision or before, whether or not it was published for that revision), from the robot's own position
  when that batch was sent to a goal it was given. Which batch became which revision is read from the
  daemon's recording (the worker's ``AppliedInput`` records in order; a BUSY refusal does not say which batch
  it refused);
- daemon side: the largest queue depth (the worker's own maximum, else the polled one), and the worker's
  ``Timings`` at the end. The JSON adds the median latencies per quarter of the window (a growing queue
  shows as a growing median), the polled queue depths and both processes' CPU seconds.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import re
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from planner_core.world.geometry import nearest_on_path, point_at_arc
from schemas import AddCircle, ErrorCode, ErrorMessage, MoveCircle, ObstacleUpdate, PathUpdate, PlanStatus
from service.bench.oracle import ahead_of, path_problem
from service.bench.serve_process import ServeProcess
from service.bench.worlds import forest, free_points
from service.client import Client, ClientError
from service.recording.recorder import read_recording
from service.scenes import InputError, comma_list, require_positive
from service.views.progress import bar
from service.views.report import emit_json
from service.wire.keys import MapKeys

MAP = "load"
MOVER_RADIUS = 2.0
MOVER_SPEED = 4.0  # units/s
KEEP_OFF = 1.5  # movers stay (R + robot radius) * KEEP_OFF away from every robot
TICK_HZ = 20.0  # the fleet's simulation
BACKOFF_S = 0.2  # a goal refused BUSY is sent again after this
MIN_LEG = 30.0  # start-goal distance of every goal
GIVE_UP_S = 3.0  # a robot stopped on a not-OK path this long picks another goal
DRAIN_S = 5.0
WARMUP_S = 120.0  # at most, for every robot's first path
LOAD_FIELDS = ("busy", "superseded", "replans", "replans_coalesced", "replans_pending", "replans_deferred",
               "queue_depth_max")
"""The worker's load counters in ``Timings``, read with a default (a daemon of another version may lack some)."""


@dataclass(frozen=True)
class LoadConfig:
    """One run: fleet size, rates and the daemon's queue (None: its default)."""

    robots: int
    seconds: float = 20.0
    update_hz: float = 5.0
    pose_hz: float = 5.0
    speed: float = 8.0
    deadline_ms: float = 1000.0
    movers: int = 6
    queue_size: int | None = None
    checkpoint_after: float | None = None  # the daemon's --checkpoint-after (None: its default)
    plan_threads: int | None = None  # the daemon's --plan-threads (None: its default)
    restart: bool = False  # afterwards, time a restart on the run's recording directory
    seed: int = 1
    drain_s: float = DRAIN_S
    label: str = ""

    @property
    def name(self) -> str:
        return self.label or f"{self.robots} robot{'s' if self.robots != 1 else ''}"


def applied_batches(path: Path | None, keys: MapKeys) -> list[int] | None:
    """Seqs of the obstacle batches the worker took, in order, from the daemon's recording (None: no file).

    The worker records an ``AppliedInput`` (with the input's receive number ``rx``) before it runs an input;
    the input itself is recorded on its kind's topic with ``rx`` as the MCAP sequence. A file cut short by a kill
    gives what was read.
    """
    if path is None or not path.exists():
        return None
    seq_of: dict[int, int] = {}
    order: list[int] = []
    for rec in read_recording(path).messages:
        if rec.topic in (keys.input("obstacles"), keys.obstacles):  # its kind's channel (older files: its key)
            seq_of[rec.sequence] = int(rec.data["seq"])
        elif rec.topic == keys.applied and rec.data.get("kind") == "obstacles" and rec.data.get("outcome") == "applied":
            order.append(int(rec.data["rx"]))
    return [seq_of[rx] for rx in order if rx in seq_of]


def _sleep_until(t: float) -> float:
    """Sleep until ``t`` (perf_counter); the next tick's base: ``t``, or now when the loop is behind."""
    delay = t - time.perf_counter()
    if delay > 0:
        time.sleep(delay)
        return t
    return time.perf_counter()


def _pct(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def _latency(values: list[float]) -> dict[str, Any]:
    return {"count": len(values), "p50_ms": _pct(values, 50), "p99_ms": _pct(values, 99),
            "max_ms": max(values) if values else None}


def _trend(samples: list[tuple[float, float]], start: float, span: float, slices: int = 4) -> list[float | None]:
    """Median latency (ms) of the samples sent in each quarter of the window: growth shows a queue that grows."""
    out: list[float | None] = []
    for k in range(slices):
        lo, hi = start + span * k / slices, start + span * (k + 1) / slices
        out.append(_pct([ms for t, ms in samples if lo <= t < hi], 50))
    return out


@dataclass
class _Robot:
    """A simulated robot: where it goes, the path it follows (arc position ``s``) and its pending goal."""

    index: int
    rid: str
    goal: np.ndarray
    state: str = "waiting"  # waiting (goal sent) | driving | stopped (not OK) | idle (drain, at its goal)
    path: np.ndarray | None = None
    s: float = 0.0
    goal_t: float = 0.0  # publish time of the outstanding goal message
    goal_t0: float = 0.0  # first publish of this goal (before BUSY retries)
    resend_at: float | None = None
    stopped_since: float = 0.0
    next_pose: float = 0.0
    first_path: bool = False
    goals_sent: list[np.ndarray] = field(default_factory=list)

    def follow(self, path: list, here: np.ndarray) -> np.ndarray:
        """Take ``path`` from its point nearest to ``here``; returns that point (the robot's new position)."""
        self.path = np.asarray(path, dtype=float)
        place = nearest_on_path(self.path, here)
        self.s, self.state = place.s, "driving"
        return place.point

    def at(self, s: float) -> np.ndarray:
        assert self.path is not None
        return point_at_arc(self.path, s)


@dataclass
class _Batch:
    seq: int
    t: float
    movers: np.ndarray  # (M, 3) every mover's circle after this batch
    robots: np.ndarray | None = None  # (N, 2) every simulated robot's position when the batch was sent


@dataclass
class _Log:
    """Everything observed in one run (times are ``time.perf_counter()`` of this process)."""

    paths: list[tuple[float, PathUpdate]] = field(default_factory=list)
    errors: list[tuple[float, ErrorMessage]] = field(default_factory=list)
    plans: list[tuple[float, float, float]] = field(default_factory=list)  # goal publish, first publish, reply
    goals: list[float] = field(default_factory=list)
    poses: list[float] = field(default_factory=list)
    batches: list[_Batch] = field(default_factory=list)
    depths: list[tuple[float, int, int]] = field(default_factory=list)  # time, queue depth, revision
    gave_up: int = 0
    holds: int = 0  # simulation ticks a robot waited in front of a mover
    status_failures: int = 0


class _LoadRun:
    """One run: the daemon, the sensor, the fleet and the status poller; ``run()`` returns the numbers."""

    def __init__(self, cfg: LoadConfig, workdir: Path) -> None:
        self.cfg, self.workdir = cfg, workdir
        self.keys = MapKeys(MAP)
        self.scenario = forest()
        self.rr = self.scenario.robot_radius
        self.bounds = np.asarray(self.scenario.bounds, dtype=float)
        self.base = np.asarray(self.scenario.circles, dtype=float)
        self.rng = np.random.default_rng(cfg.seed)
        self.pool = free_points(self.scenario, 3000, cfg.seed)
        n = cfg.robots
        self.pos = self.pool[self.rng.choice(len(self.pool), n, replace=False)].copy()
        self.mpos = self._place_movers(np.random.default_rng(cfg.seed + 1000))
        angle = np.random.default_rng(cfg.seed + 2000).uniform(0, 2 * np.pi, cfg.movers)
        self.mvel = MOVER_SPEED * np.column_stack([np.cos(angle), np.sin(angle)])
        self.robots = [_Robot(i, f"r{i}", self._pick_goal(self.pos[i])) for i in range(n)]
        self.by_id = {r.rid: r for r in self.robots}
        self.by_goal_key = {self.keys.goal(r.rid): r for r in self.robots}
        self.inbox: collections.deque[tuple[float, Any]] = collections.deque()
        self.log = _Log()
        self.sending = threading.Event()
        self.go = threading.Event()  # the window opened: robots with a path drive (before: they wait at the start)
        self.done = threading.Event()
        self.window = (0.0, 0.0)
        self.fleet: Client | None = None
        self.sensor: Client | None = None

    # --- scene --------------------------------------------------------------------------------------------
    @property
    def keep_off(self) -> float:
        return (MOVER_RADIUS + self.rr) * KEEP_OFF

    def _place_movers(self, rng: np.random.Generator) -> np.ndarray:
        lo, hi = self.bounds[:2] + MOVER_RADIUS, self.bounds[2:] - MOVER_RADIUS
        out: list[np.ndarray] = []
        while len(out) < self.cfg.movers:
            p = rng.uniform(lo, hi)
            if np.hypot(*(self.pos - p).T).min() > self.keep_off:
                out.append(p)
        return np.asarray(out).reshape(-1, 2)

    def _pick_goal(self, here: np.ndarray) -> np.ndarray:
        far = np.hypot(*(self.pool - here).T) > MIN_LEG
        movers = self.mpos
        clear = np.hypot(self.pool[:, None, 0] - movers[None, :, 0], self.pool[:, None, 1] - movers[None, :, 1])
        clear = clear.min(axis=1) > MOVER_RADIUS + self.rr + 1.0 if len(movers) else far
        pick = np.flatnonzero(far & clear)
        pick = pick if len(pick) else np.flatnonzero(far)
        return self.pool[int(self.rng.choice(pick))].copy()

    def _circles(self, movers: np.ndarray) -> np.ndarray:
        return np.column_stack([movers, np.full(len(movers), MOVER_RADIUS)])

    # --- callbacks (zenoh threads: only queue) ------------------------------------------------------------
    def _on_message(self, message: PathUpdate | ErrorMessage) -> None:
        self.inbox.append((time.perf_counter(), message))

    # --- the fleet ----------------------------------------------------------------------------------------
    def _send_goal(self, robot: _Robot, new: bool) -> None:
        assert self.fleet is not None
        now = time.perf_counter()
        if new:
            robot.goal = self._pick_goal(self.pos[robot.index])
            robot.goal_t0 = now
        robot.state, robot.resend_at, robot.path = "waiting", None, None
        robot.goals_sent.append(robot.goal.copy())
        robot.goal_t = now
        self.log.goals.append(now)
        self.fleet.set_goal(robot.rid, self.pos[robot.index], robot.goal)

    def _on_path(self, t: float, update: PathUpdate) -> None:
        self.log.paths.append((t, update))
        robot = self.by_id.get(update.robot_id)
        if robot is None or robot.state == "idle":
            return
        ok = update.status is PlanStatus.OK and len(update.path) >= 2
        ours = ok and np.allclose(update.path[-1], robot.goal, rtol=0, atol=1e-9)
        if robot.state == "waiting":
            if update.reason != "goal" or (ok and not ours):
                return  # an answer about the previous goal
            self.log.plans.append((robot.goal_t, robot.goal_t0, t))
            robot.first_path = True
        elif ok and not ours:
            return
        if ok:
            self.pos[robot.index] = robot.follow(update.path, self.pos[robot.index])
        elif robot.state != "stopped":
            robot.state, robot.stopped_since, robot.path = "stopped", t, None

    def _on_error(self, t: float, error: ErrorMessage) -> None:
        self.log.errors.append((t, error))
        robot = self.by_goal_key.get(error.key)
        if robot is not None and robot.state == "waiting" and robot.resend_at is None:
            robot.resend_at = t + BACKOFF_S  # BUSY (shed; any other refusal too): send it again after a pause

    def _handle_inbox(self) -> None:
        while self.inbox:
            t, message = self.inbox.popleft()
            if isinstance(message, PathUpdate):
                self._on_path(t, message)
            else:
                self._on_error(t, message)

    def _drive(self, dt: float) -> None:
        """Advance every driving robot by ``speed * dt`` along its path, unless a mover stands in the way."""
        driving = [r for r in self.robots if r.state == "driving"]
        if not driving or not self.go.is_set():
            return
        step = np.array([r.at(r.s + self.cfg.speed * dt) for r in driving])
        here = self.pos[[r.index for r in driving]]
        m = self.mpos
        if len(m):
            d_new = np.hypot(step[:, None, 0] - m[None, :, 0], step[:, None, 1] - m[None, :, 1])
            d_old = np.hypot(here[:, None, 0] - m[None, :, 0], here[:, None, 1] - m[None, :, 1])
            hold = ((d_new < MOVER_RADIUS + self.rr + 0.05) & (d_new < d_old)).any(axis=1)
        else:
            hold = np.zeros(len(driving), dtype=bool)
        for robot, p, wait in zip(driving, step, hold, strict=True):
            if wait:
                self.log.holds += 1
                continue
            robot.s += self.cfg.speed * dt
            self.pos[robot.index] = p

    def _sim_loop(self) -> None:
        period = 1.0 / TICK_HZ
        last = time.perf_counter()
        for robot in self.robots:
            self._send_goal(robot, new=False)
            robot.goal_t0 = robot.goal_t
        next_t = last
        while not self.done.is_set():
            next_t = _sleep_until(next_t + period)
            now = time.perf_counter()
            dt, last = min(now - last, 0.25), now
            self._handle_inbox()
            self._drive(dt)
            sending = self.sending.is_set()
            for robot in self.robots:
                at_goal = np.hypot(*(self.pos[robot.index] - robot.goal)) <= self.rr
                if robot.state == "driving" and at_goal:
                    if sending:
                        self._send_goal(robot, new=True)
                    else:
                        robot.state = "idle"
                elif not sending:
                    continue
                elif robot.state == "waiting" and robot.resend_at is not None and now >= robot.resend_at:
                    self._send_goal(robot, new=False)
                elif robot.state == "stopped" and now - robot.stopped_since > GIVE_UP_S:
                    self.log.gave_up += 1
                    self._send_goal(robot, new=True)
                elif robot.state == "driving" and self.go.is_set() and now >= robot.next_pose:
                    robot.next_pose = max(robot.next_pose + 1.0 / self.cfg.pose_hz, now)
                    self.log.poses.append(now)
                    assert self.fleet is not None
                    self.fleet.send_pose(robot.rid, self.pos[robot.index])

    # --- the sensor ---------------------------------------------------------------------------------------
    def _send_batch(self, ops: list[Any], movers: np.ndarray) -> None:
        assert self.sensor is not None
        seq = len(self.log.batches)
        self.log.batches.append(_Batch(seq, time.perf_counter(), self._circles(movers), self.pos.copy()))
        self.sensor.send_obstacles(ObstacleUpdate(seq=seq, ops=ops))

    def _sensor_tick(self, dt: float) -> None:
        lo, hi = self.bounds[:2] + MOVER_RADIUS, self.bounds[2:] - MOVER_RADIUS
        new = self.mpos + self.mvel * dt
        below, above = new < lo, new > hi
        new = np.where(below, 2 * lo - new, np.where(above, 2 * hi - new, new))
        vel = np.where(below | above, -self.mvel, self.mvel)
        robots = self.pos.copy()
        d_new = np.hypot(new[:, None, 0] - robots[None, :, 0], new[:, None, 1] - robots[None, :, 1])
        d_old = np.hypot(self.mpos[:, None, 0] - robots[None, :, 0], self.mpos[:, None, 1] - robots[None, :, 1])
        skip = ((d_new < self.keep_off) & (d_new < d_old)).any(axis=1)  # moving away from a robot is fine
        new[skip] = self.mpos[skip]
        vel[skip] = -vel[skip]
        self.mpos, self.mvel = new, vel  # one reference swap: the simulation thread reads mpos
        ops = [MoveCircle(op="move", id=f"mover-{k}", circle=(float(x), float(y), MOVER_RADIUS))
               for k, (x, y) in enumerate(new)]
        self._send_batch(ops, new)

    def _sensor_loop(self) -> None:
        period = 1.0 / self.cfg.update_hz
        next_t = time.perf_counter() - period  # the first batch at once
        while True:
            next_t = _sleep_until(next_t + period)
            if not self.sending.is_set():
                return
            self._sensor_tick(period)

    # --- the daemon's side --------------------------------------------------------------------------------
    def _status(self) -> Any:
        assert self.fleet is not None
        try:
            status = self.fleet.status(timeout=10)
        except ClientError:
            self.log.status_failures += 1
            return None
        self.log.depths.append((time.perf_counter(), status.timings.queue_depth, status.revision))
        return status

    def _poll_loop(self) -> None:
        while not self.done.wait(1.0):
            self._status()

    def _refused_batches(self) -> int:
        return sum(e.key == self.keys.obstacles for _, e in self.log.errors)

    def _settled(self) -> bool:
        """Nothing outstanding: every goal answered, every batch applied or refused, the queue empty."""
        if any(r.state == "waiting" and r.resend_at is None for r in self.robots):
            return False
        status = self._status()
        return (status is not None and status.timings.queue_depth == 0
                and not getattr(status.timings, "replans_pending", 0)
                and status.revision + self._refused_batches() >= len(self.log.batches))

    # --- the run ------------------------------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        daemon = ServeProcess(self.scenario, self.workdir, MAP, extra=self._serve_options())
        t_start, cpu_start, daemon_cpu = time.perf_counter(), time.process_time(), None
        try:
            final, warmup_s = self._exercise(daemon.endpoint)
            daemon_cpu = daemon.cpu_s()
        finally:
            daemon.stop()
        client_cpu = time.process_time() - cpu_start
        applied = applied_batches(daemon.recording(), self.keys)
        result = self._analyse(final, applied)
        result.update(warmup_s=warmup_s, wall_s=time.perf_counter() - t_start, client_cpu_s=client_cpu,
                      daemon_cpu_s=daemon_cpu)
        if final is None:
            result["daemon_log_tail"] = daemon.output()[-2000:]
        if self.cfg.restart:
            result["restart"] = self._restart(final)
        return result

    def _serve_options(self) -> list[str]:
        cfg = self.cfg
        return [*(["--queue-size", str(cfg.queue_size)] if cfg.queue_size is not None else []),
                *(["--checkpoint-after", str(cfg.checkpoint_after)] if cfg.checkpoint_after is not None else []),
                *(["--plan-threads", str(cfg.plan_threads)] if cfg.plan_threads is not None else [])]

    def _restart(self, final: Any) -> dict[str, Any]:
        """A daemon started again on the run's recording directory: how long until it serves, from what (a
        checkpoint and the inputs after it, or the whole history), and whether it has the same world."""
        again = ServeProcess(self.scenario, self.workdir, MAP, fresh=False, extra=self._serve_options(),
                             log="restart.log", timeout=600.0)
        try:
            line = next((x for x in again.output().splitlines() if "restored from" in x), "")
            with Client(MAP, [again.endpoint], timeout=30) as c:
                status = c.status()
        finally:
            again.stop()
        inputs = re.search(r"(\d+) inputs", line)
        checkpoint = re.search(r"a checkpoint at revision (\d+)", line)
        same = final is not None and (status.revision, status.circles, len(status.robots)) == (
            final.revision, final.circles, len(final.robots))
        return {"seconds": again.start_s, "inputs_rerun": int(inputs.group(1)) if inputs else None,
                "checkpoint_revision": int(checkpoint.group(1)) if checkpoint else None, "same_world": same,
                "revision": status.revision}

    def _exercise(self, endpoint: str) -> tuple[Any, float]:
        cfg = self.cfg
        self.fleet = Client(MAP, [endpoint], timeout=30)
        self.sensor = Client(MAP, [endpoint], timeout=30)
        threads: list[threading.Thread] = []
        try:
            self.fleet.follow_paths("*", callback=self._on_message)
            self.fleet.follow_errors(callback=self._on_message)
            self._send_batch([AddCircle(op="add", id=f"mover-{k}", circle=(float(x), float(y), MOVER_RADIUS))
                              for k, (x, y) in enumerate(self.mpos)], self.mpos)
            deadline = time.monotonic() + 30
            while (s := self._status()) is None or s.revision < 1:
                if time.monotonic() > deadline:
                    raise RuntimeError("the daemon did not apply the movers' batch")
                time.sleep(0.05)
            self.sending.set()
            t0 = time.perf_counter()
            threads = [threading.Thread(target=self._sim_loop, name="fleet", daemon=True),
                       threading.Thread(target=self._poll_loop, name="status", daemon=True)]
            for t in threads:
                t.start()
            deadline = time.monotonic() + WARMUP_S
            while not all(r.first_path for r in self.robots) and time.monotonic() < deadline:
                time.sleep(0.05)
            start = time.perf_counter()
            for robot in self.robots:  # poses spread over one pose period
                robot.next_pose = start + robot.index / (len(self.robots) * cfg.pose_hz)
            self.go.set()
            sensor = threading.Thread(target=self._sensor_loop, name="sensor", daemon=True)
            sensor.start()
            time.sleep(cfg.seconds)
            self.sending.clear()
            end = time.perf_counter()
            self.window = (start, end)
            sensor.join()
            deadline = time.monotonic() + cfg.drain_s
            while not self._settled() and time.monotonic() < deadline:
                time.sleep(0.2)
            time.sleep(0.2)  # the last path updates in flight
            final = self._status()
            return final, start - t0
        finally:
            self.done.set()
            for t in threads:
                t.join(10)
            self._handle_inbox()
            for client in (self.fleet, self.sensor):
                with contextlib.suppress(Exception):
                    client.close()

    # --- the numbers --------------------------------------------------------------------------------------
    def _check_in_force(self, rev_batch: dict[int, _Batch], world_at: Any) -> dict[str, Any]:
        return _in_force_check(self.robots, [u for _, u in self.log.paths], rev_batch, world_at, self.bounds,
                               self.rr)

    def _analyse(self, final: Any, applied: list[int] | None) -> dict[str, Any]:
        cfg, log = self.cfg, self.log
        start, end = self.window
        span = max(end - start, 1e-9)
        in_window = [(g, g0, t) for g, g0, t in log.plans if start <= g < end]
        plan_ms = [(t - g) * 1e3 for g, _, t in in_window]
        plan_at = [(g, (t - g) * 1e3) for g, _, t in in_window]
        with_retries = [(t - g0) * 1e3 for _, g0, t in in_window]
        first_ms = [(t - g) * 1e3 for g, _, t in log.plans if g < start]

        shed = {"goal": 0, "pose": 0, "obstacles": 0}
        codes: collections.Counter[str] = collections.Counter()
        refused_seqs: set[int] = set()
        for _, e in log.errors:
            kind = e.key.rsplit("/", 1)[-1]
            codes[f"{kind}:{e.code}"] += 1
            if e.code == ErrorCode.BUSY and kind in shed:
                shed[kind] += 1
            if kind == "obstacles" and e.code != ErrorCode.BUSY and e.seq is not None:
                refused_seqs.add(e.seq)  # refused by the engine after the worker took it: no revision
        refused = self._refused_batches()
        revision = final.revision if final is not None else None

        # revision r is the r-th batch the worker applied (the movers' batch is revision 1)
        by_seq = {b.seq: b for b in log.batches}
        if applied is None and refused == 0:  # no recording to read: without refusals, the order sent
            applied = [b.seq for b in log.batches]
        order = [s for s in (applied or []) if s not in refused_seqs]
        rev_batch = {r + 1: by_seq[s] for r, s in enumerate(order) if s in by_seq}
        worlds: dict[int, np.ndarray] = {}

        def world_at(rev: int) -> np.ndarray | None:
            """The circles of revision ``rev``, as this process sent them."""
            if rev not in worlds:
                if rev == 0:
                    worlds[rev] = self.base
                elif rev in rev_batch:
                    worlds[rev] = np.vstack([self.base, rev_batch[rev].movers])
                else:
                    return None
            return worlds[rev]

        invalid, unchecked, checked = [], 0, 0
        repair_ms, switch_ms, refined, reasons = [], [], 0, collections.Counter()
        repair_at: list[tuple[float, float]] = []
        for t, u in log.paths:
            reasons[u.reason] += 1
            if u.status is PlanStatus.OK:
                world = world_at(u.revision)
                if world is None:
                    unchecked += 1
                else:
                    checked += 1
                    why = path_problem(np.asarray(u.path, dtype=float), world, self.bounds, self.rr)
                    if why is not None:
                        invalid.append({"robot": u.robot_id, "revision": u.revision, "reason": u.reason,
                                        "seq": u.seq, "why": why})
            batch = rev_batch.get(u.revision)
            if batch is not None and batch.t >= start:
                if u.reason == "update":
                    repair_ms.append((t - batch.t) * 1e3)
                    repair_at.append((batch.t, (t - batch.t) * 1e3))
                    if u.refining:
                        switch_ms.append((t - batch.t) * 1e3)
                elif u.reason == "refine":
                    refined += 1
        in_force = self._check_in_force(rev_batch, world_at)
        dropped = sum(r.state == "waiting" and r.resend_at is None for r in self.robots)
        timings = final.timings if final is not None else None
        daemon = {} if timings is None else {**timings.model_dump(),
                                             **{name: getattr(timings, name, None) for name in LOAD_FIELDS}}
        polled = max((d for _, d, _ in log.depths), default=None)
        max_depth = daemon.get("queue_depth_max") or polled
        return {
            "run": cfg.name, "config": asdict(cfg), "window_s": span,
            "robots_with_path": sum(r.first_path for r in self.robots),
            "updates_per_s": sum(start <= b.t < end for b in log.batches) / span,
            "poses_per_s": sum(start <= t < end for t in log.poses) / span,
            "goals": sum(start <= t < end for t in log.goals), "goals_total": len(log.goals),
            "plan": _latency(plan_ms), "plan_with_retries": _latency(with_retries), "first_plan": _latency(first_ms),
            "repair": _latency(repair_ms), "repair_quick_switch": _latency(switch_ms), "refined": refined,
            "path_updates": dict(reasons),
            "trend_p50_ms": {"plan": _trend(plan_at, start, span), "repair": _trend(repair_at, start, span)},
            "queue_depths": [(round(t - start, 2), d) for t, d, _ in log.depths],
            "late": sum(ms > cfg.deadline_ms for ms in plan_ms), "dropped": dropped, "shed": shed,
            "errors": dict(codes),
            "batches": {"sent": len(log.batches), "applied": revision, "refused": refused,
                        "pending": None if revision is None else len(log.batches) - revision - refused,
                        "applied_in_recording": None if applied is None else len(order)},
            "max_queue_depth": max_depth, "max_queue_depth_polled": polled, "status_polls": len(log.depths),
            "status_failures": log.status_failures,
            "safety": {"checked": checked, "invalid": len(invalid), "unchecked": unchecked, "examples": invalid[:10],
                       "in_force": in_force},
            "gave_up": log.gave_up, "holds": log.holds, "daemon": daemon,
        }


def _in_force_check(robots: list[_Robot], paths: list[PathUpdate], rev_batch: dict[int, _Batch],
                    world_at: Any, bounds: np.ndarray, rr: float) -> dict[str, Any]:
    """After every revision r with a known batch: each robot's path in force (its newest update of revision <= r,
    by the daemon's per-map ``seq``), from the robot's position when batch r was sent on, must be safe in the
    world of r and end at a goal the robot was given; a robot without an OK path is counted, not checked."""
    by_robot = {r.rid: r for r in robots}
    ordered = sorted(paths, key=lambda u: (u.revision, u.seq))
    current: dict[str, PathUpdate] = {}
    k, checked, idle, bad = 0, 0, 0, []
    for rev in sorted(rev_batch):
        while k < len(ordered) and ordered[k].revision <= rev:
            current[ordered[k].robot_id] = ordered[k]
            k += 1
        circles, batch = world_at(rev), rev_batch[rev]
        for rid, u in current.items():
            robot = by_robot.get(rid)
            if robot is None or batch.robots is None:
                continue
            if u.status is not PlanStatus.OK or len(u.path) < 2:
                idle += 1
                continue
            path = np.asarray(u.path, dtype=float)
            checked += 1
            if not any(np.hypot(*(path[-1] - g)) <= 1e-9 * float(np.ptp(bounds)) for g in robot.goals_sent):
                why: str | None = "does not end at a goal the robot was given"
            else:
                why = path_problem(ahead_of(path, batch.robots[robot.index]), circles, bounds, rr)
            if why is not None:
                bad.append({"robot": rid, "revision": rev, "path_seq": u.seq, "path_revision": u.revision, "why": why})
    return {"revisions": len(rev_batch), "checked": checked, "without_path": idle, "invalid": len(bad),
            "examples": bad[:10]}


def run_load(cfg: LoadConfig) -> dict[str, Any]:
    """One load run against a fresh daemon; the numbers as a dict (see the module docstring)."""
    with tempfile.TemporaryDirectory(prefix="splinenav-load-") as tmp:
        return _LoadRun(cfg, Path(tmp)).run()


def _ms(value: float | None) -> str:
    return "-" if value is None else f"{value:.0f}"


def _in_force_cell(in_force: dict[str, Any] | None) -> str:
    return "-" if in_force is None else f"{in_force['checked']}/{in_force['invalid']}"


def _restart_cell(restart: dict[str, Any] | None) -> str:
    if restart is None:
        return "-"
    same = "" if restart["same_world"] else ", DIFFERENT WORLD"
    return f"{restart['seconds']:.1f} ({restart['inputs_rerun']}{same})"


def format_load(results: list[dict[str, Any]]) -> str:
    """One row per run."""
    head = ("run", "robots", "upd/s", "pose/s", "goals", "plan p50", "p99", "max", "repair p50", "p99", "late",
            "dropped", "shed g/p/o", "batches s/a/r", "maxQ", "invalid", "in force checked/invalid",
            "restart s (inputs)")
    rows = [head]
    for r in results:
        b, s = r["batches"], r["shed"]
        rows.append((r["run"], str(r["config"]["robots"]), f"{r['updates_per_s']:.1f}", f"{r['poses_per_s']:.1f}",
                     str(r["goals"]), _ms(r["plan"]["p50_ms"]), _ms(r["plan"]["p99_ms"]), _ms(r["plan"]["max_ms"]),
                     _ms(r["repair"]["p50_ms"]), _ms(r["repair"]["p99_ms"]), str(r["late"]), str(r["dropped"]),
                     f"{s['goal']}/{s['pose']}/{s['obstacles']}",
                     f"{b['sent']}/{'-' if b['applied'] is None else b['applied']}/{b['refused']}",
                     "-" if r["max_queue_depth"] is None else str(r["max_queue_depth"]),
                     str(r["safety"]["invalid"]), _in_force_cell(r["safety"].get("in_force")),
                     _restart_cell(r.get("restart"))))
    widths = [max(len(row[i]) for row in rows) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(row, widths, strict=True)))
             for row in rows]
    lines.insert(1, "-" * len(lines[0]))
    return "\n".join(lines) + "\nlatencies in ms; shed = BUSY refusals of goals / poses / obstacle batches; batches " \
        "sent / applied (the daemon's final revision) / refused; restart: seconds until a daemon started again on " \
        "the run's recording serves, and the inputs it re-ran after the newest checkpoint\n"


def run_load_bench(*, robots: list[int], seconds: float = 20.0, update_hz: float = 5.0, pose_hz: float = 5.0,
                   speed: float = 8.0, deadline_ms: float = 1000.0, overload: bool = True,
                   checkpoint_after: float | None = None, plan_threads: int | None = None,
                   json_out: Path | None = None, print_json: bool = False) -> int:
    """Every fleet size (each followed by a timed restart on its recording), then the overload run; prints the
    table (on stderr with ``print_json``, which prints the JSON on stdout) and writes the JSON."""
    out = sys.stderr if print_json else sys.stdout
    configs = [LoadConfig(robots=n, seconds=seconds, update_hz=update_hz, pose_hz=pose_hz, speed=speed,
                          deadline_ms=deadline_ms, checkpoint_after=checkpoint_after, plan_threads=plan_threads,
                          restart=True) for n in robots]
    if overload:
        configs.append(LoadConfig(robots=32, seconds=10.0, update_hz=20.0, pose_hz=20.0, speed=speed,
                                  deadline_ms=deadline_ms, queue_size=16, label="overload q16"))
    t0 = time.perf_counter()
    results = []
    with bar(len(configs), desc="load runs", unit="run") as shown:
        for cfg in configs:
            line = (f"load run: {cfg.name}, {cfg.seconds:g} s, updates {cfg.update_hz:g} Hz, poses {cfg.pose_hz:g} Hz"
                    f"{'' if cfg.queue_size is None else f', queue {cfg.queue_size}'} ...")
            if shown.disable:
                print(line, flush=True, file=out)
            else:
                shown.write(line, file=out)
            results.append(run_load(cfg))
            shown.update(1)
    total = time.perf_counter() - t0
    print(format_load(results), end="", file=out)
    print(f"total {total:.0f} s", flush=True, file=out)
    emit_json({"total_s": total, "runs": results}, json_out, print_json)
    return 0


def add_parser(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """``splinenav bench load``."""
    p = sub.add_parser("load", parents=[common], help="a simulated fleet and moving obstacles against a daemon",
                       description="Plan and repair latency, late, dropped and shed inputs, and an exact check of "
                                   "every robot's path in force after every revision, with 1, 8, 32 robots and an "
                                   "overload run.")
    p.add_argument("--robots", default="1,8,32", metavar="N,N,...",
                   help="fleet sizes, one run each (1,8,32; empty: the overload run only)")
    p.add_argument("--seconds", type=float, default=20.0, help="duration of each fleet run (20)")
    p.add_argument("--update-hz", type=float, default=5.0, help="obstacle batches per second (5)")
    p.add_argument("--pose-hz", type=float, default=5.0, help="poses per second of a driving robot (5)")
    p.add_argument("--speed", type=float, default=8.0, help="robot speed, units per second (8)")
    p.add_argument("--deadline-ms", type=float, default=1000.0, help="a plan reply slower than this is late (1000)")
    p.add_argument("--checkpoint-after", type=float, metavar="S",
                   help="the daemon's --checkpoint-after (default: its own, 2 s); 0 shows a restart that re-runs "
                        "the whole history")
    p.add_argument("--plan-threads", type=int, metavar="N", help="the daemon's --plan-threads (default: its own, 1)")
    p.add_argument("--no-overload", action="store_true",
                   help="skip the overload run (32 robots, queue 16, poses and updates at 20 Hz, 10 s)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    try:
        robots = [int(n) for n in comma_list(args.robots)]
    except ValueError as exc:
        raise InputError(f"--robots: expected a comma list of fleet sizes, got {args.robots!r}") from exc
    if (not robots and args.no_overload) or any(n < 1 for n in robots):
        raise InputError(f"--robots: expected a comma list of fleet sizes >= 1, got {args.robots!r}")
    require_positive(seconds=args.seconds, update_hz=args.update_hz, pose_hz=args.pose_hz, speed=args.speed,
                     deadline_ms=args.deadline_ms)
    if args.checkpoint_after is not None and not args.checkpoint_after >= 0:
        raise InputError(f"--checkpoint-after must be >= 0, got {args.checkpoint_after:g}")
    return run_load_bench(robots=robots, seconds=args.seconds, update_hz=args.update_hz, pose_hz=args.pose_hz,
                          speed=args.speed, deadline_ms=args.deadline_ms, overload=not args.no_overload,
                          checkpoint_after=args.checkpoint_after, plan_threads=args.plan_threads,
                          json_out=Path(args.out) if args.out else None,
                          print_json=args.json)
