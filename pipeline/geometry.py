"""Geometry core: planes, circles, lines, rotations and rigid fits.

Pure numpy functions (arrays in, arrays out, SI units). Equation numbers refer to
``METHOD.md`` (the thesis's numbering).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

__all__ = [
    "Plane", "Circle", "fit_plane", "fit_circle", "closest_points_of_lines",
    "common_normal", "rotation_aligning", "skew", "rodrigues", "fit_rigid_transform",
    "quat_to_matrix", "matrix_to_quat", "make_transform", "invert_transform",
    "transform_points", "unit", "orthonormal_basis", "lstsq", "fit_rigid_transforms",
]

PARALLEL_TOL = 1e-9  # |sin| below which two directions count as parallel


def unit(v: np.ndarray) -> np.ndarray:
    """Normalise vectors along the last axis (raises on zero-length input)."""
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    if np.any(n == 0):
        raise ValueError("cannot normalise a zero-length vector")
    return v / n


def lstsq(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Least-squares solution of ``A x ≈ b`` (complete orthogonal factorisation, LAPACK gelsy).

    Use this, not ``np.linalg.lstsq``: numpy's divide-and-conquer SVD driver (gelsd) runs ~100×
    slower under the OpenBLAS core-type override some machines here set (OPENBLAS_CORETYPE),
    while gelsy is fast everywhere and equally accurate for full-rank problems.
    """
    from scipy.linalg import lstsq as _lstsq
    return _lstsq(A, b, lapack_driver="gelsy", check_finite=False)[0]


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrix [v]x of a 3-vector (or a stack ``(..., 3)``)."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def orthonormal_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors ``(u, w)`` completing ``n`` to a right-handed basis ``(u, w, n)``."""
    n = unit(n)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = unit(np.cross(helper, n))
    return u, np.cross(n, u)


# --------------------------------------------------------------------------- planes
@dataclass(frozen=True)
class Plane:
    """Plane through ``point`` with unit ``normal``; ``rms`` of the point distances."""

    point: np.ndarray
    normal: np.ndarray
    rms: float
    singular_values: np.ndarray

    def project(self, p: np.ndarray) -> np.ndarray:
        """Orthogonal projection of points ``(..., 3)`` onto the plane."""
        p = np.asarray(p, dtype=float)
        return p - ((p - self.point) @ self.normal)[..., None] * self.normal

    def distance(self, p: np.ndarray) -> np.ndarray:
        """Signed distance of points ``(..., 3)`` along the normal."""
        return (np.asarray(p, dtype=float) - self.point) @ self.normal


def fit_plane(points: np.ndarray, towards: np.ndarray | None = None) -> Plane:
    """Least-squares plane by SVD [2.6–2.12].

    The normal is the right singular vector of the **smallest** singular value of the centred
    point matrix (METHOD.md §4 note). ``towards`` optionally fixes the normal's sign
    (``normal · towards > 0``).
    """
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"fit_plane: expected (N, 3) points, got shape {p.shape}")
    finite = np.isfinite(p).all(axis=1)
    p = p[finite]
    if len(p) < 3:
        raise ValueError(f"fit_plane: need at least 3 finite points, got {len(p)}")
    centroid = p.mean(axis=0)
    _, s, vt = np.linalg.svd(p - centroid, full_matrices=False)
    if s[1] <= 1e-12 * max(s[0], 1e-300):
        raise ValueError("fit_plane: points are collinear, the plane is undefined")
    normal = vt[2]
    if towards is not None and normal @ np.asarray(towards, dtype=float) < 0:
        normal = -normal
    rms = float(s[2] / np.sqrt(len(p)))
    return Plane(centroid, normal, rms, s)


# --------------------------------------------------------------------------- circles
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


# --------------------------------------------------------------------------- lines
def closest_points_of_lines(p1, d1, p2, d2, tol: float = PARALLEL_TOL):
    """Closest points of two lines ``p1 + s d1`` and ``p2 + t d2``.

    Returns ``(c1, c2, parallel)``. For (near-)parallel lines the common normal is not unique;
    then ``c1 = p1`` and ``c2`` is the foot of ``p1`` on the second line, and ``parallel`` is True.
    """
    p1, d1, p2, d2 = (np.asarray(v, dtype=float) for v in (p1, d1, p2, d2))
    d1, d2 = unit(d1), unit(d2)
    w0 = p1 - p2
    b = d1 @ d2
    denom = 1.0 - b * b
    if np.sqrt(max(denom, 0.0)) < tol:
        c2 = p2 + (w0 @ d2) * d2
        return p1.copy(), c2, True
    d = d1 @ w0
    e = d2 @ w0
    s = (b * e - d) / denom
    t = (e - b * d) / denom
    return p1 + s * d1, p2 + t * d2, False


def common_normal(p1, d1, p2, d2, tol: float = PARALLEL_TOL):
    """Common normal of two lines: ``(foot1, foot2, direction, distance, kind)``.

    ``kind`` is ``"skew"``, ``"intersecting"`` (direction = d1 × d2) or ``"parallel"``
    (direction from the foot of ``p1`` on line 2; undefined and returned as NaN when the lines
    coincide).
    """
    c1, c2, parallel = closest_points_of_lines(p1, d1, p2, d2, tol)
    v = c2 - c1
    dist = float(np.linalg.norm(v))
    if parallel:
        direction = v / dist if dist > tol else np.full(3, np.nan)
        return c1, c2, direction, dist, "parallel"
    scale = max(1.0, float(np.linalg.norm(c1)), float(np.linalg.norm(c2)))
    if dist <= tol * scale:
        return c1, c1.copy(), unit(np.cross(d1, d2)), 0.0, "intersecting"
    return c1, c2, v / dist, dist, "skew"


# --------------------------------------------------------------------------- rotations
def rodrigues(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix of ``angle`` about unit ``axis`` (Rodrigues' formula)."""
    k = skew(unit(axis))
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def rotation_aligning(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation R with ``R a ∥ b`` (METHOD.md eq. 3.5, numerically safe).

    Eq. 3.5 is ``R = I + [v]x + (1 − cos φ)[v]x²/‖v‖²`` with ``v = a × b``, ``cos φ = a · b``;
    for ``cos φ > 0`` it is evaluated as ``I + [v]x + [v]x²/(1 + cos φ)`` (no 0/0 at φ ≈ 0);
    otherwise as Rodrigues with axis ``v/‖v‖`` and ``φ = atan2(‖v‖, cos φ)``, accurate up to
    φ = π. Exactly antiparallel vectors get a half-turn about a perpendicular axis.
    """
    a, b = unit(a), unit(b)
    v = np.cross(a, b)
    c = float(a @ b)
    if c > 0:
        k = skew(v)
        return np.eye(3) + k + (k @ k) / (1.0 + c)
    s = float(np.linalg.norm(v))
    if s < 1e-300:
        u, _ = orthonormal_basis(a)
        return 2.0 * np.outer(u, u) - np.eye(3)
    return rodrigues(v / s, np.arctan2(s, c))


def quat_to_matrix(q_xyzw: np.ndarray) -> np.ndarray:
    """Quaternion(s) ``(x, y, z, w)`` → rotation matrix/matrices (scipy Rotation)."""
    return Rotation.from_quat(np.asarray(q_xyzw, dtype=float)).as_matrix()


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrix/matrices → quaternion(s) ``(x, y, z, w)`` with w ≥ 0."""
    q = Rotation.from_matrix(np.asarray(R, dtype=float)).as_quat()
    return np.where(q[..., 3:4] < 0, -q, q)


# --------------------------------------------------------------------------- transforms
def make_transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Homogeneous transform(s) from rotation(s) ``(..., 3, 3)`` and translation(s) ``(..., 3)``."""
    R = np.asarray(R, dtype=float)
    t = np.asarray(t, dtype=float)
    T = np.zeros(np.broadcast_shapes(R.shape[:-2], t.shape[:-1]) + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Inverse of homogeneous transform(s) ``(..., 4, 4)`` using Rᵀ."""
    T = np.asarray(T, dtype=float)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return make_transform(Rt, -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3]))


def transform_points(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Apply transform(s) ``(..., 4, 4)`` to points ``(..., 3)`` (broadcast over samples)."""
    T = np.asarray(T, dtype=float)
    p = np.asarray(p, dtype=float)
    return np.einsum("...ij,...j->...i", T[..., :3, :3], p) + T[..., :3, 3]


def fit_rigid_transform(src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None,
                        with_scale: bool = False):
    """Least-squares rigid transform ``T`` with ``dst ≈ T · src`` (Kabsch / Umeyama).

    ``src``, ``dst``: ``(N, 3)`` corresponding points (N ≥ 3, not collinear). Returns
    ``(T, rms)``; with ``with_scale`` the rotation block carries a uniform scale (Umeyama) and
    ``(T, rms, scale)`` is returned.
    """
    src = np.asarray(src, dtype=float)
    dst = np.asarray(dst, dtype=float)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3:
        raise ValueError(f"fit_rigid_transform: expected two (N, 3) arrays, got {src.shape} and {dst.shape}")
    w = np.ones(len(src)) if weights is None else np.asarray(weights, dtype=float)
    ok = np.isfinite(src).all(1) & np.isfinite(dst).all(1) & (w > 0)
    src, dst, w = src[ok], dst[ok], w[ok]
    if len(src) < 3:
        raise ValueError(f"fit_rigid_transform: need at least 3 finite point pairs, got {len(src)}")
    w = w / w.sum()
    ms, md = w @ src, w @ dst
    xs, xd = src - ms, dst - md
    H = (xs * w[:, None]).T @ xd
    U, S, Vt = np.linalg.svd(H)
    if S[1] <= 1e-12 * max(S[0], 1e-300):
        raise ValueError("fit_rigid_transform: points are collinear, rotation undefined")
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0])
    R = Vt.T @ D @ U.T
    scale = 1.0
    if with_scale:
        var = np.sum(w * (xs ** 2).sum(axis=1))
        scale = float(np.trace(np.diag(S) @ D) / var)
    t = md - scale * R @ ms
    T = make_transform(scale * R, t)
    rms = float(np.sqrt(np.sum(w * ((transform_points(T, src) - dst) ** 2).sum(axis=1))))
    return (T, rms, scale) if with_scale else (T, rms)


def fit_rigid_transforms(layout: np.ndarray, measured: np.ndarray, seen: np.ndarray):
    """Batched weighted Kabsch: per sample, ``measured ≈ R · layout + t`` over the ``seen``
    markers (the vectorised twin of :func:`fit_rigid_transform`, for rigid bodies over time).

    ``layout`` ``(k, 3)``, ``measured`` ``(N, k, 3)``, ``seen`` ``(N, k)`` bool. Returns
    ``(R (N, 3, 3), t (N, 3), valid (N,))``; ``valid`` needs ≥ 3 seen, non-collinear markers
    (elsewhere R is the identity and t the seen centroid).
    """
    w = np.asarray(seen, float)
    nv = w.sum(axis=1)
    den = np.maximum(nv, 1.0)[:, None]
    meas = np.where(seen[..., None], measured, 0.0)
    c_l = (w @ layout) / den
    c_m = np.einsum("nk,nkj->nj", w, meas) / den
    H = np.einsum("nk,nki,nkj->nij", w, layout[None] - c_l[:, None], meas - c_m[:, None])
    U, S, Vt = np.linalg.svd(H)
    V, Ut = np.swapaxes(Vt, 1, 2), np.swapaxes(U, 1, 2)
    d = np.sign(np.linalg.det(V @ Ut))
    D = np.broadcast_to(np.eye(3), H.shape).copy()
    D[:, 2, 2] = np.where(d == 0, 1.0, d)
    R = V @ D @ Ut
    valid = (nv >= 3) & (S[:, 1] > 1e-9 * np.maximum(S[:, 0], 1e-300))
    R[~valid] = np.eye(3)
    t = c_m - np.einsum("nij,nj->ni", R, c_l)
    return R, t, valid
