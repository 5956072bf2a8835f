"""Least-squares planes by SVD [2.6–2.12]."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Plane", "fit_plane", "fit_planes"]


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


def fit_planes(points: np.ndarray, seen: np.ndarray | None = None):
    """Batched least-squares planes by SVD [2.6–2.12], one per sample: ``points`` ``(N, k, 3)``,
    ``seen`` ``(N, k)`` the points that count (default: the finite ones; the others may be NaN).

    Returns ``(centroid (N, 3), normal (N, 3), singular_values (N, 3), n_seen (N,))``: the
    normal is the right singular vector of the **smallest** singular value of the centred seen
    points (METHOD.md §4 note), of either sign; unseen points enter as zero rows, which leave the
    SVD unchanged. Where fewer than 3 points are seen, or they are collinear (second singular
    value ≈ 0), the plane is undefined — the caller checks ``n_seen`` and ``singular_values``.
    """
    p = np.asarray(points, dtype=float)
    seen = np.isfinite(p).all(axis=-1) if seen is None else np.asarray(seen, bool)
    n_seen = seen.sum(axis=1)
    w = seen.astype(float)
    centroid = np.einsum("nk,nkj->nj", w, np.where(seen[..., None], p, 0.0)) / np.maximum(n_seen, 1)[:, None]
    centred = np.where(seen[..., None], p - centroid[:, None], 0.0)
    _, s, vt = np.linalg.svd(centred, full_matrices=False)
    return centroid, vt[:, 2, :], s, n_seen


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
    centroid, normal, s, _ = (a[0] for a in fit_planes(p[None]))
    if s[1] <= 1e-12 * max(s[0], 1e-300):
        raise ValueError("fit_plane: points are collinear, the plane is undefined")
    if towards is not None and normal @ np.asarray(towards, dtype=float) < 0:
        normal = -normal
    rms = float(s[2] / np.sqrt(len(p)))
    return Plane(centroid, normal, rms, s)
