"""Access control: the daemon started with the README's example config (docs/acl/daemon.json5, unchanged).

zenoh usrpwd authentication (docs/acl/credentials.txt) identifies the user; the access-control policy lets
user ``robot`` plan, query status and set goals but not change the world, and user ``sensor`` change it too.
A session without valid credentials is not admitted at all.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from schemas import AddCircle, PlannerParams, PlanStatus, StatusReply
from service.cli.main import main
from service.client import Client, ClientError
from tests.service_support import REPO, TWO_WAYS, DaemonProcess

ACL = REPO / "docs" / "acl"
FAST = PlannerParams(homotopies=1, max_knots=1, max_nm_iterations=10)
START, GOAL = TWO_WAYS["start"], TWO_WAYS["goal"]
SETTLE = 0.5  # seconds


@dataclass
class Served:
    """Where the fleet connects (the daemon itself, or the router in front of it) and the map it serves."""

    map: str
    endpoint: str


@pytest.fixture(scope="module", params=["direct", "router"])
def daemon(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    """direct: the daemon enforces docs/acl/daemon.json5; router: a router enforces docs/acl/router.json5 and
    the daemon behind it logs in as user ``daemon`` (docs/acl/daemon-behind-router.json5). Both unchanged."""
    tmp = tmp_path_factory.mktemp(f"acl-{request.param}")
    procs: list[DaemonProcess] = []
    try:
        if request.param == "direct":
            d = DaemonProcess(tmp, map_name="acl", record=False,
                              extra=("--zenoh-config", str(ACL / "daemon.json5"))).start()  # --listen: a free port
            procs.append(d)
            yield Served(d.map, d.endpoint)
        else:
            router = DaemonProcess(tmp, map_name="hub", record=False,
                                   extra=("--mode", "router", "--zenoh-config", str(ACL / "router.json5"))).start()
            procs.append(router)
            behind = DaemonProcess(tmp, map_name="acl", record=False,
                                   extra=("--mode", "client", "--connect", router.endpoint,
                                          "--zenoh-config", str(ACL / "daemon-behind-router.json5"))).start()
            procs.append(behind)
            yield Served(behind.map, router.endpoint)
    finally:
        for d in reversed(procs):
            if d.proc is not None and d.proc.poll() is None:
                assert d.terminate() == 0


def as_user(d: Served, user: str, **kw: object) -> Client:
    return Client(d.map, [d.endpoint], config_file=ACL / f"client-{user}.json5", timeout=10, **kw)  # type: ignore[arg-type]


def wait_status(c: Client, revision: int, timeout: float = 10.0) -> StatusReply:
    """The map's status once its revision is ``revision`` (or the last one seen, at the timeout).

    Polled: zenoh does not order a put and a later query of the same session (seen here: a plan query right
    after an update can be answered before the update is applied), so no single round trip proves it arrived.
    """
    deadline = time.monotonic() + timeout
    while True:
        status = c.status()
        if status.revision == revision or time.monotonic() > deadline:
            return status
        time.sleep(0.02)


def test_robot_cannot_change_the_world_sensor_can(daemon: Served) -> None:
    with as_user(daemon, "robot") as robot, as_user(daemon, "sensor") as sensor:
        before = robot.status()
        assert before.map == "acl"
        n = before.circles  # the module's daemon: other tests (any order) may have added circles
        # the robot's publisher matches the daemon's subscriber (put_raw waits for that), so the puts go out;
        # the daemon's access control drops them at ingress
        for seq in (101, 102, 103):
            robot.send_obstacles([AddCircle(op="add", id=f"robot-rock-{seq}", circle=(3.0, 8.5, 0.4))], seq=seq)
        sensor.send_obstacles([AddCircle(op="add", id="sensor-rock", circle=(3.0, 1.5, 0.4))], seq=104)
        applied = wait_status(robot, before.revision + 1)
        assert (applied.revision, applied.circles) == (before.revision + 1, n + 1)
        time.sleep(SETTLE)  # anything still on its way on loopback arrives well within this
        after = sensor.status()
        assert (after.revision, after.circles) == (before.revision + 1, n + 1)  # the sensor's rock only
        assert after.timings.errors == before.timings.errors  # denied at zenoh level: no refusal to count

        # the world holds the sensor's rock and none of the robot's: removing one of those is refused
        errors = sensor.follow_errors()
        sensor.send_obstacles([{"op": "remove", "id": "robot-rock-101"}], seq=105)
        err = errors.get(timeout=10)
        assert err.code == "UNKNOWN_ID" and err.seq == 105
        sensor.send_obstacles([{"op": "remove", "id": "sensor-rock"}], seq=106)
        final = wait_status(sensor, before.revision + 2)
        assert (final.revision, final.circles) == (before.revision + 2, n)


def test_robot_keeps_its_allowed_uses(daemon: Served) -> None:
    """The policy does not get in the way of a robot: goals, published paths, plan and status queries."""
    with as_user(daemon, "robot") as robot:
        paths = robot.follow_paths("r-acl")
        robot.set_goal("r-acl", START, GOAL, params=FAST)
        update = paths.get(timeout=20)
        assert update.robot_id == "r-acl" and update.status is PlanStatus.OK and update.reason == "goal"
        assert any(r.robot_id == "r-acl" for r in robot.status().robots)


@pytest.mark.parametrize("config", [None, "wrong-password"])
def test_a_session_without_valid_credentials_is_not_admitted(daemon: Served, tmp_path: Path,
                                                             config: str | None) -> None:
    path = None
    if config is not None:
        path = tmp_path / "intruder.json5"
        path.write_text(json.dumps({"mode": "client",
                                    "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
                                    "transport": {"auth": {"usrpwd": {"user": "sensor", "password": "guess"}}}}))
    with pytest.raises(ClientError) as info:  # (how fast it is refused is a timing, not asserted)
        Client(daemon.map, [daemon.endpoint], config_file=path, timeout=5).close()
    assert info.value.code == "NO_REPLY" and "cannot reach" in info.value.message


def test_cli_with_the_example_client_configs(daemon: Served, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    """The README's commands: status as robot, send-obstacles as sensor."""
    common = ["--map", daemon.map, "--connect", daemon.endpoint]
    assert main(["status", *common, "--json", "--zenoh-config", str(ACL / "client-robot.json5")]) == 0
    revision = json.loads(capsys.readouterr().out)["revision"]
    ops = tmp_path / "ops.json"
    ops.write_text(json.dumps([{"op": "add", "id": "cli-rock", "circle": [17.0, 1.5, 0.3]}]))
    assert main(["send-obstacles", *common, "--zenoh-config", str(ACL / "client-sensor.json5"), str(ops)]) == 0
    capsys.readouterr()
    with as_user(daemon, "robot") as robot:
        assert wait_status(robot, revision + 1).revision == revision + 1
