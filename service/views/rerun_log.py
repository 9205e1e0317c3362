"""rerun views of a map: obstacles, the Voronoi graph, candidates by class, splines, poses and cost terms.

Everything is logged on two timelines: ``iteration`` (a per-map sequence that advances with every
optimisation iteration) and ``log_time`` (wall clock, or the recorded time in a replay). Modes:
``spawn`` (start a viewer), ``save:FILE.rrd`` (headless), ``connect:ADDR`` (a running viewer), ``off``.

Every stream carries a default blueprint (``blueprint``): per map a 2D view of obstacles, graph, candidates and
robots, a 2D view of the optimiser's spline and a time series view of the cost terms, on the ``iteration``
timeline. What never changes (a map's bounds, the series' names and colours) is logged once, static. A replay
(``columns=True``) sends the cost series at the end as columns (``send_columns``) instead of row by row.

rerun-sdk >= 0.23: ``rr.Scalars``, ``rr.SeriesLines``, ``set_time(sequence=/timestamp=)`` and ``rr.TimeColumn``
appeared there; choosing the time panel's timeline from the blueprint (``TimePanel(timeline=)``) is newer and
used when the installed SDK has it.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from typing import Any

import numpy as np

from schemas import Goal, IterationMessage, PathUpdate, PlanReply

log = logging.getLogger("splinenav.views")
COST_TERMS = ("T", "R", "L", "A", "total")
COST_COLORS = {"T": [31, 119, 180], "R": [255, 127, 14], "L": [44, 160, 44], "A": [214, 39, 40],
               "total": [20, 20, 20]}
VIEW_MODES = "spawn | save:FILE.rrd | connect:ADDR | off"


def parse_mode(mode: str) -> tuple[str, str]:
    """``'save:x.rrd'`` -> ``('save', 'x.rrd')``; ValueError names the accepted forms."""
    kind, _, arg = mode.partition(":")
    if kind in ("off", "spawn") and not arg:
        return kind, ""
    if kind in ("save", "connect") and (arg or kind == "connect"):
        return kind, arg
    raise ValueError(f"--rerun {mode!r}: expected {VIEW_MODES}")


def blueprint(maps: list[str]) -> Any:
    """The default layout: per map (a tab each) its scene, the optimiser's spline and the cost terms."""
    import rerun.blueprint as rrb

    tabs = [rrb.Horizontal(
        rrb.Spatial2DView(origin=name, name=f"{name}: world and robots",
                          contents=["$origin/**", "- $origin/optimizer/**", "- $origin/cost/**"]),
        rrb.Vertical(
            rrb.Spatial2DView(origin=name, name=f"{name}: optimiser",
                              contents=["$origin/obstacles", "$origin/bounds", "$origin/optimizer/**"]),
            rrb.TimeSeriesView(origin=f"{name}/cost", name=f"{name}: cost terms"),
        ), column_shares=[3, 2], name=name) for name in maps]
    parts: list[Any] = [rrb.Tabs(*tabs) if len(tabs) > 1 else tabs[0]] if tabs else []
    with contextlib.suppress(TypeError):  # an SDK before the blueprint chose the timeline: the first one is shown
        parts.append(rrb.TimePanel(timeline="iteration"))
    return rrb.Blueprint(*parts, collapse_panels=False)


def open_views(mode: str, app_id: str = "splinenav", recording_id: str | None = None, *,
               maps: list[str] | None = None, columns: bool = False) -> Views | None:
    """A ``Views`` on a new rerun recording stream for ``mode`` (with the default blueprint of ``maps``), or
    None for ``off``."""
    kind, arg = parse_mode(mode)
    if kind == "off":
        return None
    import rerun as rr

    rec = rr.RecordingStream(app_id, recording_id=recording_id)
    layout = blueprint(list(maps or []))
    if kind == "save":
        rec.save(arg, default_blueprint=layout)
    elif kind == "spawn":
        rec.spawn(default_blueprint=layout)
    else:
        rec.connect_grpc(arg or None, default_blueprint=layout)
    return Views(rec, columns=columns)


class FanOut:
    """Several view sinks (rerun, Foxglove) behind the one interface the daemon and the replay call. A sink that
    raises is logged and skipped: a view is never a reason for a map's worker (or a restore) to fail."""

    def __init__(self, *sinks: Any) -> None:
        self.sinks = [s for s in sinks if s is not None]

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)

        def call(*args: Any, **kw: Any) -> None:
            for sink in self.sinks:
                method = getattr(sink, name, None)
                if method is None:
                    continue
                try:
                    method(*args, **kw)
                except Exception:  # noqa: BLE001 - see the class docstring
                    log.exception("view %s.%s failed", type(sink).__name__, name)
        return call


def combine(*sinks: Any) -> FanOut | None:
    """A FanOut of the sinks given (None when there is none)."""
    present = [s for s in sinks if s is not None]
    return FanOut(*present) if present else None


def _xy(points: Any) -> np.ndarray:
    return np.asarray(points if points is not None else [], dtype=float).reshape(-1, 2)


def _label(signature: Any) -> str:
    """A class as text: winding numbers by reference circle, ``straight`` for the empty signature."""
    sig = [(str(ref), int(m)) for ref, m in (signature or ())]
    text = " ".join(f"{ref}:{m:+d}" for ref, m in sig[:6]) + (" ..." if len(sig) > 6 else "")
    return text or "straight"


class Views:
    """Logs map state to one rerun recording stream (thread-safe: several map workers log here)."""

    def __init__(self, rec: Any, *, columns: bool = False) -> None:
        import rerun as rr

        self.rr, self.rec = rr, rec
        self._lock = threading.Lock()
        self._seq: dict[str, int] = {}
        self._radius: dict[str, float] = {}
        self._columns = columns
        self._series: dict[str, tuple[list[int], list[float], dict[str, list[float]]]] = {}

    def _static_styles(self, map_name: str, world: Any) -> None:
        """Once per map: the bounds (fixed for a map's life) and the cost series' names and colours."""
        rr = self.rr
        b = np.asarray(world.bounds, float)
        self.rec.log(f"{map_name}/bounds", rr.LineStrips2D(
            [[[b[0], b[1]], [b[2], b[1]], [b[2], b[3]], [b[0], b[3]], [b[0], b[1]]]], colors=[[120, 120, 120]]),
            static=True)
        for name in COST_TERMS:
            self.rec.log(f"{map_name}/cost/{name}", rr.SeriesLines(colors=[COST_COLORS[name]], names=[name],
                                                                   widths=[2.0 if name == "total" else 1.0]),
                         static=True)

    def _stamp(self, map_name: str, log_time_s: float | None) -> None:
        self.rec.set_time("iteration", sequence=self._seq.get(map_name, 0))
        self.rec.set_time("log_time", timestamp=time.time() if log_time_s is None else log_time_s)

    # --- the world ----------------------------------------------------------------------------------------
    def world(self, map_name: str, world: Any, graph: Any, log_time_s: float | None = None) -> None:
        """Obstacles as circles and the Voronoi graph's edges."""
        rr = self.rr
        with self._lock:
            if map_name not in self._radius:
                self._static_styles(map_name, world)
            self._radius[map_name] = float(world.robot_radius)
            self._stamp(map_name, log_time_s)
            c = np.asarray(world.circles, float).reshape(-1, 3)
            self.rec.log(f"{map_name}/obstacles", rr.Points2D(c[:, :2], radii=c[:, 2], colors=[[90, 90, 100]],
                                                              labels=list(world.ids) if len(c) <= 400 else None,
                                                              show_labels=False))
            if graph is not None:
                segments = np.asarray(graph.segments(), float).reshape(-1, 2, 2)
                self.rec.log(f"{map_name}/voronoi", rr.LineStrips2D(segments, colors=[[70, 160, 220]],
                                                                    radii=0.02 * self._radius[map_name]))

    # --- optimisation -------------------------------------------------------------------------------------
    def iteration(self, msg: IterationMessage, log_time_s: float | None = None) -> None:
        """The spline and via points of one iteration, and the cost terms as scalar series."""
        rr = self.rr
        with self._lock:
            self._seq[msg.map] = msg.seq
            self._stamp(msg.map, log_time_s)
            base = f"{msg.map}/optimizer"
            self.rec.log(f"{base}/spline", rr.LineStrips2D([_xy(msg.path)], colors=[[250, 170, 40]],
                                                           labels=[f"{msg.context} #{msg.candidate}"]))
            self.rec.log(f"{base}/via_points", rr.Points2D(_xy(msg.via_points), colors=[[250, 90, 40]],
                                                           radii=0.5 * self._radius.get(msg.map, 0.1)))
            if self._columns:  # sent at close(), one column per term
                seqs, times, values = self._series.setdefault(msg.map, ([], [], {n: [] for n in COST_TERMS}))
                seqs.append(int(msg.seq))
                times.append(time.time() if log_time_s is None else log_time_s)
                for name in COST_TERMS:
                    values[name].append(float(getattr(msg.cost, name)))
                return
            for name in COST_TERMS:
                self.rec.log(f"{msg.map}/cost/{name}", rr.Scalars(float(getattr(msg.cost, name))))

    def _send_series(self) -> None:
        rr = self.rr
        for map_name, (seqs, times, values) in self._series.items():
            if not seqs:
                continue
            index = [rr.TimeColumn("iteration", sequence=seqs), rr.TimeColumn("log_time", timestamp=times)]
            for name in COST_TERMS:
                self.rec.send_columns(f"{map_name}/cost/{name}", indexes=index,
                                      columns=rr.Scalars.columns(scalars=values[name]))
        self._series.clear()

    def dropped(self, map_name: str, robot_id: str, log_time_s: float | None = None) -> None:
        """A robot dropped (liveliness): its entities are cleared from now on."""
        with self._lock:
            self._stamp(map_name, log_time_s)
            self.rec.log(f"{map_name}/robots/{robot_id}", self.rr.Clear(recursive=True))

    # --- robots and replies -------------------------------------------------------------------------------
    def goal(self, map_name: str, robot_id: str, goal: Goal, log_time_s: float | None = None) -> None:
        rr = self.rr
        with self._lock:
            self._stamp(map_name, log_time_s)
            self.rec.log(f"{map_name}/robots/{robot_id}/goal", rr.Points2D([goal.goal], colors=[[40, 200, 90]],
                                                                          radii=goal.robot_radius or
                                                                          self._radius.get(map_name, 0.1)))

    def pose(self, map_name: str, robot_id: str, pose: Any, radius: float | None = None,
             log_time_s: float | None = None) -> None:
        rr = self.rr
        with self._lock:
            self._stamp(map_name, log_time_s)
            self.rec.log(f"{map_name}/robots/{robot_id}/pose", rr.Points2D(
                [pose], radii=radius or self._radius.get(map_name, 0.1), colors=[[220, 40, 160]]))

    def path(self, update: PathUpdate, outcome: Any, log_time_s: float | None = None) -> None:
        """A robot's published path, its via points and the candidates it was chosen from."""
        self._plan(f"{update.map}/robots/{update.robot_id}", update.map, update.path, outcome, log_time_s,
                   label=f"{update.status} {update.reason}{' switched' if update.switched else ''}")

    def reply(self, reply: PlanReply, outcome: Any, log_time_s: float | None = None) -> None:
        self._plan(f"{reply.map}/queries", reply.map, reply.path, outcome, log_time_s, label=str(reply.status),
                   candidates=[c.path for c in reply.candidates], signatures=[c.homotopy for c in reply.candidates])

    def _plan(self, base: str, map_name: str, path: Any, outcome: Any, log_time_s: float | None, *, label: str,
              candidates: list | None = None, signatures: list | None = None) -> None:
        rr = self.rr
        if candidates is None:
            found = list(getattr(outcome, "candidates", None) or ())
            candidates = [getattr(c, "path", None) for c in found]
            signatures = [getattr(c, "homotopy", ()) for c in found]
        pairs = [(c, s) for c, s in zip(candidates, signatures or [()] * len(candidates), strict=False)
                 if c is not None and len(c)]
        if not pairs and outcome is not None and len(getattr(outcome, "initial_path", ())):
            pairs = [(outcome.initial_path, ())]  # no candidates known: the first route
        with self._lock:
            self._stamp(map_name, log_time_s)
            self.rec.log(f"{base}/path", rr.LineStrips2D([_xy(path)], colors=[[230, 30, 30]], labels=[label]))
            via = getattr(outcome, "via_points", None)
            self.rec.log(f"{base}/via_points", rr.Points2D(_xy(via), colors=[[250, 90, 40]],
                                                           radii=0.5 * self._radius.get(map_name, 0.1)))
            if pairs:
                self.rec.log(f"{base}/candidates", rr.LineStrips2D(
                    [_xy(c) for c, _ in pairs], class_ids=list(range(len(pairs))),
                    labels=[_label(sig) for _, sig in pairs]))

    def close(self) -> None:
        with self._lock:
            self._send_series()
            self.rec.flush()
            self.rec.disconnect()
