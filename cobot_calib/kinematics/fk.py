"""Batched forward kinematics [2.13–2.17, 1.1, 4.2], vectorised over samples.

Frames are propagated as four component-major ``(3, N)`` arrays (x, y, z axes and origin, in
the world frame) by the one DH link transform :func:`cobot_calib.kinematics.dh.dh_step`, so each
joint costs a handful of contiguous vector multiply-adds; there is no Python loop over
samples, only over the (few) joints.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from cobot_calib.kinematics.dh import dh_step
from cobot_calib.kinematics.model import RobotModel


class Frames(NamedTuple):
    """World-frame axes and origins of DH frames 0..n: each array ``(n + 1, N, 3)``."""

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    o: np.ndarray


CHUNK = 8192  # samples per block: keeps the temporaries in cache (2× faster than one block)


def _blocks(N: int):
    return (slice(s, min(s + CHUNK, N)) for s in range(0, N, CHUNK))


def as_joint_array(model: RobotModel, q) -> np.ndarray:
    """Validate joint input: ``(n,)`` or ``(N, n)`` → ``(N, n)`` float array."""
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        q = q[None, :]
    if q.ndim != 2 or q.shape[1] != model.n_joints:
        raise ValueError(f"{model.name}: expected joint array (N, {model.n_joints}), got shape {q.shape}")
    return q


def _step(model: RobotModel, i: int, qi: np.ndarray, x, y, z, o):
    """Apply joint i's transform to the frame (x, y, z, o); returns the next frame."""
    return dh_step(model.convention, model.joint_types[i] == "prismatic", model.a[i],
                   model.alpha[i], model.d[i], model.theta[i], qi, x, y, z, o)


def tool_points_swarm(model: RobotModel, q, X: np.ndarray) -> np.ndarray:
    """Tool points of many parameter vectors at once: ``X`` ``(S, P)`` full parameter vectors
    (:meth:`RobotModel.parameter_vector` order) → ``(S, N, k, 3)``. Vectorised over the swarm
    and the samples together (used by the PSO baseline)."""
    from scipy.spatial.transform import Rotation

    q = as_joint_array(model, q)
    X = np.atleast_2d(np.asarray(X, dtype=float))
    S, (N, n), k = len(X), q.shape, model.n_tool_points
    dh = X[:, : 4 * n].reshape(S, n, 4)
    tool = X[:, 4 * n: 4 * n + 3 * k].reshape(S, k, 3)
    R = Rotation.from_rotvec(X[:, -3:]).as_matrix()  # (S, 3, 3)
    rep = lambda v: np.repeat(v, N, axis=-1)  # (..., S) -> (..., S*N), sample index fastest
    f = tuple(rep(R[:, :, c].T) for c in range(3)) + (rep(X[:, -6:-3].T),)
    qq = np.tile(q, (S, 1))
    for i in range(n):
        f = dh_step(model.convention, model.joint_types[i] == "prismatic", rep(dh[:, i, 0]),
                    rep(dh[:, i, 1]), rep(dh[:, i, 2]), rep(dh[:, i, 3]), qq[:, i], *f)
    x, y, z, o = (c.reshape(3, S, N) for c in f)
    p = (o[:, :, :, None] + tool[:, None, :, 0] * x[..., None] + tool[:, None, :, 1] * y[..., None]
         + tool[:, None, :, 2] * z[..., None])  # (3, S, N, k)
    return np.moveaxis(p, 0, -1)


def _base(model: RobotModel, N: int):
    T = model.T_world_base
    return tuple(np.broadcast_to(T[:3, c, None], (3, N)) for c in range(4))


def frames(model: RobotModel, q) -> Frames:
    """All DH frames 0..n in the world frame, each component ``(n + 1, N, 3)``."""
    q = as_joint_array(model, q)
    N, n = q.shape
    out = np.empty((4, n + 1, N, 3))
    for b in _blocks(N):
        f = _base(model, b.stop - b.start)
        for c in range(4):
            out[c, 0, b] = f[c].T
        for i in range(n):
            f = _step(model, i, q[b, i], *f)
            for c in range(4):
                out[c, i + 1, b] = f[c].T
    return Frames(*out)


def _last_frame(model: RobotModel, q: np.ndarray):
    f = _base(model, len(q))
    for i in range(model.n_joints):
        f = _step(model, i, q[:, i], *f)
    return f


def _compose(x, y, z, o) -> np.ndarray:
    T = np.zeros((o.shape[1], 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3] = x.T, y.T, z.T, o.T
    T[:, 3, 3] = 1.0
    return T


def fk_last(model: RobotModel, q) -> np.ndarray:
    """``(N, 4, 4)`` world pose of the last joint frame *n* (before ``T_last_tool``)."""
    q = as_joint_array(model, q)
    T = np.empty((len(q), 4, 4))
    for b in _blocks(len(q)):
        T[b] = _compose(*_last_frame(model, q[b]))
    return T


def fk(model: RobotModel, q) -> np.ndarray:
    """``(N, 4, 4)`` world pose of the tool frame: ``T_world_base Π ^{i-1}T_i T_last_tool`` [4.2]."""
    T = fk_last(model, q)
    return T if np.array_equal(model.T_last_tool, np.eye(4)) else T @ model.T_last_tool


def tool_points(model: RobotModel, q, points: np.ndarray | None = None) -> np.ndarray:
    """World positions of the tool points.

    Returns ``(N, 3)`` when the model has one tool point (or ``points`` is one point), else
    ``(N, k, 3)``. ``points`` overrides the model's tool points (last-frame coordinates).
    """
    q = as_joint_array(model, q)
    pts = model.tool_points if points is None else np.atleast_2d(np.asarray(points, float))
    p = np.empty((len(q), len(pts), 3))
    for b in _blocks(len(q)):
        x, y, z, o = _last_frame(model, q[b])  # (3, M) each
        pb = (o[None] + pts[:, 0, None, None] * x[None] + pts[:, 1, None, None] * y[None]
              + pts[:, 2, None, None] * z[None])  # (k, 3, M)
        p[b] = np.transpose(pb, (2, 0, 1))
    return p[:, 0, :] if len(pts) == 1 else p


def joint_axes(model: RobotModel, q) -> tuple[np.ndarray, np.ndarray]:
    """World lines of the joint axes: points and unit directions, each ``(N, n, 3)``.

    Standard DH: joint *i* moves about/along ``z_{i-1}`` through ``o_{i-1}``; modified DH:
    about ``z_i`` through ``o_i``.
    """
    fr = frames(model, q)
    sl = slice(0, -1) if model.convention == "standard_dh" else slice(1, None)
    return np.swapaxes(fr.o[sl], 0, 1), np.swapaxes(fr.z[sl], 0, 1)
