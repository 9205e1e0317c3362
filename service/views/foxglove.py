"""Foxglove views of a run, written into the MCAP recording beside the project's own channels.

Foxglove draws JSON channels whose schema is named like its own (``foxglove.SceneUpdate``, ...) with its
official JSON Schema (vendored in ``service/data/foxglove`` with Foxglove's MIT licence). Per map, in the fixed
frame ``<map>`` (choose it as the 3D panel's display frame; no transforms needed):

- ``splinenav/<map>/foxglove/world`` (SceneUpdate): one entity per obstacle (the circle and, translucent, the
  circle inflated by the map's robot radius), the workspace bounds and the Voronoi graph. Obstacles are sent
  as a diff (changed ones, deletions for removed ones), the graph at most once a second (and at the end);
- ``splinenav/<map>/foxglove/robots/<id>`` (SceneUpdate): the chosen path, the candidates by class, the robot
  disk at its pose and its goal; deleted when the robot is dropped;
- ``splinenav/<map>/foxglove/robots/<id>/path`` (PosesInFrame): the path as poses heading along it;
- ``splinenav/<map>/foxglove/queries`` (SceneUpdate): the last one-off plan and its candidates;
- ``splinenav/<map>/foxglove/cost`` (``splinenav.CostSample``): the cost terms of every optimisation
  iteration as flat numbers, for Foxglove's Plot panel (``.../cost.total``).

Also the run's metadata record (``recording_metadata``) and ``copy_recording`` for adding views to old files.
Sizes (thicknesses, heights) are relative to the robot radius: scenes range from 0.01 to 100000 units.
"""

from __future__ import annotations

import json
import math
import shlex
import sys
import threading
import time
from collections.abc import Callable
from importlib import metadata, resources
from pathlib import Path
from typing import Any

import numpy as np
import orjson

SCHEMA_NAMES = ("SceneUpdate", "PosesInFrame")
GRAPH_EVERY_S = 1.0
"""The Voronoi graph of a busy map changes with every update; once a second is enough to look at."""

COST_SAMPLE_SCHEMA = {
    "title": "splinenav.CostSample",
    "description": "Cost terms of one optimisation iteration (T: time, R: curvature, L: length, A: safety)",
    "type": "object",
    "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
                      "required": ["sec", "nsec"]},
        "map": {"type": "string"}, "context": {"type": "string"},
        "candidate": {"type": "integer"}, "seq": {"type": "integer"}, "iteration": {"type": "integer"},
        "evaluations": {"type": "integer"}, "feasible": {"type": "boolean"},
        **{k: {"type": ["number", "null"]} for k in ("T", "R", "L", "A", "total", "min_clearance")},
    },
    "required": ["timestamp", "map", "context", "seq", "iteration", "T", "R", "L", "A", "total"],
}

_CLASS_COLORS = [(0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.58, 0.4, 0.74),
                 (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.5, 0.5, 0.5), (0.74, 0.74, 0.13)]


def schema_bytes(name: str) -> bytes:
    """Foxglove's official JSON Schema of ``foxglove.<name>``, as vendored in the package."""
    if name == "CostSample":
        return json.dumps(COST_SAMPLE_SCHEMA).encode()
    return (resources.files("service") / "data" / "foxglove" / f"{name}.json").read_bytes()


def topics(map_name: str) -> dict[str, str]:
    base = f"splinenav/{map_name}/foxglove"
    return {"world": f"{base}/world", "robots": f"{base}/robots", "queries": f"{base}/queries",
            "cost": f"{base}/cost"}


# --- message builders (pure: dicts in Foxglove's schemas) ------------------------------------------------------
def stamp(t_s: float) -> dict[str, int]:
    sec = int(math.floor(t_s))
    return {"sec": max(sec, 0), "nsec": min(max(int(round((t_s - sec) * 1e9)), 0), 999_999_999)}


def _rgba(rgb: tuple[float, float, float], a: float = 1.0) -> dict[str, float]:
    return {"r": rgb[0], "g": rgb[1], "b": rgb[2], "a": a}


def _v(x: float, y: float, z: float = 0.0) -> dict[str, float]:
    return {"x": float(x), "y": float(y), "z": float(z)}


def _yaw(theta: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(theta / 2), "w": math.cos(theta / 2)}


def _pose(x: float = 0.0, y: float = 0.0, z: float = 0.0, theta: float = 0.0) -> dict[str, Any]:
    return {"position": _v(x, y, z), "orientation": _yaw(theta)}


def line(points: Any, rgb: tuple[float, float, float], thickness: float, *, kind: int = 0,
         alpha: float = 1.0, z: float = 0.0) -> dict[str, Any]:
    """A LinePrimitive: 0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST."""
    pts = np.asarray(points if points is not None else [], float).reshape(-1, 2)
    return {"type": kind, "pose": _pose(), "thickness": float(thickness), "scale_invariant": False,
            "points": [_v(x, y, z) for x, y in pts.tolist()], "color": _rgba(rgb, alpha), "colors": [],
            "indices": []}


def disk(x: float, y: float, r: float, rgb: tuple[float, float, float], alpha: float, height: float,
         z: float = 0.0) -> dict[str, Any]:
    """A flat cylinder: a circle of radius ``r`` seen from above."""
    return {"pose": _pose(x, y, z), "size": _v(2 * r, 2 * r, height), "bottom_scale": 1.0, "top_scale": 1.0,
            "color": _rgba(rgb, alpha)}


def entity(frame: str, eid: str, t_s: float, **parts: list) -> dict[str, Any]:
    kinds = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")
    unknown = set(parts) - set(kinds)
    if unknown:
        raise ValueError(f"not a scene primitive: {sorted(unknown)}")
    return {"timestamp": stamp(t_s), "frame_id": frame, "id": eid, "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": False, "metadata": [], **{k: parts.get(k, []) for k in kinds}}


def deletion(eid: str, t_s: float) -> dict[str, Any]:
    return {"timestamp": stamp(t_s), "type": 0, "id": eid}


def text(x: float, y: float, words: str, size: float) -> dict[str, Any]:
    return {"pose": _pose(x, y, size), "billboard": True, "font_size": float(size), "scale_invariant": False,
            "color": _rgba((0.1, 0.1, 0.1)), "text": words}


def poses_in_frame(frame: str, path: Any, t_s: float) -> dict[str, Any]:
    """A path as poses, each heading to the next point (the last keeps the previous heading)."""
    pts = np.asarray(path if path is not None else [], float).reshape(-1, 2)
    headings = np.arctan2(*np.diff(pts, axis=0)[:, ::-1].T) if len(pts) > 1 else np.zeros(0)
    if len(pts):
        headings = np.append(headings, headings[-1] if len(headings) else 0.0)
    return {"timestamp": stamp(t_s), "frame_id": frame,
            "poses": [_pose(x, y, 0.0, float(h)) for (x, y), h in zip(pts.tolist(), headings.tolist(), strict=True)]}


def cost_sample(msg: Any, t_s: float) -> dict[str, Any]:
    c = msg.cost
    return {"timestamp": stamp(t_s), "map": msg.map, "context": msg.context, "candidate": msg.candidate,
            "seq": msg.seq, "iteration": msg.iteration, "evaluations": msg.evaluations, "feasible": msg.feasible,
            "min_clearance": msg.min_clearance, "T": c.T, "R": c.R, "L": c.L, "A": c.A, "total": c.total}


# --- the sink ---------------------------------------------------------------------------------------------------
Writer = Callable[[str, str, bytes, bytes, int], None]
"""``write(topic, schema_name, schema_data, data, log_time_ns)``: ``Recorder.write_json`` in the daemon."""


class _MapState:
    def __init__(self, radius: float) -> None:
        self.radius = radius
        self.ids: tuple[str, ...] = ()
        self.index: dict[str, int] = {}  # id -> row of ``circles``
        self.circles = np.zeros((0, 3))
        self.graph: Any = None
        self.graph_dirty = False
        self.graph_written = -math.inf
        self.robot_radius: dict[str, float] = {}


class FoxgloveViews:
    """The Views interface (world, iteration, goal, pose, path, reply, dropped, close) as Foxglove messages."""

    def __init__(self, write: Writer, *, graph_every_s: float = GRAPH_EVERY_S) -> None:
        self._write = write
        self._lock = threading.Lock()
        self._maps: dict[str, _MapState] = {}
        self._graph_every = graph_every_s
        self._schemas = {name: schema_bytes(name) for name in (*SCHEMA_NAMES, "CostSample")}
        self._last_t = 0.0

    def _emit(self, topic: str, schema: str, message: dict, t_s: float) -> None:
        name = "splinenav.CostSample" if schema == "CostSample" else f"foxglove.{schema}"
        self._write(topic, name, self._schemas[schema], _dumps(message), int(t_s * 1e9))

    def _emit_raw(self, topic: str, schema: str, data: bytes, t_s: float) -> None:
        self._write(topic, f"foxglove.{schema}", self._schemas[schema], data, int(t_s * 1e9))

    def _t(self, log_time_s: float | None) -> float:
        self._last_t = time.time() if log_time_s is None else log_time_s
        return self._last_t

    # --- the world ----------------------------------------------------------------------------------------
    def world(self, map_name: str, world: Any, graph: Any, log_time_s: float | None = None) -> None:
        t = self._t(log_time_s)
        with self._lock:
            state = self._maps.get(map_name)
            first = state is None
            if state is None:
                state = self._maps[map_name] = _MapState(float(world.robot_radius))
            ids, circles = tuple(world.ids), np.asarray(world.circles, float).reshape(-1, 3)
            if ids == state.ids:  # moves keep the order: compare rows at once
                changed = np.flatnonzero(np.any(circles != state.circles, axis=1)).tolist()
                removed: list[str] = []
            else:  # adds or removals: match rows by id, then compare at once
                where = np.fromiter((state.index.get(cid, -1) for cid in ids), int, len(ids))
                known = where >= 0
                differs = np.ones(len(ids), bool)
                differs[known] = np.any(circles[known] != state.circles[where[known]], axis=1)
                changed = np.flatnonzero(differs).tolist()
                removed = sorted(set(state.ids) - set(ids)) if len(state.ids) > int(known.sum()) else []
                state.index = {cid: k for k, cid in enumerate(ids)}
            entities = _obstacle_entities(map_name, t, [ids[k] for k in changed], circles[changed], state.radius)
            if first:
                b = np.asarray(world.bounds, float)
                corners = [[b[0], b[1]], [b[2], b[1]], [b[2], b[3]], [b[0], b[3]]]
                entities.append(json.dumps(entity(map_name, "bounds", t, lines=[
                    line(corners, (0.5, 0.5, 0.5), 0.1 * state.radius, kind=1)]), separators=(",", ":")))
            state.ids, state.circles = ids, circles.copy()
            state.graph, state.graph_dirty = graph, graph is not None
            if entities or removed:
                deletions = json.dumps([deletion(f"obstacle/{cid}", t) for cid in removed], separators=(",", ":"))
                self._emit_raw(topics(map_name)["world"], "SceneUpdate",
                               f'{{"deletions":{deletions},"entities":[{",".join(entities)}]}}'.encode(), t)
            self._graph_if_due(map_name, state, t, force=first)

    def _graph_if_due(self, map_name: str, state: _MapState, t: float, force: bool = False) -> None:
        if not state.graph_dirty or (not force and time.monotonic() - state.graph_written < self._graph_every):
            return
        segments = np.asarray(state.graph.segments(), float).reshape(-1, 2)
        self._emit(topics(map_name)["world"], "SceneUpdate", {"deletions": [], "entities": [
            entity(map_name, "voronoi", t, lines=[line(segments, (0.27, 0.63, 0.86), 0.05 * state.radius,
                                                       kind=2, z=0.1 * state.radius)])]}, t)
        state.graph_dirty, state.graph_written = False, time.monotonic()

    # --- optimisation -------------------------------------------------------------------------------------
    def iteration(self, msg: Any, log_time_s: float | None = None) -> None:
        t = self._t(log_time_s)
        with self._lock:
            self._emit(topics(msg.map)["cost"], "CostSample", cost_sample(msg, t), t)

    # --- robots ---------------------------------------------------------------------------------------------
    def _radius(self, map_name: str, robot_id: str | None = None) -> float:
        state = self._maps.get(map_name)
        if state is None:
            return 1.0
        return state.robot_radius.get(robot_id or "", state.radius)

    def goal(self, map_name: str, robot_id: str, goal: Any, log_time_s: float | None = None) -> None:
        t = self._t(log_time_s)
        with self._lock:
            state = self._maps.get(map_name)
            if state is not None and goal.robot_radius:
                state.robot_radius[robot_id] = float(goal.robot_radius)
            r = self._radius(map_name, robot_id)
            (gx, gy) = goal.goal
            self._emit(f"{topics(map_name)['robots']}/{robot_id}", "SceneUpdate", {"deletions": [], "entities": [
                entity(map_name, f"robot/{robot_id}/goal", t, cylinders=[disk(gx, gy, r, (0.16, 0.78, 0.35), 0.6,
                                                                               0.05 * r, z=0.2 * r)],
                       texts=[text(gx, gy, robot_id, r)])]}, t)

    def pose(self, map_name: str, robot_id: str, pose: Any, radius: float | None = None,
             log_time_s: float | None = None) -> None:
        t = self._t(log_time_s)
        with self._lock:
            r = radius or self._radius(map_name, robot_id)
            self._emit(f"{topics(map_name)['robots']}/{robot_id}", "SceneUpdate", {"deletions": [], "entities": [
                entity(map_name, f"robot/{robot_id}/pose", t,
                       cylinders=[disk(pose[0], pose[1], r, (0.86, 0.16, 0.63), 0.9, 0.1 * r, z=0.3 * r)])]}, t)

    def path(self, update: Any, outcome: Any, log_time_s: float | None = None) -> None:
        """A robot's published path, the candidates it was chosen from, and the path as poses."""
        t = self._t(log_time_s)
        m, rid = update.map, update.robot_id
        with self._lock:
            r = self._radius(m, rid)
            lines = _candidate_lines(_candidates(outcome), r)
            if len(update.path):
                lines.append(line(update.path, (0.9, 0.12, 0.12), 0.3 * r, z=0.25 * r))
            label = f"{rid}: {update.status} ({update.reason}{', switched' if update.switched else ''})"
            end = update.path[-1] if len(update.path) else None
            texts = [text(end[0], end[1] + 2 * r, label, 0.8 * r)] if end is not None else []
            base = f"{topics(m)['robots']}/{rid}"
            entities = [entity(m, f"robot/{rid}/path", t, lines=lines, texts=texts)]
            if len(update.path):
                x, y = update.path[0]
                entities.append(entity(m, f"robot/{rid}/pose", t, cylinders=[
                    disk(x, y, r, (0.86, 0.16, 0.63), 0.9, 0.1 * r, z=0.3 * r)]))
            self._emit(base, "SceneUpdate", {"deletions": [], "entities": entities}, t)
            self._emit(f"{base}/path", "PosesInFrame", poses_in_frame(m, update.path, t), t)

    def reply(self, reply: Any, outcome: Any, log_time_s: float | None = None) -> None:
        t = self._t(log_time_s)
        with self._lock:
            r = self._radius(reply.map)
            lines = _candidate_lines([(c.path, c.homotopy) for c in reply.candidates], r)
            if len(reply.path):
                lines.append(line(reply.path, (0.9, 0.12, 0.12), 0.3 * r, z=0.25 * r))
            self._emit(topics(reply.map)["queries"], "SceneUpdate", {"deletions": [], "entities": [
                entity(reply.map, "query/last", t, lines=lines)]}, t)

    def dropped(self, map_name: str, robot_id: str, log_time_s: float | None = None) -> None:
        """The robot is gone: its entities are deleted and its path emptied."""
        t = self._t(log_time_s)
        with self._lock:
            base = f"{topics(map_name)['robots']}/{robot_id}"
            self._emit(base, "SceneUpdate", {"entities": [], "deletions": [
                deletion(f"robot/{robot_id}/{part}", t) for part in ("path", "pose", "goal")]}, t)
            self._emit(f"{base}/path", "PosesInFrame", poses_in_frame(map_name, [], t), t)

    def close(self) -> None:
        """Write what is still due (the newest graph of each map)."""
        with self._lock:
            for name, state in self._maps.items():
                self._graph_if_due(name, state, self._last_t or time.time(), force=True)


def _dumps(message: dict) -> bytes:
    """Compact JSON by orjson: a robot's path as poses is written on every pose update, and the standard encoder
    spent a millisecond per 300 points there (a fifth of the world lane's time under a fleet's poses)."""
    return orjson.dumps(message, option=orjson.OPT_SERIALIZE_NUMPY)


_SOLID, _HALO = json.dumps(_rgba((0.35, 0.35, 0.4), 1.0)), json.dumps(_rgba((0.9, 0.55, 0.2), 0.25))
_FLAT = '"orientation":{"x":0.0,"y":0.0,"z":0.0,"w":1.0}'


def _obstacle_entities(frame: str, t: float, ids: list[str], rows: np.ndarray, robot_radius: float) -> list[str]:
    """The SceneEntity JSON of each obstacle (its disk, and its disk inflated by the robot radius), written as
    text: a map's first world has up to 20000 of them, five times faster than through dicts."""
    head = (f'{{"timestamp":{json.dumps(stamp(t))},"frame_id":{json.dumps(frame)},"id":')
    tail = ',"lifetime":{"sec":0,"nsec":0},"frame_locked":false,"metadata":[],"arrows":[],"cubes":[],"spheres":[],'
    rest = '"lines":[],"triangles":[],"texts":[],"models":[]}'
    h = repr(0.05 * robot_radius)

    def cyl(x: float, y: float, z: str, d: float, color: str) -> str:
        return (f'{{"pose":{{"position":{{"x":{x!r},"y":{y!r},"z":{z}}},{_FLAT}}},'
                f'"size":{{"x":{d!r},"y":{d!r},"z":{h}}},"bottom_scale":1.0,"top_scale":1.0,"color":{color}}}')

    out = []
    for cid, (x, y, rad) in zip(ids, rows.tolist(), strict=True):
        out.append(f'{head}{json.dumps("obstacle/" + cid)}{tail}"cylinders":['
                   f'{cyl(x, y, h, 2 * rad, _SOLID)},{cyl(x, y, "0.0", 2 * (rad + robot_radius), _HALO)}],{rest}')
    return out


def _candidates(outcome: Any) -> list[tuple[Any, Any]]:
    found = list(getattr(outcome, "candidates", None) or ())
    return [(getattr(c, "path", None), getattr(c, "homotopy", ())) for c in found]


def _candidate_lines(pairs: list[tuple[Any, Any]], r: float) -> list[dict[str, Any]]:
    return [line(path, _CLASS_COLORS[k % len(_CLASS_COLORS)], 0.12 * r, alpha=0.8, z=0.15 * r)
            for k, (path, _) in enumerate(pairs) if path is not None and len(path)]


# --- metadata and old files ---------------------------------------------------------------------------------
def package_version() -> str:
    try:
        return metadata.version("splinenav")
    except metadata.PackageNotFoundError:
        return "unknown"


def recording_metadata(maps: dict[str, Any], limits: Any, *, argv: list[str] | None = None,
                       extra: dict[str, Any] | None = None) -> dict[str, str]:
    """The run in a few strings (MCAP metadata values are strings): version, maps, limits, command line."""
    return {
        "splinenav_version": package_version(),
        "python": sys.version.split()[0],
        "command_line": shlex.join(sys.argv if argv is None else argv),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "maps": json.dumps(maps, separators=(",", ":")),
        "limits": limits.model_dump_json() if hasattr(limits, "model_dump_json") else json.dumps(limits),
        **{k: v if isinstance(v, str) else json.dumps(v) for k, v in (extra or {}).items()},
    }


def map_summary(world: Any, keeper: str = "") -> dict[str, Any]:
    return {"circles": int(world.n_circles), "bounds": [float(v) for v in world.bounds],
            "robot_radius": float(world.robot_radius), "engine": keeper}


def is_view_schema(name: str) -> bool:
    return name.startswith("foxglove.") or name == "splinenav.CostSample"


def copy_recording(source: Path, recorder: Any) -> int:
    """Every complete message of ``source`` into ``recorder`` as it is (schema, topic, bytes, time, sequence),
    and its metadata records; the number of messages. A truncated file is copied up to where it ends."""
    from mcap.reader import NonSeekingReader

    n = 0
    with open(source, "rb") as f:
        try:
            for schema, channel, message in NonSeekingReader(f).iter_messages(log_time_order=False):
                if is_view_schema(schema.name if schema else ""):
                    continue  # views of an earlier conversion: the replay writes them again
                recorder.write_json(channel.topic, schema.name if schema else "", schema.data if schema else b"",
                                    message.data, log_time_ns=message.log_time, sequence=message.sequence)
                n += 1
        except Exception:  # noqa: BLE001 - a torn end: what came before is copied
            pass
    with open(source, "rb") as f:
        try:
            for record in NonSeekingReader(f).iter_metadata():
                recorder.add_metadata(record.name, dict(record.metadata))
        except Exception:  # noqa: BLE001 - a torn end: what came before is copied
            pass
    return n
