"""Gravity torques at the joints and joint compliance (METHOD.md §5 "Non-geometric errors").

A joint of finite stiffness deflects under the load torque gravity puts on it:
``q_eff,i = q_i + c_i·τ_i(q)`` with ``c_i ≥ 0`` (rad/N·m, m/N for a prismatic joint) and

    τ_i(q) = z_i · Σ_{j ≥ i} (p_j(q) − o_i) × m_j g          (revolute joint i)
    τ_i(q) = z_i · Σ_{j ≥ i} m_j g                           (prismatic joint i)

where ``z_i``, ``o_i`` are joint i's axis and a point on it, ``m_j`` and ``p_j`` the mass and
centre of mass of the body moved by joint j (everything it carries: links, hand, tool), and
``g`` gravity (m/s²) in the world frame. The sign is that of the load: a positive τ_i turns
the distal bodies in the direction of positive q_i, and so does the deflection.

Inertials are given per DH frame (``Inertials``): body i is rigid with DH frame i in both
conventions (frame i moves with q_1..q_i only), so its centre of mass is a constant vector in
that frame. :func:`inertials_from_base` re-expresses centres of mass known in the base frame at
q = 0 (e.g. from a URDF's ``<inertial>`` through its own kinematics). Pure numpy, vectorised
over samples (the loop is over joints only).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipeline.kinematics.fk import as_joint_array, frames
from pipeline.kinematics.model import RobotModel

G = 9.80665        # m/s², standard gravity


@dataclass(frozen=True)
class Inertials:
    """Per-joint body masses and centres of mass for gravity torques.

    ``mass`` ``(n,)`` kg of the body moved by joint i (0 where unknown / none); ``com``
    ``(n, 3)`` m, its centre of mass in DH frame i; ``gravity`` ``(3,)`` m/s² in the model's
    base frame (DH frame 0; default −z)."""

    mass: np.ndarray
    com: np.ndarray
    gravity: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -G]))

    def __post_init__(self):
        m = np.asarray(self.mass, float)
        c = np.asarray(self.com, float).reshape(len(m), 3)
        g = np.asarray(self.gravity, float).reshape(3)
        if np.any(~np.isfinite(m)) or np.any(m < 0) or np.any(~np.isfinite(c)) or np.any(~np.isfinite(g)):
            raise ValueError("Inertials: masses must be finite and ≥ 0, centres of mass and gravity finite")
        object.__setattr__(self, "mass", m)
        object.__setattr__(self, "com", c)
        object.__setattr__(self, "gravity", g)

    def with_tool(self, mass: float, com_last: np.ndarray) -> "Inertials":
        """These inertials with a tool (mass kg, centre of mass in the last DH frame) added to
        the last body (mass-weighted centre)."""
        m, c = self.mass.copy(), self.com.copy()
        total = m[-1] + float(mass)
        if total > 0:
            c[-1] = (m[-1] * c[-1] + float(mass) * np.asarray(com_last, float)) / total
        m[-1] = total
        return Inertials(m, c, self.gravity)


def inertials_from_base(model: RobotModel, mass, com_base0, gravity=(0.0, 0.0, -G), frame: str = "base") -> Inertials:
    """:class:`Inertials` for ``model``'s DH frames from body centres of mass ``com_base0``
    ``(n, 3)`` known with every joint at q = 0, in the base frame (DH frame 0) or, with
    ``frame="world"``, in the model's world frame (e.g. a URDF's root link, through the URDF's
    own kinematics; ``gravity`` is then a world-frame vector too)."""
    if frame not in ("base", "world"):
        raise ValueError(f"frame must be 'base' or 'world', got {frame!r}")
    com = np.asarray(com_base0, float)
    g = np.asarray(gravity, float)
    if frame == "world":
        T = np.asarray(model.T_world_base, float)
        com = (com - T[:3, 3]) @ T[:3, :3]          # R_wbᵀ (c − t)
        g = T[:3, :3].T @ g
    base = model.replace(T_world_base=np.eye(4))
    fr = frames(base, np.zeros((1, model.n_joints)))
    R = np.stack([fr.x[1:, 0], fr.y[1:, 0], fr.z[1:, 0]], axis=-1)       # (n, 3, 3) DH frame i at q = 0
    o = fr.o[1:, 0]
    local = np.einsum("nji,nj->ni", R, com - o)
    return Inertials(np.asarray(mass, float), local, g)


def _axes(model: RobotModel, fr):
    """Joint axes and points on them, world frame, ``(n, N, 3)`` each."""
    if model.convention == "standard_dh":
        return fr.z[:-1], fr.o[:-1]
    return fr.z[1:], fr.o[1:]


def gravity_torques(model: RobotModel, q, inertials: Inertials) -> np.ndarray:
    """``(N, n)`` gravity load torque at each joint (N·m; N for a prismatic joint), see the
    module docstring. The model's ``T_world_base`` only rotates gravity with the base."""
    q = as_joint_array(model, q)
    N, n = q.shape
    if len(inertials.mass) != n:
        raise ValueError(f"gravity_torques: {len(inertials.mass)} inertials for {n} joints")
    fr = frames(model, q)
    g = model.T_world_base[:3, :3] @ inertials.gravity                    # world frame
    R = np.stack([fr.x[1:], fr.y[1:], fr.z[1:]], axis=-1)                  # (n, N, 3, 3)
    com = np.einsum("inab,ib->ina", R, inertials.com) + fr.o[1:]          # (n, N, 3) world
    m = inertials.mass[:, None, None]
    # distal sums from the tip: total mass and first moment Σ m_j p_j of the bodies j ≥ i
    M = np.cumsum(m[::-1], axis=0)[::-1]                                  # (n, 1, 1)
    S = np.cumsum((m * com)[::-1], axis=0)[::-1]                          # (n, N, 3)
    z, o = _axes(model, fr)
    # Σ (p_j − o_i) × m_j g = (S_i − M_i o_i) × g
    moment = np.cross(S - M * o, g)
    tau_rev = np.einsum("inc,inc->ni", z, moment)
    tau_pri = np.einsum("inc,c->ni", z, g) * M[:, 0, 0][None, :]
    prismatic = np.array([t == "prismatic" for t in model.joint_types])
    return np.where(prismatic[None, :], tau_pri, tau_rev)


def deflected(q, compliance, torques) -> np.ndarray:
    """``q + c·τ``: the effective joint positions of a compliant robot (``compliance`` ``(n,)``,
    ``torques`` ``(N, n)``)."""
    return np.asarray(q, float) + np.asarray(torques, float) * np.asarray(compliance, float)[None, :]
