"""Multilateration of one calibration point from its teach points [3.13, 4.6] (METHOD.md §7).

A draw-wire sensor's cable end sits at a calibration point p; the robot's tool end adapter is
taught to points t_j, each giving a rope length L_j. The point solves ``‖t_j − p‖ = L_j`` by
robust least squares, with gross errors flagged and degenerate geometry (too few teach points,
coplanar or mirror-ambiguous ones) rejected. Pure numpy / scipy, metres.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from pipeline.geometry import lstsq, unit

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
