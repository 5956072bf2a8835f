"""Dual-robot base calibration by three-point wire-sensor measurement (METHOD.md §7).

A calibration tool with frame {G} stands between the robots. A draw-wire sensor's cable end sits
at a calibration point p_k (k = 1, 2, 3); for each point the robot's tool end adapter is taught
to several points t_ij, each giving a rope length L_ijk and the pendant position t_ij in the
robot base {B_i}. From those:

1. multilateration [3.13, 4.6]: p_k in {B_i} from ``‖t_ij − p_k‖ = L_ijk`` (robust least
   squares, gross errors flagged);
2. {G} in {B_i} [3.14, 3.15] from p1, p2, p3;
3. robot to robot [3.12]: ``T_B2_B1 = T_B2_G · (T_B1_G)⁻¹`` (the thesis's H_{B2}^{B1});
4. repeatability between two groups of teach points [4.7–4.12];
5. tool-centre frame [3.9, 3.10] from pendant and forward-kinematics poses.

Frame names follow the project convention: ``T_a_b`` is ^aT_b, the pose of frame b expressed
in frame a (it maps b-coordinates to a-coordinates). The thesis writes the same matrix
H_a^b, so ``T_B1_G`` = H_{B1}^G = [X Y Z O; 0 0 0 1] with the axes and origin of {G} in {B1}.

The first half of this module is the functional core (numpy in, numpy out, metres and
radians). The second half is the shell: the CSV/YAML readers (millimetres and degrees are
converted at that boundary), the output writers and the click ``command``.
"""
from __future__ import annotations

import difflib
import itertools
import typing
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import click
import numpy as np
import pandas as pd
from pydantic import Field, field_validator, model_validator
from scipy.optimize import least_squares

from pipeline.config import Strict, parse, read_yaml
from pipeline.errors import InputError
from pipeline.geometry import invert_transform, make_transform, unit, lstsq
from pipeline.io.files import atomic_path, atomic_write_text
from pipeline.io.parquet import file_hash, write_parquet

MM = 1e-3                     # metres per millimetre
POINTS = ("p1", "p2", "p3")   # calibration points of the tool, in the order of [3.15]
ALL = "all"                   # the group that holds every teach point
MIN_TEACH = 4                 # 3 spheres meet in two mirror-image points


# =============================================================================================
# Functional core — SI units, no I/O
# =============================================================================================
class DegenerateGeometry(ValueError):
    """The teach points cannot determine a calibration point (too few, coplanar, ambiguous)."""


@dataclass(frozen=True)
class FitSettings:
    """Settings of the multilateration (all lengths in metres).

    ``noise``: expected 1σ of a rope length; ``f_scale``: scale of the robust loss in multiples
    of ``noise``; a teach point is a gross error when ``|r| > max(gross_k · σ_MAD, gross_floor)``
    with σ_MAD = 1.4826 · median |r|; ``coplanar_tol``: smallest / largest singular value of the
    centred teach points below which they count as coplanar.
    """

    noise: float = 0.1 * MM
    loss: str = "soft_l1"
    f_scale: float = 3.0
    gross_k: float = 5.0
    gross_floor: float = 0.5 * MM
    coplanar_tol: float = 1e-3


@dataclass(frozen=True)
class Multilateration:
    """One calibration point from its teach points [3.13, 4.6].

    ``residuals`` (N,) are ``‖t_j − p‖ − L_j`` for every teach point (gross errors included);
    ``gross`` (N,) flags the gross errors; ``covariance`` is σ̂² (JᵀJ)⁻¹ over the used points
    with σ̂² = Σr²/(n_used − 3); ``threshold`` the gross-error threshold that was applied.
    """

    point: np.ndarray
    covariance: np.ndarray
    residuals: np.ndarray
    gross: np.ndarray
    threshold: float

    @property
    def n_used(self) -> int:
        return int((~self.gross).sum())

    @property
    def rms(self) -> float:
        """RMS of the residuals of the used (non-gross) teach points."""
        return float(np.sqrt(np.mean(self.residuals[~self.gross] ** 2)))

    @property
    def std(self) -> np.ndarray:
        """1σ of the point along x, y, z."""
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))


def check_teach_geometry(t: np.ndarray, coplanar_tol: float = 1e-3) -> np.ndarray:
    """Reject teach points that cannot fix a point by multilateration; return the unit normal
    of their best-fit plane.

    Needs ≥ 4 points that are not coplanar: spheres about coplanar centres meet in a point and
    its mirror image through that plane [3.13]. Coplanar means ``s3 / s1 < coplanar_tol`` for
    the singular values of the centred points.
    """
    n = len(t)
    if n < MIN_TEACH:
        raise DegenerateGeometry(
            f"{n} teach point(s): at least {MIN_TEACH} non-coplanar teach points are needed "
            "(three spheres meet in two mirror-image points)")
    _, s, vt = np.linalg.svd(t - t.mean(axis=0), full_matrices=False)
    ratio = s[2] / s[0] if s[0] > 0 else 0.0
    if ratio < coplanar_tol:
        spread = s / np.sqrt(n) / MM
        raise DegenerateGeometry(
            f"the {n} teach points are coplanar (out-of-plane spread {spread[2]:.3g} mm vs "
            f"in-plane {spread[0]:.3g} mm, ratio {ratio:.2g} < {coplanar_tol:g}): the calibration "
            "point and its mirror image through that plane fit the lengths equally well (mirror "
            "ambiguity). Teach at least one point well above or below the plane of the others")
    return vt[2]


def multilaterate_linear(t: np.ndarray, L: np.ndarray) -> np.ndarray:
    """Linearised multilateration: the initial guess for [4.6].

    With the teach points centred, ``d_j = t_j − t̄`` and ``q = p − t̄``, each sphere
    ``‖d_j − q‖² = L_j²`` reads ``‖d_j‖² − 2 d_jᵀq + ‖q‖² = L_j²``; subtracting the mean
    equation removes ``‖q‖²`` and leaves the linear system ``−2 d_jᵀ q = ΔL_j² − Δ‖d_j‖²``.
    Exact for noise-free lengths; biased, but close, with noise.
    """
    c = t.mean(axis=0)
    d = t - c
    L2 = L ** 2
    d2 = (d ** 2).sum(axis=1)
    b = (L2 - L2.mean()) - (d2 - d2.mean())
    q = lstsq(-2.0 * d, b)
    return c + q


def sphere_residuals(p: np.ndarray, t: np.ndarray, L: np.ndarray) -> np.ndarray:
    """Residuals of [3.13]: ``r_j = ‖t_j − p‖ − L_j`` (model minus measured)."""
    return np.linalg.norm(t - p, axis=1) - L


def _sphere_jacobian(p: np.ndarray, t: np.ndarray, L: np.ndarray) -> np.ndarray:
    """∂r_j/∂p = (p − t_j)/‖p − t_j‖ (unit vectors from the teach points to the point)."""
    return unit(p - t)


def _least_squares(p0, t, L, loss="linear", f_scale=1.0):
    method = "lm" if loss == "linear" else "trf"
    return least_squares(sphere_residuals, p0, jac=_sphere_jacobian, args=(t, L), method=method,
                         loss=loss, f_scale=f_scale, xtol=1e-15, ftol=1e-15, gtol=1e-15)


def _gross_threshold(r: np.ndarray, settings: FitSettings) -> float:
    """``max(k · σ_MAD, floor)`` with the robust σ_MAD = 1.4826 · median |r|."""
    return max(settings.gross_k * 1.4826 * float(np.median(np.abs(r))), settings.gross_floor)


def multilaterate(t: np.ndarray, L: np.ndarray, settings: FitSettings = FitSettings()
                  ) -> Multilateration:
    """Calibration point from teach points ``t`` (N, 3) and rope lengths ``L`` (N,) [3.13, 4.6].

    1. degenerate geometry is rejected (:func:`check_teach_geometry`);
    2. initial guess: the linearised solution (:func:`multilaterate_linear`) and its mirror
       image through the teach-point plane; both are refined with a robust loss and the better
       one kept — if the other is a distinct point that explains as many lengths (no more
       gross errors), the geometry is mirror-ambiguous and rejected;
    3. gross errors: ``|r| > max(k · 1.4826 · median|r|, floor)``; the point is refitted by
       plain least squares on the remaining points until the flags settle;
    4. uncertainty: σ̂² (JᵀJ)⁻¹ with σ̂² = Σr²/(n_used − 3).
    """
    t = np.asarray(t, dtype=float)
    L = np.asarray(L, dtype=float)
    if t.ndim != 2 or t.shape[1] != 3 or L.shape != (len(t),):
        raise ValueError(f"multilaterate: expected (N, 3) and (N,), got {t.shape} and {L.shape}")
    normal = check_teach_geometry(t, settings.coplanar_tol)
    robust = dict(loss=settings.loss, f_scale=settings.f_scale * settings.noise)
    p_lin = multilaterate_linear(t, L)
    p_mirror = p_lin - 2.0 * ((p_lin - t.mean(axis=0)) @ normal) * normal
    fits = sorted((_least_squares(p, t, L, **robust) for p in (p_lin, p_mirror)),
                  key=lambda s: s.cost)
    best, other = fits
    threshold = _gross_threshold(best.fun, settings)
    if (np.linalg.norm(other.x - best.x) > 10 * settings.gross_floor
            and np.sum(np.abs(other.fun) > threshold) <= np.sum(np.abs(best.fun) > threshold)):
        raise DegenerateGeometry(
            "mirror ambiguity: two solutions "
            f"{np.linalg.norm(other.x - best.x) / MM:.1f} mm apart (the point and its mirror "
            "image through the teach-point plane) fit the lengths about equally well; the teach "
            "points are too few or too close to coplanar — add teach points farther above or "
            "below that plane")

    p, used = best.x, None
    for _ in range(10):                      # flags settle in one or two rounds in practice
        r = sphere_residuals(p, t, L)
        threshold = _gross_threshold(r, settings)
        new_used = np.abs(r) <= threshold
        if new_used.sum() < MIN_TEACH:
            raise DegenerateGeometry(
                f"{(~new_used).sum()} of {len(t)} teach points are gross errors "
                f"(|residual| > {threshold / MM:.3g} mm); fewer than {MIN_TEACH} remain")
        if used is not None and np.array_equal(new_used, used):
            break
        used = new_used
        p = _least_squares(p, t[used], L[used]).x

    r = sphere_residuals(p, t, L)
    J = _sphere_jacobian(p, t[used], L[used])
    sigma2 = float(np.sum(r[used] ** 2) / (used.sum() - 3))
    cov = sigma2 * np.linalg.pinv(J.T @ J)
    return Multilateration(p, cov, r, ~used, float(threshold))


def nominal_points(z1: float, z2: float, x3: float) -> np.ndarray:
    """Calibration points in {G} [3.15]: rows p1 = (0, 0, z1), p2 = (0, 0, z2), p3 = (x3, 0, 0)."""
    return np.array([[0.0, 0.0, z1], [0.0, 0.0, z2], [x3, 0.0, 0.0]])


def frame_from_points(p1: np.ndarray, p2: np.ndarray, p3: np.ndarray) -> np.ndarray:
    """Frame spanned by three points [3.14] (METHOD.md Note, replacing [3.16, 3.17]).

    ``Z = (p1 − p2)/‖·‖``; ``Y = Z × (p3 − p2)``, normalised; ``X = Y × Z``; the origin is the
    foot of the perpendicular from p3 on the line p1p2, ``O = p2 + ((p3 − p2)·Z) Z``.
    Returns ``[X Y Z O; 0 0 0 1]`` in the frame the points are expressed in.
    """
    p1, p2, p3 = (np.asarray(v, dtype=float) for v in (p1, p2, p3))
    try:
        z = unit(p1 - p2)
        y = unit(np.cross(z, p3 - p2))
    except ValueError:
        raise DegenerateGeometry("the three calibration points are collinear or coincide; "
                                 "they do not span a frame") from None
    x = np.cross(y, z)
    origin = p2 + ((p3 - p2) @ z) * z
    return make_transform(np.column_stack([x, y, z]), origin)


def frame_G_in_base(p_base: np.ndarray, p_G: np.ndarray) -> np.ndarray:
    """``T_B_G`` (= H_B^G [3.14]) from the measured points ``p_base`` (3, 3) in {B} and their
    nominal coordinates ``p_G`` (3, 3) in {G} [3.15].

    The construction of :func:`frame_from_points` gives a frame F both ways: ``T_B_F`` from the
    measured points and ``T_G_F`` from the nominal ones, so ``T_B_G = T_B_F · (T_G_F)⁻¹``. For
    the geometry of [3.15] with z1 > z2 and x3 > 0, ``T_G_F`` is the identity and F is {G}
    itself; the product keeps other sign choices correct as well.
    """
    return frame_from_points(*p_base) @ invert_transform(frame_from_points(*p_G))


def relative_transform(T_a_G: np.ndarray, T_b_G: np.ndarray) -> np.ndarray:
    """Robot to robot [3.12]: ``T_a_b = T_a_G · (T_b_G)⁻¹``, the pose of base b in base a.

    The thesis's ``H_{B2}^{B1} = H_{B2}^G · (H_{B1}^G)⁻¹`` is ``relative_transform(T_B2_G,
    T_B1_G)`` = ``T_B2_B1``: it maps B1-coordinates to B2-coordinates.
    """
    return T_a_G @ invert_transform(T_b_G)


def point_distances(p: np.ndarray) -> np.ndarray:
    """Distances ``[‖p1 − p2‖, ‖p2 − p3‖, ‖p1 − p3‖]`` of three points (3, 3)."""
    p = np.asarray(p, dtype=float)
    return np.linalg.norm(p[[0, 1, 0]] - p[[1, 2, 2]], axis=1)


def euler_zyx(R: np.ndarray) -> np.ndarray:
    """ZYX Euler angles ``(α, β, γ)`` of ``R = Rz(α) Ry(β) Rx(γ)`` [4.8–4.10].

    ``α = atan2(n21, n11)``, ``β = asin(−n31)``, ``γ = atan2(n32, n33)`` (1-based n_ij).
    Works on stacks ``(..., 3, 3)``.
    """
    R = np.asarray(R, dtype=float)
    return np.stack([np.arctan2(R[..., 1, 0], R[..., 0, 0]),
                     np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0)),
                     np.arctan2(R[..., 2, 1], R[..., 2, 2])], axis=-1)


def rotation_zyx(angles: np.ndarray) -> np.ndarray:
    """``Rz(α) Ry(β) Rx(γ)`` from ZYX Euler angles ``(..., 3)`` (the pendant's convention)."""
    a = np.asarray(angles, dtype=float)
    ca, cb, cg = np.cos(a[..., 0]), np.cos(a[..., 1]), np.cos(a[..., 2])
    sa, sb, sg = np.sin(a[..., 0]), np.sin(a[..., 1]), np.sin(a[..., 2])
    R = np.stack([ca * cb, ca * sb * sg - sa * cg, ca * sb * cg + sa * sg,
                  sa * cb, sa * sb * sg + ca * cg, sa * sb * cg - ca * sg,
                  -sb, cb * sg, cb * cg], axis=-1)
    return R.reshape(a.shape[:-1] + (3, 3))


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles to (−π, π]."""
    w = np.mod(np.asarray(a, dtype=float) + np.pi, 2 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)


def repeatability(T_1: np.ndarray, T_2: np.ndarray) -> tuple[float, float]:
    """Repeatability of a frame estimated from two groups of teach points [4.7–4.12].

    ``Δ_p = ‖O_1 − O_2‖`` (origins) and ``Δ_a = ‖(α, β, γ)_1 − (α, β, γ)_2‖`` with ZYX Euler
    angles (:func:`euler_zyx`) and each difference wrapped to (−π, π]. Returns ``(Δ_p, Δ_a)``
    in metres and radians.
    """
    dp = float(np.linalg.norm(T_1[:3, 3] - T_2[:3, 3]))
    da = float(np.linalg.norm(wrap_angle(euler_zyx(T_1[:3, :3]) - euler_zyx(T_2[:3, :3]))))
    return dp, da


def pose_zyx(position: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Homogeneous pose(s) from position(s) ``(..., 3)`` and ZYX Euler angles ``(..., 3)``."""
    return make_transform(rotation_zyx(angles), position)


def average_rotation(R: np.ndarray) -> np.ndarray:
    """Least-squares mean of rotations ``(N, 3, 3)``: the rotation nearest (Frobenius) to
    their sum, by SVD projection onto SO(3)."""
    U, _, Vt = np.linalg.svd(np.sum(R, axis=0))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    return U @ D @ Vt


@dataclass(frozen=True)
class ToolFrame:
    """Tool-centre frame ``T_E_T`` (tool in flange) [3.9, 3.10] and its per-pose residuals:
    ``position_residuals`` (N,) in m and ``angle_residuals`` (N,) in rad, each pose's
    ``(T_B_E)⁻¹ T_B_T`` against the mean."""

    T_E_T: np.ndarray
    position_residuals: np.ndarray
    angle_residuals: np.ndarray

    @property
    def position_rms(self) -> float:
        return float(np.sqrt(np.mean(self.position_residuals ** 2)))

    @property
    def angle_rms(self) -> float:
        return float(np.sqrt(np.mean(self.angle_residuals ** 2)))


def tool_frame(T_B_T: np.ndarray, T_B_E: np.ndarray) -> ToolFrame:
    """Tool-centre frame from N pendant poses ``T_B_T`` and forward-kinematics flange poses
    ``T_B_E`` (both (N, 4, 4), in the robot base).

    Each pose gives ``H_E^T = (H_B^E)⁻¹ H_B^T`` [3.9]; the least-squares average [3.10] is the
    SVD-projected mean rotation (:func:`average_rotation`) and the mean translation.
    """
    T_B_T = np.asarray(T_B_T, dtype=float).reshape(-1, 4, 4)
    T_B_E = np.asarray(T_B_E, dtype=float).reshape(-1, 4, 4)
    if len(T_B_T) != len(T_B_E) or len(T_B_T) == 0:
        raise ValueError(f"tool_frame: need as many pendant as FK poses (≥ 1), got "
                         f"{len(T_B_T)} and {len(T_B_E)}")
    X = invert_transform(T_B_E) @ T_B_T
    R = average_rotation(X[:, :3, :3])
    t = X[:, :3, 3].mean(axis=0)
    dR = np.einsum("ji,njk->nik", R, X[:, :3, :3])
    cos = np.clip((np.trace(dR, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return ToolFrame(make_transform(R, t), np.linalg.norm(X[:, :3, 3] - t, axis=1),
                     np.arccos(cos))


# --------------------------------------------------------------------------- whole calibration
@dataclass(frozen=True)
class PointFit:
    """The fit of one calibration point for one robot and group; ``rows`` index the table."""

    robot: str
    point: str
    group: str
    rows: np.ndarray
    fit: Multilateration


@dataclass(frozen=True)
class Frame:
    """A named transform ``T_parent_child`` (SI) estimated from the teach points of ``group``."""

    parent: str
    child: str
    group: str
    T: np.ndarray

    @property
    def name(self) -> str:
        return f"T_{self.parent}_{self.child}"


@dataclass
class DualbaseResult:
    """Everything :func:`calibrate` computes (SI units)."""

    robots: list[str]
    groups: list[str]
    nominal: np.ndarray
    fits: list[PointFit]
    frames: list[Frame]
    repeatability: pd.DataFrame
    distances: pd.DataFrame
    tool_frames: dict[str, ToolFrame] = field(default_factory=dict)

    def frame(self, parent: str, child: str, group: str = ALL) -> np.ndarray:
        for f in self.frames:
            if (f.parent, f.child, f.group) == (parent, child, group):
                return f.T
        raise KeyError(f"T_{parent}_{child} ({group})")

    def point(self, robot: str, point: str, group: str = ALL) -> PointFit:
        for f in self.fits:
            if (f.robot, f.point, f.group) == (robot, point, group):
                return f
        raise KeyError(f"{robot} {point} ({group})")


def calibrate(table: pd.DataFrame, robots: list[str], nominal: np.ndarray,
              settings: FitSettings = FitSettings(), compare: list[str] | None = None
              ) -> DualbaseResult:
    """Calibrate every robot's {G} and the robot-to-robot transforms [3.12–3.15, 4.6–4.12].

    ``table``: one row per teach point with columns ``robot, point (p1|p2|p3), group, x, y, z,
    length`` in metres (``group`` may be empty strings). ``robots``: names, the first is the
    reference base B1. ``nominal``: (3, 3) points in {G} [3.15]. ``compare``: groups compared
    for repeatability (default: every group in the table), pairwise in order.

    Fits are made for group ``"all"`` (every teach point) and for each group separately. Frames:
    ``T_<robot>_G`` per robot and, for every other robot ``Bi``, ``T_<Bi>_<B1>`` (the thesis's
    H_{B2}^{B1}) and its inverse ``T_<B1>_<Bi>``.
    """
    groups = [ALL] + sorted(g for g in table["group"].unique() if g != "")
    compare = [g for g in groups[1:]] if compare is None else list(compare)
    xyz = table[["x", "y", "z"]].to_numpy(float)
    length = table["length"].to_numpy(float)
    fits, frames, dist_rows = [], [], []
    nominal_d = point_distances(nominal)
    for group in groups:
        in_group = np.ones(len(table), bool) if group == ALL else (table["group"] == group).to_numpy()
        T_G = {}
        for robot in robots:
            P = []
            for point in POINTS:
                rows = np.flatnonzero(in_group & (table["robot"] == robot).to_numpy()
                                      & (table["point"] == point).to_numpy())
                try:
                    fit = multilaterate(xyz[rows], length[rows], settings)
                except DegenerateGeometry as exc:
                    raise DegenerateGeometry(
                        f"robot '{robot}', point {point}, group '{group}': {exc}") from None
                fits.append(PointFit(robot, point, group, rows, fit))
                P.append(fit.point)
            try:
                T_G[robot] = frame_G_in_base(np.array(P), nominal)
            except DegenerateGeometry as exc:
                raise DegenerateGeometry(f"robot '{robot}', group '{group}': {exc}") from None
            frames.append(Frame(robot, "G", group, T_G[robot]))
            measured_d = point_distances(np.array(P))
            for name, m, n in zip(("p1-p2", "p2-p3", "p1-p3"), measured_d, nominal_d):
                dist_rows.append(dict(robot=robot, group=group, pair=name, measured=m,
                                      nominal=n, error=m - n))
        ref = robots[0]
        for robot in robots[1:]:
            frames.append(Frame(robot, ref, group, relative_transform(T_G[robot], T_G[ref])))
            frames.append(Frame(ref, robot, group, relative_transform(T_G[ref], T_G[robot])))

    result = DualbaseResult(list(robots), groups, np.asarray(nominal, float), fits, frames,
                            pd.DataFrame(), pd.DataFrame(dist_rows))
    result.repeatability = _repeatability_table(result, compare)
    return result


def synthetic_table(T_B_G: dict[str, np.ndarray], nominal: np.ndarray, rng: np.random.Generator,
                    n_teach: int = 14, groups: tuple[str, ...] = ("A", "B"),
                    length_noise: float = 0.1 * MM, length_noise_per_m: float = 0.0,
                    position_noise: float = 0.0) -> pd.DataFrame:
    """Forward model of the measurement, for examples, tests and benchmarks (SI).

    For every robot (``T_B_G``: the true {G} in its base) and calibration point [3.15], draws
    ``n_teach`` teach points in a box between the base and the tool (0.45 m from the points'
    centroid towards the base, ±0.2 × ±0.35 m horizontally, 0–0.6 m above the centroid), the
    true rope lengths ``‖t − p‖`` plus Gaussian noise of σ = ``length_noise +
    length_noise_per_m · L`` and pendant positions with σ = ``position_noise`` per axis. Teach
    points are numbered 1…n and split into consecutive ``groups``. Columns as
    :func:`calibrate` expects, plus ``true_length``.
    """
    rows = []
    for robot, T in T_B_G.items():
        p = (T[:3, :3] @ np.asarray(nominal, float).T).T + T[:3, 3]
        c = p.mean(axis=0)
        toward = -unit(np.array([c[0], c[1], 0.0]))
        side = np.cross([0.0, 0.0, 1.0], toward)
        for point, pk in zip(POINTS, p):
            u = rng.uniform([-0.2, -0.35, 0.0], [0.2, 0.35, 0.6], size=(n_teach, 3))
            t = c + 0.45 * toward + u[:, :1] * toward + u[:, 1:2] * side + u[:, 2:] * [0, 0, 1]
            L = np.linalg.norm(t - pk, axis=1)
            sigma = length_noise + length_noise_per_m * L
            rows.append(pd.DataFrame({
                "robot": robot, "point": point, "teach": np.arange(1, n_teach + 1).astype(str),
                "group": [groups[i * len(groups) // n_teach] for i in range(n_teach)]
                if groups else "",
                "length": L + rng.normal(size=n_teach) * sigma, "true_length": L,
                "x": t[:, 0], "y": t[:, 1], "z": t[:, 2]}))
            if position_noise:
                rows[-1][["x", "y", "z"]] += rng.normal(size=(n_teach, 3)) * position_noise
    return pd.concat(rows, ignore_index=True)


def _repeatability_table(result: DualbaseResult, compare: list[str]) -> pd.DataFrame:
    """Δ_p, Δ_a [4.7–4.12] of every frame and Δ_p of every point between each pair of groups."""
    rows = []
    for g1, g2 in itertools.combinations(compare, 2):
        for f in (f for f in result.frames if f.group == g1):
            dp, da = repeatability(f.T, result.frame(f.parent, f.child, g2))
            rows.append(dict(item=f.name, group_1=g1, group_2=g2, delta_p=dp, delta_a=da))
        for f in (f for f in result.fits if f.group == g1):
            other = result.point(f.robot, f.point, g2).fit.point
            rows.append(dict(item=f"{f.robot}/{f.point}", group_1=g1, group_2=g2,
                             delta_p=float(np.linalg.norm(f.fit.point - other)), delta_a=np.nan))
    return pd.DataFrame(rows, columns=["item", "group_1", "group_2", "delta_p", "delta_a"])


# =============================================================================================
# Shell — files in millimetres / degrees, outputs, command line
# =============================================================================================
REQUIRED_COLUMNS = ("robot", "point", "teach", "length_mm", "x_mm", "y_mm", "z_mm")
OPTIONAL_COLUMNS = ("group", "note")
TOOL_COLUMNS = ("robot", "pose",
                "tcp_x_mm", "tcp_y_mm", "tcp_z_mm", "tcp_a_deg", "tcp_b_deg", "tcp_c_deg",
                "flange_x_mm", "flange_y_mm", "flange_z_mm",
                "flange_a_deg", "flange_b_deg", "flange_c_deg")
MATRIX_COLUMNS = tuple(f"m{i}{j}" for i in range(4) for j in range(4))


# --------------------------------------------------------------------------- configuration
class RobotConfig(Strict):
    name: str = Field(min_length=1)
    description: str = ""


class GeometryConfig(Strict):
    """Calibration points in {G} [3.15], millimetres."""

    z1_mm: float
    z2_mm: float
    x3_mm: float

    @model_validator(mode="after")
    def _spans_a_frame(self):
        if self.z1_mm == self.z2_mm:
            raise ValueError("z1_mm and z2_mm must differ (p1 and p2 define the Z axis)")
        if self.x3_mm == 0:
            raise ValueError("x3_mm must not be 0 (p3 must lie off the line p1p2)")
        return self


class FitConfig(Strict):
    noise_mm: float = Field(0.1, gt=0)
    loss: typing.Literal["soft_l1", "huber", "cauchy", "arctan", "linear"] = "soft_l1"
    f_scale: float = Field(3.0, gt=0)
    gross_k: float = Field(5.0, gt=0)
    gross_floor_mm: float = Field(0.5, ge=0)
    coplanar_tol: float = Field(1e-3, gt=0, lt=1)

    def settings(self) -> FitSettings:
        return FitSettings(self.noise_mm * MM, self.loss, self.f_scale, self.gross_k,
                           self.gross_floor_mm * MM, self.coplanar_tol)


class DualbaseConfig(Strict):
    """``dualbase.yaml``: see docs/dualbase.md."""

    table: str | None = None
    robots: list[RobotConfig] = Field(min_length=1)
    geometry: GeometryConfig
    groups: list[str] | None = None
    fit: FitConfig = FitConfig()

    @field_validator("robots")
    @classmethod
    def _unique_names(cls, robots):
        names = [r.name for r in robots]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"robot names must be unique, repeated: {', '.join(dup)}")
        return robots

    @field_validator("groups")
    @classmethod
    def _groups(cls, groups):
        if groups is not None and (len(groups) < 2 or len(set(groups)) != len(groups)):
            raise ValueError("list at least two distinct groups")
        if groups and ALL in groups:
            raise ValueError(f"'{ALL}' is the built-in group of every teach point; do not list it")
        return groups


def load_config(path: str | Path) -> DualbaseConfig:
    """Read and validate ``dualbase.yaml`` (:func:`pipeline.config.read_yaml`, i.e.
    yaml.safe_load, and strict pydantic models)."""
    path = Path(path)
    try:
        data = read_yaml(path)
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the config: {exc}", file=path) from None
    if not isinstance(data, dict):
        raise InputError("the config must be a mapping of keys", file=path,
                         expected="keys robots, geometry (and optionally table, groups, fit)")
    return parse(DualbaseConfig, data, path)


# --------------------------------------------------------------------------- tables
def _read_csv(path: Path, required: tuple, optional: tuple) -> pd.DataFrame:
    """CSV as strings with stripped header; checks the columns. ``line`` = file line number."""
    try:
        raw = pd.read_csv(path, dtype=str, keep_default_na=False, skipinitialspace=True,
                          encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError("table not found", file=path) from None
    except pd.errors.EmptyDataError:
        raise InputError("the table is empty", file=path,
                         expected=f"a header {','.join(required)}") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise InputError(f"malformed CSV: {exc}", file=path) from None
    except OSError as exc:
        raise InputError(f"cannot read the table: {exc}", file=path) from None
    raw.columns = [str(c).strip() for c in raw.columns]
    missing = [c for c in required if c not in raw.columns]
    if missing:
        raise InputError(f"missing column(s) {', '.join(missing)}", file=path, column=missing[0],
                         expected=f"columns {','.join(required)}"
                                  f"{' [,' + ','.join(optional) + ']' if optional else ''}")
    unknown = [c for c in raw.columns if c not in required + optional]
    if unknown:
        close = difflib.get_close_matches(unknown[0], required + optional, 1)
        raise InputError("unknown column" + (f"; did you mean '{close[0]}'?" if close else ""),
                         file=path, column=unknown[0],
                         expected=f"columns {','.join(required + optional)}")
    if raw.empty:
        raise InputError("the table has no data rows", file=path)
    raw = raw.fillna("").apply(lambda c: c.str.strip())
    raw["line"] = np.arange(len(raw)) + 2
    return raw


def _numeric(raw: pd.DataFrame, column: str, path: Path) -> np.ndarray:
    values = pd.to_numeric(raw[column], errors="coerce").to_numpy(float)
    bad = ~np.isfinite(values)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"not a finite number: {raw[column].iloc[i]!r}", file=path,
                         row=int(raw["line"].iloc[i]), column=column, expected="a number")
    return values


def _names(raw: pd.DataFrame, column: str, path: Path, allowed=None) -> pd.Series:
    values = raw[column]
    for i in np.flatnonzero((values == "").to_numpy()):
        raise InputError("empty cell", file=path, row=int(raw["line"].iloc[i]), column=column)
    if allowed is not None:
        for i in np.flatnonzero(~values.isin(allowed).to_numpy()):
            raise InputError(f"unknown {column} {values.iloc[i]!r}", file=path,
                             row=int(raw["line"].iloc[i]), column=column,
                             expected=f"one of {', '.join(allowed)}")
    return values


def _point_label(value: str) -> str:
    v = value.lower()
    return f"p{v}" if v in ("1", "2", "3") else v


def load_measurements(path: str | Path, robots: list[str]) -> pd.DataFrame:
    """Read the measurement table (mm) and return it in metres for :func:`calibrate`.

    Columns ``robot, point, teach, length_mm, x_mm, y_mm, z_mm`` and optional ``group``,
    ``note``; ``point`` is p1, p2, p3 (or 1, 2, 3). Returns columns ``robot, point, teach,
    group, length, x, y, z, line`` (metres; ``line`` is the row's line number in the file).
    """
    path = Path(path)
    raw = _read_csv(path, REQUIRED_COLUMNS, OPTIONAL_COLUMNS)
    raw["point"] = raw["point"].map(_point_label)
    out = pd.DataFrame({"robot": _names(raw, "robot", path, robots),
                        "point": _names(raw, "point", path, POINTS),
                        "teach": _names(raw, "teach", path)})
    out["group"] = raw["group"] if "group" in raw else ""
    if (out["group"] == "").any() and (out["group"] != "").any():
        i = int(np.flatnonzero((out["group"] == "").to_numpy())[0])
        raise InputError("empty group while other rows have one", file=path,
                         row=int(raw["line"].iloc[i]), column="group")
    for i in np.flatnonzero((out["group"].str.lower() == ALL).to_numpy()):
        raise InputError(f"'{ALL}' is reserved for the fit of every teach point", file=path,
                         row=int(raw["line"].iloc[i]), column="group",
                         expected="another group name")
    for col, name in (("length_mm", "length"), ("x_mm", "x"), ("y_mm", "y"), ("z_mm", "z")):
        out[name] = _numeric(raw, col, path) * MM
    for i in np.flatnonzero((out["length"] <= 0).to_numpy()):
        raise InputError("rope length must be positive", file=path,
                         row=int(raw["line"].iloc[i]), column="length_mm")
    dup = out.duplicated(["robot", "point", "teach"]).to_numpy()
    for i in np.flatnonzero(dup):
        raise InputError(f"teach point {out['teach'].iloc[i]!r} appears twice for robot "
                         f"'{out['robot'].iloc[i]}', point {out['point'].iloc[i]}", file=path,
                         row=int(raw["line"].iloc[i]), column="teach")
    out["line"] = raw["line"].to_numpy()
    return out


def load_tool_poses(path: str | Path, robots: list[str]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Read the tool-frame table: per robot ``(T_B_T, T_B_E)`` (N, 4, 4) in metres.

    Columns ``robot, pose``, the pendant's tool pose ``tcp_{x,y,z}_mm, tcp_{a,b,c}_deg`` and the
    forward-kinematics flange pose ``flange_{x,y,z}_mm, flange_{a,b,c}_deg`` (ZYX Euler:
    R = Rz(a) Ry(b) Rx(c)), both in the robot base.
    """
    path = Path(path)
    raw = _read_csv(path, TOOL_COLUMNS, ("note",))
    robot = _names(raw, "robot", path, robots)
    v = {c: _numeric(raw, c, path) for c in TOOL_COLUMNS[2:]}

    def poses(prefix):
        xyz = np.column_stack([v[f"{prefix}_{a}_mm"] for a in "xyz"]) * MM
        abc = np.deg2rad(np.column_stack([v[f"{prefix}_{a}_deg"] for a in "abc"]))
        return pose_zyx(xyz, abc)

    T_B_T, T_B_E = poses("tcp"), poses("flange")
    return {r: (T_B_T[(robot == r).to_numpy()], T_B_E[(robot == r).to_numpy()])
            for r in robots if (robot == r).any()}


# --------------------------------------------------------------------------- output tables
def _mm_matrix(T: np.ndarray) -> np.ndarray:
    """16 row-major values of a transform with the translation in millimetres."""
    T = np.array(T, dtype=float)
    T[:3, 3] /= MM
    return T.reshape(16)


def result_tables(result: DualbaseResult, table: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """The output tables in millimetres / degrees (contract: points, teach_residuals, frames;
    extra: points_std, repeatability)."""
    points, std, resid = [], [], []
    for f in result.fits:
        x, y, z = f.fit.point / MM
        points.append(dict(robot=f.robot, point=f.point, group=f.group, x_mm=x, y_mm=y, z_mm=z,
                           rms_mm=f.fit.rms / MM, n_used=f.fit.n_used))
        sx, sy, sz = f.fit.std / MM
        std.append(dict(robot=f.robot, point=f.point, group=f.group, std_x_mm=sx, std_y_mm=sy,
                        std_z_mm=sz, threshold_mm=f.fit.threshold / MM,
                        n_gross=int(f.fit.gross.sum())))
        teach = table["teach"].to_numpy()[f.rows]
        for tid, r, g in zip(teach, f.fit.residuals / MM, f.fit.gross):
            resid.append(dict(robot=f.robot, point=f.point, group=f.group, teach=tid,
                              residual_mm=r, gross_error=bool(g)))
    frames = [dict(name=f.name, parent=f.parent, child=f.child, group=f.group,
                   **dict(zip(MATRIX_COLUMNS, _mm_matrix(f.T)))) for f in result.frames]
    frames += [dict(name="T_E_T", parent=f"{robot}/E", child=f"{robot}/T", group=ALL,
                    **dict(zip(MATRIX_COLUMNS, _mm_matrix(tf.T_E_T))))
               for robot, tf in result.tool_frames.items()]
    rep = result.repeatability.copy()
    rep["delta_p_mm"] = rep.pop("delta_p") / MM
    rep["delta_a_deg"] = np.rad2deg(rep.pop("delta_a"))
    resid = pd.DataFrame(resid, columns=["robot", "point", "group", "teach", "residual_mm",
                                         "gross_error"])
    teach = pd.to_numeric(resid["teach"], errors="coerce")
    if teach.notna().all() and (teach == teach.round()).all():
        resid["teach"] = teach.astype("int64")
    return {"points": pd.DataFrame(points), "teach_residuals": resid,
            "frames": pd.DataFrame(frames, columns=["name", "parent", "child", "group",
                                                    *MATRIX_COLUMNS]),
            "points_std": pd.DataFrame(std), "repeatability": rep}


# --------------------------------------------------------------------------- writers
def _atomic(path: Path, write) -> Path:
    """Call ``write(tmp)`` on a temporary file next to ``path``, then rename it into place
    (:func:`pipeline.io.files.atomic_path`)."""
    with atomic_path(path) as tmp:
        write(str(tmp))
    return path


def _plot_residuals(result: DualbaseResult, tables, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = tables["teach_residuals"]
    res = res[res["group"] == ALL]
    fig, axes = plt.subplots(len(result.robots), 1, squeeze=False, sharex=False,
                             figsize=(8, 2.6 * len(result.robots)))
    for ax, robot in zip(axes[:, 0], result.robots):
        ticks, labels, start = [], [], 0
        for point in POINTS:
            r = res[(res["robot"] == robot) & (res["point"] == point)]
            x = start + np.arange(len(r))
            start += len(r) + 2
            y = r["residual_mm"].to_numpy()
            bad = r["gross_error"].to_numpy()
            ax.plot(x[~bad], y[~bad], "o", ms=4, label=point)
            ax.plot(x[bad], y[bad], "x", color="red", ms=8)
            for xi, yi, tid in zip(x[bad], y[bad], r["teach"].to_numpy()[bad]):
                ax.annotate(f"{point} teach {tid}", (xi, yi), fontsize=7, color="red",
                            xytext=(4, 0), textcoords="offset points")
            thr = result.point(robot, point).fit.threshold / MM
            ax.hlines([-thr, thr], x[0] - 0.5, x[-1] + 0.5, colors="grey", linestyles=":")
            ticks += list(x)
            labels += [str(v) for v in r["teach"]]
        ax.axhline(0, color="black", lw=0.5)
        ax.set_title(f"{robot}: length residuals ‖t − p‖ − L per teach point (group {ALL}; "
                     "dotted: gross-error threshold, red: flagged)", fontsize=8)
        ax.set_ylabel("mm")
        ax.set_xticks(ticks, labels, fontsize=6)
        ax.legend(fontsize=7, ncol=3, loc="upper right")
    fig.tight_layout()
    try:
        return _atomic(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110,
                                                     metadata={"Software": None}))
    finally:
        plt.close(fig)


def _md_table(df: pd.DataFrame, floatfmt: str = ".3f") -> str:
    def cell(v):
        if isinstance(v, (float, np.floating)):
            return "–" if np.isnan(v) else format(v, floatfmt)
        return str(v)

    lines = ["| " + " | ".join(df.columns) + " |", "|" + "---|" * len(df.columns)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join(lines)


def _matrix_md(T: np.ndarray) -> str:
    M = _mm_matrix(T).reshape(4, 4)[:3]
    return "```\n" + "\n".join("  ".join(f"{v:12.6f}" if j < 3 else f"{v:12.3f}"
                                         for j, v in enumerate(row)) for row in M) + "\n```"


def render_report(result: DualbaseResult, tables, inputs: dict[str, str], plot_name: str) -> str:
    """The Markdown report."""
    ref = result.robots[0]
    pts = tables["points"].merge(tables["points_std"], on=["robot", "point", "group"])
    out = ["# Dual-robot base calibration\n",
           "Three-point wire-sensor measurement (METHOD.md §7). Units: mm, degrees. "
           f"`T_a_b` is the pose of frame b in frame a; the reference base is **{ref}**.\n",
           "Inputs: " + ", ".join(f"`{k}` (sha256 {v[:12]})" for k, v in inputs.items()) + "\n",
           "## Calibration points\n",
           "Multilateration per robot, point and group [3.13, 4.6]. 1σ from σ̂²(JᵀJ)⁻¹; rms over "
           "the used teach points; `n_gross` teach points flagged as gross errors "
           "(|residual| > threshold).\n",
           _md_table(pts[["robot", "point", "group", "x_mm", "y_mm", "z_mm", "std_x_mm",
                          "std_y_mm", "std_z_mm", "rms_mm", "n_used", "n_gross",
                          "threshold_mm"]]), "",
           f"![length residuals]({plot_name})\n", "## Gross errors\n"]
    gross = tables["teach_residuals"].query("gross_error")
    out.append(_md_table(gross[["robot", "point", "group", "teach", "residual_mm"]])
               if len(gross) else "None flagged.")
    out += ["", "## Frames\n"]
    for f in (f for f in result.frames if f.group == ALL):
        a = np.rad2deg(euler_zyx(f.T[:3, :3]))
        out += [f"**{f.name}** — {f.child} in {f.parent}; ZYX Euler (α, β, γ) = "
                f"({a[0]:.4f}°, {a[1]:.4f}°, {a[2]:.4f}°)\n", _matrix_md(f.T), ""]
    d = result.distances[result.distances["group"] == ALL].copy()
    for c in ("measured", "nominal", "error"):
        d[f"{c}_mm"] = d.pop(c) / MM
    out += ["## Tool geometry check\n",
            "Distances between the measured calibration points against the nominal geometry "
            "of the config [3.15]; a large error points at a wrong config or a bad point.\n",
            _md_table(d[["robot", "pair", "measured_mm", "nominal_mm", "error_mm"]]), ""]
    out.append("## Repeatability\n")
    rep = tables["repeatability"]
    if len(rep):
        out += ["Everything is computed from each group of teach points separately; Δ_p is the "
                "distance of the origins (or points), Δ_a the norm of the ZYX Euler-angle "
                "differences [4.7–4.12].\n", _md_table(rep), ""]
    else:
        out.append("No groups to compare (add a `group` column with two groups).\n")
    if result.tool_frames:
        out.append("## Tool-centre frame\n")
        for robot, tf in result.tool_frames.items():
            out += [f"**T_E_T** of {robot} from {len(tf.position_residuals)} poses [3.9, 3.10]: "
                    f"residual rms {tf.position_rms / MM:.3f} mm, "
                    f"{np.rad2deg(tf.angle_rms):.4f}°\n", _matrix_md(tf.T_E_T), ""]
    return "\n".join(out) + "\n"


def _write_rrd(result: DualbaseResult, table: pd.DataFrame, path: Path, recording_id: str) -> Path:
    """Rerun recording: teach points, length spheres, ropes, calibration points and frames,
    every robot under ``world/<robot>`` placed by ``T_<ref>_<robot>`` (metres)."""
    import rerun as rr

    def write(tmp):
        rec = rr.RecordingStream("pipeline_dualbase", recording_id=recording_id)
        rec.save(tmp)
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        ref = result.robots[0]
        axes = dict(vectors=np.eye(3) * 0.15, colors=[[220, 40, 40], [40, 180, 40], [40, 80, 220]],
                    labels=["X", "Y", "Z"])
        for robot in result.robots:
            base = f"world/{robot}"
            T = np.eye(4) if robot == ref else result.frame(ref, robot)
            rec.log(base, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]), static=True)
            rec.log(f"{base}/axes", rr.Arrows3D(origins=np.zeros((3, 3)), **axes), static=True)
            T_G = result.frame(robot, "G")
            rec.log(f"{base}/G", rr.Transform3D(translation=T_G[:3, 3], mat3x3=T_G[:3, :3]),
                    static=True)
            rec.log(f"{base}/G/axes", rr.Arrows3D(origins=np.zeros((3, 3)), **axes), static=True)
            fits = [result.point(robot, p) for p in POINTS]
            rec.log(f"{base}/calibration_points",
                    rr.Points3D([f.fit.point for f in fits], labels=list(POINTS), radii=0.006,
                                colors=[255, 200, 0]), static=True)
            for f in fits:
                t = table[["x", "y", "z"]].to_numpy()[f.rows]
                L = table["length"].to_numpy()[f.rows]
                colors = np.where(f.fit.gross[:, None], [[255, 0, 0]], [[80, 160, 255]])
                labels = [str(v) for v in table["teach"].to_numpy()[f.rows]]
                rec.log(f"{base}/teach/{f.point}",
                        rr.Points3D(t, colors=colors, labels=labels, radii=0.004), static=True)
                rec.log(f"{base}/ropes/{f.point}",
                        rr.LineStrips3D([[ti, f.fit.point] for ti in t], colors=colors,
                                        radii=0.0005), static=True)
                rec.log(f"{base}/spheres/{f.point}",
                        rr.Ellipsoids3D(centers=t, half_sizes=np.repeat(L[:, None], 3, axis=1),
                                        colors=colors,
                                        fill_mode=rr.components.FillMode.MajorWireframe),
                        static=True)
        rec.flush()
        rec.disconnect()

    return _atomic(path, write)


# --------------------------------------------------------------------------- run + command
@dataclass
class RunOutput:
    result: DualbaseResult
    tables: dict[str, pd.DataFrame]
    files: dict[str, Path]


def run(config_path: str | Path, table_path: str | Path | None = None,
        out_dir: str | Path = "processed/dualbase", reports_dir: str | Path = "reports/dualbase",
        tool_table: str | Path | None = None) -> RunOutput:
    """Read inputs, calibrate, and write every output (nothing is written if anything fails
    before the writing starts; each file is replaced atomically)."""
    config_path = Path(config_path)
    cfg = load_config(config_path)
    if table_path is None:
        if cfg.table is None:
            raise InputError("no measurement table: pass --table or set 'table' in the config",
                             file=config_path, key="table")
        table_path = config_path.parent / cfg.table
    table_path = Path(table_path)
    robots = [r.name for r in cfg.robots]
    table = load_measurements(table_path, robots)
    found = sorted(g for g in table["group"].unique() if g)
    for g in cfg.groups or []:
        if g not in found:
            raise InputError(f"group {g!r} is not in the table {table_path.name} "
                             f"(groups found: {', '.join(found) or 'none'})",
                             file=config_path, key="groups")
    g = cfg.geometry
    try:
        result = calibrate(table, robots, nominal_points(g.z1_mm * MM, g.z2_mm * MM, g.x3_mm * MM),
                           cfg.fit.settings(), cfg.groups)
    except DegenerateGeometry as exc:
        raise InputError(str(exc), file=table_path) from None
    inputs = {str(table_path): file_hash(table_path), str(config_path): file_hash(config_path)}
    if tool_table is not None:
        tool_table = Path(tool_table)
        for robot, (T_B_T, T_B_E) in load_tool_poses(tool_table, robots).items():
            result.tool_frames[robot] = tool_frame(T_B_T, T_B_E)
        inputs[str(tool_table)] = file_hash(tool_table)

    tables = result_tables(result, table)
    out_dir, reports_dir = Path(out_dir), Path(reports_dir)
    units = {"*_mm": "mm", "translations": "mm", "angles": "deg"}
    frames_doc = "T_a_b = pose of frame b in frame a (maps b-coordinates to a)"
    files = {name: write_parquet(df, out_dir / f"{name}.parquet", units=units, sources=inputs, frames=frames_doc)
             for name, df in tables.items()}
    files["plot"] = _plot_residuals(result, tables, reports_dir / "residuals.png")
    report = render_report(result, tables, inputs, files["plot"].name)
    files["report"] = atomic_write_text(reports_dir / "report.md", report)
    rec_id = str(uuid.uuid5(uuid.NAMESPACE_URL, "dualbase:" + ":".join(inputs.values())))
    files["rrd"] = _write_rrd(result, table, reports_dir / "dualbase.rrd", rec_id)
    return RunOutput(result, tables, files)


def summary_text(out: RunOutput) -> str:
    """Short plain-text summary printed by the command."""
    res = out.result
    pts = out.tables["points"]
    pts = pts[pts["group"] == ALL]
    std = out.tables["points_std"]
    std = std[std["group"] == ALL]
    lines = [f"{'robot':<10} {'point':<5} {'x_mm':>10} {'y_mm':>10} {'z_mm':>10} "
             f"{'rms_mm':>7} {'n_used':>6} {'gross':>5}"]
    for p, s in zip(pts.itertuples(), std.itertuples()):
        lines.append(f"{p.robot:<10} {p.point:<5} {p.x_mm:10.3f} {p.y_mm:10.3f} {p.z_mm:10.3f} "
                     f"{p.rms_mm:7.3f} {p.n_used:6d} {s.n_gross:5d}")
    for robot in res.robots[1:]:
        T = res.frame(robot, res.robots[0])
        a = np.rad2deg(euler_zyx(T[:3, :3]))
        t = T[:3, 3] / MM
        lines.append(f"T_{robot}_{res.robots[0]}: t = ({t[0]:.3f}, {t[1]:.3f}, {t[2]:.3f}) mm, "
                     f"ZYX = ({a[0]:.4f}, {a[1]:.4f}, {a[2]:.4f}) deg")
    rep = out.tables["repeatability"]
    for r in rep[rep["item"].str.startswith("T_")].itertuples():
        lines.append(f"repeatability {r.item} ({r.group_1} vs {r.group_2}): "
                     f"Δp = {r.delta_p_mm:.3f} mm, Δa = {r.delta_a_deg:.4f} deg")
    for robot, tf in res.tool_frames.items():
        lines.append(f"T_E_T {robot}: residual rms {tf.position_rms / MM:.3f} mm, "
                     f"{np.rad2deg(tf.angle_rms):.4f} deg")
    lines.append(f"wrote {len(out.files)} files: {out.files['report'].parent}/, "
                 f"{out.files['points'].parent}/")
    return "\n".join(lines)


@click.command(name="dualbase")
@click.option("--config", "config_path", required=True,
              type=click.Path(dir_okay=False, path_type=Path), help="dualbase.yaml")
@click.option("--table", "table_path", default=None, type=click.Path(dir_okay=False, path_type=Path),
              help="Measurement CSV (mm); default: the config's 'table', relative to the config.")
@click.option("--out", "out_dir", default=Path("processed/dualbase"), show_default=True,
              type=click.Path(file_okay=False, path_type=Path), help="Parquet outputs.")
@click.option("--reports", "reports_dir", default=Path("reports/dualbase"), show_default=True,
              type=click.Path(file_okay=False, path_type=Path), help="report.md, PNG, .rrd.")
@click.option("--tool-table", default=None, type=click.Path(dir_okay=False, path_type=Path),
              help="Optional CSV of pendant and FK poses for the tool-centre frame [3.9, 3.10].")
def command(config_path, table_path, out_dir, reports_dir, tool_table):
    """Dual-robot base calibration from three-point wire-sensor measurements (METHOD.md §7).

    Multilaterates the three calibration points of the tool in every robot base, builds {G}
    in each base and the robot-to-robot transform, with repeatability between groups of teach
    points. See docs/dualbase.md.
    """
    out = run(config_path, table_path, out_dir, reports_dir, tool_table)
    click.echo(summary_text(out))
