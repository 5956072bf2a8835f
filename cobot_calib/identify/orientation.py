"""Orientation residuals e_R [4.4] for the identification (METHOD.md §0, §5): the measured
orientation of a tool rigid body against the model's last-frame orientation.

A Motive rigid body's axes are arbitrary, so its rotation in the last joint frame,
``X = R_n_body``, is a nuisance. It is eliminated by variable projection: for the current
parameters it is the closed-form least-squares solution (the chordal mean of
``R_world_n(q_i)ᵀ R_i``, :func:`body_rotation`), and the residual Jacobian is projected onto the
orthogonal complement of the three directions X absorbs (Kaufman's form of the reduced
problem) — so the orientation rows inform only what a constant body rotation cannot explain,
and the identifiability analysis sees exactly that.

Residual of sample i: ``e_i = log(R̂_i X R_iᵀ)`` (rotation vector in the model's world frame,
rad), ``R̂_i = R_world_n(q_i)``; its derivative by a parameter is the angular velocity of the
last frame under that parameter's elementary screw (``identification_jacobian``'s rotation
columns): θ_i, α_i turn about their joint / link axes, lengths and tool points do not turn it,
the base rotation vector turns it by ``J_l(r)``. Pure numpy / scipy.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from cobot_calib.kinematics.fk import as_joint_array, frames
from cobot_calib.kinematics.jacobian import so3_left_jacobian
from cobot_calib.kinematics.model import RobotModel

__all__ = ["orientation_jacobian", "body_rotation", "orientation_residuals"]


def orientation_jacobian(model: RobotModel, q) -> tuple[np.ndarray, np.ndarray]:
    """``(R, W)``: the last joint frame's world rotation ``(N, 3, 3)`` and the angular-velocity
    Jacobian ``(N, 3, P)`` of that rotation by every parameter (columns of
    :meth:`RobotModel.parameter_names`; world frame, left perturbation ``R → exp([ω]δ) R``)."""
    q = as_joint_array(model, q)
    N, n = q.shape
    fr = frames(model, q)
    P = len(model.parameter_names())
    W = np.zeros((N, 3, P))
    if model.convention == "standard_dh":
        alpha, theta = fr.x[1:], fr.z[:-1]
    else:
        alpha, theta = fr.x[:-1], fr.z[1:]
    W[..., 1: 4 * n: 4] = np.moveaxis(alpha, 0, -1)          # alpha_i
    W[..., 3: 4 * n: 4] = np.moveaxis(theta, 0, -1)          # theta_i
    rv = Rotation.from_matrix(model.T_world_base[:3, :3]).as_rotvec()
    W[..., P - 3:] = so3_left_jacobian(rv)                   # base rotation vector
    R = np.stack([fr.x[-1], fr.y[-1], fr.z[-1]], axis=-1)
    return R, W


def body_rotation(R_pred: np.ndarray, R_meas: np.ndarray) -> np.ndarray:
    """``X`` ``(3, 3)`` minimising ``Σ‖R_pred,i X − R_meas,i‖_F²``: the chordal mean of
    ``R_pred,iᵀ R_meas,i`` (:meth:`scipy.spatial.transform.Rotation.mean`)."""
    return Rotation.from_matrix(np.swapaxes(R_pred, 1, 2) @ R_meas).mean().as_matrix()


def orientation_residuals(model: RobotModel, q: np.ndarray, R_meas: np.ndarray, sigma: float
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted orientation residuals and their projected Jacobian for the samples with a
    measured rotation (``R_meas`` ``(N, 3, 3)``, NaN = none): ``r`` ``(3M,)`` = ``e_i/σ``,
    ``J`` ``(3M, P)`` (the body-rotation directions projected out, module docstring), and the
    body rotation ``X``. ``sigma``: 1σ of an orientation measurement (rad)."""
    R_meas = np.asarray(R_meas, float)
    ok = np.isfinite(R_meas).all(axis=(1, 2))
    P = len(model.parameter_names())
    if not ok.any():
        return np.zeros(0), np.zeros((0, P)), np.full((3, 3), np.nan)
    R, W = orientation_jacobian(model, np.asarray(q, float)[ok])
    X = body_rotation(R, R_meas[ok])
    RX = R @ X
    e = Rotation.from_matrix(RX @ np.swapaxes(R_meas[ok], 1, 2)).as_rotvec()       # (M, 3)
    J = W.reshape(-1, P)
    # X → X exp([δ]): e changes by (R̂ X) δ (to first order); project these 3 directions out
    B = RX.reshape(-1, 3)
    Q, _ = np.linalg.qr(B)
    J = J - Q @ (Q.T @ J)
    return e.reshape(-1) / sigma, J / sigma, X
