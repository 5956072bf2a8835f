"""Analytic Jacobians, vectorised over samples.

- :func:`point_jacobian` / :func:`frame_jacobian`: geometric Jacobians w.r.t. the joint
  variables q (for IK and null-space motion, [3.18]).
- :func:`identification_jacobian`: derivatives of the tool points w.r.t. every DH parameter,
  every tool-point coordinate and the six base parameters — the Jacobian of the identification
  objective [4.5] (METHOD.md §5).

Each DH parameter acts on the chain as an elementary screw, so its column is the screw's
velocity at the point: a rotation about unit axis ``u`` through ``c`` gives ``u × (p − c)``,
a translation along ``u`` gives ``u``.
- standard DH ``Rz(θ) Tz(d) Tx(a) Rx(α)``: θ → rot(z_{i-1}, o_{i-1}); d → z_{i-1};
  a → x_i; α → rot(x_i, o_i).
- modified DH ``Rx(α) Tx(a) Rz(θ) Tz(d)``: α → rot(x_{i-1}, o_{i-1}); a → x_{i-1};
  θ → rot(z_i, o_i); d → z_i.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from cobot_calib.geometry import skew
from cobot_calib.kinematics.fk import Frames, as_joint_array, frames
from cobot_calib.kinematics.model import RobotModel


def _joint_screws(model: RobotModel, fr: Frames):
    """Axis directions and points of the joint motions, each ``(n, N, 3)``."""
    if model.convention == "standard_dh":
        return fr.z[:-1], fr.o[:-1]
    return fr.z[1:], fr.o[1:]


def _points_from_frames(fr: Frames, pts: np.ndarray) -> np.ndarray:
    """World tool points ``(N, k, 3)`` from the last frame."""
    x, y, z, o = fr.x[-1], fr.y[-1], fr.z[-1], fr.o[-1]
    return (o[:, None] + pts[None, :, 0, None] * x[:, None] + pts[None, :, 1, None] * y[:, None]
            + pts[None, :, 2, None] * z[:, None])


def point_jacobian(model: RobotModel, q, point_index: int = 0) -> np.ndarray:
    """``(N, 3, n)``: ∂p/∂q of tool point ``point_index`` in the world frame."""
    q = as_joint_array(model, q)
    fr = frames(model, q)
    p = _points_from_frames(fr, model.tool_points[point_index:point_index + 1])[:, 0]
    u, c = _joint_screws(model, fr)
    cols = np.cross(u, p[None] - c)
    prism = model.prismatic
    cols[prism] = u[prism]
    return np.moveaxis(cols, 0, -1)


def frame_jacobian(model: RobotModel, q) -> np.ndarray:
    """``(N, 6, n)`` geometric Jacobian of the tool frame origin: rows (v; ω), world frame."""
    q = as_joint_array(model, q)
    fr = frames(model, q)
    T_lt = model.T_last_tool
    p = fr.o[-1] + T_lt[0, 3] * fr.x[-1] + T_lt[1, 3] * fr.y[-1] + T_lt[2, 3] * fr.z[-1]
    u, c = _joint_screws(model, fr)
    lin = np.cross(u, p[None] - c)
    ang = u.copy()
    prism = model.prismatic
    lin[prism] = u[prism]
    ang[prism] = 0.0
    return np.moveaxis(np.concatenate([lin, ang], axis=-1), 0, -1)


def so3_left_jacobian(phi: np.ndarray) -> np.ndarray:
    """Left Jacobian of SO(3) at rotation vector ``phi``: ``exp(φ+δ) ≈ exp(J_l δ) exp(φ)``."""
    phi = np.asarray(phi, dtype=float)
    th = np.linalg.norm(phi)
    K = skew(phi)
    if th < 1e-6:
        return np.eye(3) + 0.5 * K + K @ K / 6.0
    return np.eye(3) + (1 - np.cos(th)) / th**2 * K + (th - np.sin(th)) / th**3 * (K @ K)


def identification_jacobian(model: RobotModel, q) -> tuple[np.ndarray, np.ndarray]:
    """Tool points and their identification Jacobian.

    Returns ``(p, J)`` with ``p`` of shape ``(N, k, 3)`` (world frame) and ``J`` of shape
    ``(N, k, 3, P)``, columns ordered as :meth:`RobotModel.parameter_names`
    (4 DH per joint, 3 per tool point, 6 base: translation then rotation vector).
    """
    q = as_joint_array(model, q)
    N, n = q.shape
    k = model.n_tool_points
    fr = frames(model, q)
    p = _points_from_frames(fr, model.tool_points)  # (N, k, 3)
    P = 4 * n + 3 * k + 6
    J = np.empty((N, k, 3, P))
    pk = p[None]  # (1, N, k, 3)

    def rot(u, c):  # u, c: (n, N, 3) -> (n, N, k, 3)
        return np.cross(u[:, :, None, :], pk - c[:, :, None, :])

    def trans(u):
        return np.broadcast_to(u[:, :, None, :], (n, N, k, 3))

    if model.convention == "standard_dh":
        cols = {"a": trans(fr.x[1:]), "alpha": rot(fr.x[1:], fr.o[1:]),
                "d": trans(fr.z[:-1]), "theta": rot(fr.z[:-1], fr.o[:-1])}
    else:
        cols = {"a": trans(fr.x[:-1]), "alpha": rot(fr.x[:-1], fr.o[:-1]),
                "d": trans(fr.z[1:]), "theta": rot(fr.z[1:], fr.o[1:])}
    for j, key in enumerate(("a", "alpha", "d", "theta")):
        J[..., j: 4 * n: 4] = np.moveaxis(cols[key], 0, -1)
    # tool points: dp_j / dt_j = R_world_last (columns x_n, y_n, z_n); zero for the others
    J[..., 4 * n: 4 * n + 3 * k] = 0.0
    R_last = np.stack([fr.x[-1], fr.y[-1], fr.z[-1]], axis=-1)  # (N, 3, 3)
    for j in range(k):
        J[:, j, :, 4 * n + 3 * j: 4 * n + 3 * j + 3] = R_last
    # base: p_w = R(r) p_b + t  ->  dp/dt = I, dp/dr = -[R p_b]x J_l(r)
    t = model.T_world_base[:3, 3]
    rv = Rotation.from_matrix(model.T_world_base[:3, :3]).as_rotvec()
    Jl = so3_left_jacobian(rv)
    J[..., P - 6: P - 3] = np.eye(3)
    J[..., P - 3:] = -skew(p - t) @ Jl                  # p − t = R p_b
    return p, J
