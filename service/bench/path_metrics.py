"""Shape measures of a polyline that do not depend on how densely the polyline is sampled.

Planners hand back very different polylines: ours a densely sampled cubic spline, OMPL a dozen corners. The
pointwise discrete curvature of a polyline (turning angle over the local segment length) grows without bound
as a smooth curve is sampled more finely near a corner and is meaningless at a kink. What a robot of radius
``rr`` feels is the turning over a stretch of its own size, so the curvature here is the largest total
turning within any window of arc length ``w`` (the robot radius by default), divided by ``w``: it converges
to the true maximum curvature for a smooth curve sampled finer than ``w``, and a kink of angle ``theta``
reads as ``theta / w`` however the polyline around it is sampled.
"""

from __future__ import annotations

import numpy as np


def _clean(path: np.ndarray, scale: float) -> np.ndarray:
    """Drop repeated points (zero-length segments have no direction)."""
    path = np.asarray(path, dtype=float).reshape(-1, 2)
    if len(path) < 2:
        return path
    step = np.hypot(*np.diff(path, axis=0).T)
    keep = np.r_[True, step > 1e-12 * scale]
    return path[keep]


def max_curvature(path: np.ndarray, window: float) -> float:
    """Largest turning per arc length over any window of length ``window`` (1 / length units); 0 if straight."""
    if not window > 0:
        raise ValueError("window must be > 0")
    p = _clean(path, max(window, float(np.ptp(np.asarray(path, float).reshape(-1, 2), axis=0).max(initial=0.0))))
    if len(p) < 3:
        return 0.0
    d = np.diff(p, axis=0)
    seg = np.hypot(*d.T)
    heading = np.arctan2(d[:, 1], d[:, 0])
    turn = np.abs(np.angle(np.exp(1j * np.diff(heading))))  # at interior vertices 1..n-2
    s = np.cumsum(seg)[:-1]  # arc length at each interior vertex
    cum = np.r_[0.0, np.cumsum(turn)]
    # Window [s_i, s_i + w] starting at each interior vertex: turning of the vertices inside it.
    end = np.searchsorted(s, s + window, side="right")
    total = cum[end] - cum[np.arange(len(s))]
    return float(total.max() / window)
