"""A map's worker thread behind bounded queues, so that planning never runs inside a zenoh callback.

Three lanes, taken in this order:
1. world updates (``urgent`` jobs: obstacle batches), first in first out: the world is what every path is
   checked against, so it never waits behind robots' requests;
2. robots' inputs: goals and cancels (``preempts``) first, then the others (poses, drops), each first in first
   out. A newer pose of a robot replaces its pending pose *in place* (it keeps the older one's turn: under
   load a robot's pose is not pushed back forever), and a new goal replaces the robot's pending goal and drops
   its pending poses (so a goal going before a pose never reorders one robot's inputs);
3. replans (``submit_replan``): one slot per robot, run only when no input waits, each not before its
   ``ready`` time. A replan asked for a robot that already has one waiting is coalesced into it (it runs on
   the newest world anyway; the earlier ready time wins), so this lane never holds more jobs than robots.

Lanes 1 and 2 each hold at most ``maxsize`` jobs; beyond that ``submit`` refuses and the caller answers
BUSY. Nothing is dropped silently: a superseded job goes to ``on_drop``.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import Any

from schemas.wire import InputKind

log = logging.getLogger("splinenav.worker")
REPLANS_WAIT_S = 0.002
"""How often waiting replans look whether the work they wait for (``replans_wait``) is done."""


@dataclass
class Job:
    """One input for the worker: ``coalesce`` is its slot (None: never replaced); ``clears`` are slots it empties.

    ``urgent`` jobs (world updates) go before every other input; ``preempts`` jobs (goals, cancels) go before
    the other robots' inputs, and a running replan yields to both; ``ready`` (monotonic seconds) is when a
    replan may run at the earliest. ``key`` is the key the input came in on, ``robot`` its robot, ``query`` the
    zenoh query a plan answers, ``rx`` its receive number once recorded; ``first`` a goal's first path computed
    off the world lane and ``revision`` the world revision it (or a recorded input) was computed on.
    """

    kind: InputKind
    payload: Any
    coalesce: Hashable | None = None
    clears: tuple[Hashable, ...] = ()
    key: str = ""
    robot: str | None = None
    query: Any = None
    rx: int | None = None
    urgent: bool = False
    preempts: bool = False
    ready: float = 0.0
    first: Any = None
    revision: int | None = None

    def __post_init__(self) -> None:
        self.kind = InputKind(self.kind)  # an unknown kind fails here, not deep in a handler


class Worker:
    """Runs ``handle(job)`` for every job on one thread; ``on_drop(job, why)`` for the ones it skips."""

    def __init__(self, name: str, handle: Callable[[Job], None], on_drop: Callable[[Job, str], None],
                 maxsize: int, replans_wait: Callable[[], bool] = lambda: False) -> None:
        self._handle, self._on_drop, self._maxsize = handle, on_drop, maxsize
        self.replans_wait = replans_wait  # True: background replans wait, a running one yields (urgent work elsewhere)
        self._urgent: deque[Job] = deque()
        self._jobs: deque[Job] = deque()
        self._replans: dict[Hashable, Job] = {}  # insertion order: first asked, first run
        self._cv = threading.Condition()
        self._stats = {"busy": 0, "superseded": 0, "replans_coalesced": 0, "queue_depth_max": 0}
        self._stopping = False
        self._busy = False
        self._running: Job | None = None
        self._thread = threading.Thread(target=self._run, name=f"worker-{name}", daemon=True)
        self._thread.start()

    @property
    def depth(self) -> int:
        """Inputs waiting (world updates and robots' inputs; not the replans)."""
        return len(self._urgent) + len(self._jobs)

    def should_yield(self) -> bool:
        """Whether a world update or a job marked ``preempts`` waits: a running replan asks this after every
        optimiser iteration and yields (a racy read is fine; the deque holds at most ``maxsize`` jobs)."""
        return bool(self._urgent) or any(job.preempts for job in tuple(self._jobs)) or self.replans_wait()

    def world_update_pending(self) -> bool:
        """Whether an ``urgent`` job (a world update) runs or waits (a racy read, for a pause elsewhere)."""
        running = self._running
        return bool(self._urgent) or (running is not None and running.urgent)

    def stats(self) -> dict[str, int | bool]:
        """Load counters for the status reply: refusals, coalesced inputs and replans, the deepest queue."""
        running = self._running is not None and self._running.kind == InputKind.REPLAN
        return {**self._stats, "replans_pending": len(self._replans) + running,
                "worker_busy": self._running is not None}

    def submit_replan(self, job: Job) -> None:
        """Queue a background job in its ``coalesce`` slot; if that slot waits already, keep the earlier time."""
        with self._cv:
            if self._stopping:
                return
            waiting = self._replans.get(job.coalesce)
            if waiting is not None:
                self._stats["replans_coalesced"] += 1
                waiting.ready = min(waiting.ready, job.ready)
            else:
                self._replans[job.coalesce] = job
            self._cv.notify()

    def submit(self, job: Job) -> bool:
        """Queue ``job`` (coalescing in place); False when its lane is full or the worker is stopping."""
        dropped: list[Job] = []
        with self._cv:
            if self._stopping:
                return False
            lane = self._urgent if job.urgent else self._jobs
            cleared = {s for s in job.clears if s is not None}
            kept = [old for old in lane if old.coalesce not in cleared] if cleared else list(lane)
            dropped = [old for old in lane if cleared and old.coalesce in cleared]
            slot = next((k for k, old in enumerate(kept) if job.coalesce is not None and old.coalesce == job.coalesce),
                        None)
            if slot is not None:  # a newer input of the same slot takes the older one's turn
                dropped.append(kept[slot])
                kept[slot] = job
            elif len(kept) >= self._maxsize:
                self._stats["busy"] += 1
                return False
            else:
                kept.append(job)
            lane.clear()
            lane.extend(kept)
            self._stats["superseded"] += len(dropped)
            self._stats["queue_depth_max"] = max(self._stats["queue_depth_max"], self.depth)
            self._cv.notify()
        for old in dropped:
            self._on_drop(old, "superseded")
        return True

    def requeue(self, job: Job) -> None:
        """Put a job that stopped for a world update back at the head of its lane (it keeps its turn), unless a
        newer input of its slot arrived meanwhile (then that one supersedes it: ``on_drop``)."""
        with self._cv:
            newer = job.coalesce is not None and any(old.coalesce == job.coalesce for old in self._jobs)
            if not newer and not self._stopping:
                self._jobs.appendleft(job)
                self._cv.notify()
                return
        self._on_drop(job, "superseded" if newer else "shutdown")

    def _next(self) -> Job | None | float:
        """The job to run now, or how long to wait for the next replan (None: wait for a submit)."""
        if self._urgent:
            return self._urgent.popleft()
        if self._jobs:
            first = next((k for k, job in enumerate(self._jobs) if job.preempts), 0)
            job = self._jobs[first]
            del self._jobs[first]
            return job
        if not self._replans:
            return None
        if self.replans_wait():
            return REPLANS_WAIT_S
        now = time.monotonic()
        for slot, job in self._replans.items():
            if job.ready <= now:
                return self._replans.pop(slot)
        return min(job.ready for job in self._replans.values()) - now

    def _run(self) -> None:
        while True:
            with self._cv:
                while True:
                    if self._stopping:
                        return
                    job = self._next()
                    if isinstance(job, Job):
                        break
                    self._cv.wait(job)
                self._busy, self._running = True, job
            try:
                self._handle(job)
            except Exception:  # a failing job must not take the map's worker down with it
                log.exception("worker job %s failed", job.kind)
            finally:
                with self._cv:
                    self._busy, self._running = False, None
                    self._cv.notify_all()

    def wait_idle(self, timeout: float | None = None) -> bool:
        """Block until every lane is empty and no job runs (for tests and the demo)."""
        with self._cv:
            return self._cv.wait_for(lambda: not self.depth and not self._replans and not self._busy, timeout)

    def stop(self, timeout: float = 30.0) -> None:
        """Finish the running job, drop the pending ones (``on_drop(job, 'shutdown')``; replans silently: a
        restart schedules them again), join the thread."""
        with self._cv:
            self._stopping = True
            pending = [*self._urgent, *self._jobs]
            self._urgent.clear()
            self._jobs.clear()
            self._replans.clear()
            self._cv.notify_all()
        for job in pending:
            self._on_drop(job, "shutdown")
        self._thread.join(timeout)
