"""Multilateration of one calibration point from its teach points [3.13, 4.6] (METHOD.md §7).

A draw-wire sensor's cable end sits at a calibration point p; the robot's tool end adapter is
taught to points t_j, each giving a rope length L_j. The point solves ``‖t_j − p‖ = L_j`` by
robust least squares, with gross errors flagged and degenerate geometry (too few teach points,
coplanar or mirror-ambiguous ones) rejected — unless a rough position of the point (``near``,
e.g. from CAD) picks the side of the teach-point plane, as pendant teach points that share one
coordinate need. Pure numpy / scipy, metres.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from cobot_calib.geometry import lstsq, unit

MM = 1e-3                     # metres per millimetre
MIN_TEACH = 4                 # 3 spheres meet in two mirror-image points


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

    When the geometry was mirror-ambiguous (coplanar or nearly coplanar teach points) and the
    rough position ``near`` picked the side: ``mirror`` is the other solution (the point's
    mirror image through the teach-point plane, refitted) and ``mirror_rms`` the RMS length
    residual it leaves; otherwise ``mirror`` is None. ``near_distance`` is ‖p − near‖ when a
    rough position was given (NaN otherwise); ``coplanar`` says the teach points were coplanar.
    """

    point: np.ndarray
    covariance: np.ndarray
    residuals: np.ndarray
    gross: np.ndarray
    threshold: float
    mirror: np.ndarray | None = None
    mirror_rms: float = float("nan")
    near_distance: float = float("nan")
    coplanar: bool = False

    @property
    def mirror_distance(self) -> float:
        """‖p − mirror‖ (NaN when the side was not picked by ``near``)."""
        return float("nan") if self.mirror is None else float(np.linalg.norm(self.point
                                                                             - self.mirror))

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


def teach_plane(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Singular values ``s`` (3,) of the centred teach points and the unit normal of their
    best-fit plane (the right singular vector of the smallest one)."""
    _, s, vt = np.linalg.svd(t - t.mean(axis=0), full_matrices=False)
    return s, vt[2]


def check_teach_geometry(t: np.ndarray, coplanar_tol: float = 1e-3,
                         allow_coplanar: bool = False) -> np.ndarray:
    """Reject teach points that cannot fix a point by multilateration; return the unit normal
    of their best-fit plane.

    Needs ≥ 4 points that are not coplanar: spheres about coplanar centres meet in a point and
    its mirror image through that plane [3.13]. Coplanar means ``s3 / s1 < coplanar_tol`` for
    the singular values of the centred points. ``allow_coplanar`` (a rough position of the point
    will pick the side) accepts coplanar points, but never collinear ones (``s2 / s1 <
    coplanar_tol``: the spheres then meet in a circle).
    """
    n = len(t)
    if n < MIN_TEACH:
        raise DegenerateGeometry(
            f"{n} teach point(s): at least {MIN_TEACH} non-coplanar teach points are needed "
            "(three spheres meet in two mirror-image points)")
    s, normal = teach_plane(t)
    ratio = s[2] / s[0] if s[0] > 0 else 0.0
    if (s[1] / s[0] if s[0] > 0 else 0.0) < coplanar_tol:
        raise DegenerateGeometry(
            f"the {n} teach points lie on a line (spread {s[1] / np.sqrt(n) / MM:.3g} mm across "
            f"it vs {s[0] / np.sqrt(n) / MM:.3g} mm along it): the spheres meet in a circle about "
            "that line. Teach points spread over a volume, or at least over a plane")
    if ratio < coplanar_tol and not allow_coplanar:
        spread = s / np.sqrt(n) / MM
        raise DegenerateGeometry(
            f"the {n} teach points are coplanar (out-of-plane spread {spread[2]:.3g} mm vs "
            f"in-plane {spread[0]:.3g} mm, ratio {ratio:.2g} < {coplanar_tol:g}): the calibration "
            "point and its mirror image through that plane fit the lengths equally well (mirror "
            "ambiguity). Teach at least one point well above or below the plane of the others, "
            "or give a rough position of the point (near_mm in the config) to pick the side")
    return normal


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


def multilaterate_planar(t: np.ndarray, L: np.ndarray, normal: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray]:
    """The two solutions of [3.13] for coplanar teach points: the point and its mirror image.

    With the teach points centred (``d_j = t_j − t̄``, all in the plane ⟂ ``normal``), write
    ``p = t̄ + q + h n`` with ``q`` in the plane. Each sphere reads ``‖d_j − q‖² + h² = L_j²``;
    subtracting the mean equation leaves the in-plane linear system
    ``−2 d_jᵀ q = ΔL_j² − Δ‖d_j‖²`` (2 unknowns), and then ``h² = mean(L_j² − ‖d_j − q‖²)``.
    Returns ``(t̄ + q + |h| n, t̄ + q − |h| n)``; exact for noise-free lengths on exactly
    coplanar teach points, the starting points of the refinement otherwise.
    """
    c = t.mean(axis=0)
    d = t - c
    e = np.linalg.svd(np.eye(3) - np.outer(normal, normal))[0][:, :2]   # in-plane basis
    L2 = L ** 2
    d2 = (d ** 2).sum(axis=1)
    q = e @ lstsq(-2.0 * d @ e, (L2 - L2.mean()) - (d2 - d2.mean()))
    h = np.sqrt(max(float(np.mean(L2 - ((d - q) ** 2).sum(axis=1))), 0.0))
    return c + q + h * normal, c + q - h * normal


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


def multilaterate(t: np.ndarray, L: np.ndarray, settings: FitSettings = FitSettings(),
                  near: np.ndarray | None = None) -> Multilateration:
    """Calibration point from teach points ``t`` (N, 3) and rope lengths ``L`` (N,) [3.13, 4.6].

    1. degenerate geometry is rejected (:func:`check_teach_geometry`; coplanar teach points
       only without ``near``);
    2. initial guesses: the linearised solution (:func:`multilaterate_linear`) and its mirror
       image through the teach-point plane — for coplanar teach points the two exact
       solutions of :func:`multilaterate_planar`; both are refined with a robust loss and the
       better one kept. If the other is a distinct point that explains as many lengths (no
       more gross errors), or the teach points are coplanar, the geometry is mirror-ambiguous:
       without ``near`` it is rejected; with ``near`` (a rough position of the point, e.g.
       from CAD, in the same frame) the solution nearer to it is kept, provided ``near`` is
       decisive: nearer to one solution than to the other by at least a quarter of their
       distance (else rejected too);
    3. gross errors: ``|r| > max(k · 1.4826 · median|r|, floor)``; the point is refitted by
       plain least squares on the remaining points until the flags settle;
    4. uncertainty: σ̂² (JᵀJ)⁻¹ with σ̂² = Σr²/(n_used − 3).
    """
    t = np.asarray(t, dtype=float)
    L = np.asarray(L, dtype=float)
    if t.ndim != 2 or t.shape[1] != 3 or L.shape != (len(t),):
        raise ValueError(f"multilaterate: expected (N, 3) and (N,), got {t.shape} and {L.shape}")
    if near is not None:
        near = np.asarray(near, dtype=float)
        if near.shape != (3,) or not np.isfinite(near).all():
            raise ValueError(f"multilaterate: near must be 3 finite numbers, got {near!r}")
    normal = check_teach_geometry(t, settings.coplanar_tol, allow_coplanar=near is not None)
    s, _ = teach_plane(t)
    coplanar = bool(s[2] < settings.coplanar_tol * s[0])
    robust = dict(loss=settings.loss, f_scale=settings.f_scale * settings.noise)
    if coplanar:
        starts = multilaterate_planar(t, L, normal)
    else:
        p_lin = multilaterate_linear(t, L)
        starts = (p_lin, p_lin - 2.0 * ((p_lin - t.mean(axis=0)) @ normal) * normal)
    fits = sorted((_least_squares(p, t, L, **robust) for p in starts), key=lambda f: f.cost)
    best, other = fits
    threshold = _gross_threshold(best.fun, settings)
    separation = float(np.linalg.norm(other.x - best.x))
    distinct = separation > 10 * settings.gross_floor
    ambiguous = coplanar or (distinct and np.sum(np.abs(other.fun) > threshold)
                             <= np.sum(np.abs(best.fun) > threshold))
    if ambiguous and near is None:
        raise DegenerateGeometry(
            "mirror ambiguity: two solutions "
            f"{separation / MM:.1f} mm apart (the point and its mirror "
            "image through the teach-point plane) fit the lengths about equally well; the teach "
            "points are too few or too close to coplanar — add teach points farther above or "
            "below that plane, or give a rough position of the point (near_mm in the config)")
    if ambiguous:
        d_best, d_other = (float(np.linalg.norm(f.x - near)) for f in (best, other))
        if d_other < d_best:
            best, other, d_best, d_other = other, best, d_other, d_best
        if distinct and d_other - d_best < 0.25 * separation:
            raise DegenerateGeometry(
                f"the rough position near_mm does not pick a side: it is {d_best / MM:.1f} mm "
                f"from one solution and {d_other / MM:.1f} mm from its mirror image "
                f"({separation / MM:.1f} mm apart, through the teach-point plane); give a "
                "position on the calibration point's side of that plane")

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
    mirror = mirror_rms = None
    if ambiguous:
        mirror = _least_squares(other.x, t[used], L[used]).x
        mirror_rms = float(np.sqrt(np.mean(sphere_residuals(mirror, t[used], L[used]) ** 2)))
    return Multilateration(p, cov, r, ~used, float(threshold), mirror,
                           float("nan") if mirror_rms is None else mirror_rms,
                           float("nan") if near is None else float(np.linalg.norm(p - near)),
                           coplanar)
