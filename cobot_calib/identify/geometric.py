"""Geometric identification from circle (C-) trajectories: joint axes → DH parameters.

METHOD.md §4 (and §2 for the joint-1 base correction). Functional core: arrays in, frozen
dataclasses out; no I/O, no config objects. All inputs are in the marker base frame F0 (the
robot base frame of §2 built per sample from the plate markers), SI units.

Steps, each a pure function the session stages can call on their own:

1. :func:`fit_joint_axis` — one joint segment (only that joint moves): plane [2.6–2.12] and
   circle fit per tool point → the axis line at the held configuration, its sign by the
   right-hand rule with increasing ``q``, residuals, arc, 1σ, quality flags (with warnings).
2. :func:`axes_to_zero` / :func:`points_to_zero` — bring axes (and tool points) to the zero
   configuration by undoing the recorded angles of the joints before them about their already
   identified axes (METHOD.md §4 Note).
3. :func:`model_from_zero_axes` — DH parameters from the zero-configuration axes [2.1–2.4]
   with :func:`cobot_calib.kinematics.dh.dh_from_axes`, the last joint from eq. [2.5].
4. :func:`identify_geometric` — 1–3 for a whole C session, plus :class:`GeometricDiagnostics`.
5. :func:`base_correction` — ``T_base'_base`` from the joint-1 axis and the plate plane
   [3.4–3.5], for the base stage.

Errors: an axis that cannot be fitted at all raises :class:`AxisFitError` (an
:class:`cobot_calib.errors.InputError`, hence a ``ValueError``). A fit that exists but is not to be
trusted (short arc, large residual, few points, points not following the recorded angle, other
joints moving, degenerate DH rows) is returned *flagged* and a :class:`GeometricWarning`
subclass is emitted — never a silent model. ``warnings.simplefilter("error", GeometricWarning)``
turns the warnings into exceptions.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

from cobot_calib.errors import InputError
from cobot_calib.geometry import (Circle, fit_circle, invert_transform, make_transform, orthonormal_basis,
                               rotate_about_axis, rotation_aligning, transform_points, unit, wrap_angle)
from cobot_calib.kinematics.dh import AxesToDH, convert, dh_from_axes, dh_transform, to_standard
from cobot_calib.kinematics.fk import fk_last, frames
from cobot_calib.kinematics.model import RobotModel

__all__ = [
    "FitLimits", "AxisFit", "JointSegment", "GeometricDiagnostics", "fit_joint_axis",
    "axes_to_zero", "points_to_zero", "model_from_zero_axes", "identify_geometric",
    "base_correction", "circle_sweeps", "AxisFitError", "GeometricWarning", "ShortArcWarning",
    "LargeResidualWarning", "FewPointsWarning", "AngleMismatchWarning",
    "HeldJointsMovedWarning", "DegenerateAxesWarning",
]

_EPS_VAR = 1e-30  # variance floor for inverse-variance weights (noise-free fits have σ = 0)


# --------------------------------------------------------------------------- errors, warnings
class AxisFitError(InputError):
    """A joint axis cannot be fitted at all (too few finite points, the joint angle does not
    change, the tool points do not leave the axis, …). ``joint`` names the joint."""

    def __init__(self, message: str, joint: str | None = None):
        self.joint = joint
        super().__init__(f"{joint}: {message}" if joint else message)


class GeometricWarning(UserWarning):
    """Base class: a geometric fit exists but is flagged as not to be trusted."""


class ShortArcWarning(GeometricWarning):
    """The arc covered by the joint is shorter than ``FitLimits.min_arc``."""


class LargeResidualWarning(GeometricWarning):
    """The RMS point-to-circle distance exceeds ``FitLimits.max_residual``."""


class FewPointsWarning(GeometricWarning):
    """Fewer valid samples than ``FitLimits.min_points``."""


class AngleMismatchWarning(GeometricWarning):
    """The points do not follow the recorded joint angle (time sync? wrong segment?)."""


class HeldJointsMovedWarning(GeometricWarning):
    """Joints other than the moving one changed during the segment."""


class DegenerateAxesWarning(GeometricWarning):
    """Consecutive axes (nearly) parallel: the DH row is not unique / ill-conditioned."""


_WARNINGS = {"short_arc": ShortArcWarning, "large_residual": LargeResidualWarning,
             "few_points": FewPointsWarning, "angle_mismatch": AngleMismatchWarning,
             "held_joints_moved": HeldJointsMovedWarning, "parallel": DegenerateAxesWarning,
             "coincident": DegenerateAxesWarning, "near_parallel": DegenerateAxesWarning}


def _warn(flags: dict[str, str], prefix: str) -> None:
    for code, reason in flags.items():
        warnings.warn(f"{prefix}: {reason}", _WARNINGS[code], stacklevel=3)


# --------------------------------------------------------------------------- data
@dataclass(frozen=True)
class FitLimits:
    """Acceptance limits of the geometric method (SI units). A value outside raises a flag and
    a warning, not an error."""

    min_arc: float = float(np.radians(30.0))        # rad, arc covered by the points
    max_residual: float = 1e-3                      # m, RMS point-to-circle distance
    min_points: int = 30                            # valid samples per joint segment
    max_tangential_residual: float = 1e-3           # m, RMS along the circle vs the recorded q
    max_held_motion: float = float(np.radians(0.5))  # rad, motion of the joints held still
    min_axis_angle: float = float(np.radians(1.0))  # rad, consecutive axes closer to parallel
    #                                                 than this make an ill-conditioned DH row


@dataclass(frozen=True, eq=False)
class AxisFit:
    """One joint axis fitted from its segment, in the base frame F0 at the held configuration.

    ``point`` lies on the axis (inverse-variance mean of the circle centres of the tool
    points); ``direction`` is the unit axis, signed by the right-hand rule with increasing q.
    ``circles`` holds one :class:`~cobot_calib.geometry.Circle` per tool point (normal oriented
    like ``direction``; ``None`` where that point had fewer than 4 valid samples or could not be
    fitted). ``residual_rms`` (m) is the RMS 3-D point-to-circle distance over all points;
    ``tangential_rms`` (m) the RMS distance along the circle between each point and where the
    recorded joint angle puts it; ``arc`` (rad) the angle covered by the points (largest over
    the tool points) and ``joint_range`` (rad) the recorded range of q over the valid samples;
    ``n_points`` the valid samples (finite q and at least one finite tool point);
    ``direction_std`` (rad) and ``position_std`` (m, ⊥ the axis) the 1σ of the line from the fit
    covariance. ``flags`` maps a code (``short_arc``, ``large_residual``, ``few_points``,
    ``angle_mismatch``) to a reason a user can read.
    """

    joint: str
    point: np.ndarray
    direction: np.ndarray
    circles: tuple[Circle | None, ...]
    residual_rms: float
    tangential_rms: float
    arc: float
    joint_range: float
    n_points: int
    direction_std: float
    position_std: float
    flags: dict[str, str]

    @property
    def ok(self) -> bool:
        return not self.flags


@dataclass(frozen=True, eq=False)
class JointSegment:
    """The samples of one C-trajectory segment: ``joint`` (0-based) moves, the others hold.

    ``points``: ``(M, 3)`` or ``(M, k, 3)`` tool points (markers) in the base frame F0, each
    mapped with its own sample's base transform; NaN = gap or rejected by the cleaning stage.
    ``q``: ``(M, n)`` recorded joint angles (rad); a row with any NaN is skipped.
    """

    joint: int
    points: np.ndarray
    q: np.ndarray

    def points3(self) -> np.ndarray:
        """Points as ``(M, k, 3)``."""
        p = np.asarray(self.points, float)
        return p[:, None, :] if p.ndim == 2 else p


@dataclass(frozen=True, eq=False)
class GeometricDiagnostics:
    """What a user reads about a geometric identification (all SI, frames F0).

    Per joint *i* (0-based arrays): ``axes[i]`` the :class:`AxisFit` (at the held
    configuration), ``axis_points[i]``/``axis_directions[i]`` the line at q = 0, ``q_held[i]``
    the median readings during its segment, ``held_motion[i]`` (rad) the largest motion of the
    other joints, ``coverage[i]`` the recorded range as a fraction of the joint's limits.
    Per standard-DH row 1..n: ``kinds`` — ``skew``, ``intersecting``, ``parallel`` or
    ``coincident`` (from :func:`~cobot_calib.kinematics.dh.dh_from_axes`) for rows 1..n−1, and
    ``nominal`` or ``measured`` for row n (eq. 2.5: kept from the template when only tool points
    are measured, read from a measured tool pose otherwise); ``degenerate`` the 1-based rows
    whose common normal was not unique. ``tool_points_zero`` ``(k, 3)`` the tool points at q = 0
    and ``tool_point_rms`` ``(k,)`` the RMS scatter of every sample mapped to q = 0 around them
    (a whole-model consistency residual). ``base_correction``: ``T_base'_base`` [3.4–3.5].
    ``flags``: ``"<joint>.<code>"`` / ``"row<i>.<code>"`` → reason.
    """

    axes: tuple[AxisFit, ...]
    axis_points: np.ndarray
    axis_directions: np.ndarray
    q_held: np.ndarray
    held_motion: np.ndarray
    coverage: np.ndarray
    kinds: tuple[str, ...]
    degenerate: tuple[int, ...]
    tool_points_zero: np.ndarray
    tool_point_rms: np.ndarray
    base_correction: np.ndarray
    flags: dict[str, str]

    @property
    def ok(self) -> bool:
        return not self.flags

    def rows(self) -> list[dict]:
        """One plain dict per joint (SI units) for report tables."""
        return [{"joint": f.joint, "n_points": f.n_points, "residual_rms": f.residual_rms,
                 "tangential_rms": f.tangential_rms, "arc": f.arc, "joint_range": f.joint_range,
                 "coverage": float(self.coverage[i]), "direction_std": f.direction_std,
                 "position_std": f.position_std, "held_motion": float(self.held_motion[i]),
                 "dh_kind": self.kinds[i], "flags": sorted(f.flags)}
                for i, f in enumerate(self.axes)]


# --------------------------------------------------------------------------- 1. axis fit
def _orient(circle: Circle, p: np.ndarray, q: np.ndarray) -> tuple[Circle, np.ndarray]:
    """Sign the circle normal by the right-hand rule with increasing ``q``; return it and the
    tangential residuals (m) of the points against the recorded angle.

    With the normal n, the in-plane angle φ of a point about n grows with q iff the joint
    turns about +n. The sense is the sign ``s`` whose ``φ − s·q`` is the most nearly constant
    (largest mean resultant length) — insensitive to gaps, sample order and wrapping.
    """
    u, w = orthonormal_basis(circle.normal)
    rel = p - circle.centre
    phi = np.arctan2(rel @ w, rel @ u)
    z_pos, z_neg = np.mean(np.exp(1j * (phi - q))), np.mean(np.exp(1j * (phi + q)))
    if abs(z_neg) > abs(z_pos):
        flip = np.array([1, 1, 1, -1, -1, -1, 1.0])
        circle = replace(circle, normal=-circle.normal, covariance=flip[:, None] * circle.covariance * flip)
        phi, z_pos = -phi, np.conj(z_neg)
    return circle, circle.radius * wrap_angle(phi - q - np.angle(z_pos))


def _inverse_variance(values: np.ndarray, var: np.ndarray) -> tuple[np.ndarray, float]:
    """Inverse-variance weighted mean of ``values`` ``(m, 3)`` and its 1σ."""
    w = 1.0 / (np.asarray(var) + _EPS_VAR)
    return (w[:, None] * values).sum(axis=0) / w.sum(), float(np.sqrt(1.0 / w.sum()))


def _quality_flags(limits: FitLimits, arc, joint_range, residual, tangential, n_points) -> dict[str, str]:
    flags = {}
    if arc < limits.min_arc - 1e-9:  # slack for rounding: a 30° arc passes a 30° limit
        flags["short_arc"] = (f"arc {np.degrees(arc):.1f}° < {np.degrees(limits.min_arc):.1f}° "
                              f"(recorded range {np.degrees(joint_range):.1f}°): the axis is poorly determined")
    if residual > limits.max_residual:
        flags["large_residual"] = (f"circle residual {1e3 * residual:.3f} mm > {1e3 * limits.max_residual:.3f} mm: "
                                   "the points do not lie on one circle (other joints or the base moved?)")
    if n_points < limits.min_points:
        flags["few_points"] = f"{n_points} valid samples < {limits.min_points}"
    if tangential > limits.max_tangential_residual:
        flags["angle_mismatch"] = (f"points are {1e3 * tangential:.3f} mm RMS along the circle from where the "
                                   f"recorded joint angle puts them (> {1e3 * limits.max_tangential_residual:.3f} mm): "
                                   "time sync or segmentation?")
    return flags


def fit_joint_axis(points_base: np.ndarray, q_joint: np.ndarray, *, limits: FitLimits = FitLimits(),
                   joint: str = "joint") -> AxisFit:
    """Fit one joint axis from the tool points of its C-trajectory segment [2.6–2.12, §4].

    ``points_base``: ``(M, 3)`` or ``(M, k, 3)`` tool points in F0 (several markers per sample
    allowed: each draws its own circle about the same axis); ``q_joint``: ``(M,)`` recorded
    angle of the moving joint. Rows (or single markers) with NaN are skipped.

    Per tool point: plane by SVD and circle fit (:func:`cobot_calib.geometry.fit_circle`:
    algebraic, then geometric least squares); the normal is signed by the right-hand rule with
    increasing q (see :func:`_orient`). The tool points' lines are combined by inverse
    variance. Flags (with a :class:`GeometricWarning` each) per ``limits``.

    Raises :class:`AxisFitError` when no tool point has 4 valid samples that define a circle,
    or when the recorded angle does not change.
    """
    P = np.asarray(points_base, dtype=float)
    P = P[:, None, :] if P.ndim == 2 else P
    q = np.asarray(q_joint, dtype=float)
    if P.ndim != 3 or P.shape[-1] != 3 or q.shape != (len(P),):
        raise ValueError(f"{joint}: expected points (M, 3) or (M, k, 3) and q (M,), "
                         f"got {np.shape(points_base)} and {q.shape}")
    valid = np.isfinite(P).all(axis=-1) & np.isfinite(q)[:, None]  # (M, k)
    rows = valid.any(axis=1)
    n_points = int(rows.sum())
    if n_points < 4:
        raise AxisFitError(f"{n_points} valid samples, a circle needs at least 4", joint)
    joint_range = float(np.ptp(q[rows]))
    if joint_range <= 1e-9:
        raise AxisFitError("the recorded joint angle does not change: no rotation to fit", joint)

    circles, tangential, reasons = [], [], []
    for m in range(P.shape[1]):  # loop over the (few) tool points, not over samples
        sel = valid[:, m]
        if sel.sum() < 4:
            circles.append(None)
            reasons.append(f"tool point {m}: {int(sel.sum())} valid samples")
            continue
        try:
            circle = fit_circle(P[sel, m])
        except ValueError as exc:
            circles.append(None)
            reasons.append(f"tool point {m}: {exc}")
            continue
        circle, t = _orient(circle, P[sel, m], q[sel])
        circles.append(circle)
        tangential.append(t)
    fitted = [c for c in circles if c is not None]
    if not fitted:
        raise AxisFitError("no tool point defines a circle (" + "; ".join(reasons) + ")", joint)

    normals = np.array([c.normal for c in fitted])
    normal_var = np.array([c.normal_std_rad ** 2 for c in fitted])
    mean_normal, direction_std = _inverse_variance(normals, normal_var)
    direction = unit(mean_normal)
    perp = np.eye(3) - np.outer(direction, direction)
    centre_var = np.array([np.trace(perp @ c.covariance[:3, :3] @ perp) for c in fitted])
    point, position_std = _inverse_variance(np.array([c.centre for c in fitted]), centre_var)
    counts = np.array([c.n_points for c in fitted])
    residual = float(np.sqrt(np.sum(counts * np.array([c.residual_rms for c in fitted]) ** 2) / counts.sum()))
    tang = float(np.sqrt(np.mean(np.concatenate(tangential) ** 2)))
    arc = max(c.arc_angle for c in fitted)
    flags = _quality_flags(limits, arc, joint_range, residual, tang, n_points)
    _warn(flags, joint)
    return AxisFit(joint, point, direction, tuple(circles), residual, tang, arc, joint_range,
                   n_points, direction_std, position_std, flags)


# --------------------------------------------------------------------------- 2. zero configuration
def _rotate_about_lines(p: np.ndarray, q: np.ndarray, axis_points: np.ndarray,
                        axis_directions: np.ndarray, translate: bool = True) -> np.ndarray:
    """Undo rotations ``q[..., j]`` about the lines ``j = 0, 1, …`` in that order (joint 1
    first, the innermost joint last). ``p`` ``(..., 3)`` points (or directions with
    ``translate=False``); ``q`` broadcast against ``p.shape[:-1]`` with a trailing joint axis.

    Why this order: with the zero-configuration axes ξ_j, a point moves as
    ``p(q) = E_1(q_1) E_2(q_2) ⋯ E_m(q_m) p(0)`` (product of exponentials), so
    ``p(0) = E_m⁻¹ ⋯ E_1⁻¹ p(q)``: undo joint 1 first, joint m last.
    """
    p = np.array(p, dtype=float)
    q = np.asarray(q, dtype=float)
    for j in range(q.shape[-1]):
        c = axis_points[j] if translate else np.zeros(3)
        p = c + rotate_about_axis(p - c, axis_directions[j], -q[..., j])
    return p


def points_to_zero(points: np.ndarray, q: np.ndarray, axis_points: np.ndarray,
                   axis_directions: np.ndarray) -> np.ndarray:
    """Points measured at configurations ``q`` mapped to where they are at q = 0 (METHOD.md §4
    Note), by undoing the recorded angles about the zero-configuration axes.

    ``points`` ``(M, 3)`` or ``(M, k, 3)``; ``q`` ``(M, m)`` — the first ``m`` joints are
    undone (all of them for tool points; those before joint i for points on axis i);
    ``axis_points``/``axis_directions`` ``(≥ m, 3)`` the axes at q = 0 (unit directions).
    """
    p = np.asarray(points, float)
    q = np.asarray(q, float)
    q = q[:, None, :] if p.ndim == 3 else q
    return _rotate_about_lines(p, q, np.asarray(axis_points, float), unit(axis_directions))


def axes_to_zero(axis_points: np.ndarray, axis_directions: np.ndarray,
                 q_held: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axis lines measured at their own held configurations → lines at q = 0 (§4 Note).

    ``axis_points``/``axis_directions`` ``(n, 3)``: axis i as fitted while joint i moved;
    ``q_held`` ``(n, n)``: row i the joint readings during that segment (only ``q_held[i, :i]``
    matter). Recursively from the base: axis i is rotated about the already zero-configuration
    axes 1..i−1 by minus the recorded angles, joint 1 first and joint i−1 last. The DH θ of
    the result are then joint offsets directly (the reading is subtracted).
    """
    P = np.array(axis_points, dtype=float)
    D = unit(np.array(axis_directions, dtype=float))
    Q = np.asarray(q_held, dtype=float)
    for i in range(1, len(P)):
        P[i] = _rotate_about_lines(P[i], Q[i, :i], P[:i], D[:i])
        D[i] = _rotate_about_lines(D[i], Q[i, :i], P[:i], D[:i], translate=False)
    return P, D


# --------------------------------------------------------------------------- 3. DH from axes
def base_correction(axis_point: np.ndarray, axis_direction: np.ndarray,
                    plane_point: np.ndarray | None = None,
                    plane_normal: np.ndarray | None = None) -> np.ndarray:
    """``T_base'_base``: the marker base frame F0 corrected by the joint-1 axis [3.4–3.5].

    ``axis_point``/``axis_direction``: the measured joint-1 axis a1 in F0 (its sign is turned
    to the side of the plate normal). The plate plane P0 (point, normal z0) defaults to F0's
    xy-plane, as [3.1–3.3] build it. The corrected frame F0' has z = a1 (F0 turned by the
    smallest rotation taking z0 to a1, eq. 3.5 in the numerically safe form of
    :func:`cobot_calib.geometry.rotation_aligning`) and its origin where a1 crosses P0 (eq. 3.4).
    Returns the 4×4 transform mapping F0 coordinates to F0' coordinates; the base stage applies
    it as ``T_base'_world = T_base'_base @ T_base_world``. Raises ``ValueError`` when a1 is
    (nearly) parallel to P0.
    """
    c = np.asarray(axis_point, dtype=float)
    a1 = unit(axis_direction)
    pp = np.zeros(3) if plane_point is None else np.asarray(plane_point, dtype=float)
    z0 = np.array([0.0, 0.0, 1.0]) if plane_normal is None else unit(plane_normal)
    z0 = z0 if z0[2] >= 0 else -z0  # the plate normal points away from the floor, as F0's z
    cos_phi = float(a1 @ z0)
    if abs(cos_phi) < 1e-6:
        raise ValueError("base_correction: the joint-1 axis is parallel to the plate plane")
    a1 = a1 if cos_phi > 0 else -a1
    origin = c + ((pp - c) @ z0) / (a1 @ z0) * a1
    R = rotation_aligning(z0, a1) @ rotation_aligning(np.array([0.0, 0.0, 1.0]), z0)
    return invert_transform(make_transform(R, origin))


def _read_dh(T: np.ndarray) -> tuple[float, float, float, float]:
    """``(a, α, d, θ)`` of a standard-DH row read from ``^{n−1}T_n`` (eq. 2.5): θ from x_n
    projected ⊥ z_{n−1}, α about that x, d and a from the origin. Exact when ``T`` is
    DH-representable; otherwise the remainder is left to ``T_last_tool``."""
    x, z, o = T[:3, 0], T[:3, 2], T[:3, 3]
    theta = float(np.arctan2(x[1], x[0]))
    xn = np.array([np.cos(theta), np.sin(theta), 0.0])
    alpha = float(np.arctan2(np.cross([0.0, 0.0, 1.0], z) @ xn, z[2]))
    return float(o @ xn), alpha, float(o[2]), theta


def model_from_zero_axes(template: RobotModel, axis_points: np.ndarray, axis_directions: np.ndarray,
                         tool_points_zero: np.ndarray, *,
                         T_base_tool_zero: np.ndarray | None = None) -> tuple[RobotModel, AxesToDH]:
    """Calibrated model from the joint axes at q = 0 in F0 [2.1–2.5].

    Rows 1..n−1 by :func:`cobot_calib.kinematics.dh.dh_from_axes` [2.1–2.4] with the template's
    frames as ``x_hints`` (to keep the nominal's representation) and frame 0 = the corrected
    base F0' of :func:`base_correction` (z_0 = a1, origin on the plate plane, x_0 from F0).
    Last row [2.5]: ``^{n−1}T_n = (Π_{i<n} ^{i−1}T_i)^{-1} · ^0T_E · (^nT_E)^{-1}`` with the
    known tool transform ``^nT_E`` = ``template.T_last_tool``; ``^0T_E`` is ``T_base_tool_zero``
    when the tool frame was measured at q = 0, else the template's last row is kept (tool points
    alone cannot see frame n: any frame fixed to the last link fits them). ``tool_points_zero``
    ``(k, 3)`` are expressed in the new frame n. Returns the model in the template's convention
    (world = F0) and the raw :class:`~cobot_calib.kinematics.dh.AxesToDH`.
    """
    if any(t != "revolute" for t in template.joint_types):
        raise ValueError("geometric identification needs revolute joints (circles)")
    n = template.n_joints
    P = np.asarray(axis_points, float)
    D = unit(np.asarray(axis_directions, float))
    if P.shape != (n, 3) or D.shape != (n, 3):
        raise ValueError(f"expected {n} axis points and directions (n, 3), got {P.shape}, {D.shape}")
    std = to_standard(template.replace(T_world_base=np.eye(4)))
    zero = np.zeros(n)
    T_ref = invert_transform(base_correction(P[0], D[0]))
    hints = frames(std, zero).x[:, 0]
    hints[0] = T_ref[:3, 0]  # frame 0 = F0' exactly (x_0 of F0 turned by the eq. 3.5 rotation)
    # dh_from_axes's own last row (axis n → this flange's z line) is replaced below by eq. 2.5;
    # only its frames 0..n−1 are used, so the nominal flange serves when none was measured
    T_flange_guess = fk_last(std, zero)[0] if T_base_tool_zero is None else \
        np.asarray(T_base_tool_zero, float) @ invert_transform(template.T_last_tool)
    res = dh_from_axes(P, D, T_flange_guess, T_world_ref=T_ref, x_hints=hints)
    F_prev = res.frames[n - 1]
    if T_base_tool_zero is None:
        rel = dh_transform("standard_dh", std.a[-1], std.alpha[-1], std.d[-1], std.theta[-1])
    else:
        rel = invert_transform(F_prev) @ T_flange_guess  # eq. 2.5
    row = _read_dh(rel)
    a, alpha, d, theta = (np.concatenate([v[:-1], [r]]) for v, r in zip((res.a, res.alpha, res.d, res.theta), row))
    F_n = F_prev @ dh_transform("standard_dh", *row)
    F_n_inv = invert_transform(F_n)
    tool = transform_points(F_n_inv, np.atleast_2d(np.asarray(tool_points_zero, float)))
    T_last_tool = F_n_inv @ F_prev @ rel @ template.T_last_tool  # non-DH remainder × ^nT_E
    model = std.replace(a=a, alpha=alpha, d=d, theta=theta, T_world_base=res.T_world_base,
                        T_last_tool=T_last_tool, tool_points=tool)
    return convert(model, template.convention), res


# --------------------------------------------------------------------------- 4. whole session
def _held(seg: JointSegment, n: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Valid rows, median readings and the largest motion of the joints held still."""
    q = np.asarray(seg.q, float)
    if q.ndim != 2 or q.shape[1] != n or len(q) != len(seg.points3()):
        raise ValueError(f"segment of joint {seg.joint + 1}: expected q (M, {n}) matching "
                         f"points (M, …), got {q.shape} and {np.shape(seg.points)}")
    rows = np.isfinite(q).all(axis=1) & np.isfinite(seg.points3()).all(axis=-1).any(axis=1)
    if not rows.any():
        return rows, np.full(n, np.nan), np.nan
    q_med = np.median(q[rows], axis=0)
    others = np.delete(np.abs(q[rows] - q_med), seg.joint, axis=1)
    return rows, q_med, float(others.max()) if others.size else 0.0


def identify_geometric(segments: Sequence[JointSegment], template: RobotModel, *,
                       T_base_tool_zero: np.ndarray | None = None,
                       limits: FitLimits = FitLimits()) -> tuple[RobotModel, GeometricDiagnostics]:
    """Geometric identification of a C session (METHOD.md §4): segments → calibrated model.

    ``segments``: one :class:`JointSegment` per joint (any order), points in F0. ``template``:
    the nominal model (names, limits, convention, ``T_last_tool`` = the known tool transform
    ^nT_E, representation hints). ``T_base_tool_zero``: optionally the tool frame measured at
    q = 0 in F0 (a rigid body), used for the last row by eq. 2.5.

    1. :func:`fit_joint_axis` per segment (flags → warnings);
    2. :func:`axes_to_zero` with the median held readings; tool points of every sample to q = 0
       with :func:`points_to_zero` (their mean = the tool points, their scatter a check);
    3. :func:`model_from_zero_axes`; degenerate rows (parallel, coincident, or closer to
       parallel than ``limits.min_axis_angle``) are flagged with a
       :class:`DegenerateAxesWarning`.

    Returns the model (template's convention, world = F0, ``T_world_base`` = the corrected base
    F0') and its :class:`GeometricDiagnostics`. Raises :class:`AxisFitError` when an axis
    cannot be fitted and ``ValueError`` when the segments do not cover each joint once.
    """
    n = template.n_joints
    by_joint = {}
    for seg in segments:
        if not 0 <= seg.joint < n or seg.joint in by_joint:
            raise ValueError(f"segments: joint index {seg.joint} out of range or repeated (need each of 0..{n - 1} once)")
        by_joint[seg.joint] = seg
    if len(by_joint) != n:
        missing = sorted(set(range(n)) - set(by_joint))
        raise ValueError(f"segments: no segment for joint(s) {[i + 1 for i in missing]}")
    segs = [by_joint[i] for i in range(n)]
    k = {s.points3().shape[1] for s in segs}
    if len(k) != 1:
        raise ValueError(f"segments: the number of tool points differs between segments ({sorted(k)})")

    names = template.joint_names
    held = [_held(s, n) for s in segs]
    fits = tuple(fit_joint_axis(s.points3()[rows], np.asarray(s.q, float)[rows, s.joint], limits=limits,
                                joint=names[i]) for i, (s, (rows, _, _)) in enumerate(zip(segs, held)))
    q_held = np.array([h[1] for h in held])
    held_motion = np.array([h[2] for h in held])
    P0, D0 = axes_to_zero(np.array([f.point for f in fits]), np.array([f.direction for f in fits]), q_held)

    mapped = np.concatenate([points_to_zero(s.points3()[rows], np.asarray(s.q, float)[rows], P0, D0)
                             for s, (rows, _, _) in zip(segs, held)])
    tool_zero = np.nanmean(mapped, axis=0)
    tool_rms = np.sqrt(np.nanmean(np.sum((mapped - tool_zero) ** 2, axis=-1), axis=0))

    model, res = model_from_zero_axes(template, P0, D0, tool_zero, T_base_tool_zero=T_base_tool_zero)
    kinds = tuple(res.kinds[:-1]) + ("nominal" if T_base_tool_zero is None else "measured",)

    flags: dict[str, str] = {}
    for f in fits:
        flags.update({f"{f.joint}.{c}": r for c, r in f.flags.items()})
    new: dict[str, str] = {}
    for i in np.flatnonzero(held_motion > limits.max_held_motion):
        new[f"{names[i]}.held_joints_moved"] = (f"other joints moved by up to {np.degrees(held_motion[i]):.3f}° "
                                                f"(> {np.degrees(limits.max_held_motion):.3f}°) while {names[i]} was swept")
    for i in range(n - 1):
        angle = float(np.arccos(np.clip(abs(D0[i] @ D0[i + 1]), 0.0, 1.0)))
        if kinds[i] in ("parallel", "coincident"):
            new[f"row{i + 1}.{kinds[i]}"] = (f"axes {i + 1} and {i + 2} are {kinds[i]}: the common normal is not "
                                             "unique (d chosen 0); consider a Hayati parametrisation (§5)")
        elif angle < limits.min_axis_angle:
            new[f"row{i + 1}.near_parallel"] = (f"axes {i + 1} and {i + 2} are {np.degrees(angle):.3f}° from parallel: "
                                                f"d{i + 1} = {res.d[i]:.3f} m is ill-conditioned (§5 note)")
    for key, reason in new.items():
        warnings.warn(f"{key}: {reason}", _WARNINGS[key.split(".")[1]], stacklevel=2)
    flags.update(new)

    coverage = np.array([f.joint_range for f in fits]) / (template.q_max - template.q_min)
    diag = GeometricDiagnostics(fits, P0, D0, q_held, held_motion, coverage, kinds, tuple(res.degenerate),
                                tool_zero, tool_rms, base_correction(P0[0], D0[0]), flags)
    return model, diag


# --------------------------------------------------------------------------- planning helper
def circle_sweeps(model: RobotModel, q_hold: np.ndarray, *, margin: float = 0.1, speed: float = 0.1,
                  rate: float = 240.0, n_samples: int | None = None) -> list[np.ndarray]:
    """Joint angles of a C-trajectory (METHOD.md §3): per joint, ``(M_j, n)`` samples where
    joint j sweeps its limits shrunk by ``margin`` (rad) and the others hold ``q_hold``.

    ``M_j`` = ``n_samples`` if given, else the samples at ``rate`` (Hz) of a sweep at ``speed``
    × the joint's maximum velocity (``model.v_max``) — e.g. 10 % speed at 240 Hz.
    """
    q_hold = np.asarray(q_hold, float)
    lo, hi = model.q_min + margin, model.q_max - margin
    out = []
    for j in range(model.n_joints):
        if n_samples is None:
            if model.v_max is None:
                raise ValueError("circle_sweeps: the model has no v_max; pass n_samples")
            m = int(np.ceil((hi[j] - lo[j]) / (speed * model.v_max[j]) * rate)) + 1
        else:
            m = n_samples
        q = np.tile(q_hold, (m, 1))
        q[:, j] = np.linspace(lo[j], hi[j], m)
        out.append(q)
    return out
