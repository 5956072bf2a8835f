"""A serial chain of joints given by their fixed origins and axes (as in a URDF) → DH model.

Pure maths: the joints come as :class:`ChainJoint` records (the URDF reader in
:mod:`pipeline.io.urdf` builds them); every moving joint's axis line at q = 0 in the base link
gives the DH model through :func:`pipeline.kinematics.dh.model_from_axes` [2.1–2.5]; the fixed
offsets end up in ``T_world_base`` (DH frame 0 in the chain's base link) and in ``T_last_tool``
/ the tool point (the tip link in DH frame n). So FK of the model equals the chain's FK.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.errors import InputError
from pipeline.geometry import unit
from pipeline.kinematics.dh import dh_transform, model_from_axes
from pipeline.kinematics.model import RobotModel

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
        v_max=None if any(j.velocity is None for j in moving) else [j.velocity for j in moving])
    model, _ = model_from_axes(template, pts, dirs, T_tip)
    return model



def fixed_parts(model: RobotModel) -> list[np.ndarray]:
    """The constant part of each joint transform, with the joint motion factored out:
    standard ``^{i-1}T_i = M(q_i) · C_i``, modified ``^{i-1}T_i = C_i · M(q_i)`` where M is
    ``Rz(q)`` (revolute) or ``Tz(q)`` (prismatic) — both commute with Rz(θ)/Tz(d)."""
    return [dh_transform(model.convention, model.a[i], model.alpha[i], model.d[i], model.theta[i])
            for i in range(model.n_joints)]


