"""``splinenav bench service``: what the daemon adds to a plan, and how many plans per second it serves.

1. Overhead: ``--queries`` plan queries one after another from one client; per query the round trip minus
   the planning time the daemon reports (``time_ms`` of the reply): zenoh both ways, decoding, the hand-off
   to the map's worker, encoding and recording. Cheap plans (one knot, a few simplex steps) keep the run
   short; the overhead does not depend on how long the planner takes.
2. Throughput: ``--clients`` clients, each in its own zenoh session, send plan queries with default
   parameters for ``--seconds`` on a generated 200-circle forest (fixed seed, forest_200's size).
The daemon runs as a separate process (``splinenav serve``) on a free loopback port, recording as usual.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from schemas import PlannerParams, PlanRequest, PlanStatus
from service.bench.serve_process import ServeProcess
from service.bench.worlds import forest, free_points
from service.client import Client
from service.scenes import bundled, require_positive
from service.views.progress import bar, progress_bar
from service.views.report import emit_json

CHEAP = PlannerParams(homotopies=1, max_knots=1, max_nm_iterations=10)


def overhead(endpoint: str, points: np.ndarray, queries: int) -> dict:
    rtt, plan_ms, statuses = [], [], []
    with Client("bench", [endpoint]) as client:
        client.plan(points[0], points[1], params=CHEAP)  # warm-up: session, worker, caches
        for k in progress_bar(range(queries), desc="overhead", unit="query"):
            request = PlanRequest(start=tuple(points[(2 * k) % len(points)]),
                                  goal=tuple(points[(2 * k + 1) % len(points)]), params=CHEAP)
            t0 = time.perf_counter()
            reply = client.plan_request(request)
            rtt.append((time.perf_counter() - t0) * 1e3)
            plan_ms.append(reply.time_ms)
            statuses.append(reply.status)
    over = np.asarray(rtt) - np.asarray(plan_ms)
    return {"queries": queries, "overhead_ms_median": float(np.median(over)),
            "overhead_ms_p99": float(np.percentile(over, 99)), "round_trip_ms_median": float(np.median(rtt)),
            "plan_ms_median": float(np.median(plan_ms)),
            "ok": int(sum(s is PlanStatus.OK for s in statuses))}


def throughput(endpoint: str, points: np.ndarray, clients: int, seconds: float) -> dict:
    done: list[list[float]] = [[] for _ in range(clients)]
    ok = [0] * clients
    start = threading.Barrier(clients + 1)
    stop_at = [0.0]

    def run(i: int) -> None:
        rng = np.random.default_rng(i)
        with Client("bench", [endpoint], timeout=120) as client:
            client.status()
            start.wait()
            while time.perf_counter() < stop_at[0]:
                a, b = rng.choice(len(points), 2, replace=False)
                t0 = time.perf_counter()
                reply = client.plan(points[a], points[b])
                done[i].append((time.perf_counter() - t0) * 1e3)
                ok[i] += reply.status is PlanStatus.OK

    threads = [threading.Thread(target=run, args=(i,)) for i in range(clients)]
    for t in threads:
        t.start()
    stop_at[0] = time.perf_counter() + seconds + 5.0  # set before release; corrected below
    start.wait()
    t0 = time.perf_counter()
    stop_at[0] = t0 + seconds
    with bar(round(seconds), desc="throughput", unit="s") as shown:
        while any(t.is_alive() for t in threads):
            time.sleep(0.25)
            shown.update(min(round(time.perf_counter() - t0), round(seconds)) - shown.n)
    for t in threads:
        t.join()
    elapsed = time.perf_counter() - t0
    latencies = [x for d in done for x in d]
    return {"clients": clients, "seconds": elapsed, "queries": len(latencies),
            "queries_per_s": len(latencies) / elapsed, "ok": sum(ok),
            "latency_ms_median": statistics.median(latencies) if latencies else None}


def run_service_bench(*, queries: int = 1000, clients: int = 8, qps_seconds: float = 20.0,
                      json_out: Path | None = None, print_json: bool = False) -> int:
    """Both runs; the summary lines on stdout (stderr with ``print_json``, which prints the JSON instead)."""
    out = sys.stderr if print_json else sys.stdout
    results: dict = {}
    with tempfile.TemporaryDirectory(prefix="splinenav-bench-") as tmp:
        demo = bundled("demo_world")
        with ServeProcess(demo, Path(tmp) / "overhead", "bench") as daemon:
            results["overhead"] = {"world": demo.name, "params": CHEAP.model_dump(include={"homotopies", "max_knots",
                                                                                          "max_nm_iterations"}),
                                   **overhead(daemon.endpoint, free_points(demo, 400, 1), queries)}
        o = results["overhead"]
        print(f"overhead on {demo.name}, {o['queries']} queries: median {o['overhead_ms_median']:.3f} ms, "
              f"p99 {o['overhead_ms_p99']:.3f} ms (round trip median {o['round_trip_ms_median']:.2f} ms, "
              f"planning median {o['plan_ms_median']:.2f} ms, {o['ok']} OK)", flush=True, file=out)
        woods = forest()
        with ServeProcess(woods, Path(tmp) / "throughput", "bench") as daemon:
            results["throughput"] = {"world": woods.name, **throughput(daemon.endpoint, free_points(woods, 400, 2),
                                                                       clients, qps_seconds)}
        t = results["throughput"]
        print(f"throughput on {woods.name}, {t['clients']} clients, default params: {t['queries_per_s']:.2f} "
              f"plan queries/s ({t['queries']} in {t['seconds']:.1f} s, {t['ok']} OK, client latency median "
              f"{t['latency_ms_median'] or 0:.0f} ms)", flush=True, file=out)
    emit_json(results, json_out, print_json)
    return 0


def add_parser(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """``splinenav bench service``."""
    p = sub.add_parser("service", parents=[common], help="a daemon process: query overhead and queries per second",
                       description="Starts `splinenav serve` on a free loopback port: the overhead of a plan query "
                                   "(round trip minus planning time) and plan queries per second with many clients.")
    p.add_argument("--queries", type=int, default=1000, help="plan queries for the overhead (1000)")
    p.add_argument("--clients", type=int, default=8, help="concurrent clients for the throughput (8)")
    p.add_argument("--seconds", type=float, default=20.0, help="duration of the throughput run (20)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    require_positive(queries=args.queries, clients=args.clients, seconds=args.seconds)
    return run_service_bench(queries=args.queries, clients=args.clients, qps_seconds=args.seconds,
                             json_out=Path(args.out) if args.out else None, print_json=args.json)
