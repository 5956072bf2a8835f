"""Lines: closest points of two lines and their common normal (the DH construction [2.1–2.4])."""
from __future__ import annotations

import numpy as np

from cobot_calib.geometry.vectors import unit

__all__ = ["PARALLEL_TOL", "closest_points_of_lines", "common_normal"]

PARALLEL_TOL = 1e-9  # |sin| below which two directions count as parallel


def closest_points_of_lines(p1, d1, p2, d2, tol: float = PARALLEL_TOL):
    """Closest points of two lines ``p1 + s d1`` and ``p2 + t d2``.

    Returns ``(c1, c2, parallel)``. For (near-)parallel lines the common normal is not unique;
    then ``c1 = p1`` and ``c2`` is the foot of ``p1`` on the second line, and ``parallel`` is True.
    """
    p1, d1, p2, d2 = (np.asarray(v, dtype=float) for v in (p1, d1, p2, d2))
    d1, d2 = unit(d1), unit(d2)
    w0 = p1 - p2
    b = d1 @ d2
    denom = 1.0 - b * b
    if np.sqrt(max(denom, 0.0)) < tol:
        c2 = p2 + (w0 @ d2) * d2
        return p1.copy(), c2, True
    d = d1 @ w0
    e = d2 @ w0
    s = (b * e - d) / denom
    t = (e - b * d) / denom
    return p1 + s * d1, p2 + t * d2, False


def common_normal(p1, d1, p2, d2, tol: float = PARALLEL_TOL):
    """Common normal of two lines: ``(foot1, foot2, direction, distance, kind)``.

    ``kind`` is ``"skew"``, ``"intersecting"`` (direction = d1 × d2) or ``"parallel"``
    (direction from the foot of ``p1`` on line 2; undefined and returned as NaN when the lines
    coincide).
    """
    c1, c2, parallel = closest_points_of_lines(p1, d1, p2, d2, tol)
    v = c2 - c1
    dist = float(np.linalg.norm(v))
    if parallel:
        direction = v / dist if dist > tol else np.full(3, np.nan)
        return c1, c2, direction, dist, "parallel"
    scale = max(1.0, float(np.linalg.norm(c1)), float(np.linalg.norm(c2)))
    if dist <= tol * scale:
        return c1, c1.copy(), unit(np.cross(d1, d2)), 0.0, "intersecting"
    return c1, c2, v / dist, dist, "skew"
