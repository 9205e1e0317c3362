"""The planning pool on its own (service.server.scheduler): turns by least attained service, slots, stopping.

Jobs here are plain functions that call their checkpoint; the assertions are on the order of events, never on
times (a job "computes" by spinning on the thread's CPU clock until it has used more than the quantum).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import pytest

from service.server.scheduler import PlanPool
from service.server.worker import Job

QUANTUM = 0.002


def spin(checkpoint: Callable[[], None], until: Callable[[], bool], cpu_s: float = 10.0) -> bool:
    """Compute (burn this thread's CPU) calling the checkpoint, until ``until()`` or ``cpu_s`` of CPU."""
    start = time.thread_time()
    while not until():
        if time.thread_time() - start > cpu_s:
            return False
        checkpoint()
    return True


def pool_of(handle: Callable[[Job, Callable[[], None]], None], dropped: list, **kw: object) -> PlanPool:
    return PlanPool("t", handle, lambda job, why: dropped.append((job.payload, why)), 16, quantum_s=QUANTUM, **kw)


def test_a_new_job_takes_the_turn_from_a_long_one_which_goes_on_afterwards() -> None:
    events: list[str] = []
    short_done = threading.Event()

    def handle(job: Job, checkpoint: Callable[[], None]) -> None:
        if job.payload == "long":
            events.append("long starts")
            assert spin(checkpoint, short_done.is_set), "the short job never ran"
            events.append("long ends")
        else:
            events.append("short runs")
            short_done.set()

    dropped: list = []
    pool = pool_of(handle, dropped)
    try:
        assert pool.submit(Job("plan", "long"))
        while events != ["long starts"]:
            time.sleep(0.001)
        assert pool.submit(Job("plan", "short"))
        assert pool.wait_idle(60)
    finally:
        pool.stop()
    assert events == ["long starts", "short runs", "long ends"] and not dropped
    assert pool.stats()["preempted"] >= 1


@pytest.mark.parametrize("slots,together", [(1, False), (2, True)])
def test_one_slot_runs_one_job_at_a_time_two_slots_run_two(slots: int, together: bool) -> None:
    inside, both = threading.Semaphore(0), threading.Event()
    running = [0]
    lock = threading.Lock()

    def handle(job: Job, checkpoint: Callable[[], None]) -> None:
        with lock:
            running[0] += 1
            if running[0] == 2:
                both.set()
        inside.release()
        if job.payload == "first":  # waits, computing nothing (under the quantum: no hand-over), for a second job
            both.wait(0.5 if not together else 60)  # with one slot the second cannot start while this one holds it
        with lock:
            running[0] -= 1

    dropped: list = []
    pool = pool_of(handle, dropped, slots=slots)
    try:
        pool.submit(Job("plan", "first"))
        assert inside.acquire(timeout=60)
        pool.submit(Job("plan", "second"))
        assert pool.wait_idle(60)
    finally:
        pool.stop()
    assert both.is_set() is together and not dropped


def test_stopping_drops_waiting_jobs_and_stops_running_ones_at_their_pause_point() -> None:
    started = threading.Event()

    def handle(job: Job, checkpoint: Callable[[], None]) -> None:
        started.set()
        spin(checkpoint, lambda: False)  # would compute forever

    dropped: list = []
    pool = pool_of(handle, dropped, max_threads=1)
    pool.submit(Job("plan", "forever"))
    assert started.wait(60)
    pool.submit(Job("plan", "queued"))  # not admitted: one thread at most
    pool.stop(60)
    assert sorted(dropped) == [("forever", "shutdown"), ("queued", "shutdown")]
    assert not pool.submit(Job("plan", "late"))


def test_a_full_pool_refuses_and_admits_the_cheapest_first() -> None:
    order: list[str] = []
    release = threading.Event()

    def handle(job: Job, checkpoint: Callable[[], None]) -> None:
        if job.payload == "blocker":
            release.wait(60)
        order.append(job.payload)

    dropped: list = []
    pool = PlanPool("t", handle, lambda job, why: dropped.append(job.payload), 3, max_threads=1,
                    estimate=lambda job: {"blocker": 1.0, "expensive": 1e6, "cheap": 1.0}[job.payload])
    try:
        assert pool.submit(Job("plan", "blocker"))
        assert pool.submit(Job("plan", "expensive")) and pool.submit(Job("plan", "cheap"))
        assert not pool.submit(Job("plan", "cheap"))  # 3 held: BUSY
        release.set()
        assert pool.wait_idle(60)
    finally:
        pool.stop()
    assert order == ["blocker", "cheap", "expensive"] and pool.stats()["busy"] == 1
