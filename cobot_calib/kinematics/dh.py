"""DH transforms, standard ↔ modified conversion, and DH parameters from joint-axis lines.

:func:`dh_step` is the one implementation of the DH link transform [2.17] / [1.1]: forward
kinematics (:mod:`cobot_calib.kinematics.fk`), the closed-form AUBO IK and every single 4×4 link
matrix (:func:`dh_transform`) use it. :func:`dh_from_axes` is the geometric method of
METHOD.md §4 [2.1–2.5]; the URDF importer and the geometric identification both use it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cobot_calib.geometry import common_normal, invert_transform, unit
from cobot_calib.kinematics.model import RobotModel


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def trans(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def dh_step(convention: str, prismatic: bool, a, alpha, d, theta, q, x, y, z, o):
    """The DH link transform ``^{i-1}T_i`` [2.17] / [1.1] applied to a frame: given the axes
    ``x, y, z`` and origin ``o`` of frame i−1 in the world as ``(3, ...)`` columns, returns those
    of frame i. ``q`` adds to ``theta`` (revolute) or to ``d`` (prismatic); the parameters are
    scalars or arrays broadcasting with the columns' trailing shape (one model per column, e.g.
    a whole particle swarm at once).

    Standard ``Rz(θ) Tz(d) Tx(a) Rx(α)`` and modified ``Rx(α) Tx(a) Rz(θ) Tz(d)`` are written
    as a handful of vector multiply-adds on the columns (no 4×4 products on the hot path)."""
    th = theta + (0.0 if prismatic else q)
    dd = d + (q if prismatic else 0.0)
    ca, sa = np.cos(alpha), np.sin(alpha)
    ct = np.cos(th)
    st = np.sin(th)
    if convention == "standard_dh":
        # Rz(th) Tz(d) Tx(a) Rx(alpha)
        x1 = ct * x + st * y
        y1 = ct * y - st * x
        o1 = o + dd * z + a * x1
        return x1, ca * y1 + sa * z, ca * z - sa * y1, o1
    # modified: Rx(alpha) Tx(a) Rz(th) Tz(d)
    y1 = ca * y + sa * z
    z1 = ca * z - sa * y
    o1 = o + a * x
    x2 = ct * x + st * y1
    y2 = ct * y1 - st * x
    return x2, y2, z1, o1 + dd * z1


def dh_transform(convention: str, a, alpha, d, theta, q=0.0, prismatic: bool = False) -> np.ndarray:
    """Link transform(s) ``^{i-1}T_i`` [2.17] / [1.1] as 4×4 matrices ``(..., 4, 4)``: the
    parameters (and the joint variable ``q``, added to θ or, ``prismatic``, to d) broadcast
    together. :func:`dh_step` applied to the identity frame, so it is the very transform the
    forward kinematics composes."""
    shape = np.broadcast(a, alpha, d, theta, q).shape
    eye = np.eye(3).reshape(3, 3, *(1,) * len(shape))
    cols = dh_step(convention, prismatic, a, alpha, d, theta, q,
                   *(np.broadcast_to(eye[c], (3,) + shape) for c in range(3)), np.zeros((3,) + shape))
    T = np.zeros(shape + (4, 4))
    for c, v in enumerate(cols):
        T[..., :3, c] = np.moveaxis(np.broadcast_to(v, (3,) + shape), 0, -1)
    T[..., 3, 3] = 1.0
    return T


# --------------------------------------------------------------------------- conversion
def to_modified(model: RobotModel) -> RobotModel:
    """Exact standard → modified DH conversion (same FK for every q).

    ``Π Rz Tz Tx Rx`` regroups as ``Rz(θ1)Tz(d1) · [Rx(α1)Tx(a1) Rz(θ2)Tz(d2)] · …`` (Tx and
    Rx commute); the trailing ``Tx(a_n) Rx(α_n)`` moves into ``T_last_tool`` and the tool points.
    """
    if model.convention == "modified_dh":
        return model
    n = model.n_joints
    tail = trans(x=model.a[-1]) @ rot_x(model.alpha[-1])
    a = np.concatenate([[0.0], model.a[:-1]])
    alpha = np.concatenate([[0.0], model.alpha[:-1]])
    pts = model.tool_points @ tail[:3, :3].T + tail[:3, 3]
    assert len(a) == n
    return model.replace(convention="modified_dh", a=a, alpha=alpha, tool_points=pts,
                         T_last_tool=tail @ model.T_last_tool)


def to_standard(model: RobotModel) -> RobotModel:
    """Exact modified → standard DH conversion (same FK for every q).

    The leading ``Rx(α_0) Tx(a_0)`` moves into ``T_world_base``; row *i* takes ``a, α`` of row
    *i + 1*; the last row gets ``a_n = α_n = 0``. Frame *n* is unchanged.
    """
    if model.convention == "standard_dh":
        return model
    lead = rot_x(model.alpha[0]) @ trans(x=model.a[0])
    a = np.concatenate([model.a[1:], [0.0]])
    alpha = np.concatenate([model.alpha[1:], [0.0]])
    return model.replace(convention="standard_dh", a=a, alpha=alpha,
                         T_world_base=model.T_world_base @ lead)


def convert(model: RobotModel, convention: str) -> RobotModel:
    return to_standard(model) if convention == "standard_dh" else to_modified(model)


# --------------------------------------------------------------------------- axes -> DH
@dataclass
class AxesToDH:
    """Result of :func:`dh_from_axes`: standard-DH parameters, frames and diagnostics."""

    a: np.ndarray
    alpha: np.ndarray
    d: np.ndarray
    theta: np.ndarray
    T_world_base: np.ndarray       # DH frame 0 in the world
    T_last_tool: np.ndarray        # tool frame in DH frame n
    frames: np.ndarray             # (n + 1, 4, 4) DH frames 0..n in the world at q = 0
    kinds: list[str] = field(default_factory=list)  # per joint pair: skew / intersecting / parallel / coincident

    @property
    def degenerate(self) -> list[int]:
        """1-based indices *i* of DH rows between two joint axes whose common normal was not
        unique (parallel / coincident axes). The last row, between axis n and the tool's z line,
        is never listed: there eq. 2.5 fixes the choice from the tool frame."""
        return [i + 1 for i, k in enumerate(self.kinds[:-1]) if k in ("parallel", "coincident")]


def _perp(v: np.ndarray, z: np.ndarray) -> np.ndarray | None:
    w = v - (v @ z) * z
    nw = np.linalg.norm(w)
    return w / nw if nw > 1e-9 else None


def _frame(x, z, o) -> np.ndarray:
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, o
    return T


def _dh_between(F_prev: np.ndarray, x: np.ndarray, z: np.ndarray, p_prime: np.ndarray,
                p_i: np.ndarray):
    """DH parameters of frame i relative to frame i-1 [2.1–2.4]."""
    x0, z0, o0 = F_prev[:3, 0], F_prev[:3, 2], F_prev[:3, 3]
    theta = np.arctan2(np.cross(x0, x) @ z0, x0 @ x)
    d = (p_prime - o0) @ z0
    a = (p_i - p_prime) @ x
    alpha = np.arctan2(np.cross(z0, z) @ x, z0 @ z)
    return a, alpha, d, theta


def dh_from_axes(points: np.ndarray, directions: np.ndarray, T_world_tool: np.ndarray,
                 T_world_ref: np.ndarray | None = None, x_hints: np.ndarray | None = None,
                 tol: float = 1e-9) -> AxesToDH:
    """Standard-DH parameters from the joint-axis lines at q = 0 [2.1–2.5].

    ``points``/``directions`` ``(n, 3)``: a point on each axis and its unit direction (sign =
    positive joint motion, right-hand rule). ``T_world_tool``: the tool frame at q = 0 (its z
    line plays the role of axis n + 1, eq. 2.5). ``T_world_ref``: a reference frame for frame 0
    (e.g. the marker base frame or a URDF root); frame 0 gets ``z_0`` = axis 1, its origin where
    axis 1 crosses the reference's xy-plane [3.4–3.5] and ``x_0`` the reference x projected
    ⊥ z_0. ``x_hints`` ``(n + 1, 3)``: preferred x directions of frames 0..n; where the geometry
    leaves the sign (or the direction) free, the hint decides — pass a nominal model's frames to
    get parameters in the nominal's representation.

    Degenerate pairs: intersecting axes take ``x_i = ±z_{i-1} × z_i``; parallel axes take
    ``d_i = 0`` (common normal through o_{i-1}); coincident axes keep ``x_i`` from the hint or
    ``x_{i-1}``. They are reported in ``kinds``.
    """
    P = np.asarray(points, dtype=float)
    D = unit(np.asarray(directions, dtype=float))
    n = len(P)
    T_ref = np.eye(4) if T_world_ref is None else np.asarray(T_world_ref, dtype=float)
    T_tool = np.asarray(T_world_tool, dtype=float)
    hints = None if x_hints is None else np.asarray(x_hints, dtype=float)

    # frame 0 ------------------------------------------------------------------------------
    z0 = D[0]
    zr, orf = T_ref[:3, 2], T_ref[:3, 3]
    denom = z0 @ zr
    if abs(denom) > 1e-6:
        o0 = P[0] + ((orf - P[0]) @ zr) / denom * z0
    else:
        o0 = P[0] + ((orf - P[0]) @ z0) * z0
    x0 = None
    if hints is not None:
        x0 = _perp(hints[0], z0)
    if x0 is None:
        x0 = _perp(T_ref[:3, 0], z0)
    if x0 is None:
        x0 = _perp(T_ref[:3, 1], z0)
    frames_ = [_frame(x0, z0, o0)]

    # lines of axes 2..n and the tool z line
    lines_p = list(P[1:]) + [T_tool[:3, 3]]
    lines_d = list(D[1:]) + [unit(T_tool[:3, 2])]
    a = np.zeros(n)
    alpha = np.zeros(n)
    d = np.zeros(n)
    theta = np.zeros(n)
    kinds = []
    for i in range(n):
        F = frames_[-1]
        zp, op = F[:3, 2], F[:3, 3]
        pl, zl = lines_p[i], lines_d[i]
        last = i == n - 1
        c1, c2, direction, dist, kind = common_normal(op, zp, pl, zl, tol)
        hint = None if hints is None else hints[i + 1]
        if kind == "parallel":
            if last:  # tool line: put frame n at the tool origin (eq. 2.5 leaves only Rz, Tz)
                c2 = T_tool[:3, 3]
                c1 = op + ((c2 - op) @ zp) * zp
                dist = np.linalg.norm(c2 - c1)
            if dist <= tol * max(1.0, np.linalg.norm(c1)):
                kind = "coincident"
                x = _perp(hint, zl) if hint is not None else None
                if x is None and last:
                    x = _perp(T_tool[:3, 0], zl)
                if x is None:
                    x = _perp(F[:3, 0], zl)
                c2 = c1
            else:
                x = (c2 - c1) / dist
        else:
            x = direction
        if hint is not None and kind != "coincident" and x @ hint < 0:
            x = -x
        Fi = _frame(x, zl, c2)
        a[i], alpha[i], d[i], theta[i] = _dh_between(F, x, zl, c1, c2)
        frames_.append(Fi)
        kinds.append(kind)
    frames_arr = np.array(frames_)
    return AxesToDH(a, alpha, d, theta, frames_arr[0], invert_transform(frames_arr[-1]) @ T_tool,
                    frames_arr, kinds)


def model_from_axes(template: RobotModel, points, directions, T_world_tool,
                    T_world_ref=None, x_hints=None, tool_points_world=None) -> tuple[RobotModel, AxesToDH]:
    """A standard-DH model (names, types, limits from ``template``) from axis lines at q = 0.

    ``tool_points_world`` ``(k, 3)``: tool points at q = 0 in the world; they are expressed in
    the new frame n. Returns the model (converted to the template's convention) and the raw
    :class:`AxesToDH` result.
    """
    res = dh_from_axes(points, directions, T_world_tool, T_world_ref, x_hints)
    if tool_points_world is None:
        tool = res.T_last_tool[:3, 3][None]
    else:
        Finv = invert_transform(res.frames[-1])
        tp = np.atleast_2d(np.asarray(tool_points_world, float))
        tool = tp @ Finv[:3, :3].T + Finv[:3, 3]
    model = template.replace(convention="standard_dh", a=res.a, alpha=res.alpha, d=res.d,
                             theta=res.theta, T_world_base=res.T_world_base,
                             T_last_tool=res.T_last_tool, tool_points=tool)
    return convert(model, template.convention), res
