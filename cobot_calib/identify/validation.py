"""Validation (METHOD.md §6): per-sample position errors ‖e_p‖ [4.3], orientation errors
‖e_R‖ [4.4] where the measurement has an orientation (a tool rigid body), and the statistics of
the thesis tables.

Layering inside :mod:`cobot_calib.identify`: validation sits above the least-squares
identification (it refits tool points with it, :func:`scored_model`); what both need — the
socket centres — lives below both, in :mod:`cobot_calib.identify.sockets`.
"""
from __future__ import annotations

import numpy as np

from scipy.spatial.transform import Rotation

from cobot_calib.geometry import fit_rigid_transform
from cobot_calib.identify.least_squares import Measurements, identify
from cobot_calib.identify.sockets import socket_centres
from cobot_calib.kinematics import tool_points
from cobot_calib.kinematics.fk import fk_last
from cobot_calib.kinematics.gravity import effective_joints
from cobot_calib.kinematics.model import RobotModel

__all__ = ["predicted_points", "mocap_errors", "scored_model", "scored_sphere_model", "orientation_errors", "closed_chain_errors", "socket_centres",
           "distance_errors", "error_stats", "repetition_stats", "joint_coverage", "training_range", "beyond_range", "joints_outside",
           "inside_outside_stats", "RANGE_MARGIN"]


def predicted_points(model: RobotModel, q: np.ndarray) -> np.ndarray:
    """``(N, k, 3)`` tool points of ``model`` at the joint positions ``q`` — at the effective
    joints of a compliant model (:func:`cobot_calib.kinematics.gravity.effective_joints`)."""
    p = tool_points(model, effective_joints(model, q))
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


def orientation_errors(model: RobotModel, q: np.ndarray, R_meas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(N,)`` orientation errors ‖e_R‖ = ‖log(R̂ Rᵀ)‖ [4.4] (rad) of the measured tool-body
    rotations ``R_meas`` ``(N, 3, 3)`` (in the model's world frame; NaN = none) against the
    model's, and the body's rotation in the last joint frame ``R_n_body`` ``(3, 3)``.

    The body's orientation on the flange is not part of the kinematic model (Motive's rigid
    body axes are arbitrary), so it is fitted first, as the tool offset is for positions:
    ``R̂_i = R_world_n(q_i) · R_n_body`` with ``R_n_body`` the chordal mean of
    ``R_world_n(q_i)ᵀ R_i`` — the least-squares solution of ``Σ‖R_world_n,i X − R_i‖_F²``
    (:meth:`scipy.spatial.transform.Rotation.mean`). NaN when no sample has an orientation."""
    R_meas = np.asarray(R_meas, float)
    R_n = fk_last(model, effective_joints(model, q))[:, :3, :3]
    ok = np.isfinite(R_meas).all(axis=(1, 2))
    out = np.full(len(R_meas), np.nan)
    if not ok.any():
        return out, np.full((3, 3), np.nan)
    X = Rotation.from_matrix(np.swapaxes(R_n[ok], 1, 2) @ R_meas[ok]).mean().as_matrix()
    E = R_n[ok] @ X @ np.swapaxes(R_meas[ok], 1, 2)
    out[ok] = Rotation.from_matrix(E).magnitude()
    return out, X


MAX_TOOL_FIT_SAMPLES = 2000    # samples of a sphere set its ball-offset fit uses (evenly spaced)


def scored_sphere_model(model: RobotModel, q: np.ndarray, fit_tool: bool = False,
                        max_samples: int = MAX_TOOL_FIT_SAMPLES) -> RobotModel:
    """The model a validation scores on one socket's joint samples ``q`` (a sphere set,
    METHOD.md §6, thesis Table 4.4): its first tool point is the ball. ``fit_tool``: the ball
    offset (3 coordinates in the last joint frame) fitted first — the closed-chain objective
    [4.5] with every robot parameter fixed and the socket centre a nuisance — for a model
    calibrated with another tool (a mocap marker body), exactly as :func:`scored_model` fits
    the tool on mocap sets: the score is then the robot's, not the unknown ball offset's. The
    fit uses at most ``max_samples`` evenly spaced samples (1 kHz logs are highly redundant)."""
    model = model.with_tool_points(model.tool_points[:1])
    if not fit_tool:
        return model
    q = np.asarray(q, float)
    sub = q[np.unique(np.linspace(0, len(q) - 1, min(len(q), max_samples)).round().astype(int))]
    fix = [nm for nm in model.parameter_names() if not nm.startswith("tool")]
    return identify(model, Measurements(sub, socket=np.zeros(len(sub), int)), fix=fix, refine=False).model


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


# A validation posture is "inside" the calibration's training range when every joint lies within
# the range of the training configurations widened by this margin (rad; m for a prismatic joint);
# beyond it, the model's prediction is an extrapolation (FIGAROH's held-out protocol groups its
# postures the same way).
RANGE_MARGIN = {"revolute": 0.05, "prismatic": 0.005}


def training_range(q: np.ndarray) -> np.ndarray:
    """``(n, 2)`` per joint the lowest and highest position of the training configurations
    ``q`` ``(N, n)`` (finite rows only): the domain the calibration saw (METHOD.md §6)."""
    q = np.asarray(q, float)
    q = q[np.isfinite(q).all(axis=1)]
    if not len(q):
        raise ValueError("training_range: no finite configuration")
    return np.column_stack([q.min(axis=0), q.max(axis=0)])


def beyond_range(q: np.ndarray, joint_range: np.ndarray, prismatic: np.ndarray | None = None) -> np.ndarray:
    """``(N, n)``: whether each joint of each configuration of ``q`` lies beyond ``joint_range``
    (:func:`training_range`) by more than :data:`RANGE_MARGIN`."""
    q = np.asarray(q, float)
    lo, hi = np.asarray(joint_range, float).T
    pr = np.zeros(q.shape[1], bool) if prismatic is None else np.asarray(prismatic, bool)
    margin = np.where(pr, RANGE_MARGIN["prismatic"], RANGE_MARGIN["revolute"])
    return (q < lo - margin) | (q > hi + margin)


def joints_outside(q: np.ndarray, joint_range: np.ndarray, prismatic: np.ndarray | None = None) -> np.ndarray:
    """``(N,)`` per configuration of ``q`` ``(N, n)``, how many joints lie beyond ``joint_range``
    (:func:`beyond_range`) — 0: the posture is inside the calibration's training range, > 0:
    its prediction extrapolates."""
    return np.count_nonzero(beyond_range(q, joint_range, prismatic), axis=1)


def inside_outside_stats(errors: np.ndarray, outside: np.ndarray) -> dict[str, float]:
    """The share of samples outside the training range and the RMS error inside and outside it
    (m; NaN for an empty group): ``errors`` and ``outside`` (:func:`joints_outside`) per sample."""
    e = np.asarray(errors, float).ravel()
    out = np.asarray(outside).ravel() > 0
    ok = np.isfinite(e)
    e, out = e[ok], out[ok]
    rms = (lambda v: float(np.sqrt(np.mean(v ** 2))) if len(v) else float("nan"))
    return {"outside_share": float(out.mean()) if len(e) else float("nan"),
            "rms_inside": rms(e[~out]), "rms_outside": rms(e[out])}
