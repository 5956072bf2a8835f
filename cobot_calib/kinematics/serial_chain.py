"""A serial chain of joints given by their fixed origins and axes (as in a URDF) → DH model.

Pure maths: the joints come as :class:`ChainJoint` records (the URDF reader in
:mod:`cobot_calib.io.urdf` builds them); every moving joint's axis line at q = 0 in the base link
gives the DH model through :func:`cobot_calib.kinematics.dh.model_from_axes` [2.1–2.5]; the fixed
offsets end up in ``T_world_base`` (DH frame 0 in the chain's base link) and in ``T_last_tool``
/ the tool point (the tip link in DH frame n). So FK of the model equals the chain's FK.

The way back — a calibrated DH model onto the same chain, for a drop-in calibrated URDF — is
:func:`calibrate_chain`. It rests on the *joint frames* ``F_i`` (:func:`joint_frames`): the
frame of body *i* with z on joint axis *i*, ``F_i = (frames before joint i) · Rz(θ_i + q_i) ·
Tz(d_i)`` — standard DH [2.15–2.17] ``F_i = ^0T_{i-1} Rz Tz`` (frame *i* without its
``Tx(a_i) Rx(α_i)``), modified DH [1.1] ``F_i = ^0T_i``. The exact standard ↔ modified
conversion leaves every ``F_i`` unchanged, and ``F_i`` depends only on the parameters of rows
≤ *i* in either convention.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cobot_calib.errors import InputError
from cobot_calib.geometry import invert_transform, make_transform, unit
from cobot_calib.kinematics.dh import convert, dh_transform, model_from_axes, rot_x, rot_z, trans
from cobot_calib.kinematics.model import RobotModel

CONTINUOUS_LIMIT = np.pi


@dataclass(frozen=True)
class ChainJoint:
    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray  # 4x4 parent link -> joint frame
    axis: np.ndarray
    lower: float
    upper: float
    velocity: float | None
    effort: float | None = None


def chain(joints: dict[str, ChainJoint], base_link: str, tip_link: str, file=None) -> list[ChainJoint]:
    """Joints from ``base_link`` to ``tip_link`` in order."""
    out = []
    link = tip_link
    while link != base_link:
        if link not in joints:
            raise InputError(f"no chain from '{base_link}' to '{tip_link}' (link '{link}' has no parent joint)",
                             file=file, key="urdf.base_link / urdf.tip_link")
        out.append(joints[link])
        link = joints[link].parent
    return out[::-1]


def axes_at_zero(ch: list[ChainJoint]):
    """Axis points, directions and types of the moving joints, and the tip pose, at q = 0."""
    T = np.eye(4)
    pts, dirs, moving = [], [], []
    for j in ch:
        T = T @ j.origin
        if j.type != "fixed":
            pts.append(T[:3, 3].copy())
            dirs.append(unit(T[:3, :3] @ j.axis))
            moving.append(j)
    return np.array(pts), np.array(dirs), moving, T


def model_from_chain(ch: list[ChainJoint], name: str, convention: str = "standard_dh") -> RobotModel:
    """DH model of a serial chain of joints (in order from the base link) with FK equal to the
    chain's: every moving joint's axis line at q = 0 → :func:`model_from_axes` [2.1–2.5]."""
    pts, dirs, moving, T_tip = axes_at_zero(ch)
    if not moving:
        raise ValueError("the chain has no moving joint")
    n = len(moving)
    template = RobotModel(
        name=name, convention=convention,
        joint_names=[j.name for j in moving],
        joint_types=["prismatic" if j.type == "prismatic" else "revolute" for j in moving],
        a=np.zeros(n), alpha=np.zeros(n), d=np.zeros(n), theta=np.zeros(n),
        q_min=[j.lower for j in moving], q_max=[j.upper for j in moving],
        v_max=None if any(j.velocity is None for j in moving) else [j.velocity for j in moving],
        effort=None if any(j.effort is None for j in moving) else [j.effort for j in moving])
    model, _ = model_from_axes(template, pts, dirs, T_tip)
    return model



def fixed_parts(model: RobotModel) -> list[np.ndarray]:
    """The constant part of each joint transform, with the joint motion factored out:
    standard ``^{i-1}T_i = M(q_i) · C_i``, modified ``^{i-1}T_i = C_i · M(q_i)`` where M is
    ``Rz(q)`` (revolute) or ``Tz(q)`` (prismatic) — both commute with Rz(θ)/Tz(d)."""
    return [dh_transform(model.convention, model.a[i], model.alpha[i], model.d[i], model.theta[i])
            for i in range(model.n_joints)]


# --------------------------------------------------------------------------- joint frames
def joint_frames(model: RobotModel) -> tuple[np.ndarray, np.ndarray]:
    """The joint frames ``F_1..F_n`` (see the module docstring) and DH frame *n*, all at q = 0
    in the model's world frame: ``((n, 4, 4), (4, 4))``. ``F_i`` is rigid on body *i*, its z
    axis is joint *i*'s axis (positive motion) and its origin lies on that axis, so the
    motion of joint *i* is ``F_i(q) = F_i(0) · Rz(q_i)`` (revolute) or ``· Tz(q_i)``
    (prismatic) whatever the other joints do."""
    T = np.array(model.T_world_base, dtype=float)
    out = np.empty((model.n_joints, 4, 4))
    for i in range(model.n_joints):
        a, alpha, d, theta = model.a[i], model.alpha[i], model.d[i], model.theta[i]
        if model.convention == "standard_dh":
            out[i] = T @ rot_z(theta) @ trans(z=d)
            T = out[i] @ trans(x=a) @ rot_x(alpha)
        else:
            T = T @ rot_x(alpha) @ trans(x=a) @ rot_z(theta) @ trans(z=d)
            out[i] = T
    return out, T


def dh_to_joint_frames(model: RobotModel) -> np.ndarray:
    """``(n, 4, 4)`` constant ``O_i`` with ``F_i = ^0T_i · O_i`` (DH frame *i* → joint frame
    *i*): ``(Tx(a_i) Rx(α_i))⁻¹`` in standard DH, the identity in modified DH."""
    out = np.tile(np.eye(4), (model.n_joints, 1, 1))
    if model.convention == "standard_dh":
        for i in range(model.n_joints):
            out[i] = invert_transform(trans(x=model.a[i]) @ rot_x(model.alpha[i]))
    return out


def transform_inertials(inertials: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Rigid-body inertials ``(n, 10)`` = (mass, centre of mass xyz, inertia about the centre
    of mass ``ixx, ixy, ixz, iyy, iyz, izz``) given in frames A_i, re-expressed in frames B_i
    where ``T`` ``(n, 4, 4)`` gives A_i in B_i: ``c_B = T c_A``, ``I_B = R I_A Rᵀ``. NaN rows
    (no inertial) stay NaN."""
    X = np.asarray(inertials, dtype=float)
    T = np.asarray(T, dtype=float)
    out = np.full_like(X, np.nan)
    c = np.einsum("nij,nj->ni", T[:, :3, :3], X[:, 1:4]) + T[:, :3, 3]
    i6 = X[:, 4:]
    I = np.stack([i6[:, [0, 1, 2]], i6[:, [1, 3, 4]], i6[:, [2, 4, 5]]], axis=1)  # (n, 3, 3)
    R = T[:, :3, :3]
    Ib = R @ I @ np.swapaxes(R, 1, 2)
    out[:, 0] = X[:, 0]
    out[:, 1:4] = c
    out[:, 4:] = Ib[:, [0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]]
    return np.where(np.isfinite(X).all(axis=1, keepdims=True), out, np.nan)


# --------------------------------------------------------------------------- calibrated chain
@dataclass(frozen=True)
class CalibratedChain:
    """Result of :func:`calibrate_chain`: new origins of the chain's moving joints (parent
    link → joint frame, by joint name; fixed joints and every axis keep their values) and the
    calibrated tool-point frames ``(k, 4, 4)`` in the tip link (position: tool point *k*;
    orientation: the model's tool frame ``T_last_tool``)."""

    origins: dict[str, np.ndarray]
    tool_frames: np.ndarray


def _angle_diff(x, y):
    return np.abs(np.angle(np.exp(1j * (np.asarray(x) - np.asarray(y)))))


def calibrate_chain(ch: list[ChainJoint], nominal: RobotModel, calibrated: RobotModel, *,
                    keep_base: bool = False, tol: float = 1e-6, file=None) -> CalibratedChain:
    """Carry a calibrated DH model onto the URDF chain ``ch`` it was derived from.

    Every link of the chain is rigid on one body; the body of moving joint *i* carries the
    child link frame ``L_i`` and the joint frame ``F_i`` (:func:`joint_frames`), so
    ``X_i = F_i⁻¹ L_i`` is constant and the same for the nominal and the calibrated robot (the
    link keeps its place on its body: meshes, inertials and collision shapes stay right).
    ``X_i`` maps z onto the URDF axis and puts the link origin on it, so with the calibrated
    ``L'_i = F'_i X_i`` the URDF axis vector stays exact and only the joint origin changes:
    ``origin'_i = (L'_{i-1} S_i)⁻¹ L'_i``, ``S_i`` the (unchanged) fixed joints between. At
    every q the chain then reproduces ``F'_i(q) X_i``, i.e. the calibrated FK [4.2]; the tool
    points become frames in the tip link.

    The nominal model gives where the chain's base link sits in the model's world frame
    (``W = T_world_base^nom · (T_world_base^chain)⁻¹``, the identity unless a robot config
    overrides ``T_world_base``); the chain's FK (from its base link) equals ``W⁻¹`` times the
    calibrated model's FK: the identified base change lands on the first moving joint's origin.
    ``keep_base``: use the nominal base instead (the chain then equals the calibrated FK up to
    ``T_world_base^nom (T_world_base^cal)⁻¹``, for models whose base was identified in a
    measurement frame).
    """
    moving = [j for j in ch if j.type != "fixed"]
    names = tuple(j.name for j in moving)
    for label, m in (("nominal", nominal), ("calibrated", calibrated)):
        if tuple(m.joint_names) != names:
            raise InputError(f"{label} model joints {list(m.joint_names)} are not the chain's "
                             f"moving joints {list(names)}", file=file)
    ref = model_from_chain(ch, nominal.name, nominal.convention)
    for key in ("a", "d"):
        bad = np.flatnonzero(np.abs(getattr(ref, key) - getattr(nominal, key)) > tol)
        if bad.size:
            i = int(bad[0])
            raise InputError(f"nominal model is not this URDF's chain: {key}{i + 1} = "
                             f"{getattr(nominal, key)[i]!r}, the chain gives {getattr(ref, key)[i]!r}",
                             file=file)
    for key in ("alpha", "theta"):
        bad = np.flatnonzero(_angle_diff(getattr(ref, key), getattr(nominal, key)) > tol)
        if bad.size:
            i = int(bad[0])
            raise InputError(f"nominal model is not this URDF's chain: {key}{i + 1} = "
                             f"{getattr(nominal, key)[i]!r}, the chain gives {getattr(ref, key)[i]!r}",
                             file=file)
    W_inv = ref.T_world_base @ invert_transform(nominal.T_world_base)   # model world -> base link
    cal = convert(calibrated, nominal.convention)
    base = nominal.T_world_base if keep_base else cal.T_world_base
    cal = cal.replace(T_world_base=W_inv @ base)
    F_nom, _ = joint_frames(ref)
    F_cal, last_cal = joint_frames(cal)
    T_nom = np.eye(4)          # nominal link frames at q = 0 in the base link
    T_cal = np.eye(4)          # calibrated link frames
    origins: dict[str, np.ndarray] = {}
    i = 0
    for j in ch:
        T_nom = T_nom @ j.origin
        if j.type == "fixed":
            T_cal = T_cal @ j.origin
            continue
        X = invert_transform(F_nom[i]) @ T_nom
        X[:2, 3] = 0.0                         # on the axis (exact in theory, 1e-16 here)
        L = F_cal[i] @ X
        origins[j.name] = invert_transform(T_cal) @ L
        T_cal = L
        i += 1
    tip_inv = invert_transform(T_cal)
    tool = np.array([tip_inv @ last_cal @ make_transform(cal.T_last_tool[:3, :3], p)
                     for p in cal.tool_points])
    return CalibratedChain(origins, tool)

