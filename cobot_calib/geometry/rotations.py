"""Rotations: axis–angle (Rodrigues), the rotation aligning two vectors [3.5], quaternions, the
rotation logarithm (rotation vectors, angles), ZYX Euler angles [4.8–4.10] and angle wrapping.

Quaternions, the logarithm and Euler angles go through :class:`scipy.spatial.transform.Rotation`;
the two closed forms below stay written out (:func:`rodrigues` is the formula the geometric
identification cites, :func:`rotation_aligning` needs its numerically safe branches).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from cobot_calib.geometry.vectors import orthonormal_basis, skew, unit

__all__ = ["rodrigues", "rotate_about_axis", "rotation_aligning", "quat_to_matrix", "matrix_to_quat", "rotation_log",
           "rotation_angle", "rotation_zyx", "euler_zyx", "wrap_angle", "TWO_PI"]

TWO_PI = 2.0 * np.pi


def rodrigues(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix of ``angle`` about unit ``axis`` (Rodrigues' formula)."""
    k = skew(unit(axis))
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def rotate_about_axis(v: np.ndarray, axis: np.ndarray, angle) -> np.ndarray:
    """Vectors ``v`` ``(..., 3)`` turned by ``angle`` (broadcast against ``v.shape[:-1]``) about
    the unit ``axis`` through the origin — Rodrigues' formula on the vectors,
    ``v cos φ + (a × v) sin φ + a (a · v)(1 − cos φ)``, without building matrices."""
    v = np.asarray(v, dtype=float)
    a = np.asarray(axis, dtype=float)
    ang = np.asarray(angle, dtype=float)[..., None]
    return v * np.cos(ang) + np.cross(a, v) * np.sin(ang) + a * (v @ a)[..., None] * (1 - np.cos(ang))


def rotation_aligning(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation R with ``R a ∥ b`` (METHOD.md eq. 3.5, numerically safe).

    Eq. 3.5 is ``R = I + [v]x + (1 − cos φ)[v]x²/‖v‖²`` with ``v = a × b``, ``cos φ = a · b``;
    for ``cos φ > 0`` it is evaluated as ``I + [v]x + [v]x²/(1 + cos φ)`` (no 0/0 at φ ≈ 0);
    otherwise as Rodrigues with axis ``v/‖v‖`` and ``φ = atan2(‖v‖, cos φ)``, accurate up to
    φ = π. Exactly antiparallel vectors get a half-turn about a perpendicular axis.
    """
    a, b = unit(a), unit(b)
    v = np.cross(a, b)
    c = float(a @ b)
    if c > 0:
        k = skew(v)
        return np.eye(3) + k + (k @ k) / (1.0 + c)
    s = float(np.linalg.norm(v))
    if s < 1e-300:
        u, _ = orthonormal_basis(a)
        return 2.0 * np.outer(u, u) - np.eye(3)
    return rodrigues(v / s, np.arctan2(s, c))


def quat_to_matrix(q_xyzw: np.ndarray) -> np.ndarray:
    """Quaternion(s) ``(x, y, z, w)`` → rotation matrix/matrices (scipy Rotation)."""
    return Rotation.from_quat(np.asarray(q_xyzw, dtype=float)).as_matrix()


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrix/matrices → quaternion(s) ``(x, y, z, w)`` with w ≥ 0."""
    q = Rotation.from_matrix(np.asarray(R, dtype=float)).as_quat()
    return np.where(q[..., 3:4] < 0, -q, q)


def _stack_map(R: np.ndarray, fn, width: int) -> np.ndarray:
    """``fn`` (a scipy Rotation → ``(M, width)`` map) over a stack ``(..., 3, 3)``; NaN where a
    matrix is not finite (scipy refuses NaN)."""
    R = np.asarray(R, dtype=float)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"expected rotation matrices (..., 3, 3), got shape {R.shape}")
    flat = R.reshape(-1, 3, 3)
    out = np.full((len(flat), width), np.nan)
    ok = np.isfinite(flat).all(axis=(1, 2))
    if ok.any():
        out[ok] = fn(Rotation.from_matrix(flat[ok]))
    return out.reshape(R.shape[:-2] + (width,))


def rotation_log(R: np.ndarray) -> np.ndarray:
    """``log(R)`` as a rotation vector ``(..., 3)`` (axis × angle, angle in [0, π]) of rotation
    matrices ``(..., 3, 3)``; accurate for tiny angles (no ``acos`` of the trace). A matrix that
    is not quite orthonormal is first replaced by the nearest rotation (scipy); NaN in → NaN out."""
    return _stack_map(R, lambda r: r.as_rotvec(), 3)


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Rotation angle(s) in [0, π] of ``(..., 3, 3)``: ``‖log R‖`` (:func:`rotation_log`)."""
    return np.linalg.norm(rotation_log(R), axis=-1)


def rotation_zyx(angles: np.ndarray) -> np.ndarray:
    """``Rz(α) Ry(β) Rx(γ)`` from ZYX Euler angles ``(..., 3)`` = ``(α, β, γ)`` (rad) [4.8–4.10]
    (intrinsic z–y′–x″, the robot pendants' convention)."""
    a = np.asarray(angles, dtype=float)
    if a.shape[-1:] != (3,):
        raise ValueError(f"expected ZYX angles (..., 3), got shape {a.shape}")
    return Rotation.from_euler("ZYX", a.reshape(-1, 3)).as_matrix().reshape(a.shape[:-1] + (3, 3))


def euler_zyx(R: np.ndarray) -> np.ndarray:
    """ZYX Euler angles ``(α, β, γ)`` of ``R = Rz(α) Ry(β) Rx(γ)`` [4.8–4.10], ``(..., 3)``.

    In exact arithmetic ``α = atan2(n21, n11)``, ``β = asin(−n31)``, ``γ = atan2(n32, n33)``
    (1-based n_ij), with α, γ in (−π, π] and β in [−π/2, π/2]. At gimbal lock (|β| = π/2) only
    α ∓ γ is defined: then γ = 0 (scipy's choice, no warning)."""
    return _stack_map(R, lambda r: r.as_euler("ZYX", suppress_warnings=True), 3)


def wrap_angle(x: np.ndarray) -> np.ndarray:
    """Angles wrapped into **[−π, π)** (π itself maps to −π; the only interval used in the core).

    ``(x + π) mod 2π − π``, with one guard: for ``x`` a rounding step below an odd multiple of
    −π the float ``mod`` returns 2π instead of just under it, which would give +π; that case is
    mapped to −π, so the result is always inside the half-open interval."""
    w = (np.asarray(x, dtype=float) + np.pi) % TWO_PI - np.pi
    return np.where(w >= np.pi, w - TWO_PI, w)[()]
