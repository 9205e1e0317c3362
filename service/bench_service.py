"""``splinenav bench --service``: what the daemon adds to a plan, and how many plans per second it serves.

1. Overhead: ``--queries`` plan queries one after another from one client; per query the round trip minus
   the planning time the daemon reports (``time_ms`` of the reply): zenoh both ways, decoding, the hand-off
   to the map's worker, encoding and recording. Cheap plans (one knot, a few simplex steps) keep the run
   short; the overhead does not depend on how long the planner takes.
2. Throughput: ``--clients`` clients, each in its own zenoh session, send plan queries with default
   parameters for ``--seconds`` on a generated 200-circle forest (fixed seed, forest_200's size).
The daemon runs as a separate process (``splinenav serve``) on a free loopback port, recording as usual.
"""

from __future__ import annotations

import json
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from planner_core.world import World
from schemas import PlannerParams, PlanRequest, PlanStatus, Scenario
from service.client import Client
from service.demo import bundled
from service.progress import bar, progress_bar
from service.serve_process import ServeProcess

CHEAP = PlannerParams(homotopies=1, max_knots=1, max_nm_iterations=10)


def forest(n: int = 200, size: float = 100.0, seed: int = 200) -> Scenario:
    """Random circles (r 0.5-2.5) in a size x size field, like forest_200, corners kept free."""
    rng = np.random.default_rng(seed)
    circles = []
    while len(circles) < n:
        x, y = rng.uniform(0, size, 2)
        r = rng.uniform(0.5, 2.5)
        if min(np.hypot(x - 2, y - 2), np.hypot(x - size + 2, y - size + 2)) > r + 1.5:
            circles.append([round(float(x), 6), round(float(y), 6), round(float(r), 6)])
    return Scenario(name=f"forest_{n}_seed{seed}", bounds=(0.0, 0.0, size, size), robot_radius=0.5,
                    circles=circles, start=(2.0, 2.0), goal=(size - 2, size - 2))


def free_points(scenario: Scenario, count: int, seed: int) -> np.ndarray:
    """``count`` random points where the robot fits (for query endpoints)."""
    world = World.from_scenario(scenario)
    rng = np.random.default_rng(seed)
    b, rr = np.asarray(scenario.bounds), scenario.robot_radius
    out: list[np.ndarray] = []
    while len(out) < count:
        p = rng.uniform(b[:2] + rr, b[2:] - rr, (count, 2))
        out.extend(p[world.clearance(p) > 2 * rr])
    return np.asarray(out[:count])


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
    if json_out is not None:
        json_out.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    if print_json:
        print(json.dumps(results, indent=2))
    return 0
