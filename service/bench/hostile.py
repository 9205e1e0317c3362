"""``splinenav bench hostile``: how long an obstacle update takes to apply while a hostile client loads the map.

A fresh ``splinenav serve`` per phase on a forest of ``--circles`` circles (``bench_service.forest``, 200 x 200,
robot radius 0.5); one sensor session moves one circle (``mover``, radius 1) at ``--update-hz`` for
``--seconds``; a poller asks the status every ``POLL_S`` and notes when each revision first shows. Apply latency
= batch sent -> the first status with its revision (the status is swapped in when the batch is applied, before
its paths are published; the poll adds up to ``POLL_S``).

Phases:
- quiet: the sensor alone;
- hostile: the sensor, plus a hostile client sending plan queries one after another with the most expensive
  parameters the daemon accepts (``HOSTILE``: homotopies, max_knots, max_nm_iterations at the daemon's
  default caps, Nelder-Mead, a 30 s budget), plus a hostile robot sending a goal with those parameters every
  ``GOAL_EVERY_S``, plus a polite client with a cheap plan query every second (its latency is reported: it
  queues behind the hostile queries on the query thread). The issue's query (homotopies 16, max_knots 64,
  max_nm_iterations 100000) is sent once first: the daemon must refuse it with LIMIT_EXCEEDED.

``--repo DIR`` runs another checkout's daemon with the same clients (the "before" figures: a daemon without
the query thread and the per-request limits accepts the issue's query, which is then the hostile one).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from schemas import AddCircle, MoveCircle, ObstacleUpdate, PlannerParams
from service.bench.serve_process import ServeProcess
from service.bench.worlds import forest, free_points
from service.client import Client, ClientError
from service.scenes import require_positive
from service.views.report import emit_json

MAP = "hostile"
POLL_S = 0.01
GOAL_EVERY_S = 1.0
ISSUE_QUERY = PlannerParams(homotopies=16, max_knots=64, max_nm_iterations=100000, optimizer="nelder-mead",
                            time_budget_s=30)
HOSTILE = PlannerParams(homotopies=8, max_knots=32, max_nm_iterations=5000, optimizer="nelder-mead", time_budget_s=30)
CHEAP = PlannerParams(homotopies=1, max_knots=2, max_nm_iterations=40)


def _pct(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


class _Phase:
    """One phase against its own daemon: sensor, poller and (hostile) the three clients."""

    def __init__(self, name: str, hostile: bool, circles: int, seconds: float, update_hz: float,
                 workdir: Path, repo: Path | None) -> None:
        self.name, self.hostile, self.seconds, self.update_hz = name, hostile, seconds, update_hz
        self.scenario = forest(circles, size=200.0)
        self.workdir, self.repo = workdir, repo
        self.points = free_points(self.scenario, 64, 7)
        self.sent: dict[int, float] = {}  # revision -> send time
        self.seen: dict[int, float] = {}  # revision -> first status showing it
        self.stop = threading.Event()
        self.log: dict[str, Any] = {"hostile_queries": [], "cheap_ms": [], "hostile_goals": 0, "issue_query": None}

    def _poll(self, c: Client) -> None:
        while not self.stop.is_set():
            try:
                rev = c.status(timeout=10).revision
            except ClientError:
                continue
            now = time.perf_counter()
            for r in range(max(self.seen, default=0) + 1, rev + 1):
                self.seen.setdefault(r, now)
            time.sleep(POLL_S)

    def _sensor(self, c: Client) -> None:
        period, k = 1.0 / self.update_hz, 0
        next_t = time.perf_counter()
        end = next_t + self.seconds
        while next_t < end:
            x = 20.0 + (k * 3.7) % 160.0
            self.sent[k + 2] = time.perf_counter()  # revision 1 is the mover's add
            c.send_obstacles(ObstacleUpdate(seq=k + 1, ops=[MoveCircle(op="move", id="mover",
                                                                       circle=(x, 100.0, 1.0))]))
            k += 1
            next_t += period
            time.sleep(max(0.0, next_t - time.perf_counter()))

    def _hostile_queries(self, c: Client, params: PlannerParams) -> None:
        k = 0
        while not self.stop.is_set():
            a, b = self.points[k % 32], self.points[32 + k % 32]
            t0 = time.perf_counter()
            try:
                reply = c.plan(a, b, params=params, timeout=120)
                outcome = str(reply.status)
            except ClientError as exc:
                outcome = str(exc.code)
                time.sleep(0.05)
            self.log["hostile_queries"].append((outcome, (time.perf_counter() - t0) * 1e3))
            k += 1

    def _hostile_goals(self, c: Client, params: PlannerParams) -> None:
        k = 0
        while not self.stop.wait(GOAL_EVERY_S):
            c.set_goal("hostile", self.points[k % 32], self.points[63 - k % 32], params=params)
            self.log["hostile_goals"] += 1
            k += 1

    def _polite(self, c: Client) -> None:
        k = 0
        while not self.stop.wait(1.0):
            t0 = time.perf_counter()
            try:
                c.plan(self.points[40 + k % 8], self.points[50 + k % 8], params=CHEAP, timeout=120)
                self.log["cheap_ms"].append((time.perf_counter() - t0) * 1e3)
            except ClientError as exc:
                self.log.setdefault("cheap_errors", []).append(str(exc.code))
            k += 1

    def run(self) -> dict[str, Any]:
        with ServeProcess(self.scenario, self.workdir / self.name, MAP, repo=self.repo) as daemon:
            clients = [Client(MAP, [daemon.endpoint], timeout=30) for _ in range(5)]
            sensor, poller, hq, hg, polite = clients
            try:
                sensor.send_obstacles(ObstacleUpdate(seq=0, ops=[AddCircle(op="add", id="mover",
                                                                           circle=(20.0, 100.0, 1.0))]))
                while poller.status().revision < 1:
                    time.sleep(0.05)
                hostile = HOSTILE
                if self.hostile:
                    try:
                        reply = hq.plan(self.points[0], self.points[32], params=ISSUE_QUERY, timeout=120)
                        self.log["issue_query"] = str(reply.status)
                        hostile = ISSUE_QUERY  # an older daemon takes it: then it is the hostile one
                    except ClientError as exc:
                        self.log["issue_query"] = str(exc.code)
                self.log["hostile_params"] = hostile.model_dump() if self.hostile else None
                threads = [threading.Thread(target=self._poll, args=(poller,), daemon=True)]
                if self.hostile:
                    threads += [threading.Thread(target=self._hostile_queries, args=(hq, hostile), daemon=True),
                                threading.Thread(target=self._hostile_goals, args=(hg, hostile), daemon=True),
                                threading.Thread(target=self._polite, args=(polite,), daemon=True)]
                for t in threads:
                    t.start()
                time.sleep(1.0 if self.hostile else 0.0)  # the hostile work is under way
                self._sensor(sensor)
                deadline = time.monotonic() + 60
                while max(self.seen, default=0) < max(self.sent) and time.monotonic() < deadline:
                    time.sleep(0.05)
                self.stop.set()
                for t in threads:
                    t.join(5)
            finally:
                for c in clients:
                    c.close()
        lat = [(self.seen[r] - t) * 1e3 for r, t in self.sent.items() if r in self.seen]
        queries = self.log["hostile_queries"]
        return {"phase": self.name, "circles": len(self.scenario.circles), "batches": len(self.sent),
                "applied_seen": len(lat), "apply_ms": {"p50": _pct(lat, 50), "p99": _pct(lat, 99),
                                                       "max": max(lat) if lat else None},
                "issue_query": self.log["issue_query"], "hostile_params": self.log["hostile_params"],
                "hostile_queries": {"answered": len(queries), "outcomes": sorted({o for o, _ in queries}),
                                    "ms_p50": _pct([ms for _, ms in queries], 50)},
                "hostile_goals": self.log["hostile_goals"],
                "cheap_query_ms": {"count": len(self.log["cheap_ms"]), "p50": _pct(self.log["cheap_ms"], 50),
                                   "max": max(self.log["cheap_ms"]) if self.log["cheap_ms"] else None},
                "cheap_errors": self.log.get("cheap_errors", [])}


def _f(v: float | None) -> str:
    return "-" if v is None else f"{v:.0f}"


def run_hostile_bench(*, seconds: float = 10.0, update_hz: float = 5.0, circles: int = 1000,
                      repo: Path | None = None, json_out: Path | None = None, print_json: bool = False) -> int:
    """The quiet and the hostile phase; prints one line each (on stderr with ``print_json``, which prints the
    JSON on stdout) and writes the JSON."""
    out = sys.stderr if print_json else sys.stdout
    results = []
    with tempfile.TemporaryDirectory(prefix="splinenav-hostile-") as tmp:
        for name, hostile in (("quiet", False), ("hostile", True)):
            print(f"hostile bench: {name}, {circles} circles, updates {update_hz:g} Hz for {seconds:g} s"
                  f"{f', daemon of {repo}' if repo else ''} ...", file=out, flush=True)
            results.append(_Phase(name, hostile, circles, seconds, update_hz, Path(tmp), repo).run())
    for r in results:
        a, q, c = r["apply_ms"], r["hostile_queries"], r["cheap_query_ms"]
        print(f"{r['phase']:8s} update apply p50 {_f(a['p50'])} ms, p99 {_f(a['p99'])} ms, max {_f(a['max'])} ms "
              f"({r['applied_seen']}/{r['batches']} batches seen); issue's query: {r['issue_query'] or '-'}; "
              f"hostile queries answered {q['answered']} ({', '.join(q['outcomes']) or '-'}), hostile goals "
              f"{r['hostile_goals']}; cheap query p50 {_f(c['p50'])} ms, max {_f(c['max'])} ms ({c['count']})",
              file=out)
    emit_json({"repo": str(repo) if repo else None, "runs": results}, json_out, print_json)
    return 0


def add_parser(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """``splinenav bench hostile``."""
    p = sub.add_parser("hostile", parents=[common], help="obstacle updates beside a client sending expensive work",
                       description="Update apply latency against a daemon with a sensor alone, then with a hostile "
                                   "client sending the most expensive plan queries and goals the limits allow.")
    p.add_argument("--seconds", type=float, default=20.0, help="duration of each phase (20)")
    p.add_argument("--update-hz", type=float, default=5.0, help="obstacle batches per second (5)")
    p.add_argument("--circles", type=int, default=1000, help="circles of the forest (1000)")
    p.add_argument("--repo", metavar="DIR", help="run this checkout's daemon instead (before/after figures)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    require_positive(seconds=args.seconds, update_hz=args.update_hz, circles=args.circles)
    return run_hostile_bench(seconds=args.seconds, update_hz=args.update_hz, circles=args.circles,
                             repo=Path(args.repo) if args.repo else None,
                             json_out=Path(args.out) if args.out else None, print_json=args.json)
