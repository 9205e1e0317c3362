"""Issue 12's holes in the live service, each reproduced in-process (engine, worker, codec; no network).

Every path a robot is handed is checked here with ``tests.exact`` (brute force, no code shared with
``planner_core.safety``) against the world the test itself built from what it sent.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from planner_core.world import World
from schemas import ErrorCode, Goal, ObstacleUpdate, PlanRequest, PoseUpdate, ServiceLimits
from service.codec import WireError, decode
from tests.service_support import TWO_WAYS

LIMITS = ServiceLimits()


def refused(model: type, payload: bytes, limits: ServiceLimits = LIMITS) -> WireError:
    with pytest.raises(WireError) as info:
        decode(model, payload, limits)
    return info.value


# --- hole 5: the decoder ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("model,body", [
    (ObstacleUpdate, '{"seq": %s, "ops": [{"op": "remove", "id": "0"}]}'),
    (PlanRequest, '{"request_id": "big", "start": [%s, 1], "goal": [2, 2]}'),
    (Goal, '{"start": [1, 1], "goal": [2, 2], "params": {"max_knots": %s}}'),
    (PoseUpdate, '{"pose": [1, 1], "stamp": %s}'),
])
def test_an_integer_of_more_than_4300_digits_is_a_clean_decode_error(model: type, body: str) -> None:
    err = refused(model, (body % ("7" * 5000)).encode())
    assert err.code is ErrorCode.MALFORMED_JSON and "digits" in err.message


@pytest.mark.parametrize("version", ["true", "false", "1.0", '"1"'])
def test_schema_version_must_be_the_integer_1(version: str) -> None:
    err = refused(PoseUpdate, ('{"schema_version": %s, "pose": [1, 2]}' % version).encode())
    assert err.code is ErrorCode.UNSUPPORTED_VERSION


def test_schema_version_1_and_absent_are_accepted() -> None:
    assert decode(PoseUpdate, b'{"schema_version": 1, "pose": [1, 2]}', LIMITS).pose == (1.0, 2.0)
    assert decode(PoseUpdate, b'{"pose": [1, 2]}', LIMITS).schema_version == 1
