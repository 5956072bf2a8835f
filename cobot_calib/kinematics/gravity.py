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

A :class:`~cobot_calib.kinematics.model.RobotModel` carries what the compliance needs: its
``inertials`` (the one representation of link inertials, also exported to URDF: ``(n, 10)``
in joint frames F_i), ``payload`` (a tool mass and centre in the last DH frame), ``gravity``
(base frame) and ``compliance``; :func:`inertials_of` turns them into :class:`Inertials` and
:func:`effective_joints` is what every consumer of a model calls before FK.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cobot_calib.kinematics.fk import as_joint_array, frames
from cobot_calib.kinematics.model import RobotModel
from cobot_calib.kinematics.serial_chain import dh_to_joint_frames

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


# --------------------------------------------------------------------------- the model's own
def inertials_of(model: RobotModel) -> Inertials:
    """The :class:`Inertials` of ``model``: its ``inertials`` rows (joint frames F_i → DH frame
    i; a joint without one carries no mass), its ``payload`` on the last body and its
    ``gravity`` (base frame; default −z·g). ValueError when the model has no inertials."""
    if model.inertials is None and model.payload is None:
        raise ValueError(f"robot {model.name!r} has no inertials (URDF <inertial>s or the robot config's "
                         "'inertials:'), so its gravity torques, and a joint compliance, are unknown")
    n = model.n_joints
    X = np.full((n, 10), np.nan) if model.inertials is None else np.asarray(model.inertials, float)
    ok = np.isfinite(X[:, :4]).all(axis=1)
    O = dh_to_joint_frames(model)                                   # F_i in DH frame i
    com = np.einsum("nij,nj->ni", O[:, :3, :3], np.where(ok[:, None], X[:, 1:4], 0.0)) + O[:, :3, 3]
    g = model.gravity if model.gravity is not None else np.array([0.0, 0.0, -G])
    out = Inertials(np.where(ok, X[:, 0], 0.0), np.where(ok[:, None], com, 0.0), g)
    if model.payload is not None and model.payload[0] > 0:
        out = out.with_tool(model.payload[0], model.payload[1:])
    return out


def effective_joints(model: RobotModel, q) -> np.ndarray:
    """The joint positions FK must use for ``model`` at the commanded / measured ``q``: ``q``
    for a rigid model, ``q + c·τ(q)`` (METHOD.md §5 "Non-geometric errors") when
    ``model.compliance`` is set. Every consumer of a model (validation, evaluate, the API, the
    recordings, compensate) calls it; FK itself stays rigid, so identification Jacobians never
    count the deflection twice."""
    q = as_joint_array(model, q)
    if model.compliance is None or not np.any(model.compliance):
        return q
    return deflected(q, model.compliance, gravity_torques(model, q, inertials_of(model)))


def commanded_joints(model: RobotModel, q_eff, iterations: int = 50, tol: float = 1e-13) -> np.ndarray:
    """The joint positions ``q`` a compliant ``model`` must read for its effective joints to be
    ``q_eff`` — the inverse of :func:`effective_joints` (fixed point ``q = q_eff − c·τ(q)``, a
    contraction: ``|c·∂τ/∂q| ≪ 1``; iterated until the step is below ``tol`` rad).
    ``q_eff`` itself for a rigid model."""
    q_eff = as_joint_array(model, q_eff)
    if model.compliance is None or not np.any(model.compliance):
        return q_eff
    inert = inertials_of(model)
    c = np.asarray(model.compliance)[None, :]
    q = q_eff
    for _ in range(iterations):
        q_new = q_eff - c * gravity_torques(model, q, inert)
        step = float(np.abs(q_new - q).max())
        q = q_new
        if step < tol:
            break
    return q


def compliance_joint(name: str) -> int | None:
    """The 0-based joint of an identification parameter named ``c<i>`` (joint i's compliance,
    next to the DH, tool and base parameters of :meth:`RobotModel.parameter_names`), else None."""
    return int(name[1:]) - 1 if name[:1] == "c" and name[1:].isdigit() else None


def with_compliance(model: RobotModel, compliance, inertials: Inertials) -> RobotModel:
    """``model`` carrying ``compliance`` and the gravity of ``inertials``; its own inertials are
    replaced by the masses and centres of ``inertials`` (inertia tensors unknown: NaN) only where
    they differ from what :func:`inertials_of` gives — so τ is recomputed exactly from the model."""
    m = model.replace(compliance=np.asarray(compliance, float), gravity=inertials.gravity)
    try:
        mine = inertials_of(m)
        same = np.allclose(mine.mass, inertials.mass) and np.allclose(mine.com, inertials.com)
    except ValueError:
        same = False
    if same:
        return m
    O = dh_to_joint_frames(model)
    Oi = np.linalg.inv(O)
    com_F = np.einsum("nij,nj->ni", Oi[:, :3, :3], inertials.com) + Oi[:, :3, 3]
    X = np.full((model.n_joints, 10), np.nan)
    X[:, 0], X[:, 1:4] = inertials.mass, com_F
    return m.replace(inertials=X, payload=None)


def lump_inertials(X, owner, n: int) -> np.ndarray:
    """Rigid bodies ``X`` ``(m, 10)`` (mass, centre, inertia about the centre ``ixx ixy ixz iyy
    iyz izz``; one common frame) lumped into ``n`` bodies by ``owner`` ``(m,)`` (0-based): masses
    add, centres are mass-weighted, inertias move to the common centre (parallel axes,
    ``I + m(|d|²E − d dᵀ)``). A body without mass gets a NaN row; NaN inertias stay NaN."""
    X = np.asarray(X, float).reshape(-1, 10)
    owner = np.asarray(owner, int)
    out = np.full((n, 10), np.nan)
    for i in range(n):
        B = X[owner == i]
        M = B[:, 0].sum() if len(B) else 0.0
        if M <= 0:
            continue
        c = (B[:, :1] * B[:, 1:4]).sum(axis=0) / M
        d = B[:, 1:4] - c
        i6 = B[:, 4:]
        I = np.stack([i6[:, [0, 1, 2]], i6[:, [1, 3, 4]], i6[:, [2, 4, 5]]], axis=1)
        I = I + B[:, 0, None, None] * (np.einsum("ki,ki->k", d, d)[:, None, None] * np.eye(3)
                                        - np.einsum("ki,kj->kij", d, d))
        I = I.sum(axis=0)
        out[i] = [M, *c, I[0, 0], I[0, 1], I[0, 2], I[1, 1], I[1, 2], I[2, 2]]
    return out
