"""A map's worker thread behind a bounded queue, so that planning never runs inside a zenoh callback.

Pending inputs are coalesced: a newer pose of a robot replaces its pending pose, and a new goal drops the
robot's pending goal and poses (they would be overwritten anyway). Obstacle batches and plan queries are
never dropped; when the queue is full ``submit`` refuses, and the caller answers BUSY.

Beside the inputs there is a background lane of replans (``submit_replan``): one slot per robot, taken only
when no input waits. A replan asked for a robot that already has one pending is coalesced into it (the
pending one will run on the newest world anyway), so the lane never holds more jobs than there are robots,
and inputs (world updates, goals, plan queries) are never delayed by optimisation that can wait.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import Any

log = logging.getLogger("splinenav.worker")


@dataclass
class Job:
    """One input for the worker: ``coalesce`` is its slot (None: never replaced); ``clears`` are slots it empties."""

    kind: str
    payload: Any
    coalesce: Hashable | None = None
    clears: tuple[Hashable, ...] = ()
    extra: dict[str, Any] = field(default_factory=dict)


class Worker:
    """Runs ``handle(job)`` for every job in order on one thread; ``on_drop(job, why)`` for the ones it skips."""

    def __init__(self, name: str, handle: Callable[[Job], None], on_drop: Callable[[Job, str], None],
                 maxsize: int) -> None:
        self._handle, self._on_drop, self._maxsize = handle, on_drop, maxsize
        self._jobs: deque[Job] = deque()
        self._replans: dict[Hashable, Job] = {}  # insertion order: first asked, first run
        self._cv = threading.Condition()
        self._stats = {"busy": 0, "superseded": 0, "replans_coalesced": 0, "queue_depth_max": 0}
        self._stopping = False
        self._busy = False
        self._thread = threading.Thread(target=self._run, name=f"worker-{name}", daemon=True)
        self._thread.start()

    @property
    def depth(self) -> int:
        return len(self._jobs)

    def stats(self) -> dict[str, int]:
        """Load counters for the status reply: refusals, coalesced inputs and replans, the deepest queue."""
        return {**self._stats, "replans_pending": len(self._replans)}

    def submit_replan(self, job: Job) -> None:
        """Queue a background job in its ``coalesce`` slot, unless that slot is already waiting."""
        with self._cv:
            if self._stopping:
                return
            if job.coalesce in self._replans:
                self._stats["replans_coalesced"] += 1
                return
            self._replans[job.coalesce] = job
            self._cv.notify()

    def submit(self, job: Job) -> bool:
        """Queue ``job`` (coalescing); False when the queue is full or the worker is stopping."""
        dropped: list[Job] = []
        with self._cv:
            if self._stopping:
                return False
            original = self._jobs
            slots = {s for s in (job.coalesce, *job.clears) if s is not None}
            if slots:
                keep = deque()
                for old in self._jobs:
                    (dropped if old.coalesce in slots else keep).append(old)
                self._jobs = keep
            if len(self._jobs) >= self._maxsize:
                self._jobs = original  # refused: leave the queue as it was
                self._stats["busy"] += 1
                return False
            self._jobs.append(job)
            self._stats["superseded"] += len(dropped)
            self._stats["queue_depth_max"] = max(self._stats["queue_depth_max"], len(self._jobs))
            self._cv.notify()
        for old in dropped:
            self._on_drop(old, "superseded")
        return True

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._jobs and not self._replans and not self._stopping:
                    self._cv.wait()
                if self._stopping:
                    return
                job = self._jobs.popleft() if self._jobs else self._replans.pop(next(iter(self._replans)))
                self._busy = True
            try:
                self._handle(job)
            except Exception:  # a failing job must not take the map's worker down with it
                log.exception("worker job %s failed", job.kind)
            finally:
                with self._cv:
                    self._busy = False
                    self._cv.notify_all()

    def wait_idle(self, timeout: float | None = None) -> bool:
        """Block until the queue is empty and no job runs (for tests and the demo)."""
        with self._cv:
            return self._cv.wait_for(lambda: not self._jobs and not self._replans and not self._busy, timeout)

    def stop(self, timeout: float = 30.0) -> None:
        """Finish the running job, drop the pending ones (``on_drop(job, 'shutdown')``; replans silently: a
        restart schedules them again), join the thread."""
        with self._cv:
            self._stopping = True
            pending = list(self._jobs)
            self._jobs.clear()
            self._replans.clear()
            self._cv.notify_all()
        for job in pending:
            self._on_drop(job, "shutdown")
        self._thread.join(timeout)
