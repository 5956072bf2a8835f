"""Straight-line Cartesian interpolation with closed-form IK at every step [1.10–1.11,
2.18–2.20] (METHOD.md §8): the interpolated points, the waypoint and segment solvers.
Metres and radians."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cobot_calib.geometry import make_transform
from cobot_calib.kinematics.ik_aubo import follow_path, ik, nearest_solution
from cobot_calib.kinematics.model import RobotModel


class Unreachable(ValueError):
    """A waypoint or an interpolated pose has no valid IK solution; ``key`` names it in the
    plan file (e.g. ``screws.5``)."""

    def __init__(self, message: str, key: str):
        super().__init__(message)
        self.key = key


def straight_line(P_s: np.ndarray, P_g: np.ndarray, step: float) -> np.ndarray:
    """``(N + 1, 3)`` points ``p_i = P_s + (P_g − P_s)·i/N``, ``N = ⌈L / step⌉`` [2.18–2.20]
    (the closed form; METHOD.md §8 notes the thesis's recurrence accumulates wrongly)."""
    P_s, P_g = np.asarray(P_s, float), np.asarray(P_g, float)
    N = max(1, int(math.ceil(np.linalg.norm(P_g - P_s) / step - 1e-12)))
    return P_s + (P_g - P_s) * (np.arange(N + 1) / N)[:, None]


def poses(points: np.ndarray, R: np.ndarray) -> np.ndarray:
    """``(N, 4, 4)`` tool poses at ``points`` with fixed orientation ``R``."""
    return make_transform(np.broadcast_to(R, (len(points), 3, 3)), points)


def format_mm(p) -> str:
    """A point in millimetres for messages: ``(x, y, z) mm``."""
    return "(" + ", ".join(f"{1000 * v:.1f}" for v in p) + ") mm"


def solve_waypoint(model: RobotModel, p: np.ndarray, R: np.ndarray, reference: np.ndarray,
                   label: str, key: str, weights=None) -> np.ndarray:
    """The IK solution [1.10–1.11] at one waypoint nearest ``reference``; raises
    :class:`Unreachable` naming the waypoint."""
    res = ik(model, poses(np.asarray(p, float)[None], R), q6_singular=reference[5])
    k, q, _ = nearest_solution(res.q[0], res.valid[0], reference, model, weights)
    if k < 0:
        why = "no IK solution" if not np.isfinite(res.q[0]).all(-1).any() else "no IK solution within the joint limits"
        raise Unreachable(f"{label} at {format_mm(p)} is out of reach of {model.name} with the fixed "
                          f"tool orientation ({why})", key)
    return q


@dataclass
class LinePath:
    """Straight-line result of one segment: Cartesian targets, joint path, IK branches."""

    points: np.ndarray
    q: np.ndarray
    branch: np.ndarray


def plan_line(model: RobotModel, P_s, P_g, R: np.ndarray, q_start: np.ndarray, step: float,
              label: str, key: str, weights=None) -> LinePath:
    """Straight-line Cartesian interpolation [2.18–2.20] with IK at every step, each step
    taking the solution nearest the previous configuration (METHOD.md §8). All steps of the
    segment are solved in one vectorised IK call."""
    pts = straight_line(P_s, P_g, step)
    res = ik(model, poses(pts, R), q6_singular=q_start[5])
    q, branch, fail = follow_path(res, q_start, model, weights)
    if fail >= 0:
        raise Unreachable(f"{label}: step {fail} of {len(pts) - 1} at {format_mm(pts[fail])} has no IK "
                          f"solution within the joint limits", key)
    return LinePath(pts, q, branch)
