"""Replay a recording into a fresh planner and compare what it produces; optionally log it to rerun.

The daemon records each map's initial world (``MapSnapshot``), every input when received, and, from the
map's worker, an ``AppliedInput`` before the outputs that input caused. Replay walks the file in order,
feeds each applied input to a fresh ``MapEngine`` and compares its path updates, plan reply and refusal
with the recorded ones: same statuses, codes, classes and revisions; paths equal to a tolerance relative
to the scene's size. A truncated recording is replayed up to its last complete chunk; the outputs of its
last input may be cut off, so they only have to be a prefix of the replayed ones.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from planner_core import kernels
from planner_core.world.obstacles import World
from schemas import (
    AppliedInput,
    CancelGoal,
    DeferredReplan,
    ErrorMessage,
    Goal,
    MapCheckpoint,
    MapSnapshot,
    ObstacleUpdate,
    PathUpdate,
    PlanReply,
    PlanRequest,
    PoseUpdate,
    RadiusClaim,
    RobotGone,
)
from schemas.wire import InputKind
from service.recording.recorder import NotARecording, Recorded, is_splinenav, read_recording
from service.server.engine import MapEngine
from service.views.progress import progress_bar
from service.wire.codec import WireError

RTOL = 1e-6
"""Path points may differ by this fraction of the scene's diagonal (float noise, not behaviour)."""

SIDE_INPUTS = ("plan", "radius")
"""Inputs of the daemon's query thread: their outputs are recorded in parallel with the world lane's."""

INPUTS = {"obstacles": ObstacleUpdate, "goal": Goal, "pose": PoseUpdate, "plan": PlanRequest,
          "replan": DeferredReplan, "cancel": CancelGoal,
          "radius": RadiusClaim, "drop": RobotGone}


@dataclass
class Difference:
    where: str
    what: str

    def __str__(self) -> str:
        return f"{self.where}: {self.what}"


@dataclass
class _Group:
    """One applied input: what the recording says it caused, and what the replay produced."""

    applied: AppliedInput
    log_time_s: float
    recorded: list[Any] = field(default_factory=list)
    replayed: list[Any] = field(default_factory=list)
    cut: bool = False  # the segments after it were deleted: some of its outputs may be missing


@dataclass
class ReplayReport:
    file: Path
    truncated: bool
    read_error: str = ""
    maps: list[str] = field(default_factory=list)
    inputs: int = 0
    outputs: int = 0
    differences: list[Difference] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    checked: bool = True
    damage: str = ""  # a corrupt recording: what the reader could not read (the replay is then not a check)
    files: list[Path] = field(default_factory=list)

    @property
    def equal(self) -> bool:
        return not self.differences and not self.damage

    def as_json(self) -> dict[str, Any]:
        return {"file": str(self.file), "truncated": self.truncated, "read_error": self.read_error,
                "maps": self.maps, "inputs": self.inputs, "outputs": self.outputs, "checked": self.checked,
                "equal": self.equal, "differences": [{"where": d.where, "what": d.what} for d in self.differences],
                "damage": self.damage, "notes": self.notes}

    def summary(self) -> str:
        head = (f"{self.file}: {self.inputs} input(s) replayed on map(s) {', '.join(self.maps) or '-'}, "
                f"{self.outputs} recorded output(s) compared")
        lines = [head]
        if len(self.files) > 1:
            lines.append(f"  {len(self.files)} segments: {', '.join(f.name for f in self.files)}")
        if self.damage:
            lines.append(f"  {self.damage}: replayed what is readable, the result is not a check")
        if self.truncated:
            lines.append(f"  the recording is truncated ({self.read_error or 'no footer'}): replayed up to its end")
        lines.extend(f"  note: {n}" for n in self.notes)
        if not self.checked:
            lines.append("  not compared (--no-check)")
        elif self.equal:
            lines.append("  no differences")
        else:
            lines.append(f"  {len(self.differences)} difference(s):")
            lines.extend(f"    {d}" for d in self.differences[:50])
        return "\n".join(lines)


class _MapReplay:
    """A fresh engine for one map, fed the recorded inputs in the recorded order."""

    def __init__(self, snapshot: MapSnapshot, views: Any, log_time_s: float, notes: list[str]) -> None:
        world = World.from_snapshot(snapshot)
        self.engine = MapEngine(snapshot.map, world, snapshot.limits, on_iteration=self._on_iteration,
                                defer_replans=snapshot.defer_replans)
        self.scale = world.extent
        self.views = views
        self.now = log_time_s
        self.group: _Group | None = None  # the world lane's input whose outputs are being recorded
        self.side: _Group | None = None  # the query thread's (plan queries, radius claims): recorded in parallel
        self.resync = False  # after deleted segments: waiting for a checkpoint to go on from
        if views is not None:
            views.world(snapshot.map, world, self.engine.graph, log_time_s)

    def _on_iteration(self, message: Any) -> None:
        if self.views is not None:
            self.views.iteration(message, self.now)

    def checkpoint(self, cp: MapCheckpoint) -> list[Difference]:
        """A restarted daemon's starting state (``restored``): continue from it, as the daemon did. A periodic
        one: the replayed state must equal it (world exactly; robots' goals, statuses, classes and paths)."""
        if cp.restored or self.resync:
            self.engine = MapEngine.from_checkpoint(cp, self.engine.limits, on_iteration=self._on_iteration)
            self.group = self.side = None
            self.resync = False
            return []
        mine = self.engine.checkpoint()
        where = f"{cp.map} checkpoint at revision {cp.revision}"
        if (mine.revision, mine.ids, mine.circles) != (cp.revision, cp.ids, cp.circles):
            return [Difference(where, f"world: replayed revision {mine.revision} with {len(mine.ids)} circles")]
        out = []
        theirs = {r.robot_id: r for r in cp.robots}
        for r in mine.robots:
            t = theirs.pop(r.robot_id, None)
            if t is None or (r.status, r.homotopy, r.pending) != (t.status, t.homotopy, t.pending):
                out.append(Difference(where, f"robot {r.robot_id}: replayed {r.status} {r.homotopy} "
                                             f"{r.pending}, recorded {t and (t.status, t.homotopy, t.pending)}"))
            else:
                out.extend(Difference(where, f"robot {r.robot_id} {d}") for d in _compare_path(t.path, r.path,
                                                                                                self.scale))
        out.extend(Difference(where, f"robot {rid} recorded, not replayed") for rid in theirs)
        return out

    def feed(self, applied: AppliedInput, message: Any, log_time_s: float) -> list[Any]:
        """Run one input; its outputs in the daemon's order (paths, then reply), or the refusal."""
        self.now = log_time_s
        views, name = self.views, self.engine.name
        out: list[Any] = []

        def early(update: PathUpdate, outcome: Any) -> None:
            out.append(update)
            if views is not None:
                views.path(update, outcome, log_time_s)

        try:
            emitted = self.engine.run(applied.kind, message, applied.robot_id, early, at_revision=applied.revision)
        except WireError as exc:
            return [*out, *(u for u, _ in exc.paths), exc.to_message(applied.topic, applied.rx)]
        if views is not None:
            if applied.kind == InputKind.GOAL:
                views.goal(name, applied.robot_id, message, log_time_s)
            if applied.kind == InputKind.POSE:
                views.pose(name, applied.robot_id, message.pose, log_time_s=log_time_s)
            if applied.kind == InputKind.DROP:
                views.dropped(name, applied.robot_id, log_time_s)
            if emitted.world_changed:
                views.world(name, self.engine.world, self.engine.graph, log_time_s)
        for update, outcome in emitted.paths:
            out.append(update)
            if views is not None:
                views.path(update, outcome, log_time_s)
        if emitted.reply is not None:
            out.append(emitted.reply[0])
            if views is not None:
                views.reply(*emitted.reply, log_time_s)
        return out


def _close(group: _Group, scale: float, last: bool, truncated: bool, diffs: list[Difference]) -> int:
    """Compare one group; returns the number of recorded outputs compared."""
    a = group.applied
    where = f"{a.topic} (rx {a.rx})"
    rec, rep = group.recorded, group.replayed
    if len(rec) != len(rep) and not ((last and truncated or group.cut) and len(rec) < len(rep)):
        diffs.append(Difference(where, f"{len(rec)} recorded output(s) "
                                       f"({', '.join(type(m).__name__ for m in rec) or 'none'}), "
                                       f"{len(rep)} replayed ({', '.join(type(m).__name__ for m in rep) or 'none'})"))
    for k, (r, p) in enumerate(zip(rec, rep, strict=False)):
        for what in _compare(r, p, scale):
            diffs.append(Difference(f"{where} output {k} ({type(r).__name__})", what))
    return len(rec)


def _compare(recorded: Any, replayed: Any, scale: float) -> list[str]:
    if type(recorded) is not type(replayed):
        return [f"recorded a {type(recorded).__name__}, replay produced a {type(replayed).__name__}"]
    out = []
    fields: tuple[str, ...] = ()
    if isinstance(recorded, PathUpdate):
        fields = ("robot_id", "status", "reason", "switched", "revision")
    elif isinstance(recorded, PlanReply):
        fields = ("status", "revision", "method")
    elif isinstance(recorded, ErrorMessage):
        fields = ("code",)
    for name in fields:
        a, b = getattr(recorded, name), getattr(replayed, name)
        if a != b:
            out.append(f"{name}: recorded {a!r}, replayed {b!r}")
    if isinstance(recorded, PathUpdate | PlanReply):
        out.extend(_compare_path(recorded.path, replayed.path, scale))
        ha = [tuple(x) for x in recorded.homotopy or []]
        hb = [tuple(x) for x in replayed.homotopy or []]
        if ha != hb:  # classes are integers: equal or not
            out.append(f"homotopy: recorded {ha}, replayed {hb}")
    return out


def _compare_path(a: list, b: list, scale: float) -> list[str]:
    pa, pb = np.asarray(a, float).reshape(-1, 2), np.asarray(b, float).reshape(-1, 2)
    if pa.shape != pb.shape:
        return [f"path: recorded {len(pa)} points, replayed {len(pb)}"]
    if len(pa) == 0:
        return []
    err = float(np.hypot(*(pa - pb).T).max())
    if err > RTOL * scale:
        i = int(np.argmax(np.hypot(*(pa - pb).T)))
        return [f"path point {i}: recorded {pa[i].tolist()}, replayed {pb[i].tolist()} "
                f"({err / scale:.2e} of the scene's size)"]
    return []


def _model(rec: Recorded) -> Any:
    models = {m.__name__: m for m in (PathUpdate, PlanReply, ErrorMessage, AppliedInput, MapSnapshot)}
    return models[rec.schema].model_validate(rec.data)


def _open_views(path: Path, recording: Any, rrd: Path | None, foxglove: Path | None) -> tuple[Any, Any]:
    """The replay's view sinks: rerun (series sent as columns at the end) and a copy of ``path`` with Foxglove's
    channels added; returns (views, the copy's recorder)."""
    from service.views.rerun_log import combine, open_views

    names = list(dict.fromkeys(r.data.get("map", "") for r in recording.messages if r.schema == "MapSnapshot"))
    rerun = open_views(f"save:{rrd}", app_id="splinenav-replay", maps=names, columns=True) if rrd else None
    fox, copy = None, None
    if foxglove is not None:
        from service.recording.recorder import Recorder
        from service.views.foxglove import FoxgloveViews, copy_recording

        copy = Recorder(foxglove)
        copied = copy_recording(path, copy)
        copy.add_metadata("splinenav.replay", {"source": str(path), "messages_copied": str(copied)})
        fox = FoxgloveViews(lambda topic, name, schema, data, t: copy.write_json(topic, name, schema, data,
                                                                                 log_time_ns=t))
    return combine(rerun, fox), copy


def replay_file(path: Path, *, rrd: Path | None = None, check: bool = True, foxglove: Path | None = None,
                progress: bool = False) -> ReplayReport:
    """Replay ``path`` (a run's first segment brings the later ones); with ``rrd`` also write a rerun recording
    of the replay; with ``foxglove`` write a copy of the file with Foxglove's view channels added (for
    recordings made before they existed). ``progress``: a bar on stderr (only when it is a terminal).
    NotARecording when it is not MCAP or not a splinenav recording (no map's initial world).

    The planner's arithmetic follows the recording: its compiled kernels on or off as they were in the daemon
    (``MapSnapshot.kernels``; on for a file that does not say, as a daemon plans by default), and back as they
    were in this process afterwards."""
    recording = read_recording(path)
    was_on = kernels.active() is not None
    first = next((m for m in recording.messages if m.schema == "MapSnapshot"), None)
    if first is not None and first.data.get("kernels") is False:
        kernels.disable()
    else:
        kernels.warm_up()
    try:
        return _replay(path, recording, rrd=rrd, check=check, foxglove=foxglove, progress=progress)
    finally:
        if was_on:
            kernels.enable()
        else:
            kernels.disable()


def _replay(path: Path, recording: Any, *, rrd: Path | None, check: bool, foxglove: Path | None,
            progress: bool) -> ReplayReport:
    if not any(m.schema == "MapSnapshot" for m in recording.messages):
        what = "a splinenav recording without any map's initial world" if is_splinenav(recording) else \
            f"an MCAP file, but not a splinenav recording (profile {recording.profile!r}, no map's initial world)"
        raise NotARecording(f"{path}: {what}" + (f"; {recording.damage_summary()}" if recording.corrupt else ""))
    report = ReplayReport(path, recording.truncated, recording.error, checked=check, files=recording.files,
                          damage=recording.damage_summary() if recording.corrupt else "")
    views, copy = _open_views(path, recording, rrd, foxglove)
    inputs: dict[int, Recorded] = {}
    maps: dict[str, _MapReplay] = {}
    groups: list[tuple[_Group, _MapReplay]] = []
    try:
        gaps = dict(recording.gaps)
        for index, rec in enumerate(progress_bar(recording.messages, enabled=progress, desc="replay", unit="msg")):
            t = rec.log_time_ns * 1e-9
            if index in gaps:  # older segments deleted (serve --record-keep): go on from each map's next checkpoint
                report.notes.append(f"{gaps[index]}: each map is replayed from its next checkpoint")
                for replay in maps.values():
                    for group in (replay.group, replay.side):
                        if group is not None:
                            group.cut = True
                    replay.resync = True
                    replay.group = replay.side = None
            if rec.schema in {m.__name__ for m in INPUTS.values()} and rec.sequence:
                inputs[rec.sequence] = rec
            elif rec.schema == "MapSnapshot":
                snap = _model(rec)
                if snap.map not in maps:
                    maps[snap.map] = _MapReplay(snap, views, t, report.notes)
                    report.maps.append(snap.map)
            elif rec.schema == "MapCheckpoint":
                cp = MapCheckpoint.model_validate(rec.data)
                replay = maps.get(cp.map)
                if replay is not None:
                    report.differences.extend(replay.checkpoint(cp))
            elif rec.schema == "AppliedInput":
                applied = _model(rec)
                replay = maps.get(applied.map)
                if applied.outcome != "applied" or replay is None or replay.resync:
                    continue
                source = inputs.get(applied.rx)
                if source is None:
                    report.differences.append(Difference(applied.topic, f"input rx {applied.rx} is not in the file"))
                    continue
                group = _Group(applied, t)
                group.replayed = replay.feed(applied, INPUTS[applied.kind].model_validate(source.data), t)
                if applied.kind == InputKind.PLAN:
                    replay.side = group
                elif applied.kind not in SIDE_INPUTS:  # a radius claim has no outputs of its own
                    replay.group = group
                groups.append((group, replay))
                report.inputs += 1
            elif rec.schema in ("PathUpdate", "PlanReply", "ErrorMessage"):
                message = _model(rec)
                replay = maps.get(message.key.split("/")[1] if isinstance(message, ErrorMessage) and message.key
                                  else getattr(message, "map", ""))
                if replay is None:
                    continue
                if isinstance(message, ErrorMessage):  # the output of the input it names, in either lane
                    target = next((g for g in (replay.group, replay.side) if g is not None
                                   and message.rx == g.applied.rx), None)  # None: refused in a callback
                else:
                    target = replay.side if isinstance(message, PlanReply) else replay.group
                if target is not None:
                    target.recorded.append(message)
    finally:
        if views is not None:
            views.close()
        if copy is not None:
            copy.close()
    # the last input of each lane (a radius claim has no outputs: it is nobody's last)
    last_of = {(id(r), g.applied.kind == InputKind.PLAN): g for g, r in groups if g.applied.kind != InputKind.RADIUS}
    for group, replay in groups:
        last = last_of.get((id(replay), group.applied.kind == InputKind.PLAN)) is group
        report.outputs += _close(group, replay.scale, last, recording.truncated, report.differences if check else [])
    return report
