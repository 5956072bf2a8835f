"""Joint paths as trajectories, and the metrics that compare planners (METHOD.md §8):
densification, the velocity-limited time law, resampling, deviation from the straight
segment, smoothness and the spread of repeated runs. Pure numpy, SI units."""
from __future__ import annotations

import math

import numpy as np


def densify(q: np.ndarray, max_step: float) -> tuple[np.ndarray, np.ndarray]:
    """Joint-space linear interpolation so no joint moves more than ``max_step`` per sample;
    returns ``(q_dense, is_waypoint)``."""
    q = np.asarray(q, float)
    dq = np.diff(q, axis=0)
    m = np.maximum(1, np.ceil(np.abs(dq).max(axis=1) / max_step).astype(int))
    parts = [q[i] + dq[i] * (np.arange(m[i]) / m[i])[:, None] for i in range(len(dq))]
    dense = np.concatenate(parts + [q[-1:]])
    way = np.zeros(len(dense), bool)
    way[np.concatenate([[0], np.cumsum(m)])] = True
    return dense, way


def time_law(q: np.ndarray, p: np.ndarray, v_joint: np.ndarray, v_cart: float) -> np.ndarray:
    """Time stamps of a path: each step takes ``max(max_j |Δq_j| / v_j, ‖Δp‖ / v_cart)`` (the
    same velocity-limited law for both planners)."""
    dt = np.maximum((np.abs(np.diff(q, axis=0)) / v_joint).max(axis=1),
                    np.linalg.norm(np.diff(p, axis=0), axis=1) / v_cart)
    return np.concatenate([[0.0], np.cumsum(dt)])


def resample(t: np.ndarray, y: np.ndarray, t_new: np.ndarray) -> np.ndarray:
    """Linear interpolation of the columns of ``y`` ``(K, m)`` at ``t_new``."""
    return np.column_stack([np.interp(t_new, t, y[:, j]) for j in range(y.shape[1])])


def segment_deviation(p: np.ndarray, P_s: np.ndarray, P_g: np.ndarray) -> np.ndarray:
    """Distances of points ``p`` ``(K, 3)`` from the segment ``P_s P_g``."""
    d = P_g - P_s
    s = np.clip((p - P_s) @ d / max(float(d @ d), 1e-300), 0.0, 1.0)
    return np.linalg.norm(p - (P_s + s[:, None] * d), axis=1)


def segment_metrics(q: np.ndarray, p: np.ndarray, t: np.ndarray, P_s, P_g, sample_dt: float) -> dict:
    """Metrics of one densified, time-stamped segment (SI units):
    joint and Cartesian path length, max deviation from the straight segment, duration,
    ``accel_sq`` ≈ ∫‖q̈‖² dt and ``max_jerk`` = max |Δ³q| / dt³ on the trajectory resampled
    every ``sample_dt``."""
    n = max(2, int(math.ceil(t[-1] / sample_dt)) + 1)
    dt = t[-1] / (n - 1) if t[-1] > 0 else sample_dt
    qs = resample(t, q, np.linspace(0.0, t[-1], n))
    d2 = np.diff(qs, 2, axis=0)
    d3 = np.diff(qs, 3, axis=0)
    return {
        "joint_length": float(np.linalg.norm(np.diff(q, axis=0), axis=1).sum()),
        "cart_length": float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()),
        "max_deviation": float(segment_deviation(p, np.asarray(P_s, float), np.asarray(P_g, float)).max()),
        "duration": float(t[-1]),
        "accel_sq": float((d2 ** 2).sum() / dt ** 3),
        "max_jerk": float(np.abs(d3).max() / dt ** 3) if len(d3) else 0.0,
    }


def arclength_resample(q: np.ndarray, m: int = 101) -> np.ndarray:
    """``(m, n)`` joint path resampled uniformly in normalised joint-space arc length."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(q, axis=0), axis=1))])
    s = s / s[-1] if s[-1] > 0 else np.linspace(0.0, 1.0, len(q))
    return resample(s, q, np.linspace(0.0, 1.0, m))


def spread(runs: list[np.ndarray]) -> tuple[float, float]:
    """Repeatability of runs of one segment (same shape, e.g. from :func:`arclength_resample`):
    mean and max over the path of the RMS distance of the runs from their mean path."""
    X = np.stack(runs)
    rms = np.sqrt(((X - X.mean(axis=0)) ** 2).sum(axis=-1).mean(axis=0))
    return float(rms.mean()), float(rms.max())
