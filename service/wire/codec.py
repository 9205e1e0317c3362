"""Bytes <-> wire models, with the limits checked before the work: every refusal is a ``WireError`` with a code."""

from __future__ import annotations

import json
from typing import TypeVar

from pydantic import BaseModel, ValidationError

from schemas import WIRE_SCHEMA_VERSION, ErrorCode, ErrorMessage, ServiceLimits
from schemas.common import describe_validation

M = TypeVar("M", bound=BaseModel)


class WireError(Exception):
    """A refused message: the code and reason go back to the sender (error reply or ``errors`` topic)."""

    def __init__(self, code: ErrorCode, message: str, details: list[str] | None = None, *,
                 seq: int | None = None, request_id: str | None = None) -> None:
        super().__init__(message)
        self.code, self.message, self.details = code, message, details or []
        self.seq, self.request_id = seq, request_id
        self.paths: list = []  # path updates the refused input still caused (a world keeper rolled back)

    def to_message(self, key: str, rx: int | None = None) -> ErrorMessage:
        return ErrorMessage(code=self.code, message=self.message, key=key, details=self.details, seq=self.seq,
                            rx=rx, request_id=self.request_id)


def encode(message: BaseModel) -> bytes:
    """The JSON of a model (non-finite floats become null: JSON has no inf)."""
    return message.model_dump_json().encode("utf-8")


def _int_or_none(value: object) -> int | None:
    return value if isinstance(value, int) and not isinstance(value, bool) else None


def decode(model: type[M], payload: bytes | None, limits: ServiceLimits) -> M:
    """Parse and validate ``payload`` as ``model``; raises WireError saying what is wrong and where."""
    payload = payload or b""
    if len(payload) > limits.max_payload_bytes:
        raise WireError(ErrorCode.PAYLOAD_TOO_LARGE,
                        f"payload of {len(payload)} bytes exceeds the limit of {limits.max_payload_bytes} bytes")
    try:
        raw = json.loads(payload)  # NaN/Infinity literals parse here and are refused by name by the models
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise WireError(ErrorCode.MALFORMED_JSON, f"not valid JSON: {exc}") from exc
    except RecursionError as exc:  # '[[[[...' within the size limit: the decoder gives up, we refuse
        raise WireError(ErrorCode.MALFORMED_JSON, "JSON nested too deeply (no message of this service nests "
                        "more than a few levels)") from exc
    except ValueError as exc:  # an integer literal of more than 4300 digits (Python's int conversion limit)
        raise WireError(ErrorCode.MALFORMED_JSON, f"a number the decoder cannot read: {str(exc).split(';')[0]} "
                        "(no field of this service takes such a number)") from exc
    if not isinstance(raw, dict):
        raise WireError(ErrorCode.INVALID_MESSAGE, f"expected a JSON object, got {type(raw).__name__}")
    seq, request_id = _int_or_none(raw.get("seq")), raw.get("request_id")
    request_id = request_id if isinstance(request_id, str) else None
    version = raw.get("schema_version", WIRE_SCHEMA_VERSION)
    if type(version) is not int or version != WIRE_SCHEMA_VERSION:  # strictly: True and 1.0 equal 1 in Python
        raise WireError(ErrorCode.UNSUPPORTED_VERSION,
                        f"schema_version {version!r} is not supported (this daemon speaks {WIRE_SCHEMA_VERSION})",
                        seq=seq, request_id=request_id)
    ops = raw.get("ops")
    if isinstance(ops, list) and len(ops) > limits.max_ops_per_update:
        raise WireError(ErrorCode.LIMIT_EXCEEDED,
                        f"{len(ops)} ops in one update exceed the limit of {limits.max_ops_per_update}", seq=seq)
    try:
        message = model.model_validate(raw)
    except RecursionError as exc:  # nesting the JSON decoder still took, too deep for the validator
        raise WireError(ErrorCode.MALFORMED_JSON, "JSON nested too deeply", seq=seq, request_id=request_id) from exc
    except ValidationError as exc:
        lines = describe_validation(exc).splitlines()
        raise WireError(ErrorCode.INVALID_MESSAGE, f"invalid {model.__name__} ({exc.error_count()} error(s))",
                        [line.strip() for line in lines], seq=seq, request_id=request_id) from exc
    params = getattr(message, "params", None)
    if params is not None:
        check_params(params, limits, request_id)
    return message


PARAM_LIMITS = (("time_budget_s", "max_time_budget_s", "--max-time-budget"),
                ("homotopies", "max_homotopies", "--max-homotopies"),
                ("max_knots", "max_knots", "--max-knots"),
                ("max_nm_iterations", "max_nm_iterations", "--max-nm-iterations"))
"""The request parameters that multiply a plan's work, the ``ServiceLimits`` field capping each, its serve flag."""


def check_params(params: object, limits: ServiceLimits, request_id: str | None = None) -> None:
    """LIMIT_EXCEEDED, one detail line per parameter over its cap (the work of a plan grows with each)."""
    over = [(name, getattr(params, name), getattr(limits, cap), flag) for name, cap, flag in PARAM_LIMITS
            if getattr(params, name) > getattr(limits, cap)]
    if over:
        raise WireError(ErrorCode.LIMIT_EXCEEDED, "request parameters over the daemon's limits: " + ", ".join(
            f"params.{name} {value:g} > {cap:g} (serve {flag})" for name, value, cap, flag in over),
            [f"params.{name}: {value:g} exceeds the limit of {cap:g}" for name, value, cap, _ in over],
            request_id=request_id)
