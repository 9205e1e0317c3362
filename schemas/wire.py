"""Wire messages of the replanning service (zenoh payloads and MCAP records), JSON, versioned.

Every message carries ``schema_version``; a receiver rejects a version it does not speak instead of guessing.
Inputs (obstacle updates, goals, poses, plan requests) forbid unknown fields so that a typo is an error, not a
silently ignored option. Outputs carry what a client needs to act without asking again: status, path, the
homotopy class and the world revision the plan was made on.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictInt

from schemas.common import Bounds, Circle, Finite, PlanStatus, Point, PositiveFinite
from schemas.params import PlannerParams
from schemas.plan import CandidateResult, CostTerms, HomotopySignature, PlanResult
from schemas.scenario import ObstacleEvent

WIRE_SCHEMA_VERSION = 1
"""The version of every message in this module; bumped on an incompatible change."""

RobotId = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.\-]+$",
                               description="one key segment: letters, digits, '_', '.', '-'")]

WireFloat = Finite
WirePoint = Point


class ErrorCode(StrEnum):
    """Why a message was refused (published on ``errors`` or sent as a query's error reply)."""

    PAYLOAD_TOO_LARGE = "PAYLOAD_TOO_LARGE"
    MALFORMED_JSON = "MALFORMED_JSON"
    INVALID_MESSAGE = "INVALID_MESSAGE"
    UNSUPPORTED_VERSION = "UNSUPPORTED_VERSION"
    LIMIT_EXCEEDED = "LIMIT_EXCEEDED"
    UNKNOWN_ID = "UNKNOWN_ID"
    DUPLICATE_ID = "DUPLICATE_ID"
    UNKNOWN_ROBOT = "UNKNOWN_ROBOT"
    ROBOT_ID_MISMATCH = "ROBOT_ID_MISMATCH"
    BUSY = "BUSY"
    INTERNAL_ERROR = "INTERNAL_ERROR"


class WireMessage(BaseModel):
    """Base of every wire message: the version field and strict field names (inputs)."""

    model_config = ConfigDict(extra="forbid")

    schema_version: StrictInt = Field(WIRE_SCHEMA_VERSION, description="wire format version of this message "
                                      "(an integer: true or 1.0 is refused)")


class WireOutput(WireMessage):
    """Base of the daemon's messages: a client ignores fields a newer daemon adds."""

    model_config = ConfigDict(extra="ignore")


# --- inputs ---------------------------------------------------------------------------------------------------


class ObstacleUpdate(WireMessage):
    """A batch of obstacle changes, applied all or nothing; ``seq`` orders batches of one sender."""

    seq: int = Field(ge=0, description="sender's sequence number of this batch")
    ops: list[ObstacleEvent] = Field(min_length=1, max_length=100_000, description="add / move / remove by id")


class Goal(WireMessage):
    """Give a robot a goal: the daemon plans, publishes the path and keeps repairing it."""

    robot_id: RobotId | None = Field(None, description="optional; must equal the key's robot id when given")
    start: Point = Field(description="the robot's current position")
    goal: Point
    robot_radius: PositiveFinite | None = Field(None, description="the robot's radius; default: the map's")
    params: PlannerParams = Field(default_factory=PlannerParams)


class PoseUpdate(WireMessage):
    """The robot's current position: the driven part of its path is dropped."""

    robot_id: RobotId | None = Field(None, description="optional; must equal the key's robot id when given")
    pose: Point
    stamp: float | None = Field(None, description="sender's time in seconds (informational)")


class CancelGoal(WireMessage):
    """Forget the robot's goal: the daemon stops planning for it and frees its slot (``max_robots``)."""

    robot_id: RobotId | None = Field(None, description="optional; must equal the key's robot id when given")


class PlanRequest(WireMessage):
    """A one-off plan on the map's current world; registers no robot."""

    request_id: str | None = Field(None, max_length=128, description="echoed in the reply")
    start: Point
    goal: Point
    robot_radius: PositiveFinite | None = Field(None, description="default: the map's robot radius")
    params: PlannerParams = Field(default_factory=PlannerParams)


class InputKind(StrEnum):
    """What an input is (``AppliedInput.kind``), and the daemon worker's jobs of its own (a snapshot, a
    checkpoint: never inputs, never recorded as applied)."""

    OBSTACLES = "obstacles"
    GOAL = "goal"
    POSE = "pose"
    CANCEL = "cancel"
    DROP = "drop"
    PLAN = "plan"
    REPLAN = "replan"
    RADIUS = "radius"
    SNAPSHOT = "snapshot"  # the world lane copies its graph for planning off the lane (not an input)
    CHECKPOINT = "checkpoint"  # a new recording segment asks for the map's state in it (not an input)


# --- outputs --------------------------------------------------------------------------------------------------


class PlanReply(WireOutput, PlanResult):
    """The answer to a plan request: a ``PlanResult`` (the CLI's result, field for field) plus map, request and
    revision; ``time_ms`` is the planning time in the daemon."""

    map: str
    request_id: str | None = Field(None, description="the request's, echoed")
    revision: int = Field(0, description="world revision the plan was made on")


PathReason = Literal["goal", "pose", "update", "refine", "cancel"]


class PathUpdate(WireOutput):
    """A robot's plan changed (new goal, pose, or an obstacle update that blocked or improved it)."""

    map: str
    robot_id: RobotId
    status: PlanStatus
    message: str = ""
    path: list[WirePoint] = Field(default_factory=list, description="from the robot's position to its goal; "
                                                                    "empty unless OK")
    homotopy: HomotopySignature = Field(default_factory=list, description="class signature of the path")
    switched: bool = Field(False, description="the class changed against the previous path")
    revision: int = Field(description="world revision the path was planned on")
    reason: PathReason
    refining: bool = Field(False, description="a quick class switch: the refined path of this revision follows")
    time_ms: float = 0.0
    seq: int = Field(0, description="per-map counter of published path updates")


class IterationMessage(WireOutput):
    """One optimisation iteration, for the recording and the views."""

    map: str
    context: str = Field(description="what was planned: 'robot:<id>' or 'plan:<request id>'")
    candidate: int = Field(0, description="index of the candidate (homotopy class) within the plan")
    seq: int = Field(description="per-map counter of iterations (the views' sequence timeline)")
    iteration: int
    via_points: list[WirePoint]
    path: list[WirePoint]
    cost: CostTerms
    evaluations: int
    elapsed_s: float
    feasible: bool
    min_clearance: float | None


class RobotStatus(BaseModel):
    """A robot as the daemon sees it."""

    robot_id: RobotId
    status: PlanStatus
    goal: Point
    pose: Point
    homotopy: HomotopySignature = Field(default_factory=list)
    revision: int
    path_points: int


class Timings(BaseModel):
    """How fast the map's worker has been (milliseconds)."""

    plans: int = 0
    updates: int = 0
    path_updates: int = 0
    errors: int = 0
    replans: int = Field(0, description="pending replans run (refine, reconsider, retry after an update)")
    busy: int = Field(0, description="inputs refused with BUSY: the queue was full")
    superseded: int = Field(0, description="pending poses and goals replaced by a newer one of the same robot")
    replans_coalesced: int = Field(0, description="replans asked for a robot that already had one pending")
    replans_pending: int = Field(0, description="robots with a replan waiting or running now")
    queue_depth_max: int = Field(0, description="the most inputs ever pending at once")
    plan_queries_pending: int = Field(0, description="planning jobs (plan queries, goals' first paths) held by the "
                                      "planning pool beside the world lane (counted in queue_depth too)")
    plan_turns_handed: int = Field(0, description="times a planning job handed its turn to one that had had less "
                                   "time (a cheap query going ahead of an expensive one)")
    worker_busy: bool = Field(False, description="the worker is running an input or a replan now (idle: not busy, "
                              "queue_depth 0 and replans_pending 0)")
    plan_ms_median: float | None = None
    plan_ms_max: float | None = None
    update_ms_median: float | None = None
    update_ms_last: float | None = None
    queue_depth: int = 0


class StatusReply(WireOutput):
    """The answer of the ``status`` queryable."""

    map: str
    revision: int
    circles: int
    bounds: Bounds
    robot_radius: float
    robots: list[RobotStatus] = Field(default_factory=list)
    timings: Timings = Field(default_factory=Timings)
    uptime_s: float = 0.0
    engine: str = Field(description="the world keeper in use (living or rebuild)")


class ErrorMessage(WireOutput):
    """A refused message: what was wrong, where it came in, and why (one line per bad field)."""

    code: ErrorCode
    message: str
    key: str = Field("", description="the key the refused message came in on")
    details: list[str] = Field(default_factory=list)
    seq: int | None = Field(None, description="the refused batch's seq, when it could be read")
    rx: int | None = Field(None, description="the daemon's receive number of the refused input, when it got one")
    request_id: str | None = None


class ServiceLimits(BaseModel):
    """Safety limits of the daemon (configuration); messages beyond them are refused before any work."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    max_payload_bytes: int = Field(1_000_000, ge=256, description="checked before the payload is parsed")
    max_ops_per_update: int = Field(1_000, ge=1)
    max_circles: int = Field(20_000, ge=1, description="circles a map may hold")
    max_robots: int = Field(256, ge=1, description="robots with a goal a map may hold")
    max_robot_radii: int = Field(4, ge=1, description="distinct robot radii a map keeps a Voronoi graph for (the "
                                 "map's own included): every one is updated on every obstacle change")
    max_reach: float = Field(1.0, gt=0, le=1e6, allow_inf_nan=False,
                             description="how far outside the bounds a circle may reach, and how large a circle "
                                         "or robot radius may be, in workspace diagonals (keeps the geometry "
                                         "finite)")
    queue_size: int = Field(256, ge=1, description="pending inputs per map before BUSY (world updates and "
                            "robots' inputs each)")
    reconsider_period_s: float = Field(2.0, ge=0, allow_inf_nan=False,
                                       description="after obstacle moves or removals, a robot's valid path is "
                                                   "re-planned for a cheaper class at most this often")
    max_time_budget_s: float = Field(30.0, gt=0, description="cap on a request's params.time_budget_s")
    max_homotopies: int = Field(8, ge=1, description="cap on a request's params.homotopies (classes optimised)")
    max_knots: int = Field(32, ge=1, description="cap on a request's params.max_knots (optimiser iterations)")
    max_nm_iterations: int = Field(5000, ge=1, description="cap on a request's params.max_nm_iterations")


# --- recording only -------------------------------------------------------------------------------------------


class MapWorld(WireMessage):
    """A map's world at a revision: its circles by id, bounds and robot radius, and the world keeper."""

    map: str
    revision: int
    bounds: Bounds
    robot_radius: PositiveFinite
    circles: list[Circle]
    ids: list[str]
    engine: str


class MapSnapshot(MapWorld):
    """A map's whole world at a revision: the first record of a map in a recording, so replay starts from it."""

    limits: ServiceLimits | None = None
    defer_replans: bool = Field(False, description="obstacle updates leave optimisation to DeferredReplan inputs")
    restored: int = Field(0, ge=0, description="inputs re-run from an earlier recording at start (a restart); "
                          "a file with fewer applied inputs was cut during that restore")
    from_checkpoint: bool = Field(False, description="a restart that starts from a checkpoint: a file without "
                                  "that restored MapCheckpoint was cut during the restore")
    kernels: bool | None = Field(None, description="the planner's compiled kernels were on (they round "
                                 "differently from numpy): replay plans the same way; None: not recorded (older)")


class RobotState(BaseModel):
    """A robot with a goal, as the world keeper holds it (checkpoint only): enough to go on without re-planning."""

    robot_id: RobotId
    goal_message: Goal
    start: WirePoint = Field(description="where the robot is: its last pose (the goal's start before any)")
    goal: WirePoint
    robot_radius: float
    params: PlannerParams
    status: PlanStatus
    path: list[WirePoint]
    homotopy: HomotopySignature
    cost: float | None = Field(None, description="None: not optimised (a quick switch's polyline)")
    candidates: list[CandidateResult] = Field(default_factory=list, description="with via points and first "
                                              "polylines: the robot's next class switch starts from them")
    pending: Literal["refine", "goal", "reconsider", "retry"] | None = None
    pending_via: list[WirePoint] = Field(default_factory=list)
    pending_switched: bool = False
    last: PathUpdate | None = Field(None, description="the robot's last published path update")


class MapCheckpoint(MapWorld):
    """Recording only: a map's whole state, so a restart starts here instead of re-running the whole history.

    Written by the worker after every ``--checkpoint-after`` seconds of work (between two inputs, flushed); a
    restarted daemon starts from the newest one and re-runs the inputs applied after it, and records the state
    it started from with ``restored`` set, so that its own recording replays from there.
    """

    defer_replans: bool = False
    robot_radii: list[float] = Field(default_factory=list, description="radii the map keeps a graph for")
    robots: list[RobotState] = Field(default_factory=list)
    path_seq: int = 0
    iteration_seq: int = 0
    restored: bool = Field(False, description="the state a restarted daemon started from")


class DeferredReplan(WireMessage):
    """Recording only: the worker ran a robot's pending replan (defer mode) here, between two inputs."""

    robot_id: RobotId
    revision: int = Field(description="world revision it ran on")


class RadiusClaim(WireMessage):
    """Recording only: a plan query was the first to use this robot radius (it takes one of ``max_robot_radii``
    slots); restart and replay re-run it so that the map's slots agree before and after."""

    robot_radius: PositiveFinite


class AppliedInput(WireMessage):
    """The worker took the input recorded as ``rx`` on ``topic``: replay feeds inputs in this order."""

    map: str
    rx: int = Field(description="receive counter (the MCAP sequence) of the input message")
    topic: str
    kind: InputKind
    robot_id: RobotId | None = None
    revision: int | None = Field(None, description="a plan query: the world revision it was answered on (plan "
                                 "queries run beside the world lane, on a keeper that follows its batches)")
    outcome: Literal["applied", "rejected", "superseded"] = "applied"
