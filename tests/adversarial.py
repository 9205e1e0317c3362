"""Adversarial wire messages for the fuzz tests: each comes with the error codes that may refuse it.

A case is ``(kind, payload, codes)``: ``kind`` is the input key (obstacles, goal, pose, plan), ``codes`` the
refusals it must get (an empty set: it must be accepted). Every case is invalid by construction (wrong types
are values no lax coercion turns into the right one; out-of-range numbers are out of range on every map of the
tests), so the set of codes is what a clear refusal of it means, not whatever the code happens to answer.
"""

from __future__ import annotations

import json
from typing import Any

from hypothesis import strategies as st

from schemas import ErrorCode

Case = tuple[str, bytes, frozenset[ErrorCode]]

E = ErrorCode
INVALID = frozenset({E.INVALID_MESSAGE})
MALFORMED = frozenset({E.MALFORMED_JSON})
UNPARSED = frozenset({E.MALFORMED_JSON, E.INVALID_MESSAGE})

KINDS = ("obstacles", "goal", "pose", "plan")
FREE_A, FREE_B = (1.0, 5.0), (19.0, 5.5)  # free points of tests.service_support.TWO_WAYS


def valid_body(kind: str, seq: int = 1) -> dict[str, Any]:
    """A message of ``kind`` that the TWO_WAYS map accepts (the template every mutation starts from)."""
    if kind == "obstacles":
        return {"seq": seq, "ops": [{"op": "add", "id": f"v{seq}", "circle": [3.0, 8.5, 0.3]}]}
    if kind == "pose":
        return {"pose": list(FREE_A)}
    return {"start": list(FREE_A), "goal": list(FREE_B), "params": {"max_knots": 2, "max_nm_iterations": 40}}


def dump(body: Any) -> bytes:
    return json.dumps(body, allow_nan=True).encode()


# --- values no field of the right type accepts ----------------------------------------------------------------
not_a_number = st.one_of(st.none(), st.booleans().map(lambda b: {"b": b}), st.dictionaries(st.text(max_size=3),
                         st.integers(), max_size=2), st.text(alphabet="abcxyz", min_size=1).map(lambda s: "x" + s),
                         st.lists(st.integers(), min_size=3, max_size=4))
not_a_point = st.one_of(not_a_number, st.lists(st.floats(-5, 5), min_size=3, max_size=5), st.just([]),
                        st.just([1.0]))
not_a_circle = st.one_of(not_a_number.filter(lambda v: not (isinstance(v, list) and len(v) == 3)),  # [0, 0, 1] is one
                         st.lists(st.floats(0.1, 5), min_size=4, max_size=6),
                         st.lists(st.floats(0.1, 5), max_size=2))
non_finite = st.sampled_from(["NaN", "Infinity", "-Infinity", "1e400", "-1e999"])
huge = st.sampled_from([1e300, -1e300, 1.7976931348623157e308, 1e150])
non_positive = st.one_of(st.just(0.0), st.just(-0.0), st.floats(max_value=0.0, allow_nan=False, allow_infinity=False))


def _replace_number(kind: str, literal: str) -> bytes:
    """A valid message with one number spelled ``literal`` (NaN, Infinity, 1e400: JSON parses them to non-finite
    floats, which no field takes)."""
    body = valid_body(kind)
    marker = 12345.678
    if kind == "obstacles":
        body["ops"][0]["circle"][1] = marker
    elif kind == "pose":
        body["pose"][0] = marker
    else:
        body["goal"][1] = marker
    return dump(body).replace(b"12345.678", literal.encode())


@st.composite
def broken_json(draw: st.DrawFn) -> Case:
    kind = draw(st.sampled_from(KINDS))
    text = dump(valid_body(kind))
    how = draw(st.sampled_from(["cut", "bytes", "garbage"]))
    if how == "cut":  # a prefix of a JSON object is never a JSON object
        return kind, text[: draw(st.integers(0, len(text) - 1))], MALFORMED
    if how == "bytes":
        return kind, draw(st.binary(max_size=64)), UNPARSED
    return kind, b"\xff\xfe" + draw(st.binary(max_size=16)), MALFORMED


@st.composite
def wrong_types(draw: st.DrawFn) -> Case:
    kind = draw(st.sampled_from(KINDS))
    body = valid_body(kind)
    if kind == "obstacles":
        target = draw(st.sampled_from(["seq", "ops", "op", "id", "circle", "x"]))
        op = body["ops"][0]
        if target == "seq":
            body["seq"] = draw(st.one_of(not_a_number, st.integers(max_value=-1)))
        elif target == "ops":
            body["ops"] = draw(st.one_of(not_a_number, st.just([])))
        elif target == "op":
            op["op"] = draw(st.one_of(not_a_number, st.sampled_from(["ADD", "delete", "", "move "])))
        elif target == "id":
            op["id"] = draw(st.one_of(st.just(""), st.just("i" * 129), st.none(), st.just(7), st.just(["a"])))
        elif target == "circle":
            op["circle"] = draw(not_a_circle)
        else:
            op["circle"][0] = draw(not_a_number)
    else:
        field = "pose" if kind == "pose" else draw(st.sampled_from(["start", "goal"]))
        body[field] = draw(not_a_point)
    return kind, dump(body), INVALID


@st.composite
def bad_numbers(draw: st.DrawFn) -> Case:
    """NaN / inf literals, radii <= 0 and coordinates of 1e300 in circles, and robot radii out of range."""
    kind = draw(st.sampled_from(KINDS))
    how = draw(st.sampled_from(["non-finite", "radius", "huge", "robot-radius"]))
    if how == "non-finite":
        return kind, _replace_number(kind, draw(non_finite)), INVALID
    if kind != "obstacles" and how in ("radius", "robot-radius") and kind != "pose":
        body = valid_body(kind)
        body["robot_radius"] = draw(st.one_of(non_positive, huge, st.just(1e-300)))
        return kind, dump(body), INVALID
    body = valid_body("obstacles")
    circle = body["ops"][0]["circle"]
    if how == "huge":
        circle[draw(st.integers(0, 2))] = draw(huge)
    else:  # <= 0 by the schema; 5e-324 and 1e-9 below the engine's smallest radius (1e-6 diagonals)
        circle[2] = draw(st.one_of(non_positive, st.sampled_from([5e-324, 1e-300, 1e-9])))
    return "obstacles", dump(body), INVALID


@st.composite
def structural(draw: st.DrawFn) -> Case:
    """Deep nesting, unknown fields, another schema version, a message that is not an object."""
    kind = draw(st.sampled_from(KINDS))
    how = draw(st.sampled_from(["nested", "unknown-field", "version", "not-object", "params"]))
    body = valid_body(kind)
    if how == "nested":
        depth = draw(st.sampled_from([100, 1000, 5000, 100_000]))
        field = {"obstacles": "ops", "pose": "pose"}.get(kind, "start")
        body[field] = "@@"
        nested = b"[" * depth + b"]" * depth
        return kind, dump(body).replace(b'"@@"', nested), UNPARSED
    if how == "unknown-field":
        body[draw(st.sampled_from(["colour", "Seq", "opss", "robot"]))] = 1
        return kind, dump(body), INVALID
    if how == "version":
        body["schema_version"] = draw(st.one_of(st.integers(2, 10**6), st.just(0), st.just("1")))
        return kind, dump(body), frozenset({E.UNSUPPORTED_VERSION})
    if how == "not-object":
        return kind, dump(draw(st.one_of(st.lists(st.integers(), max_size=3), st.integers(), st.text(max_size=5),
                                         st.none()))), INVALID
    if kind in ("goal", "plan"):
        body["params"] = draw(st.sampled_from([{"homotopies": 0}, {"max_knots": 10**6}, {"time_budget_s": -1},
                                               {"method": "magic"}, {"weights": [1, 2]}, {"alpha": 0}]))
        return kind, dump(body), INVALID
    return kind, dump({**body, "extra": None}), INVALID


any_bad = st.one_of(broken_json(), wrong_types(), bad_numbers(), structural())
