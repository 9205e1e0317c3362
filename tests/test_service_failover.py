"""Failover: two daemons serving the same map; one is killed with SIGKILL while plan queries keep coming.

Two topologies, all on 127.0.0.1: ``router``, the README's router setup (a router, here ``splinenav serve
--mode router`` serving another map; daemons A and B in client mode connected to it, both serving map ``t``;
the test's client connected to the router), and ``peers`` (A and B in peer mode, the client a peer connected to
both). Both daemons subscribe to the map's obstacles and declare its plan and status queryables, so every
obstacle update reaches both and a plan query reaches both; with zenoh's default consolidation (one reply per
key, the replies have the same key) the client gets one reply, once every daemon still alive has answered.

Plan queries are sent one after another across the kill of A (the kill lands while a slower query is being
planned by both): every one must be answered OK within its timeout, and B's world must hold every update, those
sent before the kill and those sent after it.
"""

from __future__ import annotations

import json
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
import zenoh

from schemas import AddCircle, PlannerParams, PlanStatus, StatusReply
from service.client import Client, ClientError
from tests.service_support import TWO_WAYS, DaemonProcess

FAST = PlannerParams(homotopies=1, max_knots=1, max_nm_iterations=10)
START, GOAL = TWO_WAYS["start"], TWO_WAYS["goal"]
QUERY_TIMEOUT = 3.0  # seconds, per plan query
BEFORE_KILL, AFTER_KILL = 2.0, 2.0  # seconds of continuous queries on each side of the kill
KILL_DELAY = 0.03  # seconds after the slower query was sent
HANG = 2.0  # seconds a daemon is stopped (well under the 10 s zenoh lease: its link stays up)



def wait_for_revision(c: Client, revision: int, daemons: int = 2, timeout: float = 10.0) -> list[StatusReply]:
    """The statuses of every daemon, once they all report ``revision`` (or at the timeout)."""
    deadline = time.monotonic() + timeout
    while True:
        both = statuses_of_all(c, daemons)
        if [s.revision for s in both] == [revision] * daemons or time.monotonic() > deadline:
            return both
        time.sleep(0.05)

def behind(router: DaemonProcess, tmp: Path, name: str) -> DaemonProcess:
    """A client-mode daemon serving map ``t``, connected to the router (and listening on a free port of its own,
    not on the default 7447)."""
    return DaemonProcess(tmp / name, map_name="t", record=False,
                         extra=("--mode", "client", "--connect", router.endpoint))


def statuses_of_all(c: Client, expected: int, timeout: float = 5.0) -> list[StatusReply]:
    """The status of every daemon serving the map (query target ALL, no consolidation), ``expected`` of them."""
    deadline = time.monotonic() + timeout
    while True:
        replies = c.session.get(c.keys.status, target=zenoh.QueryTarget.ALL,
                                consolidation=zenoh.ConsolidationMode.NONE, timeout=2.0)
        out = [StatusReply.model_validate_json(r.ok.payload.to_bytes()) for r in replies if r.ok is not None]
        if len(out) >= expected or time.monotonic() > deadline:
            return out
        time.sleep(0.1)


def median_ms(results: list[tuple[float, float, str]]) -> float:
    return round(sorted(r[1] for r in results)[len(results) // 2] * 1000, 1)


def corner_rock(i: int) -> AddCircle:
    """A small circle in the bottom-left corner, off every path between START and GOAL."""
    return AddCircle(op="add", id=f"rock-{i}", circle=(0.4 + 0.5 * (i % 4), 0.4 + 0.5 * (i // 4), 0.15))


@pytest.mark.parametrize("topology", ["router", "peers"])
def test_plan_queries_survive_the_sigkill_of_one_of_two_daemons(tmp_path: Path, topology: str) -> None:
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
    if topology == "router":  # the README's router setup: daemons and clients all connect to one router
        router = DaemonProcess(tmp_path, map_name="hub", record=False, extra=("--mode", "router"))
        a, b = behind(router, tmp_path, "a"), behind(router, tmp_path, "b")
        procs, connect, mode = [router, a, b], [router.endpoint], "client"
    else:  # no router: two peer-mode daemons, the client a peer connected to both
        a, b = (DaemonProcess(tmp_path / name, map_name="t", record=False) for name in ("a", "b"))
        procs, connect, mode = [a, b], [a.endpoint, b.endpoint], "peer"
    try:
        for p in procs:
            p.start()
        with Client("t", connect, mode=mode, timeout=QUERY_TIMEOUT) as c:
            base = statuses_of_all(c, 2)
            assert len(base) == 2 and {s.revision for s in base} == {base[0].revision}
            revision0 = base[0].revision

            # both daemons apply the updates sent before the kill (their publisher matches both subscribers)
            for i in range(4):
                c.send_obstacles([corner_rock(i)])
            both = wait_for_revision(c, revision0 + 4)
            assert [(s.revision, s.circles) for s in both] == [(revision0 + 4, 7)] * 2

            # continuous plan queries across the kill, and more updates after it; the kill lands while a
            # slower query (default parameters: 3 classes) is in flight at both daemons
            results: list[tuple[float, float, str]] = []  # (sent at, latency s, status or error code)
            t0 = time.monotonic()
            killed_at = None
            after_updates = 0
            while time.monotonic() - t0 < BEFORE_KILL + AFTER_KILL:
                params = FAST
                if killed_at is None and time.monotonic() - t0 >= BEFORE_KILL:
                    params, killed_at = PlannerParams(), time.monotonic() + KILL_DELAY
                    threading.Timer(KILL_DELAY, a.proc.kill).start()  # SIGKILL: the socket just closes
                elif killed_at is not None and after_updates < 3 and time.monotonic() - killed_at > 0.3 * after_updates:
                    c.send_obstacles([corner_rock(4 + after_updates)])
                    after_updates += 1
                sent = time.monotonic()
                try:
                    outcome = c.plan(START, GOAL, params=params, timeout=QUERY_TIMEOUT).status.value
                except ClientError as exc:
                    outcome = exc.code
                results.append((sent - t0, time.monotonic() - sent, outcome))
            assert a.proc.wait(5) == -9

            assert killed_at is not None
            kill_s = killed_at - t0
            in_flight = [r for r in results if r[0] < kill_s < r[0] + r[1]]
            before = [r for r in results if r[0] + r[1] <= kill_s]
            after = [r for r in results if r[0] >= kill_s]
            worst = max(r[1] for r in results)
            figures = {"queries": len(results), "before_kill": len(before), "in_flight_at_kill": len(in_flight),
                       "after_kill": len(after), "in_flight_latency_ms": round(in_flight[0][1] * 1000, 1),
                       "answered_ok": sum(r[2] == "OK" for r in results),
                       "max_latency_ms": round(worst * 1000, 1),
                       "max_latency_after_kill_ms": round(max(r[1] for r in after) * 1000, 1),
                       "median_latency_before_kill_ms": median_ms(before),
                       "median_latency_after_kill_ms": median_ms(after)}
            print(f"failover figures ({topology}):", json.dumps(figures))
            assert len(before) >= 5 and len(in_flight) == 1 and len(after) >= 5
            assert [r for r in results if r[2] != "OK"] == []  # every query answered, with a plan
            assert worst < QUERY_TIMEOUT

            # B alone now, with every update: the four before the kill and the three after it
            deadline = time.monotonic() + 10
            while True:
                left = statuses_of_all(c, 1)
                if (len(left) == 1 and left[0].revision == revision0 + 7) or time.monotonic() > deadline:
                    break
                time.sleep(0.05)
            assert [(s.revision, s.circles) for s in left] == [(revision0 + 7, 10)]
            assert c.plan(START, GOAL, params=FAST).status is PlanStatus.OK
    finally:
        for p in procs:
            if p.proc is not None and p.proc.poll() is None:
                try:
                    p.terminate(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()


def test_plan_queries_are_answered_while_one_of_two_daemons_hangs(tmp_path: Path) -> None:
    """A daemon that hangs (SIGSTOP: its link stays up, it just never answers) must not hold the queries up.

    Both daemons still get every query; the client takes the first good reply instead of waiting for all of
    them. After SIGCONT the stopped daemon catches up on the updates sent meanwhile (they waited in its socket).
    """
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
    router = DaemonProcess(tmp_path, map_name="hub", record=False, extra=("--mode", "router"))
    a, b = behind(router, tmp_path, "a"), behind(router, tmp_path, "b")
    procs = [router, a, b]
    try:
        for p in procs:
            p.start()
        with Client("t", [router.endpoint], timeout=QUERY_TIMEOUT) as c:
            revision0 = statuses_of_all(c, 2)[0].revision
            a.proc.send_signal(signal.SIGSTOP)
            latencies, outcomes = [], []
            t0 = time.monotonic()
            for i in range(2):
                c.send_obstacles([corner_rock(i)])
            while time.monotonic() - t0 < HANG:
                sent = time.monotonic()
                try:
                    outcomes.append(c.plan(START, GOAL, params=FAST, timeout=QUERY_TIMEOUT).status.value)
                except ClientError as exc:
                    outcomes.append(exc.code)
                latencies.append(time.monotonic() - sent)
            a.proc.send_signal(signal.SIGCONT)
            print("hang figures:", json.dumps({"queries": len(outcomes), "answered_ok": outcomes.count("OK"),
                                               "max_latency_ms": round(max(latencies) * 1000, 1)}))
            assert len(outcomes) >= 5 and set(outcomes) == {"OK"} and max(latencies) < 1.0
            both = wait_for_revision(c, revision0 + 2)
            assert [(s.revision, s.circles) for s in both] == [(revision0 + 2, 5)] * 2
    finally:
        for p in procs:
            if p.proc is not None and p.proc.poll() is None:
                p.proc.send_signal(signal.SIGCONT)
                try:
                    p.terminate(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
