"""A client speaking for many robots: every publication arrives, in order, through one declared publisher per
kind of robot key (a declared publisher per key cost the daemon's session 3.7 kB of routing state per robot id
for as long as the client lived: docs/reliability.md, "Memory per robot key")."""

from __future__ import annotations

import json
import threading
import time

import zenoh

from service.client import Client
from service.wire.zconfig import free_port, make_config


def test_two_hundred_robot_keys_arrive_in_order_through_one_publisher_per_kind() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    got: list[tuple[str, list[float]]] = []
    done = threading.Event()
    n = 200

    def on_pose(sample: zenoh.Sample) -> None:
        got.append((str(sample.key_expr), json.loads(sample.payload.to_bytes())["pose"]))
        if len(got) == 2 * n:
            done.set()

    with zenoh.open(make_config(listen=[endpoint])) as daemon_side:
        daemon_side.declare_subscriber("splinenav/m/robots/*/pose", on_pose)
        daemon_side.declare_subscriber("splinenav/m/robots/*/cancel", lambda s: None)
        with Client("m", [endpoint], timeout=20) as c:
            for k in range(n):
                c.put_raw(c.keys.pose(f"r{k}"), json.dumps({"pose": [float(k), 0.0]}).encode())
                c.put_raw(c.keys.cancel(f"r{k}"), b"{}")
            for k in range(n):
                c.put_raw(c.keys.pose(f"r{k}"), json.dumps({"pose": [float(k), 1.0]}).encode())
            assert done.wait(20), f"{len(got)} of {2 * n} arrived"
            assert sorted(c._publishers) == ["splinenav/m/robots/*/cancel", "splinenav/m/robots/*/pose"]
            c.put_raw(c.keys.obstacles, b"{}", wait=False)  # a map key: a publisher of its own
            assert c.keys.obstacles in c._publishers
        time.sleep(0.05)
    assert [key for key, _ in got] == [f"splinenav/m/robots/r{k}/pose" for k in range(n)] * 2
    assert [pose for _, pose in got] == [[float(k), y] for y in (0.0, 1.0) for k in range(n)]
