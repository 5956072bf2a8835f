"""Frames from the three calibration points and their repeatability (METHOD.md §7).

- {G} from p1, p2, p3 [3.14, 3.15] in each robot base, and robot to robot [3.12];
- the repeatability Δ_p, Δ_a between two estimates of a frame [4.7–4.12], with the ZYX Euler
  angles [4.8–4.10] of :func:`cobot_calib.geometry.euler_zyx` (``R = Rz(α) Ry(β) Rx(γ)``, the
  pendant's convention);
- the tool-centre frame from pendant and forward-kinematics poses [3.9, 3.10].

Frame names follow the project convention: ``T_a_b`` is ^aT_b, the pose of frame b expressed
in frame a (it maps b-coordinates to a-coordinates). The thesis writes the same matrix
H_a^b, so ``T_B1_G`` = H_{B1}^G = [X Y Z O; 0 0 0 1] with the axes and origin of {G} in {B1}.
Pure numpy / scipy, metres and radians.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from cobot_calib.apps.dualbase.multilateration import DegenerateGeometry
from cobot_calib.geometry import (euler_zyx, invert_transform, make_transform, rotation_angle,
                               rotation_zyx, unit, wrap_angle)

POINTS = ("p1", "p2", "p3")   # calibration points of the tool, in the order of [3.15]


def nominal_points(z1: float, z2: float, x3: float) -> np.ndarray:
    """Calibration points in {G} [3.15]: rows p1 = (0, 0, z1), p2 = (0, 0, z2), p3 = (x3, 0, 0)."""
    return np.array([[0.0, 0.0, z1], [0.0, 0.0, z2], [x3, 0.0, 0.0]])


def frame_from_points(p1: np.ndarray, p2: np.ndarray, p3: np.ndarray) -> np.ndarray:
    """Frame spanned by three points [3.14] (METHOD.md Note, replacing [3.16, 3.17]).

    ``Z = (p1 − p2)/‖·‖``; ``Y = Z × (p3 − p2)``, normalised; ``X = Y × Z``; the origin is the
    foot of the perpendicular from p3 on the line p1p2, ``O = p2 + ((p3 − p2)·Z) Z``.
    Returns ``[X Y Z O; 0 0 0 1]`` in the frame the points are expressed in.
    """
    p1, p2, p3 = (np.asarray(v, dtype=float) for v in (p1, p2, p3))
    try:
        z = unit(p1 - p2)
        y = unit(np.cross(z, p3 - p2))
    except ValueError:
        raise DegenerateGeometry("the three calibration points are collinear or coincide; "
                                 "they do not span a frame") from None
    x = np.cross(y, z)
    origin = p2 + ((p3 - p2) @ z) * z
    return make_transform(np.column_stack([x, y, z]), origin)


def frame_G_in_base(p_base: np.ndarray, p_G: np.ndarray) -> np.ndarray:
    """``T_B_G`` (= H_B^G [3.14]) from the measured points ``p_base`` (3, 3) in {B} and their
    nominal coordinates ``p_G`` (3, 3) in {G} [3.15].

    The construction of :func:`frame_from_points` gives a frame F both ways: ``T_B_F`` from the
    measured points and ``T_G_F`` from the nominal ones, so ``T_B_G = T_B_F · (T_G_F)⁻¹``. For
    the geometry of [3.15] with z1 > z2 and x3 > 0, ``T_G_F`` is the identity and F is {G}
    itself; the product keeps other sign choices correct as well.
    """
    return frame_from_points(*p_base) @ invert_transform(frame_from_points(*p_G))


def relative_transform(T_a_G: np.ndarray, T_b_G: np.ndarray) -> np.ndarray:
    """Robot to robot [3.12]: ``T_a_b = T_a_G · (T_b_G)⁻¹``, the pose of base b in base a.

    The thesis's ``H_{B2}^{B1} = H_{B2}^G · (H_{B1}^G)⁻¹`` is ``relative_transform(T_B2_G,
    T_B1_G)`` = ``T_B2_B1``: it maps B1-coordinates to B2-coordinates.
    """
    return T_a_G @ invert_transform(T_b_G)


def point_distances(p: np.ndarray) -> np.ndarray:
    """Distances ``[‖p1 − p2‖, ‖p2 − p3‖, ‖p1 − p3‖]`` of three points (3, 3)."""
    p = np.asarray(p, dtype=float)
    return np.linalg.norm(p[[0, 1, 0]] - p[[1, 2, 2]], axis=1)


def repeatability(T_1: np.ndarray, T_2: np.ndarray) -> tuple[float, float]:
    """Repeatability of a frame estimated from two groups of teach points [4.7–4.12].

    ``Δ_p = ‖O_1 − O_2‖`` (origins) and ``Δ_a = ‖(α, β, γ)_1 − (α, β, γ)_2‖`` with ZYX Euler
    angles (:func:`cobot_calib.geometry.euler_zyx`) and each difference wrapped to [−π, π)
    (:func:`cobot_calib.geometry.wrap_angle`; the norm does not depend on which end of the
    interval ±π goes to). Returns ``(Δ_p, Δ_a)`` in metres and radians.
    """
    dp = float(np.linalg.norm(T_1[:3, 3] - T_2[:3, 3]))
    da = float(np.linalg.norm(wrap_angle(euler_zyx(T_1[:3, :3]) - euler_zyx(T_2[:3, :3]))))
    return dp, da


def pose_zyx(position: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Homogeneous pose(s) from position(s) ``(..., 3)`` and ZYX Euler angles ``(..., 3)``."""
    return make_transform(rotation_zyx(angles), position)


def average_rotation(R: np.ndarray) -> np.ndarray:
    """Least-squares mean of rotations ``(N, 3, 3)``: the rotation nearest (Frobenius) to
    their sum, i.e. minimising ``Σ‖R − R_n‖²_F`` (``Rotation.mean``: the quaternion average,
    which minimises the same sum since ``‖R_a − R_b‖²_F = 8 (1 − (q_a·q_b)²)``)."""
    return Rotation.from_matrix(np.asarray(R, dtype=float)).mean().as_matrix()


@dataclass(frozen=True)
class ToolFrame:
    """Tool-centre frame ``T_E_T`` (tool in flange) [3.9, 3.10] and its per-pose residuals:
    ``position_residuals`` (N,) in m and ``angle_residuals`` (N,) in rad, each pose's
    ``(T_B_E)⁻¹ T_B_T`` against the mean."""

    T_E_T: np.ndarray
    position_residuals: np.ndarray
    angle_residuals: np.ndarray

    @property
    def position_rms(self) -> float:
        return float(np.sqrt(np.mean(self.position_residuals ** 2)))

    @property
    def angle_rms(self) -> float:
        return float(np.sqrt(np.mean(self.angle_residuals ** 2)))


def tool_frame(T_B_T: np.ndarray, T_B_E: np.ndarray) -> ToolFrame:
    """Tool-centre frame from N pendant poses ``T_B_T`` and forward-kinematics flange poses
    ``T_B_E`` (both (N, 4, 4), in the robot base).

    Each pose gives ``H_E^T = (H_B^E)⁻¹ H_B^T`` [3.9]; the least-squares average [3.10] is the
    mean rotation (:func:`average_rotation`) and the mean translation. The angle residual of a
    pose is the rotation angle of ``R̄ᵀ R_n``.
    """
    T_B_T = np.asarray(T_B_T, dtype=float).reshape(-1, 4, 4)
    T_B_E = np.asarray(T_B_E, dtype=float).reshape(-1, 4, 4)
    if len(T_B_T) != len(T_B_E) or len(T_B_T) == 0:
        raise ValueError(f"tool_frame: need as many pendant as FK poses (≥ 1), got "
                         f"{len(T_B_T)} and {len(T_B_E)}")
    X = invert_transform(T_B_E) @ T_B_T
    R = average_rotation(X[:, :3, :3])
    t = X[:, :3, 3].mean(axis=0)
    angles = rotation_angle(R.T @ X[:, :3, :3])
    return ToolFrame(make_transform(R, t), np.linalg.norm(X[:, :3, 3] - t, axis=1), angles)
