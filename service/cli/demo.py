"""``splinenav demo``: the daemon on the bundled wall-with-gaps world, a simulated robot and obstacles.

The robot drives along its published path. Obstacles close the wall gap it is heading for (it has to take
another gap: another homotopy class), then open again, and one appears on its way in the open. The daemon
runs in this process on a free loopback port, records to ``OUT/demo-<time>.mcap`` and logs rerun views to
the ``.rrd`` beside it; at the end the recording is replayed and compared.
"""

from __future__ import annotations

import queue
import statistics
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from planner_core.world.geometry import nearest_on_path, point_at_arc
from schemas import AddCircle, PathUpdate, PlannerParams, PlanStatus, RemoveCircle, Scenario
from service.client import Client
from service.recording.recorder import recording_path
from service.scenes import bundled
from service.server.daemon import Daemon, DaemonConfig, MapSpec
from service.wire.zconfig import free_port

MAP = "demo"
ROBOT = "r1"
STEP = 0.8  # driven distance per pose update, in robot radii
RATE_HZ = 25.0  # pose updates per second of the simulated robot
WALL_X = 20.0


@dataclass
class DemoStats:
    plans: int = 0
    replans: int = 0
    switches: int = 0
    pose_updates: int = 0
    no_path: int = 0
    latencies_ms: list[float] = field(default_factory=list)
    refine_ms: list[float] = field(default_factory=list)
    events: list[str] = field(default_factory=list)


def _advance(path: np.ndarray, pose: np.ndarray, distance: float) -> np.ndarray:
    """The point ``distance`` further along ``path`` from its point nearest to ``pose``."""
    return point_at_arc(path, nearest_on_path(path, pose).s + distance)


def _gap_of(path: np.ndarray) -> float | None:
    """The y where the path crosses the wall (x = WALL_X), if it still does ahead of the robot."""
    x = path[:, 0]
    cross = np.flatnonzero((x[:-1] - WALL_X) * (x[1:] - WALL_X) <= 0)
    if not len(cross):
        return None
    i = int(cross[0])
    a, b = path[i], path[i + 1]
    u = 0.0 if b[0] == a[0] else (WALL_X - a[0]) / (b[0] - a[0])
    return float(a[1] + u * (b[1] - a[1]))


class _Robot:
    """The simulated robot: its pose, its latest path, and the follower of its path updates."""

    def __init__(self, client: Client, scenario: Scenario, stats: DemoStats) -> None:
        self.client, self.stats = client, stats
        self.paths = client.follow_paths(ROBOT)
        self.pose = np.asarray(scenario.start, float)
        self.goal = np.asarray(scenario.goal, float)
        self.path: np.ndarray | None = None
        self.last: PathUpdate | None = None

    def take(self, update: PathUpdate) -> None:
        self.last = update
        self.path = np.asarray(update.path, float) if update.status is PlanStatus.OK else None
        if update.reason == "update":  # a refine completes the same replan: not counted again
            self.stats.replans += 1
        elif update.reason == "goal":
            self.stats.plans += 1
        self.stats.switches += bool(update.switched) and update.reason != "refine"
        self.stats.no_path += update.status is not PlanStatus.OK

    def drain(self) -> None:
        for update in self.paths.drain():
            self.take(update)

    def wait(self, reasons: tuple[str, ...], timeout: float = 30.0) -> PathUpdate:
        """The next path update for one of ``reasons`` (the ones before it are taken too)."""
        deadline = time.monotonic() + timeout
        while True:
            update = self.paths.get(timeout=max(0.0, deadline - time.monotonic()))
            self.take(update)
            if update.reason in reasons:
                return update

    def after_update(self, revision: int, timeout: float = 30.0) -> PathUpdate | None:
        """The repair caused by the world revision ``revision``, or None once the daemon applied it without one."""
        deadline = time.monotonic() + timeout
        applied_at = None
        while time.monotonic() < deadline:
            try:
                update = self.paths.get(timeout=0.01)
            except queue.Empty:
                if applied_at is None and self.client.status().revision >= revision:
                    applied_at = time.monotonic()  # repairs are published right after the revision is visible
                if applied_at is not None and time.monotonic() - applied_at > 0.2:
                    return None
                continue
            self.take(update)
            if update.reason in ("update", "refine") and update.revision >= revision:
                return update
        return None

    def refined(self, first: PathUpdate, timeout: float = 30.0) -> PathUpdate:
        """After a quick class switch (``refining``), the refined path of the same revision."""
        if not first.refining:
            return first
        return self.wait(("refine",), timeout)


def run_demo(out_dir: Path, *, port: int = 0, figures: bool = True, say=print) -> bool:  # noqa: ANN001
    """Run the demo; True when the robot reached its goal and the replay found no differences."""
    from service.replay import replay_file

    out_dir.mkdir(parents=True, exist_ok=True)
    scenario = bundled("demo_gaps")
    mcap = recording_path(out_dir, "demo")
    rrd = mcap.with_suffix(".rrd")
    endpoint = f"tcp/127.0.0.1:{port or free_port()}"
    config = DaemonConfig(maps=[MapSpec(MAP, scenario)], listen=[endpoint], record=mcap, rerun=f"save:{rrd}")
    stats = DemoStats()
    rr = scenario.robot_radius
    params = PlannerParams(homotopies=3)
    t0 = time.perf_counter()
    with Daemon(config) as daemon, Client(MAP, [endpoint]) as client:
        say(f"demo: daemon on {endpoint} ({daemon.maps[MAP].engine.keeper_name} world), map {MAP!r} "
            f"= {scenario.name} ({len(scenario.circles)} circles)")
        robot = _Robot(client, scenario, stats)
        client.set_goal(ROBOT, scenario.start, scenario.goal, params=params)
        robot.wait(("goal",))
        say(f"  goal set: {robot.last.status}, path through the gap at y = {_gap_of(robot.path) or 0:.1f}")
        blocks: list[str] = []
        schedule = [(6.0, "block"), (10.0, "block"), (14.0, "open"), (26.0, "appear"), (30.0, "open-all")]
        steps = 0
        while np.hypot(*(robot.pose - robot.goal)) > 1e-6 * np.hypot(40, 20) and steps < 400:
            steps += 1
            if schedule and robot.pose[0] >= schedule[0][0]:
                _, what = schedule.pop(0)
                ops = _event(what, robot, blocks, rr)
                if ops:
                    revision = client.status().revision + 1
                    sent = time.perf_counter()
                    update = client.send_obstacles(ops)
                    reply = robot.after_update(revision)
                    head = f"  x={robot.pose[0]:5.1f} {what:8s} (seq {update.seq})"
                    if reply is None:
                        note = f"{head}: path still valid, kept"
                    else:
                        first_ms = (time.perf_counter() - sent) * 1e3
                        final = robot.refined(reply)
                        stats.latencies_ms.append(first_ms)
                        stats.refine_ms.append((time.perf_counter() - sent) * 1e3)
                        gap = _gap_of(robot.path) if robot.path is not None else None
                        timing = (f"first valid path {first_ms:.0f} ms, refined {stats.refine_ms[-1]:.0f} ms"
                                  if reply.refining else f"{first_ms:.0f} ms")
                        note = (f"{head}: {final.status}{', class switch' if reply.switched else ''}"
                                + (f", now through the gap at y = {gap:.1f}" if gap is not None else "")
                                + f" - {timing}")
                    stats.events.append(note)
                    say(note)
            robot.drain()
            if robot.path is None:
                time.sleep(0.05)
                continue
            robot.pose = _advance(robot.path, robot.pose, STEP * rr)
            client.send_pose(ROBOT, robot.pose)
            stats.pose_updates += 1
            time.sleep(1.0 / RATE_HZ)
        daemon.wait_idle()
        robot.drain()
        status = client.status()
    arrived = bool(np.hypot(*(robot.pose - robot.goal)) <= 1e-6 * np.hypot(40, 20))
    timings = status.timings
    lat = stats.latencies_ms
    say(f"demo: {'arrived' if arrived else 'did not arrive'} after {stats.pose_updates} pose updates in "
        f"{time.perf_counter() - t0:.1f} s; plans {stats.plans}, replans {stats.replans}, class switches "
        f"{stats.switches}, no-path answers {stats.no_path}")
    if lat:
        say(f"  obstacle update -> first valid path at the robot: median {statistics.median(lat):.0f} ms, "
            f"max {max(lat):.0f} ms; -> refined path: median {statistics.median(stats.refine_ms):.0f} ms; "
            f"daemon plan time median {timings.plan_ms_median or 0:.0f} ms, graph update median "
            f"{timings.update_ms_median or 0:.1f} ms")
    report = replay_file(mcap, check=True)
    say(f"  recording {mcap} ({report.inputs} inputs): replay {'identical' if report.equal else 'DIFFERS'}")
    if not report.equal:
        say(report.summary())
    say(f"  rerun views {rrd}  (rerun {rrd})")
    if figures:
        _figures(out_dir, say)
    return arrived and report.equal


def _event(what: str, robot: _Robot, blocks: list[str], rr: float) -> list:
    """The ops of one scripted event, aimed at the robot's current path."""
    if what == "block":
        gap = _gap_of(robot.path) if robot.path is not None else None
        if gap is None:
            return []
        blocks.append(f"block-{len(blocks)}")
        return [AddCircle(op="add", id=blocks[-1], circle=(WALL_X, round(gap, 3), 1.6))]
    if what == "open" and blocks:
        return [RemoveCircle(op="remove", id=blocks.pop(0))]
    if what == "appear" and robot.path is not None:
        p = _advance(robot.path, robot.pose, 10 * rr)
        blocks.append("boulder")
        return [AddCircle(op="add", id="boulder", circle=(float(p[0]), float(p[1]), 2 * rr))]
    if what == "open-all" and blocks:
        ops = [RemoveCircle(op="remove", id=b) for b in blocks]
        blocks.clear()
        return ops
    return []


def _figures(out_dir: Path, say) -> None:  # noqa: ANN001
    """The original and the smart method on the paper's concave world (the figures of the README)."""
    from service.scenes import solve, with_overrides
    from service.views.plot import plot_outcome

    scenario = bundled("demo_world")
    for method in ("original", "smart"):
        world, outcome = solve(scenario, with_overrides(scenario.params, method=method))
        figure = plot_outcome(world, outcome, out_dir / f"demo-{method}.png", title=scenario.name,
                              start=scenario.start, goal=scenario.goal)
        say(f"  figure {figure} ({method}: {outcome.status})")
