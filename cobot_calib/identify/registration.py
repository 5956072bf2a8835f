"""A starting point from the data for mocap in an unknown world frame (METHOD.md §5: the
world→base transform and the tool point are parameters; ^0p = ^0T_W · ^Wp [3.2] with ^0T_W
unknown): when the world→base transform and the tool points are unknown, the
nominal model's predictions can be hundreds of mm from the measurements, and a local
least-squares fit from there may stop in a wrong minimum. This module finds, with the nominal
joints, the registration that best maps the model onto the data:

1. a closed-form rigid fit (Kabsch) of the last DH frame's origins onto the centroids of each
   sample's measured points;
2. alternation: tool points = mean over samples of the measurements mapped into the last frame
   (their least-squares estimate for a fixed transform), then the transform = rigid fit of the
   predicted onto the measured points (its least-squares estimate for fixed tools); each step
   lowers the same sum of squares, so it converges;
3. several starts (the closed-form one, it turned by 180° about each of its axes, and the given
   model's own transform and tools), the lowest RMS kept.

Pure numpy; :func:`cobot_calib.identify.least_squares.identify` calls it for ``identify_base``
mocap data (``register="auto"``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cobot_calib.geometry import fit_rigid_transform
from cobot_calib.kinematics.fk import fk_last
from cobot_calib.kinematics.model import RobotModel

ITERATIONS = 200        # alternation steps per start (each costs one (N, k) einsum and one Kabsch)
TOL = 1e-12             # m², stop when the mean squared residual changes less than this


@dataclass(frozen=True)
class Registration:
    model: RobotModel      # the input model with the found T_world_base and tool points
    rms: float             # RMS point residual (m) of that model on the data
    start: str             # which start won
    rms_by_start: dict[str, float]


def _alternate(T: np.ndarray, pts: np.ndarray, mask: np.ndarray, X: np.ndarray, tool: np.ndarray | None,
               iterations: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Alternating least squares from ``X`` (and ``tool``; None: computed from ``X`` first).
    ``T`` (N, 4, 4) base → last frame; ``pts`` (N, k, 3) with NaN where ``~mask``."""
    w = mask.astype(float)
    cnt = np.maximum(w.sum(axis=0), 1.0)[:, None]
    filled = np.where(mask[..., None], pts, 0.0)
    prev = np.inf
    ms = np.inf
    for it in range(iterations + 1):
        W = X @ T                                                   # world → last frame, (N, 4, 4)
        if tool is None or it > 0:
            local = np.einsum("nji,nkj->nki", W[:, :3, :3], filled - W[:, None, :3, 3])
            tool = (local * w[..., None]).sum(axis=0) / cnt         # (k, 3)
        pred = np.einsum("nij,kj->nki", T[:, :3, :3], tool) + T[:, None, :3, 3]   # in the base frame
        X, _ = fit_rigid_transform(pred[mask], pts[mask])
        W = X @ T
        world = np.einsum("nij,kj->nki", W[:, :3, :3], tool) + W[:, None, :3, 3]
        ms = float(np.mean(np.sum((world - pts)[mask] ** 2, axis=-1)))
        if prev - ms < TOL:
            break
        prev = ms
    return X, tool, float(np.sqrt(ms))


def register_start(model: RobotModel, q: np.ndarray, points: np.ndarray,
                   iterations: int = ITERATIONS) -> Registration:
    """The nominal-joint registration of ``model`` to measured points ``points`` (N, k, 3) in
    an unknown world frame (NaN = missing): ``T_world_base`` and the k tool points in the last
    DH frame minimising Σ‖T_world_base · FK(q) · tool − p‖² (the "registration only" model).

    Needs at least 3 samples with a measured point whose last-frame origins are not collinear."""
    q = np.asarray(q, float)
    pts = np.asarray(points, float).reshape(len(q), -1, 3)
    mask = np.isfinite(pts).all(axis=-1)
    rows = mask.any(axis=1)
    if rows.sum() < 3:
        raise ValueError(f"register_start: need ≥ 3 samples with a measured point, got {int(rows.sum())}")
    if pts.shape[1] != model.n_tool_points:
        model = model.with_tool_points(np.resize(model.tool_points, (pts.shape[1], 3)))
    base = model.replace(T_world_base=np.eye(4))
    T = fk_last(base, q)                                            # DH base → last frame
    centroid = np.where(mask[..., None], pts, 0.0).sum(axis=1) / np.maximum(mask.sum(axis=1), 1)[:, None]
    X0, _ = fit_rigid_transform(T[rows, :3, 3], centroid[rows])
    starts: dict[str, tuple[np.ndarray, np.ndarray | None]] = {"closed-form": (X0, None)}
    for ax in range(3):
        F = np.diag([-1.0, -1.0, -1.0, 1.0])
        F[ax, ax] = 1.0                                              # 180° about axis ax
        starts[f"closed-form turned 180° about {'xyz'[ax]}"] = (X0 @ F, None)
    given = np.asarray(model.T_world_base, float)
    starts["given"] = (given, np.asarray(model.tool_points, float))
    best, rms_by = None, {}
    for label, (X, tool) in starts.items():
        Xs, ts, rms = _alternate(T, pts, mask, X, tool, iterations)
        rms_by[label] = rms
        if np.isfinite(rms) and (best is None or rms < best[2] * (1 - 1e-9)):
            best = (Xs, ts, rms, label)
    X, tool, rms, label = best
    return Registration(model.replace(T_world_base=X).with_tool_points(tool), rms, label, rms_by)
