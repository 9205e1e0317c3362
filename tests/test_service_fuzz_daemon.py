"""A few hundred bad messages at a daemon in its own process: each is refused with its code, nothing changes.

The in-process fuzz (test_service_fuzz) covers thousands of variants; this one shows the same holds over
zenoh: the callbacks, the worker and the errors topic, and that the daemon still answers afterwards.
"""

from __future__ import annotations

import json
import time
from collections import Counter
from pathlib import Path

import pytest

from schemas import ErrorCode, PlannerParams, PlanStatus
from service.client import ClientError
from service.recording.recorder import read_recording
from tests.adversarial import FREE_A, FREE_B, dump, valid_body
from tests.service_support import TWO_WAYS, DaemonProcess

E = ErrorCode
FAST = PlannerParams(max_knots=2, max_nm_iterations=40)


def bad_publications(keys, n: int) -> list[tuple[str, bytes, ErrorCode]]:  # noqa: ANN001 - service.wire.keys.MapKeys
    """Round ``n`` of refused publications on the obstacles, goal and pose keys, with the code each must get.

    Robot ids differ per round: the worker coalesces a robot's pending goals and poses (a newer one supersedes
    the older, which then gets no reply at all), and this test counts every refusal.
    """
    add = valid_body("obstacles")
    circle = add["ops"][0]["circle"]
    g = valid_body("goal")

    def goal(k: int) -> str:
        return keys.goal(f"fz{n}-{k}")

    many = {"seq": 3, "ops": [{"op": "remove", "id": "0"}] * 1001}
    return [
        (keys.obstacles, b'{"seq": 1, "ops": [', E.MALFORMED_JSON),
        (keys.obstacles, dump(add).replace(str(circle[1]).encode(), b"NaN"), E.INVALID_MESSAGE),
        (keys.obstacles, dump({**add, "ops": [{**add["ops"][0], "circle": [3.0, 8.5, 0.0]}]}), E.INVALID_MESSAGE),
        (keys.obstacles, dump({**add, "ops": [{**add["ops"][0], "circle": [1e300, 8.5, 1.0]}]}), E.INVALID_MESSAGE),
        (keys.obstacles, dump({"seq": 2, "ops": [{"op": "add", "id": "0", "circle": [3, 3, 0.2]}]}), E.DUPLICATE_ID),
        (keys.obstacles, dump({"seq": 2, "ops": [{"op": "remove", "id": "ghost"}]}), E.UNKNOWN_ID),
        (keys.obstacles, dump(many), E.LIMIT_EXCEEDED),
        (keys.obstacles, b'{"seq": 1, "ops": ' + b"[" * 50_000 + b"]" * 50_000 + b"}", E.MALFORMED_JSON),
        (keys.obstacles, dump({**add, "schema_version": 2}), E.UNSUPPORTED_VERSION),
        (keys.obstacles, dump({"seq": "first", "ops": {"add": 1}}), E.INVALID_MESSAGE),
        (goal(1), dump({**g, "start": "left"}), E.INVALID_MESSAGE),
        (goal(2), dump(g).replace(b"19.0", b"Infinity"), E.INVALID_MESSAGE),
        (goal(3), dump({**g, "robot_radius": -1.0}), E.INVALID_MESSAGE),
        (goal(4), dump({**g, "robot_radius": 1e300}), E.INVALID_MESSAGE),
        (goal(5), dump({**g, "start": [1e300, 5.0]}), E.INVALID_MESSAGE),
        (goal(6), dump({**g, "robot_id": "someone-else"}), E.ROBOT_ID_MISMATCH),
        (goal(7), dump({**g, "params": {"homotopies": 0}}), E.INVALID_MESSAGE),
        (keys.pose(f"ghost{n}"), dump({"pose": list(FREE_A)}), E.UNKNOWN_ROBOT),
        (keys.pose(f"ghost{n}"), b"[1, 2]", E.INVALID_MESSAGE),
        (keys.pose(f"ghost{n}"), b"\xff\xfe\x00", E.MALFORMED_JSON),
    ]


@pytest.mark.timeout(120)
def test_hundreds_of_bad_messages_leave_the_daemon_serving_the_same_world(tmp_path: Path) -> None:
    daemon = DaemonProcess(tmp_path, map_name="fz").start()
    try:
        with daemon.client() as c:
            before = c.status()
            sent = [m for n in range(15) for m in bad_publications(c.keys, n)]
            sent.append((c.keys.obstacles, b" " * 1_000_001, E.PAYLOAD_TOO_LARGE))
            deadline = time.monotonic() + 60
            for k, (key, payload, _) in enumerate(sent, 1):
                c.put_raw(key, payload)
                # in bursts of 20: each burst refused before the next (every refusal is counted by the daemon)
                while k % 20 == 0 or k == len(sent):
                    if (counted := c.status().timings.errors - before.timings.errors) >= k:
                        break
                    assert time.monotonic() < deadline, f"{counted} of {k} refused"
                    time.sleep(0.02)
            assert counted == len(sent)

            queries = [(b'{"start": [1, 5], "goal": ', E.MALFORMED_JSON),
                       (dump({"start": list(FREE_A), "goal": list(FREE_B), "robot_radius": 1e300}), E.INVALID_MESSAGE),
                       (dump({"start": "left", "goal": list(FREE_B)}), E.INVALID_MESSAGE),
                       (json.dumps({"start": [1, 5], "goal": [2, 5], "params": {"time_budget_s": 1e9}}).encode(),
                        E.INVALID_MESSAGE)]
            for payload, code in queries * 10:
                with pytest.raises(ClientError) as info:
                    c.query_raw(c.keys.plan, payload, timeout=10)
                assert info.value.code == code
            same = c.plan(FREE_A, FREE_A, params=FAST)  # start == goal: a correct reply, not an error
            assert same.status is PlanStatus.OK and same.path == [FREE_A, FREE_A]

            after = c.status()
            assert (after.revision, after.circles, after.robots) == (before.revision, before.circles, [])
            assert after.circles == len(TWO_WAYS["circles"])
            assert after.timings.errors == before.timings.errors + len(sent) + len(queries) * 10
            assert c.plan(TWO_WAYS["start"], TWO_WAYS["goal"], params=FAST).status is PlanStatus.OK
        assert daemon.proc.poll() is None
    finally:
        code = daemon.terminate()
    assert code == 0, "".join(daemon.output)
    assert "Traceback" not in "".join(daemon.output)
    # the codes, from the recording: the errors topic is best effort (zenoh drops puts under congestion)
    recorded = [m.data["code"] for m in read_recording(daemon.recording).messages if m.schema == "ErrorMessage"]
    assert Counter(recorded) == Counter(code.value for _, _, code in sent) + Counter(c.value for _, c in queries * 10)
