"""Planning off the world lane: plan queries and goals' first paths, so that no client's work holds up another's.

Each admitted job runs on a thread of its own, but only ``slots`` of them compute at once (a slot is a turn at
the interpreter; more than one pays off only where the kernels release the GIL). The slots go to the jobs that
have had the least CPU time so far (least attained service): a new job, which has had none, takes a slot at
the next pause point of a running one (its ``checkpoint``, called before every cost evaluation and between a
plan's steps) once that one has computed for ``quantum_s`` since its turn began. So a cheap query is answered
while expensive ones run, whatever their parameters and whoever sent them (zenoh does not tell who asked), and
an expensive one loses no work: it waits at its pause point and goes on later. A job that waits for a slot ages
(``AGING`` seconds of CPU credited per second of waiting), so nothing starves under a stream of cheap ones.

At most ``max_threads`` jobs are admitted (started) at once; beyond that, jobs wait for admission cheapest
first by ``estimate`` (the work their parameters allow), which ages the same way; ``maxsize`` bounds the jobs
held in all, beyond it ``submit`` refuses (BUSY).
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from service.server.worker import Job

log = logging.getLogger("splinenav.scheduler")

AGING = 0.1
"""CPU seconds credited to a job per second it waits (for a slot, or for admission as a fraction of its estimate)."""


class Stopping(Exception):  # noqa: N818 - a signal, not an error
    """Raised at a job's pause point when the pool stops: the job is dropped (``on_drop(job, 'shutdown')``)."""


@dataclass(eq=False)
class _Ticket:
    job: Job
    order: int
    estimate: float
    queued: float = field(default_factory=time.monotonic)  # since when it waits (for admission, then for a slot)
    attained: float = 0.0  # CPU seconds computed so far
    turn_cpu: float = 0.0  # thread CPU time when its current turn began

    def key(self, now: float) -> tuple[float, int]:
        return self.attained - AGING * (now - self.queued), self.order


Checkpoint = Callable[[], None]


class PlanPool:
    """Runs ``handle(job, checkpoint)`` per job; ``checkpoint()`` must be called at the job's pause points."""

    def __init__(self, name: str, handle: Callable[[Job, Checkpoint], None], on_drop: Callable[[Job, str], None],
                 maxsize: int, *, slots: int = 1, max_threads: int = 16, quantum_s: float = 0.01,
                 estimate: Callable[[Job], float] = lambda job: 1.0,
                 hold: Callable[[], bool] = lambda: False) -> None:
        if slots < 1 or max_threads < slots:
            raise ValueError(f"need 1 <= slots <= max_threads, got {slots} and {max_threads}")
        self.name = name
        self._handle, self._on_drop, self._maxsize = handle, on_drop, maxsize
        self._slots, self._max_threads, self._quantum = slots, max_threads, quantum_s
        self._estimate, self._hold = estimate, hold
        self._cv = threading.Condition()
        self._waiting: list[_Ticket] = []  # not admitted yet
        self._admitted: set[_Ticket] = set()
        self._ready: list[_Ticket] = []  # admitted, waiting for a slot
        self._running: set[_Ticket] = set()
        self._order = itertools.count()
        self._stopping = False
        self._stats = {"busy": 0, "preempted": 0, "jobs": 0, "pauses": 0}

    # --- the outside ----------------------------------------------------------------------------------------
    @property
    def depth(self) -> int:
        """Jobs held: waiting for admission or admitted (computing or paused)."""
        return len(self._waiting) + len(self._admitted)

    def holds(self, kind: str) -> bool:
        """Whether a job of ``kind`` waits or runs (a racy read)."""
        return any(t.job.kind == kind for t in (*tuple(self._waiting), *tuple(self._admitted)))

    def stats(self) -> dict[str, int]:
        return {**self._stats, "waiting": len(self._waiting), "admitted": len(self._admitted)}

    def submit(self, job: Job) -> bool:
        """Queue ``job``; False when ``maxsize`` jobs are held already or the pool is stopping."""
        with self._cv:
            if self._stopping:
                return False
            if self.depth >= self._maxsize:
                self._stats["busy"] += 1
                return False
            self._waiting.append(_Ticket(job, next(self._order), max(float(self._estimate(job)), 1e-9)))
            self._admit()
        return True

    def wait_idle(self, timeout: float | None = None) -> bool:
        with self._cv:
            return self._cv.wait_for(lambda: not self._waiting and not self._admitted, timeout)

    def stop(self, timeout: float = 30.0) -> None:
        """Drop the jobs not admitted, stop the admitted ones at their next pause point (dropped), wait for them."""
        with self._cv:
            self._stopping = True
            pending, self._waiting = self._waiting, []
            self._cv.notify_all()
        for t in pending:
            self._on_drop(t.job, "shutdown")
        with self._cv:
            self._cv.wait_for(lambda: not self._admitted, timeout)

    # --- scheduling (under self._cv) ----------------------------------------------------------------------------
    def _admit(self) -> None:
        now = time.monotonic()
        while self._waiting and len(self._admitted) < self._max_threads:
            best = min(self._waiting, key=lambda t: (t.estimate / (1.0 + AGING * (now - t.queued)), t.order))
            self._waiting.remove(best)
            self._admitted.add(best)
            best.queued = now
            self._ready.append(best)
            self._stats["jobs"] += 1
            threading.Thread(target=self._run, args=(best,), name=f"plan-{self.name}-{best.order}",
                             daemon=True).start()

    def _grant(self) -> None:
        """Free slots to the ready jobs of least attained service (aged)."""
        now = time.monotonic()
        while self._ready and len(self._running) < self._slots:
            best = min(self._ready, key=lambda t: t.key(now))
            self._ready.remove(best)
            self._running.add(best)
        self._cv.notify_all()

    def _wait_turn(self, t: _Ticket) -> None:
        self._grant()
        self._cv.wait_for(lambda: t in self._running or self._stopping)
        if self._stopping:
            raise Stopping
        t.turn_cpu = time.thread_time()

    # --- a job's thread -------------------------------------------------------------------------------------
    def _run(self, t: _Ticket) -> None:
        try:
            with self._cv:
                self._wait_turn(t)
            self._handle(t.job, lambda: self._checkpoint(t))
        except Stopping:
            self._on_drop(t.job, "shutdown")
        except Exception:  # a failing job must not take the pool down with it (the handler answers its errors)
            log.exception("planning job %s failed", t.job.kind)
        finally:
            with self._cv:
                self._running.discard(t)
                if t in self._ready:
                    self._ready.remove(t)
                self._admitted.discard(t)
                self._admit()
                self._grant()

    def _checkpoint(self, t: _Ticket) -> None:
        """A pause point: wait while the world lane has an update (``hold``), hand the slot over when a job of
        less attained service waits and this one has had its quantum."""
        self._stats["pauses"] += 1
        while self._hold() and not self._stopping:
            time.sleep(0.0005)
        if self._stopping:
            raise Stopping
        if not self._ready:
            return
        now_cpu = time.thread_time()
        if now_cpu - t.turn_cpu < self._quantum:
            return
        with self._cv:
            t.attained += now_cpu - t.turn_cpu
            t.turn_cpu = now_cpu
            now = time.monotonic()
            if not self._ready or min(r.key(now) for r in self._ready) >= (t.attained, t.order):
                return
            self._running.discard(t)
            t.queued = now
            self._ready.append(t)
            self._stats["preempted"] += 1
            self._wait_turn(t)
