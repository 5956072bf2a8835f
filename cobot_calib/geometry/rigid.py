"""Rigid fits: weighted least-squares rotation + translation between corresponding point sets
(Kabsch, with Umeyama's uniform scale as an option). One batched implementation
(:func:`fit_rigid_transforms`, many fits at once, e.g. a rigid body over time); the single fit
:func:`fit_rigid_transform` is that with one sample, plus input checks, scale and RMS.
"""
from __future__ import annotations

import numpy as np

from cobot_calib.geometry.transforms import make_transform, transform_points

__all__ = ["fit_rigid_transform", "fit_rigid_transforms"]

COLLINEAR_RTOL = 1e-9     # second/first singular value of the cross-covariance below: degenerate


def _kabsch(src: np.ndarray, dst: np.ndarray, w: np.ndarray):
    """Batched weighted Kabsch: per sample n, ``R_n`` minimising ``Σ_k w_nk ‖R (src_k − c_s) −
    (dst_nk − c_d)‖²`` with the weighted centroids ``c_s``, ``c_d``.

    ``src`` ``(k, 3)`` (one layout for every sample) or ``(N, k, 3)``; ``dst`` ``(N, k, 3)``;
    ``w`` ``(N, k)`` weights ≥ 0 (bool allowed; where 0 the points are ignored and may be NaN).
    Returns ``R (N, 3, 3)``, ``c_s (N, 3)``, ``c_d (N, 3)``, the singular values ``S (N, 3)``
    of the cross-covariance and the sign ``D (N, 3, 3)`` that keeps ``det R = +1``."""
    w = np.asarray(w, float)
    used = w > 0
    total = w.sum(axis=1)
    den = np.where(total > 0, total, 1.0)[:, None]
    dst = np.where(used[..., None], dst, 0.0)
    c_d = np.einsum("nk,nkj->nj", w, dst) / den
    if src.ndim == 2:
        c_s = (w @ src) / den
        xs = src[None] - c_s[:, None]
    else:
        src = np.where(used[..., None], src, 0.0)
        c_s = np.einsum("nk,nkj->nj", w, src) / den
        xs = src - c_s[:, None]
    H = np.einsum("nk,nki,nkj->nij", w, xs, dst - c_d[:, None])
    U, S, Vt = np.linalg.svd(H)
    V, Ut = np.swapaxes(Vt, 1, 2), np.swapaxes(U, 1, 2)
    d = np.sign(np.linalg.det(V @ Ut))
    D = np.broadcast_to(np.eye(3), H.shape).copy()
    D[:, 2, 2] = np.where(d == 0, 1.0, d)
    return V @ D @ Ut, c_s, c_d, S, D


def fit_rigid_transforms(layout: np.ndarray, measured: np.ndarray, seen: np.ndarray):
    """Batched weighted Kabsch: per sample, ``measured ≈ R · layout + t`` over the ``seen``
    markers (a rigid body over time).

    ``layout`` ``(k, 3)`` (or ``(N, k, 3)``, one per sample), ``measured`` ``(N, k, 3)``,
    ``seen`` ``(N, k)`` bool (or weights ≥ 0). Returns ``(R (N, 3, 3), t (N, 3), valid (N,))``;
    ``valid`` needs ≥ 3 seen, non-collinear markers (elsewhere R is the identity and t the seen
    centroid minus the layout's).
    """
    layout = np.asarray(layout, float)
    measured = np.asarray(measured, float)
    R, c_l, c_m, S, _ = _kabsch(layout, measured, seen)
    n_seen = (np.asarray(seen, float) > 0).sum(axis=1)
    valid = (n_seen >= 3) & (S[:, 1] > COLLINEAR_RTOL * np.maximum(S[:, 0], 1e-300))
    R[~valid] = np.eye(3)
    t = c_m - np.einsum("nij,nj->ni", R, c_l)
    return R, t, valid


def fit_rigid_transform(src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None,
                        with_scale: bool = False):
    """Least-squares rigid transform ``T`` with ``dst ≈ T · src`` (Kabsch / Umeyama).

    ``src``, ``dst``: ``(N, 3)`` corresponding points (N ≥ 3 finite pairs with positive weight,
    not collinear; others are dropped). Returns ``(T, rms)`` with the weighted RMS residual;
    with ``with_scale`` the rotation block carries a uniform scale (Umeyama) and
    ``(T, rms, scale)`` is returned. Computed by :func:`fit_rigid_transforms` with one sample.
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
    R, c_s, c_d, S, D = (a[0] for a in _kabsch(src, dst[None], w[None]))
    if S[1] <= 1e-12 * max(S[0], 1e-300):
        raise ValueError("fit_rigid_transform: points are collinear, rotation undefined")
    scale = 1.0
    if with_scale:
        var = np.sum(w * ((src - c_s) ** 2).sum(axis=1))
        scale = float(np.trace(np.diag(S) @ D) / var)
    T = make_transform(scale * R, c_d - scale * R @ c_s)
    wn = w / w.sum()
    rms = float(np.sqrt(np.sum(wn * ((transform_points(T, src) - dst) ** 2).sum(axis=1))))
    return (T, rms, scale) if with_scale else (T, rms)
