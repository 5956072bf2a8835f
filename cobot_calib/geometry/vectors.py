"""Vectors: normalisation, cross-product matrices, orthonormal completion, least squares."""
from __future__ import annotations

import numpy as np

__all__ = ["unit", "skew", "orthonormal_basis", "lstsq"]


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
    """Cross-product matrix [v]x of a 3-vector (or a stack ``(..., 3)``): ``skew(v) @ w = v × w``."""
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
