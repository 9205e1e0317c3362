"""ROS 2 through zenoh-bridge-ros2dds: CDR bytes laid out by hand from the CDR rules (the oracle, independent
of rosbags) go through a real zenoh session on loopback to ``serve --ros2`` as the bridge would put them, and
the nav_msgs/Path that comes back is read by hand too: it starts at the robot's pose, ends at its goal, is
collision free by the exact segment-to-circle check, and is in the goal's frame."""

from __future__ import annotations

import math
import queue
import struct
from pathlib import Path

import numpy as np
import pytest
import zenoh

from schemas import ErrorMessage, PlanStatus
from service.recording.recorder import read_recording
from service.replay import replay_file
from service.server.ros2 import bridge_namespace, decode_path, decode_pose_stamped, path_cdr, pose_stamped_cdr
from service.wire.zconfig import make_config
from tests.exact import assert_valid_path
from tests.service_support import TWO_WAYS, DaemonProcess


# --- CDR by hand (little endian, encapsulation header 00 01 00 00, alignment counted after it) ---------------
class _Out:
    def __init__(self) -> None:
        self.body = bytearray()

    def align(self, n: int) -> None:
        self.body += b"\0" * (-len(self.body) % n)

    def put(self, fmt: str, *values: object) -> None:
        self.align(struct.calcsize(fmt[-1]))
        self.body += struct.pack("<" + fmt, *values)

    def string(self, text: str) -> None:
        data = text.encode() + b"\0"
        self.put("I", len(data))
        self.body += data

    def header(self, sec: int, nanosec: int, frame: str) -> None:
        self.put("iI", sec, nanosec)
        self.string(frame)

    def pose(self, x: float, y: float, yaw: float) -> None:
        self.put("ddd", x, y, 0.0)
        self.put("dddd", 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))

    def bytes(self) -> bytes:
        return b"\x00\x01\x00\x00" + bytes(self.body)


class _In:
    def __init__(self, data: bytes) -> None:
        assert data[:4] == b"\x00\x01\x00\x00", "not little-endian plain CDR"
        self.body, self.at = data[4:], 0

    def get(self, fmt: str) -> tuple:
        size = struct.calcsize(fmt[-1])
        self.at += -self.at % size
        values = struct.unpack_from("<" + fmt, self.body, self.at)
        self.at += struct.calcsize("<" + fmt)
        return values

    def string(self) -> str:
        (n,) = self.get("I")
        text = self.body[self.at:self.at + n - 1].decode()
        self.at += n
        return text

    def header(self) -> tuple[int, int, str]:
        sec, nsec = self.get("iI")
        return sec, nsec, self.string()

    def pose(self) -> tuple[float, float, float]:
        x, y, _ = self.get("ddd")
        _, _, qz, qw = self.get("dddd")
        return x, y, 2 * math.atan2(qz, qw)


def pose_by_hand(x: float, y: float, frame: str = "map", sec: int = 7, nanosec: int = 5) -> bytes:
    out = _Out()
    out.header(sec, nanosec, frame)
    out.pose(x, y, 0.0)
    return out.bytes()


def path_by_hand(data: bytes) -> tuple[str, list[tuple[float, float, float]]]:
    cdr = _In(data)
    _, _, frame = cdr.header()
    (n,) = cdr.get("I")
    poses = []
    for _ in range(n):
        cdr.header()
        poses.append(cdr.pose())
    assert cdr.at == len(cdr.body), "trailing bytes"
    return frame, poses


def test_cdr_agrees_with_the_layout_by_hand() -> None:
    for frame in ("map", "odom_frame", ""):
        ours = pose_by_hand(1.25, -3.5, frame)
        x, y, got_frame, stamp = decode_pose_stamped(ours)
        assert (x, y, got_frame) == (1.25, -3.5, frame) and stamp == pytest.approx(7 + 5e-9, rel=1e-15)
        assert pose_stamped_cdr(1.25, -3.5, frame_id=frame, stamp_s=7 + 5e-9) == ours
    points = [(0.0, 0.0), (1.0, 0.0), (1.0, 2.0), (1.0, 2.0)]
    frame, poses = path_by_hand(path_cdr(points, "odom", stamp_s=3.0))
    assert frame == "odom" and [(x, y) for x, y, _ in poses] == points
    assert [round(yaw, 12) for *_, yaw in poses[:3]] == [0.0, round(math.pi / 2, 12), 0.0]  # heading to the next
    assert decode_path(path_cdr([], "map")) == ([], [], "map")
    with pytest.raises(ValueError, match="PoseStamped"):
        decode_pose_stamped(b"\x00\x01\x00\x00\x01")
    assert bridge_namespace("demo", "r1") == "/demo/r1" and bridge_namespace("demo", "r1", "/fleet/") == \
        "/fleet/demo/r1"


class Bridge:
    """What zenoh-bridge-ros2dds does on the robot, as seen from zenoh: CDR puts on the robot's keys, and a
    subscriber on its plan key."""

    def __init__(self, endpoint: str, base: str) -> None:
        self.session = zenoh.open(make_config(mode="client", connect=[endpoint]))
        self.base = base
        self.plans: queue.Queue[bytes] = queue.Queue()
        self.errors: queue.Queue[ErrorMessage] = queue.Queue()
        self._subs = [self.session.declare_subscriber(f"{base}/*/plan", lambda s: self.plans.put(s.payload.to_bytes())),
                      self.session.declare_subscriber("splinenav/t/errors", lambda s: self.errors.put(
                          ErrorMessage.model_validate_json(s.payload.to_bytes())))]
        list(self.session.get("splinenav/t/status", timeout=10))  # our subscriptions are known to the daemon now

    def plan(self, timeout: float = 30.0) -> tuple[str, list[tuple[float, float, float]]]:
        """The next nav_msgs/Path the daemon publishes, read by hand."""
        try:
            return path_by_hand(self.plans.get(timeout=timeout))
        except queue.Empty:
            seen = [self.errors.get_nowait() for _ in range(self.errors.qsize())]
            raise AssertionError(f"no plan within {timeout} s; refusals seen: {seen}") from None

    def put(self, robot: str, leaf: str, data: bytes) -> None:
        pub = self.session.declare_publisher(f"{self.base}/{robot}/{leaf}")
        while not pub.matching_status.matching:
            pass
        pub.put(data)
        pub.undeclare()

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self.session.close()


@pytest.fixture()
def served(tmp_path: Path):  # noqa: ANN201
    daemon = DaemonProcess(tmp_path, extra=("--ros2",)).start()
    bridge = Bridge(daemon.endpoint, "t")
    try:
        yield daemon, bridge
    finally:
        bridge.close()
        daemon.terminate()


def test_a_ros2_robot_gets_its_path_as_nav_msgs_path(served: tuple[DaemonProcess, Bridge]) -> None:
    daemon, bridge = served
    start, goal = TWO_WAYS["start"], TWO_WAYS["goal"]
    bridge.put("r1", "pose", pose_by_hand(*start))
    bridge.put("r1", "goal_pose", pose_by_hand(*goal, frame="odom"))
    frame, poses = bridge.plan()
    assert frame == "odom"
    path = [(x, y) for x, y, _ in poses]
    assert_valid_path(path, TWO_WAYS["circles"], TWO_WAYS["bounds"], TWO_WAYS["robot_radius"], start, goal)
    for (x0, y0, yaw), (x1, y1, _) in zip(poses, poses[1:], strict=False):
        if (x1, y1) != (x0, y0):
            assert math.isclose(math.atan2(y1 - y0, x1 - x0), yaw, abs_tol=1e-9)
    with daemon.client() as c:  # the JSON side sees the same robot, on its newest path
        status = {r.robot_id: r for r in c.status().robots}["r1"]
        assert status.status is PlanStatus.OK
        while status.path_points != len(path):  # the refinement of the first path came meanwhile (else: no plan, fails)
            _, poses = bridge.plan()
            path = [(x, y) for x, y, _ in poses]
            assert_valid_path(path, TWO_WAYS["circles"], TWO_WAYS["bounds"], TWO_WAYS["robot_radius"], start, goal)


def test_bad_ros2_input_is_refused_and_the_daemon_goes_on(served: tuple[DaemonProcess, Bridge]) -> None:
    daemon, bridge = served
    bridge.put("r9", "pose", b"\x00\x01\x00\x00garbage")
    refusal = bridge.errors.get(timeout=20)
    assert refusal.code == "INVALID_MESSAGE" and refusal.key == "t/r9/pose"
    bridge.put("r9", "pose", pose_by_hand(float("nan"), 1.0))
    assert bridge.errors.get(timeout=20).code == "INVALID_MESSAGE"
    bridge.put("r9", "goal_pose", pose_by_hand(19.0, 5.5))  # before any good pose: it waits for one
    bridge.put("r9", "pose", pose_by_hand(1.0, 5.0))
    frame, poses = bridge.plan()
    assert frame == "map" and poses[0][:2] == (1.0, 5.0) and poses[-1][:2] == (19.0, 5.5)
    assert bridge.errors.empty()


def test_ros2_inputs_are_recorded_as_json_inputs_and_replay(tmp_path: Path) -> None:
    daemon = DaemonProcess(tmp_path, extra=("--ros2-prefix", "fleet")).start()
    bridge = Bridge(daemon.endpoint, "fleet/t")
    try:
        bridge.put("r1", "pose", pose_by_hand(1.0, 5.0))
        bridge.put("r1", "goal_pose", pose_by_hand(19.0, 5.5))
        _, first = bridge.plan()
        half_way = first[len(first) // 2][:2]
        bridge.put("r1", "pose", pose_by_hand(*half_way))  # the driven part is dropped
        second = first
        while second[0][:2] != half_way:  # a refinement of the first path may come before
            _, second = bridge.plan()
        def length(poses: list) -> float:  # the first path may be a polyline and later ones splines (issue 12a)
            p = np.asarray([q[:2] for q in poses], float)
            return float(np.hypot(*np.diff(p, axis=0).T).sum())

        assert second[-1][:2] == (19.0, 5.5) and length(second) < length(first)
    finally:
        bridge.close()
        assert daemon.terminate() == 0
    recording = read_recording(daemon.recording)
    topics = {(m.topic, m.schema) for m in recording.messages}
    assert ("splinenav/t/inputs/goal", "Goal") in topics and ("splinenav/t/inputs/pose", "PoseUpdate") in topics
    applied = {(m.data["kind"], m.data["robot_id"]) for m in recording.messages if m.schema == "AppliedInput"}
    assert {("goal", "r1"), ("pose", "r1")} <= applied
    report = replay_file(daemon.recording)
    assert report.equal and report.inputs >= 2, report.summary()
