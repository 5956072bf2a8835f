"""Pose errors [4.3, 4.4] between two stacks of homogeneous transforms (METHOD.md §0):
``e_p = p̂ − p`` and ``e_R = log(R̂ Rᵀ)`` (a rotation vector, via scipy's ``Rotation``)."""
from __future__ import annotations

import numpy as np

from cobot_calib.geometry import rotation_log

__all__ = ["pose_error", "pose_errors", "CHORD_MAX_ANGLE"]

CHORD_MAX_ANGLE = 2.0   # rad: above, the chord's asin amplifies rounding (×3.7 at 2 rad, ×28 at 3)


def pose_error(T_hat: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position error ``e_p = p̂ − p`` [4.3] (m) and rotation error ``e_R = log(R̂ Rᵀ)`` [4.4]
    (rotation vector, rad, in the world frame) of ``T_hat`` against ``T``; both ``(..., 4, 4)``,
    broadcast; each result ``(..., 3)``. NaN poses give NaN errors."""
    T_hat = np.asarray(T_hat, dtype=float)
    T = np.asarray(T, dtype=float)
    e_p = T_hat[..., :3, 3] - T[..., :3, 3]
    e_R = rotation_log(T_hat[..., :3, :3] @ np.swapaxes(T[..., :3, :3], -1, -2))
    return e_p, e_R


def pose_errors(T_hat: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The sizes of :func:`pose_error`: ``(‖e_p‖ (m), ‖e_R‖ (rad, the rotation angle in
    [0, π]))``, each of the broadcast shape ``(...)``.

    ‖e_R‖ comes from the chord: for rotations ``‖R̂ − R‖_F = ‖R̂Rᵀ − I‖_F = 2√2 sin(θ/2)``, so
    ``θ = 2 asin(‖R̂ − R‖_F / √8)`` — the same angle as ``‖log(R̂Rᵀ)‖``, as accurate for small
    angles and ~20× cheaper (the IK checks every branch of every pose). Above
    :data:`CHORD_MAX_ANGLE`, where asin loses digits, it is ``‖log(R̂Rᵀ)‖`` itself."""
    T_hat = np.asarray(T_hat, dtype=float)
    T = np.asarray(T, dtype=float)
    dp = np.linalg.norm(T_hat[..., :3, 3] - T[..., :3, 3], axis=-1)
    chord = np.linalg.norm(T_hat[..., :3, :3] - T[..., :3, :3], axis=(-2, -1))
    angle = np.asarray(2.0 * np.arcsin(np.minimum(chord / np.sqrt(8.0), 1.0)))
    large = angle > CHORD_MAX_ANGLE
    if large.any():
        R_hat, R = np.broadcast_arrays(T_hat[..., :3, :3], T[..., :3, :3])
        angle[large] = np.linalg.norm(rotation_log(R_hat[large] @ np.swapaxes(R[large], -1, -2)), axis=-1)
    return dp, angle[()]
