"""Restart after a crash: find a map's history in the newest usable recording of the recording directory.

With checkpoints (``serve --checkpoint-after S``) the history is the newest ``MapCheckpoint`` in the file and
the inputs applied after it, which took the crashed worker about S seconds: that bounds the re-run, however
long the run was (the file is still read to its end; only the records a restore needs are decoded).

The daemon records every input when received and, from the map's worker, an ``AppliedInput`` before running
it; obstacle updates, goals and poses are flushed to the file before their effect is visible (daemon
``_handle``). So the inputs a recording marks as applied are every change any client could have seen, and
feeding them again, in order, into a fresh engine on the recording's initial world rebuilds the world and the
robots' goals exactly (the engine is deterministic: the replay test checks that). A restarted daemon re-runs
them through its normal worker path, so its own recording holds the whole history again, and a later crash is
restored from it the same way.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydantic import BaseModel

from schemas import (
    AppliedInput,
    CancelGoal,
    DeferredReplan,
    Goal,
    MapCheckpoint,
    MapSnapshot,
    ObstacleUpdate,
    PoseUpdate,
    RadiusClaim,
    RobotGone,
)
from service.recording.recorder import NotARecording, Recorded, read_recording, run_of, runs, segment_topics
from service.wire.keys import MapKeys

log = logging.getLogger("splinenav.restore")

STATE_INPUTS: dict[str, type[BaseModel]] = {"obstacles": ObstacleUpdate, "goal": Goal, "pose": PoseUpdate,
                                            "replan": DeferredReplan, "cancel": CancelGoal,
                                            "radius": RadiusClaim, "drop": RobotGone}
"""Inputs that change a map's state; plan queries are not answered again (the robot radius one was first to use is
re-run as its RadiusClaim)."""


@dataclass
class History:
    """What to re-run for one map: the file it comes from (a run's first segment), its initial world and the
    applied inputs in order; ``damage`` says what a corrupt recording lost (empty: none)."""

    file: Path
    snapshot: MapSnapshot
    inputs: list[tuple[AppliedInput, BaseModel]] = field(default_factory=list)
    truncated: bool = False
    checkpoint: MapCheckpoint | None = None  # the newest state in the file: ``inputs`` are those after it
    damage: str = ""
    files: list[Path] = field(default_factory=list)
    read_from: int = 0  # the first segment read after the first one's initial world (0: the whole run)
    unmatched: int = 0  # inputs applied after the checkpoint whose message was not read


def lost_inputs(received: set[int], accounted: set[int]) -> int:
    """Inputs a damaged recording lost: receive numbers (consecutive in a run) missing between the first and
    the last one read, inputs marked applied whose message was lost, and inputs read whose outcome was lost
    (no ``AppliedInput`` although later inputs have one)."""
    if not received:
        return len(accounted)
    gaps = max(received) - min(received) + 1 - len(received)
    last = max(accounted, default=0)
    return gaps + len(accounted - received) + sum(1 for rx in received - accounted if rx < last)


def same_world(a: MapSnapshot, b: MapSnapshot) -> bool:
    """Same bounds, robot radius, circles and ids: the recording started from the world this map starts from."""
    def arr(x: object) -> np.ndarray:
        return np.asarray(x, float).reshape(-1)

    return (a.ids == b.ids and a.robot_radius == b.robot_radius and np.array_equal(arr(a.bounds), arr(b.bounds))
            and np.array_equal(arr(a.circles), arr(b.circles)))


SCHEMAS = {"MapSnapshot", "MapCheckpoint", "AppliedInput", "PlanRequest", *(m.__name__ for m in STATE_INPUTS.values())}


def history_of(path: Path | list[Path], initial: MapSnapshot) -> History | None:
    """The map's history in ``path`` (a file, or a run's segments in order), or None: not a recording, no
    snapshot of the map, another initial world, or a file cut short while it was itself being restored (fewer
    applied inputs than its snapshot says it re-ran, or no trace of the checkpoint it says it started from).
    A damaged recording is restored from what is readable, and says so (``History.damage``, a warning).

    A rotated run is read from the segment before the newest one whose summary lists the map's checkpoints
    (and the first segment up to the map's initial world): the restart reads about two segments, not the whole
    run. When that tail does not hold a complete history (no periodic checkpoint in it, or an input applied
    after the checkpoint that was received further back), the whole run is read."""
    files = [path] if isinstance(path, Path) else list(path)
    start = _tail_start(files, initial.map)
    if start:
        history = _read_history(files, initial, start)
        if history is not None:
            return history
    indexes = [run_of(f)[1] for f in files]
    if indexes != list(range(indexes[0], indexes[0] + len(indexes))):
        log.warning("restore: %s: the run's tail holds no usable checkpoint of map %s and segments before it "
                    "were deleted (serve --record-keep): it cannot be re-run", files[0], initial.map)
        return None
    return _read_history(files, initial, 0)


def _tail_start(files: list[Path], map_name: str) -> int:
    """The segment to read a rotated run from (0: all of it)."""
    topic = MapKeys(map_name).checkpoint
    for k in range(len(files) - 1, 1, -1):
        topics = segment_topics(files[k])
        if topics is not None and topic in topics:
            return k - 1  # and the one before: inputs received before the rotation, applied after it
    return 0


def _read_history(files: list[Path], initial: MapSnapshot, start: int) -> History | None:
    try:
        head: list = []
        if start:
            def initial_world(rec: Recorded) -> bool:
                return rec.schema == "MapSnapshot" and rec.data.get("map") == initial.map

            head = [m for m in read_recording([files[0]], {"MapSnapshot"}, until=initial_world).messages
                    if initial_world(m)][:1]
            if not head:
                return None
        recording = read_recording(files[start:], SCHEMAS)
    except (NotARecording, OSError) as exc:
        log.warning("restore: %s is passed over: %s", files[0], exc)
        return None
    history = _history(head + recording.messages, initial, files, recording.truncated, tail=bool(start))
    if start and (history is None or history.checkpoint is None or history.checkpoint.restored
                  or history.unmatched):
        return None
    if recording.corrupt:
        received = {rec.sequence for rec in recording.messages
                    if rec.sequence and rec.schema in SCHEMAS - {"MapSnapshot", "MapCheckpoint", "AppliedInput"}}
        accounted = {rec.data.get("rx") for rec in recording.messages if rec.schema == "AppliedInput"}
        text = f"{recording.damage_summary()}; {lost_inputs(received, accounted)} input(s) lost"
        if history is None:
            log.warning("restore: %s holds no usable history of map %s: %s", files[0], initial.map, text)
        else:
            history.damage = text
            log.warning("restore: map %s from %s: %s", initial.map, files[0], text)
    if history is not None:
        history.read_from = start
    return history


def _history(messages: list, initial: MapSnapshot, files: list[Path], truncated: bool,
             tail: bool = False) -> History | None:
    """The history in ``messages``; ``tail``: they are a run's last segments (after its initial world), so the
    checks of a run cut while restoring, which look at its start, do not apply."""
    path = files[0]
    inputs: dict[int, object] = {}
    history: History | None = None
    applied = 0
    started_from_checkpoint = False
    for rec in messages:
        if rec.schema == "MapSnapshot" and history is None and rec.data.get("map") == initial.map:
            snapshot = MapSnapshot.model_validate(rec.data)
            if not same_world(snapshot, initial):
                return None
            history = History(path, snapshot, truncated=truncated, files=files)
        elif history is None:
            continue
        elif rec.schema in {m.__name__ for m in STATE_INPUTS.values()} and rec.sequence:
            inputs[rec.sequence] = rec.data
        elif rec.schema == "MapCheckpoint" and rec.data.get("map") == initial.map:
            history.checkpoint = MapCheckpoint.model_validate(rec.data)
            started_from_checkpoint |= history.checkpoint.restored
            history.inputs = []  # what the checkpoint holds need not run again
            history.unmatched = 0
        elif rec.schema == "AppliedInput" and rec.data.get("map") == initial.map:
            done = AppliedInput.model_validate(rec.data)
            if done.outcome != "applied":
                continue
            applied += 1
            if done.kind in STATE_INPUTS and done.rx in inputs:
                history.inputs.append((done, STATE_INPUTS[done.kind].model_validate(inputs[done.rx])))
            elif done.kind in STATE_INPUTS:
                history.unmatched += 1
    if history is None or tail:
        return history
    if applied < history.snapshot.restored:
        return None
    if history.snapshot.from_checkpoint and not started_from_checkpoint:
        return None  # cut before the checkpoint it started from was in the file: it holds no usable history
    return history


def find_history(directory: Path, initial: MapSnapshot, exclude: Path | None = None) -> History | None:
    """The map's history from the newest run in ``directory`` that has a usable one (a run: its rotated
    segments read in order as one stream); ``exclude`` is the new run's first file."""
    skip = run_of(exclude)[0] if exclude is not None and exclude.parent.resolve() == directory.resolve() else None
    for files in runs(directory):  # names sort by time (recorder.recording_path)
        if run_of(files[0])[0] == skip:
            continue
        history = history_of(files, initial)
        if history is not None:
            return history
    return None


def tracked_robots(path: Path, map_name: str) -> set[str]:
    """Robots of ``map_name`` that held a liveliness token in the recording ``path`` and were not dropped (read up
    to where a crashed file ends): after a restart from it, their tokens are expected again."""
    keys = MapKeys(map_name)
    topics, tracked = {keys.alive(""), keys.input("drop")}, set()
    try:
        for rec in read_recording(path, {"RobotAlive", "RobotGone"}).messages:
            if rec.topic in topics:
                if rec.schema == "RobotAlive":
                    tracked.add(rec.data["robot_id"])
                else:
                    tracked.discard(rec.data["robot_id"])
    except Exception:  # noqa: BLE001 - a torn end: what came before counts
        pass
    return tracked
