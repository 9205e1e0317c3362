"""Figures like the paper's: potential heat map, obstacles, Voronoi graph, initial and final spline."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PatchCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle as CirclePatch
from matplotlib.patches import Patch, Rectangle

from planner_core.optimisation.cost import potential_field
from planner_core.planner import PlanOutcome
from planner_core.world.obstacles import World

GRID_CELLS = 300
"""Heat-map cells along the scene's long side: fine enough to show each circle's well."""


def _grid(bounds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    xmin, ymin, xmax, ymax = (float(v) for v in bounds)
    step = max(xmax - xmin, ymax - ymin) / GRID_CELLS
    nx = max(2, round((xmax - xmin) / step))
    ny = max(2, round((ymax - ymin) / step))
    return np.linspace(xmin, xmax, nx), np.linspace(ymin, ymax, ny)


def _points(data: object) -> np.ndarray:
    return np.asarray(data if data is not None else [], float).reshape(-1, 2)


def _draw_field(fig: Figure, ax: Axes, world: World) -> None:
    bounds = np.asarray(world.bounds, float)
    xs, ys = _grid(bounds)
    image = ax.imshow(
        potential_field(world, xs, ys),
        extent=(bounds[0], bounds[2], bounds[1], bounds[3]),
        origin="lower",
        cmap="YlOrRd",
        interpolation="bilinear",
        zorder=0,
    )
    fig.colorbar(image, ax=ax, shrink=0.8, label="obstacle potential")
    size = bounds[2:] - bounds[:2]
    ax.add_patch(Rectangle(tuple(bounds[:2]), size[0], size[1], fill=False, edgecolor="k", linewidth=1.0, zorder=3))


def _draw_obstacles(ax: Axes, world: World) -> list[Artist]:
    circles = np.asarray(world.circles, float).reshape(-1, 3)
    if len(circles) == 0:
        return []
    filled = [CirclePatch((x, y), r) for x, y, r in circles]
    ax.add_collection(PatchCollection(filled, facecolor="0.35", edgecolor="0.15", linewidth=0.4, zorder=2))
    inflated = [CirclePatch((x, y), r + world.robot_radius) for x, y, r in circles]
    ax.add_collection(
        PatchCollection(inflated, facecolor="none", edgecolor="0.1", linestyle="--", linewidth=0.5, zorder=2)
    )
    return [
        Patch(facecolor="0.35", edgecolor="0.15", label="obstacles"),
        Line2D([], [], color="0.1", linestyle="--", linewidth=0.8, label="inflated by robot radius"),
    ]


def _draw_graph(ax: Axes, outcome: PlanOutcome) -> list[Artist]:
    if outcome.graph is None:
        return []
    segments = np.asarray(outcome.graph.segments(), float).reshape(-1, 2, 2)
    if len(segments) == 0:
        return []
    ax.add_collection(LineCollection(segments, colors="tab:blue", linewidths=0.8, alpha=0.9, zorder=3))
    return [Line2D([], [], color="tab:blue", linewidth=0.8, label="Voronoi graph")]


def _draw_paths(ax: Axes, outcome: PlanOutcome) -> list[Artist]:
    handles: list[Artist] = []
    initial, via, final = _points(outcome.initial_path), _points(outcome.via_points), _points(outcome.path)
    if len(initial):
        handles += ax.plot(*initial.T, color="tab:purple", ls=":", lw=1.6, zorder=4, label="initial path")
    if len(final):
        handles += ax.plot(*final.T, color="tab:green", lw=2.0, zorder=5, label="final path")
    if len(via):
        handles += ax.plot(*via.T, "o", color="tab:green", mec="k", ms=5, zorder=6, label="via points")
    elif outcome.history:  # no accepted spline: show where the optimisation ended (e.g. in a potential well)
        last = _points(outcome.history[-1].via_points)
        handles += ax.plot(*last.T, "x", color="tab:red", mew=2, ms=7, zorder=6, ls="none",
                           label="last iterate's via points (rejected)")
    return handles


def _endpoints(outcome: PlanOutcome, start: Sequence[float] | None, goal: Sequence[float] | None):
    """Start and goal as given, else the ends of whichever path the outcome has."""
    line = next((p for p in (_points(outcome.path), _points(outcome.initial_path)) if len(p)), None)
    start_pt = np.asarray(start, float) if start is not None else (line[0] if line is not None else None)
    goal_pt = np.asarray(goal, float) if goal is not None else (line[-1] if line is not None else None)
    return start_pt, goal_pt


def _frame(ax, bounds: np.ndarray, handles: list, start, goal, title: str) -> None:  # noqa: ANN001
    """Start, goal, the workspace as limits, the title and the legend below the axes."""
    if start is not None:
        handles += ax.plot(*start, "s", color="tab:cyan", mec="k", ms=9, zorder=7, label="start")
    if goal is not None:
        handles += ax.plot(*goal, "*", color="gold", mec="k", ms=14, zorder=7, label="goal")
    ax.set_xlim(bounds[0], bounds[2])
    ax.set_ylim(bounds[1], bounds[3])
    ax.set_aspect("equal")
    ax.set_title(title)
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.07), ncol=4, fontsize=8)


def plot_outcome(
    world: World,
    outcome: PlanOutcome,
    path_png: str | Path,
    *,
    title: str = "",
    start: Sequence[float] | None = None,
    goal: Sequence[float] | None = None,
) -> Path:
    """Write the figure of one plan to ``path_png`` (parents created) and return its path."""
    bounds = np.asarray(world.bounds, float)
    width, height = bounds[2] - bounds[0], bounds[3] - bounds[1]
    # A bare Agg figure, not pyplot: no global backend switch, safe to call from worker threads.
    fig = Figure(figsize=(10.0, float(np.clip(10.0 * height / width, 3.0, 12.0)) + 0.8), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.subplots()

    _draw_field(fig, ax, world)
    handles = _draw_obstacles(ax, world) + _draw_graph(ax, outcome) + _draw_paths(ax, outcome)
    start_pt, goal_pt = _endpoints(outcome, start, goal)
    status = getattr(outcome.status, "value", str(outcome.status))
    head = f"{title} - " if title else ""
    heading = f"{head}{outcome.method}: {status} ({outcome.iterations} iterations)"
    _frame(ax, bounds, handles, start_pt, goal_pt, heading)

    out = Path(path_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, bbox_inches="tight")
    return out


_PATH_COLOURS = ("tab:green", "tab:blue", "tab:orange", "tab:red", "tab:purple", "tab:brown", "tab:pink")


def plot_paths(
    world: World,
    paths: Mapping[str, np.ndarray],
    path_png: str | Path,
    *,
    title: str = "",
    start: Sequence[float] | None = None,
    goal: Sequence[float] | None = None,
    shortest: np.ndarray | None = None,
    widest: np.ndarray | None = None,
) -> Path:
    """Several planners' paths on one figure (the benchmark's), with the exact shortest path and the
    widest (maximum-clearance) route as references; no heat map, so the paths stay readable."""
    bounds = np.asarray(world.bounds, float)
    width, height = bounds[2] - bounds[0], bounds[3] - bounds[1]
    fig = Figure(figsize=(9.0, float(np.clip(9.0 * height / width, 3.0, 11.0)) + 0.8), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.add_patch(Rectangle(tuple(bounds[:2]), width, height, fill=False, edgecolor="k", linewidth=1.0, zorder=3))
    handles = _draw_obstacles(ax, world)
    if widest is not None and len(widest):
        handles += ax.plot(*_points(widest).T, color="0.55", ls=":", lw=1.4, zorder=4, label="widest route")
    if shortest is not None and len(shortest):
        handles += ax.plot(*_points(shortest).T, color="k", ls="--", lw=1.2, zorder=4, label="exact shortest")
    for k, (name, path) in enumerate(paths.items()):
        pts = _points(path)
        if len(pts):
            handles += ax.plot(*pts.T, color=_PATH_COLOURS[k % len(_PATH_COLOURS)], lw=1.8, zorder=5, label=name)
    _frame(ax, bounds, handles, start, goal, title)
    out = Path(path_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, bbox_inches="tight")
    return out
