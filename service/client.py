"""A small Python client of the daemon: send updates, goals and poses, query plans and status, follow paths.

Puts wait until the daemon's subscriber is matched (a message published before the subscription has
propagated is silently dropped); followers are synchronised with a status round trip for the same reason.
"""

from __future__ import annotations

import itertools
import queue
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, Generic, TypeVar

import zenoh
from pydantic import BaseModel, ValidationError

from schemas import (
    CancelGoal,
    ErrorCode,
    ErrorMessage,
    Goal,
    ObstacleUpdate,
    PathUpdate,
    PlannerParams,
    PlanReply,
    PlanRequest,
    PoseUpdate,
    StatusReply,
)
from service.wire.codec import encode
from service.wire.keys import MapKeys
from service.wire.presence import live_set, robot_token_key
from service.wire.zconfig import DEFAULT_ENDPOINT, make_config

M = TypeVar("M", bound=BaseModel)
JSON = zenoh.Encoding.APPLICATION_JSON


class ClientError(Exception):
    """The daemon refused a request (``code`` is an ErrorCode) or did not answer (``code`` is NO_REPLY)."""

    def __init__(self, code: str, message: str, details: Sequence[str] = ()) -> None:
        super().__init__(f"{code}: {message}" + "".join(f"\n  {d}" for d in details))
        self.code, self.message, self.details = code, message, list(details)

    @classmethod
    def from_payload(cls, payload: bytes) -> ClientError:
        try:
            err = ErrorMessage.model_validate_json(payload)
        except ValidationError:
            text = payload.decode("utf-8", "replace")
            return cls("NO_REPLY" if "timeout" in text.lower() else ErrorCode.INTERNAL_ERROR, text)
        return cls(err.code, err.message, err.details)


class Follower(Generic[M]):
    """Messages of one key expression, as a queue (``get``) or through a callback."""

    def __init__(self, session: zenoh.Session, key: str, model: type[M],
                 callback: Callable[[M], None] | None = None) -> None:
        self.model, self.callback = model, callback
        self.queue: queue.Queue[M] = queue.Queue()
        self._sub = session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        self._deliver(self.model.model_validate_json(sample.payload.to_bytes()))

    def _deliver(self, message: M) -> None:
        if self.callback is not None:
            self.callback(message)
        else:
            self.queue.put(message)

    def get(self, timeout: float = 10.0) -> M:
        """The next message; queue.Empty after ``timeout`` seconds."""
        return self.queue.get(timeout=timeout)

    def wait_for(self, predicate: Callable[[M], bool], timeout: float = 10.0) -> M:
        """The first message satisfying ``predicate`` (earlier ones are consumed); queue.Empty at the timeout."""
        deadline = time.monotonic() + timeout
        while True:
            message = self.queue.get(timeout=max(0.0, deadline - time.monotonic()))
            if predicate(message):
                return message

    def drain(self) -> list[M]:
        out = []
        while True:
            try:
                out.append(self.queue.get_nowait())
            except queue.Empty:
                return out

    def close(self) -> None:
        """Stop following (safe to call twice: the client closes its followers again)."""
        sub, self._sub = self._sub, None
        if sub is not None:
            sub.undeclare()


class Client:
    """A zenoh session talking to the daemon about one map (``with Client(...) as c:``).

    Client mode by default: it reaches the daemon directly or through a zenoh router alike (a peer behind a
    router is not forwarded to another peer without gossip).
    """

    def __init__(self, map_name: str = "demo", connect: Iterable[str] = (DEFAULT_ENDPOINT,), *,
                 config_file: str | Path | None = None, mode: str = "client", timeout: float = 30.0,
                 session: zenoh.Session | None = None) -> None:
        self.keys = MapKeys(map_name)
        self.timeout = timeout
        self._own = session is None
        if session is None:
            endpoints = list(connect)
            try:
                session = zenoh.open(make_config(mode=mode, connect=endpoints, config_file=config_file))
            except zenoh.ZError as exc:  # client mode: nothing to connect to
                raise ClientError("NO_REPLY", f"cannot reach a daemon or router at {', '.join(endpoints)}: "
                                  f"{str(exc).split(' at ')[0]}") from exc
        self.session = session
        self._publishers: dict[str, Any] = {}
        self._followers: list[Follower] = []
        self._tokens: dict[str, Any] = {}
        self._seq = itertools.count(int(time.time() * 1000))

    # --- lifecycle ----------------------------------------------------------------------------------------
    def close(self) -> None:
        for follower in self._followers:
            follower.close()
        for pub in self._publishers.values():
            pub.undeclare()
        for token in self._tokens.values():
            token.undeclare()
        self._followers, self._publishers, self._tokens = [], {}, {}
        if self._own:
            self.session.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- publications -------------------------------------------------------------------------------------
    def put_raw(self, key: str, payload: bytes, *, wait: bool = True) -> None:
        """Publish bytes on ``key``, after the daemon's subscriber matched (ClientError NO_REPLY otherwise)."""
        pattern = self._pattern(key)
        pub = self._publishers.get(pattern)
        if pub is None:
            # BLOCK, not zenoh's default DROP: a burst of inputs waits for the link instead of vanishing
            pub = self._publishers[pattern] = self.session.declare_publisher(
                pattern, encoding=JSON, congestion_control=zenoh.CongestionControl.BLOCK)
        if wait:
            deadline = time.monotonic() + self.timeout
            while not pub.matching_status:
                if time.monotonic() > deadline:
                    raise ClientError("NO_REPLY", f"no daemon subscribes to {key} (is it running and reachable?)")
                time.sleep(0.001)
        if pattern == key:
            pub.put(payload)
        else:
            self.session.put(key, payload, encoding=JSON, congestion_control=zenoh.CongestionControl.BLOCK)

    def _pattern(self, key: str) -> str:
        """The key a publisher is declared on: ``robots/*/<leaf>`` for every robot key.

        A declared publisher costs the daemon's zenoh session a few kB of routing state per key expression
        that stays until this session closes, even after an undeclare (measured: 3.7 kB per robot key); one
        publisher per kind of robot key keeps that independent of how many robots a client speaks for.
        """
        try:
            robot = self.keys.robot_of(key)
        except ValueError:
            return key
        head, _, leaf = key.rpartition("/")
        return f"{head.removesuffix(robot)}*/{leaf}"

    def send_obstacles(self, update: ObstacleUpdate | Sequence[Any], seq: int | None = None) -> ObstacleUpdate:
        """Send an update batch (or a list of ops, numbered with a fresh ``seq``)."""
        if not isinstance(update, ObstacleUpdate):
            update = ObstacleUpdate(seq=next(self._seq) if seq is None else seq, ops=list(update))
        self.put_raw(self.keys.obstacles, encode(update))
        return update

    def set_goal(self, robot_id: str, start: Sequence[float], goal: Sequence[float], *,
                 robot_radius: float | None = None, params: PlannerParams | None = None) -> Goal:
        message = Goal(robot_id=robot_id, start=tuple(start), goal=tuple(goal), robot_radius=robot_radius,
                       params=params or PlannerParams())
        self.put_raw(self.keys.goal(robot_id), encode(message))
        return message

    def cancel_goal(self, robot_id: str) -> None:
        """Forget the robot's goal: the daemon stops planning for it and frees its slot (a last path update,
        reason ``cancel``, follows)."""
        self.put_raw(self.keys.cancel(robot_id), encode(CancelGoal(robot_id=robot_id)))

    def send_pose(self, robot_id: str, pose: Sequence[float]) -> None:
        self.put_raw(self.keys.pose(robot_id), encode(PoseUpdate(robot_id=robot_id, pose=tuple(pose),
                                                                 stamp=time.time())))

    # --- queries ------------------------------------------------------------------------------------------
    def query_raw(self, key: str, payload: bytes | None = None, timeout: float | None = None) -> bytes:
        """One query; the first good reply's bytes, ClientError for a refusal or no reply.

        No consolidation: with zenoh's default a query returns only once every queryable has answered, so
        with two daemons on a map (failover) a hung one would hold every query until its timeout. Here the
        first good reply returns at once; a daemon's refusal (an ErrorMessage) is raised at once too (every
        daemon would refuse it alike); zenoh's own error replies (a timeout) only when nothing better came.
        """
        replies = self.session.get(key, payload=payload, timeout=timeout or self.timeout,
                                   consolidation=zenoh.ConsolidationMode.NONE,
                                   encoding=JSON if payload is not None else None)
        other: bytes | None = None
        for reply in replies:
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
            err = reply.err.payload.to_bytes()
            try:
                refusal = ErrorMessage.model_validate_json(err)
            except ValidationError:  # not the daemon's: zenoh's timeout of a queryable that never answered
                other = other or err
                continue
            raise ClientError(refusal.code, refusal.message, refusal.details)
        if other is not None:
            raise ClientError.from_payload(other)
        raise ClientError("NO_REPLY", f"no daemon answers on {key} (is it running, reachable, serving this map?)")

    def plan_request(self, request: PlanRequest, timeout: float | None = None) -> PlanReply:
        return PlanReply.model_validate_json(self.query_raw(self.keys.plan, encode(request), timeout))

    def plan(self, start: Sequence[float], goal: Sequence[float], *, robot_radius: float | None = None,
             params: PlannerParams | None = None, request_id: str | None = None,
             timeout: float | None = None) -> PlanReply:
        """A one-off plan on the map's current world (registers no robot)."""
        request = PlanRequest(request_id=request_id, start=tuple(start), goal=tuple(goal),
                              robot_radius=robot_radius, params=params or PlannerParams())
        return self.plan_request(request, timeout)

    def status(self, timeout: float | None = None) -> StatusReply:
        return StatusReply.model_validate_json(self.query_raw(self.keys.status, None, timeout))

    # --- liveliness ---------------------------------------------------------------------------------------
    def declare_robot(self, robot_id: str) -> None:
        """Hold a liveliness token for ``robot_id`` while this client is open: when the session closes or dies,
        the daemon drops the robot after its grace period (``serve --liveliness-grace``)."""
        if robot_id not in self._tokens:
            self._tokens[robot_id] = self.session.liveliness().declare_token(robot_token_key(self.keys.map, robot_id))

    def release_robot(self, robot_id: str) -> None:
        """Give the robot's token up now (the daemon drops it after the grace period)."""
        token = self._tokens.pop(robot_id, None)
        if token is not None:
            token.undeclare()

    def live(self, timeout: float = 2.0) -> dict[str, Any]:
        """Daemons serving the map and robots holding a token, as the zenoh network knows them now."""
        return live_set(self.session, self.keys.map, timeout)

    def current_paths(self, robot_id: str = "*", timeout: float | None = None) -> list[PathUpdate]:
        """The current path of the robot (or of every robot), asked of the daemon: a late follower need not wait
        for the next change. With two daemons on the map (failover), each robot's newest."""
        replies = self.session.get(self.keys.path(robot_id), timeout=timeout or self.timeout,
                                   consolidation=zenoh.ConsolidationMode.NONE)
        newest: dict[str, PathUpdate] = {}
        for reply in replies:
            if reply.ok is not None:
                update = PathUpdate.model_validate_json(reply.ok.payload.to_bytes())
                known = newest.get(update.robot_id)
                if known is None or (update.revision, update.seq) > (known.revision, known.seq):
                    newest[update.robot_id] = update
        return [newest[k] for k in sorted(newest)]

    def current_path(self, robot_id: str, timeout: float | None = None) -> PathUpdate | None:
        """The robot's current path (None: the robot has no goal on the map)."""
        found = self.current_paths(robot_id, timeout)
        return found[0] if found else None

    # --- following ----------------------------------------------------------------------------------------
    def follow_paths(self, robot_id: str = "*", callback: Callable[[PathUpdate], None] | None = None,
                     sync: bool = True, current: bool = False) -> Follower[PathUpdate]:
        """Path updates of one robot (or all); ``sync`` makes sure the daemon knows the subscription; ``current``
        first delivers the paths the robots have now (asked after subscribing: nothing falls in between; a
        change that crosses the question may come twice, ``seq`` tells)."""
        follower = self._follow(self.keys.path(robot_id), PathUpdate, callback, sync)
        if current:
            for update in self.current_paths(robot_id):
                follower._deliver(update)
        return follower

    def follow_errors(self, callback: Callable[[ErrorMessage], None] | None = None,
                      sync: bool = True) -> Follower[ErrorMessage]:
        return self._follow(self.keys.errors, ErrorMessage, callback, sync)

    def _follow(self, key: str, model: type[M], callback: Callable[[M], None] | None, sync: bool) -> Follower[M]:
        follower = Follower(self.session, key, model, callback)
        self._followers.append(follower)
        if sync:
            self.status()  # declarations travel before this query on the same link: when it returns, we are known
        return follower
