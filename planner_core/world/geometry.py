"""Exact distance primitives between points, segments and circles (vectorised)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points ``p`` to segments ``a-b`` (all (M, 2), broadcast row by row)."""
    ab = b - a
    ap = p - a
    denom = np.einsum("ij,ij->i", ab, ab)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(denom > 0, np.einsum("ij,ij->i", ap, ab) / denom, 0.0)
    t = np.clip(t, 0.0, 1.0)
    closest = a + t[:, None] * ab
    return np.hypot(*(p - closest).T)


def polyline_length(path: np.ndarray) -> float:
    """Total length of a polyline (M, 2)."""
    if len(path) < 2:
        return 0.0
    return float(np.hypot(*np.diff(path, axis=0).T).sum())


def split_long_segments(a: np.ndarray, b: np.ndarray, max_len: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cut segments longer than ``max_len`` into equal pieces.

    Returns the pieces' ends and, for each piece, the index of the segment it came from; the minimum of a
    distance over the pieces is the exact minimum over the segment.
    """
    lengths = np.hypot(*(b - a).T)
    pieces = np.maximum(1, np.ceil(lengths / max_len)).astype(np.int64)
    owner = np.repeat(np.arange(len(a)), pieces)
    first = np.cumsum(pieces) - pieces
    k = np.arange(len(owner)) - first[owner]
    frac0 = (k / pieces[owner])[:, None]
    frac1 = ((k + 1) / pieces[owner])[:, None]
    d = (b - a)[owner]
    return a[owner] + frac0 * d, a[owner] + frac1 * d, owner


@dataclass(frozen=True)
class PathPosition:
    """Where a point is along a polyline: its nearest segment, the fraction along it, and the arc length."""

    segment: int
    t: float
    s: float
    point: np.ndarray


def nearest_on_path(path: np.ndarray, point: np.ndarray) -> PathPosition:
    """The point of the polyline ``path`` (M >= 2, 2) nearest to ``point``: how a robot finds its place on a
    path it is handed (the one path follower of the demo, the benchmarks and the living world)."""
    path = np.asarray(path, dtype=float)
    point = np.asarray(point, dtype=float)
    seg = path[1:] - path[:-1]
    sq = np.einsum("ij,ij->i", seg, seg)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(sq > 0, np.einsum("ij,ij->i", point - path[:-1], seg) / sq, 0.0)
    t = np.clip(t, 0.0, 1.0)
    near = path[:-1] + t[:, None] * seg
    k = int(np.argmin(np.hypot(*(near - point).T)))
    lengths = np.sqrt(sq)
    return PathPosition(k, float(t[k]), float(lengths[:k].sum() + t[k] * lengths[k]), near[k])


def point_at_arc(path: np.ndarray, s: float) -> np.ndarray:
    """The point at arc length ``s`` along ``path`` (clamped to its ends)."""
    path = np.asarray(path, dtype=float)
    lengths = np.hypot(*np.diff(path, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    s = min(max(float(s), 0.0), float(cum[-1]))
    k = min(int(np.searchsorted(cum, s, side="right")) - 1, len(lengths) - 1)
    f = (s - cum[k]) / lengths[k] if lengths[k] > 0 else 1.0
    return path[k] + f * (path[k + 1] - path[k])
