"""ROS 2 robots through zenoh-bridge-ros2dds: PoseStamped goals and poses in, nav_msgs/Path out, as CDR.

zenoh-bridge-ros2dds routes a ROS topic ``/a/b`` to the zenoh key ``a/b`` (the leading slash dropped), its
namespace option (``-n /ns``) prefixing every name, and carries the CDR bytes of the message unchanged. A
robot whose bridge runs with ``-n /[<prefix>/]<map>/<robot>`` therefore talks to ``serve --ros2`` on:

- ``[<prefix>/]<map>/<robot>/goal_pose`` (geometry_msgs/msg/PoseStamped, RViz's "2D Goal Pose"): a goal,
  planned from the robot's last pose (a goal that comes before any pose waits for the first one: the bridge
  forwards each topic on its own, so their order is not kept);
- ``[<prefix>/]<map>/<robot>/pose`` (geometry_msgs/msg/PoseStamped): where the robot is now;
- ``[<prefix>/]<map>/<robot>/plan`` (nav_msgs/msg/Path, published by the daemon): the path, each pose heading
  along it, in the frame of the robot's goal.

Decoded messages become the service's own ``Goal`` and ``PoseUpdate`` and enter the map exactly as JSON ones
do (recorded on the robot's JSON key, replayed alike). ``rosbags`` does the CDR; no ROS install is needed.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import zenoh
from pydantic import ValidationError

from schemas import ErrorCode, Goal, PathUpdate, PoseUpdate
from schemas.common import describe_validation
from service.wire.codec import WireError
from service.wire.keys import check_segment

log = logging.getLogger("splinenav.ros2")

POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
PATH = "nav_msgs/msg/Path"
LEAVES = {"goal": "goal_pose", "pose": "pose", "path": "plan"}
MAX_WAITING = 1024
"""Goals kept for robots that have sent no pose yet (the oldest goes beyond)."""
_typestore: Any = None


def typestore() -> Any:
    """The ROS 2 message definitions (Humble's: PoseStamped and Path are the same in every distribution since)."""
    global _typestore
    if _typestore is None:
        from rosbags.typesys import Stores, get_typestore

        _typestore = get_typestore(Stores.ROS2_HUMBLE)
    return _typestore


def base_key(map_name: str, prefix: str = "") -> str:
    return f"{prefix.strip('/')}/{map_name}" if prefix.strip("/") else map_name


def bridge_namespace(map_name: str, robot_id: str, prefix: str = "") -> str:
    """The ``-n`` of a robot's zenoh-bridge-ros2dds."""
    return f"/{base_key(map_name, prefix)}/{robot_id}"


# --- CDR <-> plain values (pure) ------------------------------------------------------------------------------
def pose_stamped_cdr(x: float, y: float, *, yaw: float = 0.0, frame_id: str = "map", stamp_s: float = 0.0) -> bytes:
    """A PoseStamped as the bridge delivers it (CDR with its encapsulation header)."""
    ts = typestore()
    t = ts.types
    msg = t[POSE_STAMPED](header=_header(frame_id, stamp_s), pose=_pose(x, y, yaw))
    return bytes(ts.serialize_cdr(msg, POSE_STAMPED))


def decode_pose_stamped(data: bytes) -> tuple[float, float, str, float]:
    """x, y, frame id and stamp (seconds) of a CDR PoseStamped; ValueError for bytes that are not one."""
    try:
        msg = typestore().deserialize_cdr(data, POSE_STAMPED)
    except Exception as exc:  # rosbags raises assorted errors on a short or foreign buffer
        raise ValueError(f"not a CDR {POSE_STAMPED}: {type(exc).__name__}: {exc}") from exc
    p = msg.pose.position
    return float(p.x), float(p.y), str(msg.header.frame_id), msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def path_cdr(points: Any, frame_id: str = "map", stamp_s: float | None = None) -> bytes:
    """A nav_msgs/Path of ``points``: every pose stamped alike and heading to the next point."""
    ts = typestore()
    t = ts.types
    stamp_s = time.time() if stamp_s is None else stamp_s
    pts = np.asarray(points if points is not None else [], float).reshape(-1, 2)
    yaws = np.arctan2(*np.diff(pts, axis=0)[:, ::-1].T).tolist() if len(pts) > 1 else []
    if len(pts):
        yaws.append(yaws[-1] if yaws else 0.0)
    poses = [t[POSE_STAMPED](header=_header(frame_id, stamp_s), pose=_pose(x, y, yaw))
             for (x, y), yaw in zip(pts.tolist(), yaws, strict=True)]
    return bytes(ts.serialize_cdr(t[PATH](header=_header(frame_id, stamp_s), poses=poses), PATH))


def decode_path(data: bytes) -> tuple[list[tuple[float, float]], list[float], str]:
    """Points, headings and frame id of a CDR nav_msgs/Path."""
    msg = typestore().deserialize_cdr(data, PATH)
    points = [(float(p.pose.position.x), float(p.pose.position.y)) for p in msg.poses]
    yaws = [2 * math.atan2(p.pose.orientation.z, p.pose.orientation.w) for p in msg.poses]
    return points, yaws, str(msg.header.frame_id)


def _header(frame_id: str, stamp_s: float) -> Any:
    t = typestore().types
    sec = math.floor(stamp_s)
    return t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](
        sec=int(sec), nanosec=min(int(round((stamp_s - sec) * 1e9)), 999_999_999)), frame_id=frame_id)


def _pose(x: float, y: float, yaw: float) -> Any:
    t = typestore().types
    return t["geometry_msgs/msg/Pose"](
        position=t["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
        orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)))


# --- the daemon side ------------------------------------------------------------------------------------------
Accept = Callable[[str, str, Any], None]
"""``accept(kind, robot_id, message)``: the map takes a decoded Goal or PoseUpdate as if it came as JSON."""
Refuse = Callable[[WireError, str], None]
"""``refuse(error, key)``: the map's refusal path (errors topic, recording)."""


class MapRos2:
    """One map's ROS 2 keys on the daemon's session."""

    def __init__(self, session: zenoh.Session, map_name: str, accept: Accept, refuse: Refuse, *,
                 known: Callable[[str], bool] = lambda robot: True, prefix: str = "",
                 max_payload_bytes: int = 1_000_000) -> None:
        self.session, self.map, self._accept, self._refuse, self._known = session, map_name, accept, refuse, known
        self.base = base_key(map_name, prefix)
        self._max = max_payload_bytes
        self._lock = threading.Lock()
        self._poses: dict[str, tuple[float, float]] = {}  # the last ROS pose of each robot
        self._frames: dict[str, str] = {}  # the frame of each robot's last goal
        self._waiting: dict[str, Goal] = {}  # goals that came before the robot's first pose
        self._declared = [
            session.declare_subscriber(f"{self.base}/*/{LEAVES['goal']}", lambda s: self._on_sample("goal", s)),
            session.declare_subscriber(f"{self.base}/*/{LEAVES['pose']}", lambda s: self._on_sample("pose", s)),
        ]

    def key(self, robot_id: str, leaf: str) -> str:
        return f"{self.base}/{robot_id}/{LEAVES[leaf]}"

    def _robot_of(self, key: str) -> str:
        rest = key[len(self.base) + 1:] if key.startswith(self.base + "/") else ""
        robot, _, _leaf = rest.partition("/")
        return check_segment(robot, "robot id")

    def _on_sample(self, kind: str, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        try:
            robot = self._robot_of(key)
            payload = sample.payload.to_bytes()
            if len(payload) > self._max:
                raise WireError(ErrorCode.PAYLOAD_TOO_LARGE,
                                f"payload of {len(payload)} bytes exceeds the limit of {self._max} bytes")
            try:
                x, y, frame, stamp = decode_pose_stamped(payload)
            except ValueError as exc:
                raise WireError(ErrorCode.INVALID_MESSAGE, str(exc)) from exc
            inputs: list[tuple[str, Any]] = []
            with self._lock:
                if kind == "pose":
                    pose = PoseUpdate(robot_id=robot, pose=(x, y), stamp=stamp)  # checks the numbers
                    self._poses[robot] = (x, y)
                    waiting = self._waiting.pop(robot, None)
                    if waiting is not None:  # the goal that came first: planned from this pose
                        inputs.append(("goal", waiting.model_copy(update={"start": (x, y)})))
                    elif self._known(robot):
                        inputs.append(("pose", pose))
                    # else: a ROS robot streams its pose before it has a goal; kept for its first goal
                else:
                    goal = Goal(robot_id=robot, start=self._poses.get(robot, (x, y)), goal=(x, y))
                    self._frames[robot] = frame or "map"
                    if robot in self._poses:
                        inputs.append(("goal", goal))
                    else:  # the bridge forwards each topic on its own: the pose may be a moment behind
                        log.info("map %s: goal of ROS 2 robot %s waits for its first pose on %s", self.map, robot,
                                 self.key(robot, "pose"))
                        self._waiting[robot] = goal
                        while len(self._waiting) > MAX_WAITING:
                            self._waiting.pop(next(iter(self._waiting)))
        except ValueError as exc:  # a bad robot segment, or a pydantic ValidationError (non-finite numbers)
            details = describe_validation(exc).splitlines() if isinstance(exc, ValidationError) else []
            self._refuse(WireError(ErrorCode.INVALID_MESSAGE, str(exc).splitlines()[0], details), key)
            return
        except WireError as exc:
            self._refuse(exc, key)
            return
        for input_kind, message in inputs:
            self._accept(input_kind, robot, message)

    def path(self, update: PathUpdate) -> None:
        """Publish a robot's path as nav_msgs/Path (an empty one when it has no valid path)."""
        with self._lock:
            frame = self._frames.get(update.robot_id, "map")
        try:
            self.session.put(self.key(update.robot_id, "path"), path_cdr(update.path, frame))
        except zenoh.ZError as exc:  # the session is closing
            log.debug("ROS 2 path of %s not sent: %s", update.robot_id, exc)

    def close(self) -> None:
        for entity in self._declared:
            with contextlib.suppress(Exception):
                entity.undeclare()
        self._declared = []
