"""3-D circle fits [2.6–2.12, METHOD.md §4]: plane by SVD, algebraic (Kåsa) start, geometric
refinement (Levenberg–Marquardt), with the fit's covariance."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from cobot_calib.geometry.planes import fit_plane
from cobot_calib.geometry.vectors import lstsq, orthonormal_basis

__all__ = ["Circle", "fit_circle"]


@dataclass(frozen=True)
class Circle:
    """A 3-D circle: ``centre``, ``radius``, unit plane ``normal``.

    ``residual_rms`` is the RMS 3-D distance of the points to the circle (in-plane radial
    error and out-of-plane distance together); ``plane_rms`` the out-of-plane part only;
    ``covariance`` the 7×7 covariance of (centre (3), normal (3), radius) from the fit;
    ``arc_angle`` the angle spanned by the points (rad).
    """

    centre: np.ndarray
    radius: float
    normal: np.ndarray
    residual_rms: float
    plane_rms: float
    arc_angle: float
    n_points: int
    covariance: np.ndarray  # (7, 7): centre (3), normal (3), radius (1)

    @property
    def centre_std(self) -> np.ndarray:
        return np.sqrt(np.clip(np.diag(self.covariance)[:3], 0, None))

    @property
    def normal_std_rad(self) -> float:
        """1σ tilt of the normal (rad), root of the summed normal variances."""
        return float(np.sqrt(max(np.trace(self.covariance[3:6, 3:6]), 0.0)))

    def distances(self, points: np.ndarray) -> np.ndarray:
        """3-D distance of each point to the circle."""
        return _circle_distances(np.asarray(points, float), self.centre, self.normal, self.radius)


def _circle_distances(p, c, n, r):
    d = p - c
    h = d @ n
    rho = np.linalg.norm(d - h[:, None] * n, axis=1)
    return np.hypot(rho - r, h)


def _arc_angle(p_plane2d: np.ndarray) -> float:
    """Angle (rad) covered by 2-D points around the origin: 2π minus the largest gap."""
    ang = np.sort(np.arctan2(p_plane2d[:, 1], p_plane2d[:, 0]))
    gaps = np.diff(np.concatenate([ang, ang[:1] + 2 * np.pi]))
    return float(2 * np.pi - gaps.max())


def fit_circle(points: np.ndarray, towards: np.ndarray | None = None) -> Circle:
    """3-D circle fit [2.6–2.12, METHOD.md §4].

    1. Plane by SVD (:func:`fit_plane`); project the points onto it.
    2. Algebraic (Kåsa) fit of the centre and radius in the plane coordinates.
    3. Geometric refinement: least squares of the 3-D point-to-circle distance over the centre,
       the normal (two tilt angles) and the radius (Levenberg–Marquardt).

    ``towards`` fixes the sign of the normal (e.g. the right-hand-rule direction of the joint).
    The covariance comes from the Gauss–Newton approximation ``σ² (JᵀJ)⁻¹`` at the solution.
    """
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"fit_circle: expected (N, 3) points, got shape {p.shape}")
    p = p[np.isfinite(p).all(axis=1)]
    if len(p) < 4:
        raise ValueError(f"fit_circle: need at least 4 finite points, got {len(p)}")
    plane = fit_plane(p, towards=towards)
    u, w = orthonormal_basis(plane.normal)
    rel = p - plane.point
    xy = np.column_stack([rel @ u, rel @ w])
    # Kåsa: x² + y² = 2 a x + 2 b y + c
    A = np.column_stack([2 * xy, np.ones(len(xy))])
    rhs = (xy ** 2).sum(axis=1)
    a, b, c = lstsq(A, rhs)
    r0 = np.sqrt(max(c + a * a + b * b, 0.0))
    c0 = plane.point + a * u + b * w
    n0 = plane.normal

    def unpack(x):
        n = n0 + x[3] * u + x[4] * w
        return x[:3], n / np.linalg.norm(n), x[5]

    def resid(x):
        c, n, r = unpack(x)
        d = p - c
        h = d @ n
        rho = np.sqrt(np.maximum(((d - h[:, None] * n) ** 2).sum(axis=1), 1e-300))
        return np.concatenate([rho - r, h])

    x0 = np.concatenate([c0, [0.0, 0.0, r0]])
    scale = max(r0, 1e-6)
    sol = least_squares(resid, x0, method="lm", x_scale=[scale] * 3 + [1, 1, scale],
                        xtol=1e-15, ftol=1e-15, gtol=1e-15)
    c, n, r = unpack(sol.x)
    dist = _circle_distances(p, c, n, r)
    rms = float(np.sqrt(np.mean(dist ** 2)))
    dof = max(2 * len(p) - 6, 1)
    sigma2 = float(np.sum(sol.fun ** 2) / dof)
    J = sol.jac
    try:
        cov6 = sigma2 * np.linalg.pinv(J.T @ J)
    except np.linalg.LinAlgError:  # pragma: no cover - pinv does not raise in practice
        cov6 = np.full((6, 6), np.nan)
    # map (centre, tilt_u, tilt_w, r) covariance to (centre, normal, r)
    M = np.zeros((7, 6))
    M[:3, :3] = np.eye(3)
    M[3:6, 3] = u
    M[3:6, 4] = w
    M[6, 5] = 1.0
    cov = M @ cov6 @ M.T
    rel = p - c
    xy = np.column_stack([rel @ u, rel @ w])
    plane_rms = float(np.sqrt(np.mean((rel @ n) ** 2)))
    return Circle(c, float(r), n, rms, plane_rms, _arc_angle(xy), len(p), cov)
