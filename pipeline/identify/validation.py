"""Validation (METHOD.md §6): per-sample position errors ‖e_p‖ [4.3] and the statistics of the
thesis tables.

Layering inside :mod:`pipeline.identify`: validation sits above the least-squares
identification (it refits tool points with it, :func:`scored_model`); what both need — the
socket centres — lives below both, in :mod:`pipeline.identify.sockets`.
"""
from __future__ import annotations

import numpy as np

from pipeline.geometry import fit_rigid_transform
from pipeline.identify.least_squares import Measurements, identify
from pipeline.identify.sockets import socket_centres
from pipeline.kinematics import tool_points
from pipeline.kinematics.model import RobotModel

__all__ = ["predicted_points", "mocap_errors", "scored_model", "closed_chain_errors", "socket_centres",
           "distance_errors", "error_stats", "repetition_stats", "joint_coverage"]


def predicted_points(model: RobotModel, q: np.ndarray) -> np.ndarray:
    p = tool_points(model, q)
    return p.reshape(len(q), -1, 3)


def mocap_errors(model: RobotModel, q: np.ndarray, points: np.ndarray, align: bool = False,
                 fit_tool: bool = False) -> np.ndarray:
    """``(N, k)`` distances between predicted and measured tool points (NaN where missing),
    predicted by :func:`scored_model`."""
    meas = np.asarray(points, float).reshape(len(q), -1, 3)
    return np.linalg.norm(predicted_points(scored_model(model, q, meas, align, fit_tool), q) - meas, axis=-1)


def scored_model(model: RobotModel, q: np.ndarray, meas: np.ndarray, align: bool = False,
                 fit_tool: bool = False) -> RobotModel:
    """The model a validation scores against measured points ``meas`` ``(N, k, 3)``.

    ``align``: its base registered to the data first (6-dof rigid fit; for data in a frame
    whose relation to the model's world is unknown). ``fit_tool``: its tool points (3 per point,
    in the last joint frame) fitted too — for a model calibrated with another tool, so that the
    score is the robot's accuracy, not the unknown offset of this tool."""
    if align:
        model = _registered(model, q, meas)
    if fit_tool:
        fix = [nm for nm in model.parameter_names() if not nm.startswith("tool") and not (align and nm.startswith("base_"))]
        model = identify(model, Measurements(q, points=meas), fix=fix, identify_base=align).model
    return model


def _registered(model: RobotModel, q: np.ndarray, meas: np.ndarray) -> RobotModel:
    """The model with its base moved by the rigid fit of its predictions onto ``meas``."""
    pred = predicted_points(model, q)
    ok = np.isfinite(meas).all(-1)
    T, _ = fit_rigid_transform(pred[ok], meas[ok])
    return model.replace(T_world_base=T @ model.T_world_base)


def closed_chain_errors(model: RobotModel, q: np.ndarray, socket: np.ndarray) -> np.ndarray:
    """``(N,)`` distance of each predicted ball position from its socket's centre, the centre
    being the mean of that socket's predictions (its least-squares estimate for this model)."""
    p = predicted_points(model, q)[:, 0]
    _, index = np.unique(np.asarray(socket), return_inverse=True)     # any socket labels
    return np.linalg.norm(p - socket_centres(p, index)[index], axis=1)


def distance_errors(centres: np.ndarray, distances) -> list[dict[str, float]]:
    """Per known distance ``(a, b, D)`` between sockets (METHOD.md §5): the distance between
    the centres of sockets a and b and its error against D — the scale check of a closed chain,
    which the spread around each centre cannot see (a uniformly shrunk robot has no spread
    either)."""
    out = []
    for a, b, D in distances:
        d = float(np.linalg.norm(centres[int(a)] - centres[int(b)]))
        out.append({"a": int(a), "b": int(b), "known": float(D), "predicted": d, "error": d - float(D)})
    return out


def error_stats(errors: np.ndarray) -> dict[str, float]:
    """mean / std / max / rms / count of finite errors (metres)."""
    e = np.asarray(errors, float).ravel()
    e = e[np.isfinite(e)]
    if not len(e):
        return {"mean": float("nan"), "std": float("nan"), "max": float("nan"), "rms": float("nan"), "n": 0}
    return {"mean": float(e.mean()), "std": float(e.std(ddof=1)) if len(e) > 1 else 0.0,
            "max": float(e.max()), "rms": float(np.sqrt(np.mean(e ** 2))), "n": int(len(e))}


def repetition_stats(per_model: list[dict[str, float]]) -> dict[str, float]:
    """Thesis table layout over repetitions: mean / std / max of the per-model mean error and of
    the per-model max error (Table 3.1, 4.4, 4.5)."""
    means = np.array([s["mean"] for s in per_model])
    maxes = np.array([s["max"] for s in per_model])
    sd = (lambda v: float(v.std(ddof=1)) if len(v) > 1 else 0.0)
    return {"mean_of_mean": float(means.mean()), "std_of_mean": sd(means), "max_of_mean": float(means.max()),
            "mean_of_max": float(maxes.mean()), "std_of_max": sd(maxes), "max_of_max": float(maxes.max()),
            "n_models": len(per_model)}


def joint_coverage(q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray, bins: int = 20):
    """Per joint: fraction of the joint range visited (share of non-empty bins) and the
    percentage histogram over ``bins`` bins of the range (thesis Fig. 4.7)."""
    q = np.asarray(q, float)
    frac = np.empty(q.shape[1])
    hist = np.empty((q.shape[1], bins))
    for j in range(q.shape[1]):
        h, _ = np.histogram(q[:, j], bins=bins, range=(q_min[j], q_max[j]))
        hist[j] = 100.0 * h / max(len(q), 1)
        frac[j] = np.count_nonzero(h) / bins
    return frac, hist
