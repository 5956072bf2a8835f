"""``RobotModel``: the constant description of a serial chain (Pinocchio-style: data only,
the algorithms are free functions in :mod:`cobot_calib.kinematics.fk` and
:mod:`cobot_calib.kinematics.jacobian`).

Conventions (METHOD.md §0):
- ``standard_dh`` [2.15–2.17]: ``^{i-1}T_i = Rz(θ_i + q_i) Tz(d_i) Tx(a_i) Rx(α_i)``.
- ``modified_dh`` (Craig) [1.1]: ``^{i-1}T_i = Rx(α_{i-1}) Tx(a_{i-1}) Rz(θ_i + q_i) Tz(d_i)``;
  row *i* of the arrays stores ``(a_{i-1}, α_{i-1}, d_i, θ_i)`` as Craig's table does.
- Prismatic joints add ``q_i`` to ``d_i`` instead of ``θ_i``.
- Full chain [2.13, 4.2]: ``T_world_tool(q) = T_world_base · Π ^{i-1}T_i(q_i) · T_last_tool``.
  Frame 0 of the DH chain *is* the robot base frame; ``T_world_base`` places it in the world
  (mocap, or a URDF's root link). ``tool_points`` are points (e.g. markers, a ball centre) in
  the last joint frame *n*.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.transform import Rotation

CONVENTIONS = ("standard_dh", "modified_dh")
JOINT_TYPES = ("revolute", "prismatic")
DH_KEYS = ("a", "alpha", "d", "theta")
BASE_KEYS = ("tx", "ty", "tz", "rx", "ry", "rz")


def _frozen(a, shape=None) -> np.ndarray:
    arr = np.array(a, dtype=float)
    if shape is not None:
        arr = arr.reshape(shape)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class RobotModel:
    """Immutable kinematic model. Build new ones with :meth:`replace` / :meth:`with_parameters`."""

    name: str
    convention: str
    joint_names: tuple[str, ...]
    joint_types: tuple[str, ...]
    a: np.ndarray
    alpha: np.ndarray
    d: np.ndarray
    theta: np.ndarray
    q_min: np.ndarray
    q_max: np.ndarray
    tool_points: np.ndarray = field(default_factory=lambda: np.zeros((1, 3)))
    T_last_tool: np.ndarray = field(default_factory=lambda: np.eye(4))
    T_world_base: np.ndarray = field(default_factory=lambda: np.eye(4))
    v_max: np.ndarray | None = None
    #: ``(n,)`` joint effort limits (N·m / N), for URDF export only; ``None`` when unknown
    effort: np.ndarray | None = None
    #: ``(n, 10)`` inertial of the body moved by each joint — mass (kg), centre of mass (m) and
    #: inertia about it (kg·m², ``ixx ixy ixz iyy iyz izz``) in the joint frame ``F_i``
    #: (:func:`cobot_calib.kinematics.serial_chain.joint_frames`; a NaN row: not given); for URDF
    #: export only, ``None`` when no joint has one
    inertials: np.ndarray | None = None
    #: ``(n,)`` joint compliances c_i ≥ 0 (rad/N·m; m/N prismatic): the joints read
    #: ``q + c·τ(q)`` under the gravity torques τ of ``inertials`` (+ ``payload``), METHOD.md §5
    #: "Non-geometric errors" (:func:`cobot_calib.kinematics.gravity.effective_joints`). ``None``: rigid
    compliance: np.ndarray | None = None
    #: ``(3,)`` gravity (m/s²) in the base frame (DH frame 0) for the compliance; ``None``: −z·g
    gravity: np.ndarray | None = None
    #: ``(4,)`` tool payload for the compliance: mass (kg) and centre of mass (m, last joint frame n)
    payload: np.ndarray | None = None

    def __post_init__(self):
        n = len(self.joint_names)
        if self.convention not in CONVENTIONS:
            raise ValueError(f"convention must be one of {CONVENTIONS}, got {self.convention!r}")
        if len(self.joint_types) != n:
            raise ValueError("joint_types and joint_names differ in length")
        bad = [t for t in self.joint_types if t not in JOINT_TYPES]
        if bad:
            raise ValueError(f"joint types must be in {JOINT_TYPES}, got {bad}")
        set_ = object.__setattr__
        for key in DH_KEYS + ("q_min", "q_max"):
            arr = _frozen(getattr(self, key))
            if arr.shape != (n,):
                raise ValueError(f"{key}: expected {n} values, got shape {arr.shape}")
            set_(self, key, arr)
        if self.v_max is not None:
            set_(self, "v_max", _frozen(self.v_max, (n,)))
        if self.effort is not None:
            set_(self, "effort", _frozen(self.effort, (n,)))
        if self.inertials is not None:
            set_(self, "inertials", _frozen(self.inertials, (n, 10)))
        if self.compliance is not None:
            c = _frozen(self.compliance, (n,))
            if not (np.isfinite(c).all() and (c >= 0).all()):
                raise ValueError(f"compliance: expected {n} finite values ≥ 0, got {c.tolist()}")
            set_(self, "compliance", c)
        if self.gravity is not None:
            set_(self, "gravity", _frozen(self.gravity, (3,)))
        if self.payload is not None:
            set_(self, "payload", _frozen(self.payload, (4,)))
        tp = _frozen(self.tool_points)
        if tp.ndim == 1:
            tp = _frozen(tp, (1, 3))
        if tp.ndim != 2 or tp.shape[1] != 3 or len(tp) == 0:
            raise ValueError(f"tool_points: expected (k, 3), got shape {tp.shape}")
        set_(self, "tool_points", tp)
        set_(self, "T_last_tool", _frozen(self.T_last_tool, (4, 4)))
        set_(self, "T_world_base", _frozen(self.T_world_base, (4, 4)))
        set_(self, "joint_names", tuple(self.joint_names))
        set_(self, "joint_types", tuple(self.joint_types))

    # ------------------------------------------------------------------ basics
    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def n_tool_points(self) -> int:
        return len(self.tool_points)

    @property
    def prismatic(self) -> np.ndarray:
        return np.array([t == "prismatic" for t in self.joint_types])

    def replace(self, **changes) -> "RobotModel":
        """A copy with some fields changed (the model itself never changes)."""
        return replace(self, **changes)

    # ------------------------------------------------------------------ parameter vector
    def parameter_names(self) -> list[str]:
        """Names of every identification parameter, in the column order of
        :func:`cobot_calib.kinematics.jacobian.identification_jacobian`:
        ``a1, alpha1, d1, theta1, …, a_n…theta_n, tool1_x, tool1_y, tool1_z, …,
        base_tx, base_ty, base_tz, base_rx, base_ry, base_rz`` (base rotation as a rotation
        vector, rad)."""
        names = [f"{k}{i + 1}" for i in range(self.n_joints) for k in DH_KEYS]
        names += [f"tool{j + 1}_{c}" for j in range(self.n_tool_points) for c in "xyz"]
        names += [f"base_{k}" for k in BASE_KEYS]
        return names

    def parameter_vector(self) -> np.ndarray:
        """All parameters as one vector, ordered as :meth:`parameter_names`."""
        dh = np.column_stack([self.a, self.alpha, self.d, self.theta]).ravel()
        rv = Rotation.from_matrix(self.T_world_base[:3, :3]).as_rotvec()
        return np.concatenate([dh, self.tool_points.ravel(), self.T_world_base[:3, 3], rv])

    def with_parameter_vector(self, x: np.ndarray) -> "RobotModel":
        """A new model from a full parameter vector (inverse of :meth:`parameter_vector`)."""
        x = np.asarray(x, dtype=float)
        n, k = self.n_joints, self.n_tool_points
        if x.shape != (4 * n + 3 * k + 6,):
            raise ValueError(f"expected {4 * n + 3 * k + 6} parameters, got {x.shape}")
        dh = x[: 4 * n].reshape(n, 4)
        tool = x[4 * n: 4 * n + 3 * k].reshape(k, 3)
        T = np.eye(4)
        T[:3, 3] = x[-6:-3]
        T[:3, :3] = Rotation.from_rotvec(x[-3:]).as_matrix()
        return self.replace(a=dh[:, 0], alpha=dh[:, 1], d=dh[:, 2], theta=dh[:, 3],
                            tool_points=tool, T_world_base=T)

    def with_parameters(self, values: dict[str, float]) -> "RobotModel":
        """A new model with the named parameters (see :meth:`parameter_names`) set."""
        names = self.parameter_names()
        index = {nm: i for i, nm in enumerate(names)}
        x = self.parameter_vector()
        for key, val in values.items():
            if key not in index:
                raise KeyError(f"unknown parameter {key!r}; known: {', '.join(names)}")
            x[index[key]] = val
        return self.with_parameter_vector(x)

    def with_tool_points(self, points) -> "RobotModel":
        return self.replace(tool_points=np.atleast_2d(np.asarray(points, dtype=float)))

    def within_limits(self, q: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """Boolean ``(N,)``: every joint inside ``[q_min − tol, q_max + tol]``."""
        q = np.atleast_2d(q)
        return np.all((q >= self.q_min - tol) & (q <= self.q_max + tol), axis=-1)

    def random_configurations(self, n: int, rng: np.random.Generator | int | None = None,
                              margin: float = 0.0) -> np.ndarray:
        """``(n, n_joints)`` uniform samples inside the limits shrunk by ``margin`` (rad / m)."""
        rng = np.random.default_rng(rng)
        lo, hi = self.q_min + margin, self.q_max - margin
        return lo + (hi - lo) * rng.random((n, self.n_joints))

    def __repr__(self) -> str:
        return (f"RobotModel({self.name!r}, {self.convention}, {self.n_joints} joints, "
                f"{self.n_tool_points} tool point(s))")
