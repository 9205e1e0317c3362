"""rerun views of a map: obstacles, the Voronoi graph, candidates by class, splines, poses and cost terms.

Everything is logged on two timelines: ``iteration`` (a per-map sequence that advances with every
optimisation iteration) and ``log_time`` (wall clock, or the recorded time in a replay). Modes:
``spawn`` (start a viewer), ``save:FILE.rrd`` (headless), ``connect:ADDR`` (a running viewer), ``off``.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np

from schemas import Goal, IterationMessage, PathUpdate, PlanReply

COST_TERMS = ("T", "R", "L", "A", "total")
VIEW_MODES = "spawn | save:FILE.rrd | connect:ADDR | off"


def parse_mode(mode: str) -> tuple[str, str]:
    """``'save:x.rrd'`` -> ``('save', 'x.rrd')``; ValueError names the accepted forms."""
    kind, _, arg = mode.partition(":")
    if kind in ("off", "spawn") and not arg:
        return kind, ""
    if kind in ("save", "connect") and (arg or kind == "connect"):
        return kind, arg
    raise ValueError(f"--rerun {mode!r}: expected {VIEW_MODES}")


def open_views(mode: str, app_id: str = "splinenav", recording_id: str | None = None) -> Views | None:
    """A ``Views`` on a new rerun recording stream for ``mode``, or None for ``off``."""
    kind, arg = parse_mode(mode)
    if kind == "off":
        return None
    import rerun as rr

    rec = rr.RecordingStream(app_id, recording_id=recording_id)
    if kind == "save":
        rec.save(arg)
    elif kind == "spawn":
        rec.spawn()
    else:
        rec.connect_grpc(arg or None)
    return Views(rec)


def _xy(points: Any) -> np.ndarray:
    return np.asarray(points if points is not None else [], dtype=float).reshape(-1, 2)


def _label(signature: Any) -> str:
    """A class as text: winding numbers by reference circle, ``straight`` for the empty signature."""
    sig = [(str(ref), int(m)) for ref, m in (signature or ())]
    text = " ".join(f"{ref}:{m:+d}" for ref, m in sig[:6]) + (" ..." if len(sig) > 6 else "")
    return text or "straight"


class Views:
    """Logs map state to one rerun recording stream (thread-safe: several map workers log here)."""

    def __init__(self, rec: Any) -> None:
        import rerun as rr

        self.rr, self.rec = rr, rec
        self._lock = threading.Lock()
        self._seq: dict[str, int] = {}
        self._radius: dict[str, float] = {}

    def _stamp(self, map_name: str, log_time_s: float | None) -> None:
        self.rec.set_time("iteration", sequence=self._seq.get(map_name, 0))
        self.rec.set_time("log_time", timestamp=time.time() if log_time_s is None else log_time_s)

    # --- the world ----------------------------------------------------------------------------------------
    def world(self, map_name: str, world: Any, graph: Any, log_time_s: float | None = None) -> None:
        """Obstacles as circles and the Voronoi graph's edges."""
        rr = self.rr
        self._radius[map_name] = float(world.robot_radius)
        with self._lock:
            self._stamp(map_name, log_time_s)
            b = np.asarray(world.bounds, float)
            self.rec.log(f"{map_name}/bounds", rr.LineStrips2D(
                [[[b[0], b[1]], [b[2], b[1]], [b[2], b[3]], [b[0], b[3]], [b[0], b[1]]]], colors=[[120, 120, 120]]))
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
            for name in COST_TERMS:
                self.rec.log(f"{msg.map}/cost/{name}", rr.Scalars(float(getattr(msg.cost, name))))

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
            self.rec.flush()
            self.rec.disconnect()
