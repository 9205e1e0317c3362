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

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydantic import BaseModel

from schemas import (
    AppliedInput,
    DeferredReplan,
    Goal,
    MapCheckpoint,
    MapSnapshot,
    ObstacleUpdate,
    PoseUpdate,
    RobotGone,
)
from service.recorder import read_recording

STATE_INPUTS: dict[str, type[BaseModel]] = {"obstacles": ObstacleUpdate, "goal": Goal, "pose": PoseUpdate,
                                            "replan": DeferredReplan, "drop": RobotGone}
"""Inputs that change a map's state; plan queries do not (and cannot be answered again), so they are skipped."""


@dataclass
class History:
    """What to re-run for one map: the file it comes from, its initial world and the applied inputs in order."""

    file: Path
    snapshot: MapSnapshot
    inputs: list[tuple[AppliedInput, BaseModel]] = field(default_factory=list)
    truncated: bool = False
    checkpoint: MapCheckpoint | None = None  # the newest state in the file: ``inputs`` are those after it


def same_world(a: MapSnapshot, b: MapSnapshot) -> bool:
    """Same bounds, robot radius, circles and ids: the recording started from the world this map starts from."""
    def arr(x: object) -> np.ndarray:
        return np.asarray(x, float).reshape(-1)

    return (a.ids == b.ids and a.robot_radius == b.robot_radius and np.array_equal(arr(a.bounds), arr(b.bounds))
            and np.array_equal(arr(a.circles), arr(b.circles)))


def history_of(path: Path, initial: MapSnapshot) -> History | None:
    """The map's history in ``path``, or None: no snapshot of the map, another initial world, or a file cut
    short while it was itself being restored (fewer applied inputs than its snapshot says it re-ran, or no
    trace of the checkpoint it says it started from)."""
    recording = read_recording(path, {"MapSnapshot", "MapCheckpoint", "AppliedInput",
                                      *(m.__name__ for m in STATE_INPUTS.values())})
    inputs: dict[int, object] = {}
    history: History | None = None
    applied = 0
    started_from_checkpoint = False
    for rec in recording.messages:
        if rec.schema == "MapSnapshot" and history is None and rec.data.get("map") == initial.map:
            snapshot = MapSnapshot.model_validate(rec.data)
            if not same_world(snapshot, initial):
                return None
            history = History(path, snapshot, truncated=recording.truncated)
        elif history is None:
            continue
        elif rec.schema in {m.__name__ for m in STATE_INPUTS.values()} and rec.sequence:
            inputs[rec.sequence] = rec.data
        elif rec.schema == "MapCheckpoint" and rec.data.get("map") == initial.map:
            history.checkpoint = MapCheckpoint.model_validate(rec.data)
            started_from_checkpoint |= history.checkpoint.restored
            history.inputs = []  # what the checkpoint holds need not run again
        elif rec.schema == "AppliedInput" and rec.data.get("map") == initial.map:
            done = AppliedInput.model_validate(rec.data)
            if done.outcome != "applied":
                continue
            applied += 1
            if done.kind in STATE_INPUTS and done.rx in inputs:
                history.inputs.append((done, STATE_INPUTS[done.kind].model_validate(inputs[done.rx])))
    if history is None or applied < history.snapshot.restored:
        return None
    if history.snapshot.from_checkpoint and not started_from_checkpoint:
        return None  # cut before the checkpoint it started from was in the file: it holds no usable history
    return history


def find_history(directory: Path, initial: MapSnapshot, exclude: Path | None = None) -> History | None:
    """The map's history from the newest recording in ``directory`` that has a usable one."""
    for path in sorted(directory.glob("*.mcap"), reverse=True):  # names sort by time (recorder.recording_path)
        if exclude is not None and path.resolve() == exclude.resolve():
            continue
        history = history_of(path, initial)
        if history is not None:
            return history
    return None
