"""zenoh liveliness on a map: the daemon's token, robots' tokens, and dropping a robot whose token went away.

Keys (liveliness tokens, not data):
- ``splinenav/<map>/daemon/<zenoh id>``: declared by every daemon serving the map, for as long as it serves;
- ``splinenav/<map>/robots/<id>/alive``: declared by a client for a robot (``Client.declare_robot``).

A robot whose token disappears (its session closed or died) and does not come back within the grace period is
dropped: the daemon enqueues a ``RobotGone`` input, which is recorded and applied like any other input, so a
replay and a restart drop it at the same place. Robots that never declared a token are never dropped.
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Callable, Iterable
from typing import Any

import zenoh

from service.wire.keys import ROOT, check_segment

log = logging.getLogger("splinenav.presence")

DEFAULT_GRACE_S = 5.0


def daemon_token_key(map_name: str, zid: str) -> str:
    return f"{ROOT}/{map_name}/daemon/{zid}"


def robot_token_key(map_name: str, robot_id: str) -> str:
    return f"{ROOT}/{map_name}/robots/{robot_id}/alive"


def robot_of_token(key: str) -> str:
    """``splinenav/<map>/robots/<id>/alive`` -> ``<id>`` (ValueError otherwise)."""
    parts = key.split("/")
    if len(parts) != 5 or parts[0] != ROOT or parts[2] != "robots" or parts[4] != "alive":
        raise ValueError(f"not a robot liveliness key: {key!r}")
    return check_segment(parts[3], "robot id")


class MapPresence:
    """The daemon side for one map: its token, and the robots' tokens watched with a grace timer each.

    ``on_gone(robot_id)`` is called (from a timer thread) once a robot's token has been away for ``grace_s``.
    """

    def __init__(self, session: zenoh.Session, map_name: str, grace_s: float, on_gone: Callable[[str], None], *,
                 on_change: Callable[[str, bool], None] | None = None, expect: Iterable[str] = ()) -> None:
        self.map, self.grace_s, self._on_gone, self._on_change = map_name, grace_s, on_gone, on_change
        self._lock = threading.Lock()
        self._alive: set[str] = set()
        self._timers: dict[str, threading.Timer] = {}
        self._closed = False
        for robot in expect:  # restored robots that held a token: dropped unless it shows up within the grace
            self._start_timer(robot)
        zid = str(session.info.zid())
        self.token = session.liveliness().declare_token(daemon_token_key(map_name, zid))
        self._sub = session.liveliness().declare_subscriber(robot_token_key(map_name, "*"), self._on_sample,
                                                            history=True)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            robot = robot_of_token(str(sample.key_expr))
        except ValueError:
            return
        with self._lock:
            if self._closed:
                return
            timer = self._timers.pop(robot, None)
            if timer is not None:
                timer.cancel()
            alive = sample.kind == zenoh.SampleKind.PUT
            if alive:
                self._alive.add(robot)
            else:
                self._alive.discard(robot)
                self._start_timer(robot)
        if self._on_change is not None:
            self._on_change(robot, alive)

    def _start_timer(self, robot: str) -> None:
        timer = threading.Timer(self.grace_s, self._expire, args=(robot,))
        timer.daemon = True
        self._timers[robot] = timer
        timer.start()

    def _expire(self, robot: str) -> None:
        with self._lock:
            if self._closed or robot in self._alive or self._timers.get(robot) is None:
                return
            del self._timers[robot]
        log.info("map %s: robot %s lost its liveliness token %.3g s ago: dropping it", self.map, robot, self.grace_s)
        self._on_gone(robot)

    def robots(self) -> tuple[list[str], list[str]]:
        """Robots with a token now, and robots in their grace period (token gone, not dropped yet)."""
        with self._lock:
            return sorted(self._alive), sorted(self._timers)

    def close(self) -> None:
        with self._lock:
            self._closed = True
            for timer in self._timers.values():
                timer.cancel()
            self._timers.clear()
        for entity in (self._sub, self.token):
            with contextlib.suppress(Exception):  # a closing session may have dropped it already
                entity.undeclare()


def live_set(session: zenoh.Session, map_name: str, timeout: float = 2.0) -> dict[str, Any]:
    """Who holds a token on ``map_name`` now (a liveliness query: answered by the zenoh network, no daemon
    needed): ``{"map", "daemons": [zid...], "robots": [id...]}``."""
    daemons, robots = [], []
    for reply in session.liveliness().get(daemon_token_key(map_name, "*"), timeout=timeout):
        if reply.ok is not None:
            daemons.append(str(reply.ok.key_expr).rsplit("/", 1)[-1])
    for reply in session.liveliness().get(robot_token_key(map_name, "*"), timeout=timeout):
        if reply.ok is not None:
            with contextlib.suppress(ValueError):
                robots.append(robot_of_token(str(reply.ok.key_expr)))
    return {"map": map_name, "daemons": sorted(set(daemons)), "robots": sorted(set(robots))}
