"""How well an identified model predicts positions over the joint space (METHOD.md §5–§6):
the parameter covariance propagated to the tool points, against the size of the correction.

A calibration is only meaningful where its correction (identified − nominal predictions) is
clearly larger than its own uncertainty (:func:`expected_improvement`). Both are RMS values over random joint configurations inside
the limits. For a closed chain, whose base pose is not observable, rigid motions of the whole
prediction set are removed from both (they are absorbed by the socket centres; validation
re-registers such models).
"""
from __future__ import annotations

import numpy as np

from cobot_calib.geometry import fit_rigid_transform, transform_points
from cobot_calib.kinematics import identification_jacobian, tool_points
from cobot_calib.kinematics.model import RobotModel

N_CONFIGURATIONS = 500        # random joint configurations the RMS values are taken over
SEED = 0                      # fixed: the same configurations for every call (deterministic reports)


def evaluation_configurations(model: RobotModel, n: int = N_CONFIGURATIONS) -> np.ndarray:
    """``(n, dof)`` seeded uniform random configurations inside the model's joint limits."""
    return model.random_configurations(n, rng=SEED)


RANK_RTOL = 1e-10             # relative size below which a rigid-motion direction moves no point


def rigid_motion_basis(points: np.ndarray) -> np.ndarray:
    """``(3M, r)`` orthonormal basis of the small rigid motions of ``points`` ``(M, 3)``:
    ``δp = t + ω × p`` (translation t, rotation ω). ``r = 6`` for three or more non-collinear
    points; collinear points (a rotation about their line moves none of them) give ``r = 5``,
    a single point (or coincident ones) ``r = 3`` — the basis spans exactly the motions the
    points can make, never a direction outside them."""
    p = np.asarray(points, float)
    A = np.zeros((len(p), 3, 6))
    A[:, :, :3] = np.eye(3)
    A[:, 0, 4], A[:, 0, 5] = p[:, 2], -p[:, 1]      # (ω × p)_x = ω_y p_z − ω_z p_y
    A[:, 1, 3], A[:, 1, 5] = -p[:, 2], p[:, 0]
    A[:, 2, 3], A[:, 2, 4] = p[:, 1], -p[:, 0]
    A = A.reshape(-1, 6)
    Q, R = np.linalg.qr(A)
    diag = np.abs(np.diag(R))
    if diag.min() > RANK_RTOL * diag.max():
        return Q
    # rank-deficient (QR's extra columns would be arbitrary directions): the left singular
    # vectors of the non-zero singular values span the motions exactly
    U_, s, _ = np.linalg.svd(A, full_matrices=False)
    return U_[:, s > RANK_RTOL * s[0]]


def point_sigmas(model: RobotModel, names: list[str], cov: np.ndarray, q: np.ndarray,
                 rigid_free: bool = False, groups: np.ndarray | None = None) -> np.ndarray:
    """``(N, k)`` the 1σ position uncertainty (m) of each tool point at each configuration of
    ``q``: ``sqrt(tr(J_i C J_iᵀ))``, ``J`` the Jacobian of the predicted points with respect to
    the parameters ``names`` and ``C`` their covariance (linear propagation, METHOD.md §5). A
    compliance ``c<i>`` moves the points as ``θ_i`` (``d_i`` prismatic) does, times the gravity
    torque ``τ_i(q)`` of the model's own inertials; ``q`` are the measured joints (the points
    are predicted at :func:`~cobot_calib.kinematics.gravity.effective_joints`).

    What a validation cannot see is removed first: ``rigid_free``, the rigid motions of the
    whole set (a model registered to the data, a closed chain); ``groups`` ``(N,)``, each
    group's mean displacement (a socket's centre is the mean of its predictions, so a common
    shift of one socket's points is no error of the spread about it)."""
    from cobot_calib.kinematics.gravity import compliance_joint, effective_joints, gravity_torques, inertials_of

    q = np.asarray(q, float)
    q_eff = effective_joints(model, q)
    all_names = model.parameter_names()
    _, J = identification_jacobian(model, q_eff)               # (N, k, 3, P)
    cols = []
    tau = None
    for nm in names:
        i = compliance_joint(nm)
        if i is not None:                                      # a joint compliance: ∂p/∂c_i = ∂p/∂q_i · τ_i
            tau = gravity_torques(model, q_eff, inertials_of(model)) if tau is None else tau
            joint = all_names.index(f"{'d' if model.prismatic[i] else 'theta'}{i + 1}")
            cols.append(J[..., joint] * tau[:, i, None, None])
        else:
            cols.append(J[..., all_names.index(nm)])
    N, k = J.shape[:2]
    Jp = np.stack(cols, axis=-1) if cols else np.zeros((N, k, 3, 0))    # (N, k, 3, p)
    if groups is not None:
        g = np.asarray(groups)
        for u in np.unique(g):
            Jp[g == u] -= Jp[g == u].mean(axis=0)
    if rigid_free:
        Jv = Jp.reshape(-1, Jp.shape[-1])
        Q = rigid_motion_basis(tool_points(model, q_eff).reshape(-1, 3))
        Jp = (Jv - Q @ (Q.T @ Jv)).reshape(Jp.shape)
    return np.sqrt(np.clip(np.einsum("nkip,pq,nkiq->nk", Jp, np.asarray(cov, float), Jp), 0.0, None))


def prediction_sigma(model: RobotModel, names: list[str], cov: np.ndarray, q: np.ndarray,
                     rigid_free: bool = False) -> float:
    """RMS over ``q`` of the 1σ position uncertainty (m) of every tool point: ``sqrt(mean_i
    tr(J_i C J_iᵀ))`` (:func:`point_sigmas`). ``rigid_free``: rigid motions of the whole set
    of predictions are projected out first (closed chains)."""
    return float(np.sqrt(np.mean(point_sigmas(model, names, cov, q, rigid_free) ** 2)))


def covariance(std: np.ndarray, correlation: np.ndarray) -> np.ndarray:
    """The covariance of parameters with 1σ ``std`` and ``correlation`` matrix."""
    s = np.asarray(std, float)
    return np.asarray(correlation, float) * np.outer(s, s)


def posterior_point_sigmas(model: RobotModel, free, std, correlation, q: np.ndarray, rigid_free: bool = False,
                           groups: np.ndarray | None = None, drop=lambda name: False) -> np.ndarray:
    """:func:`point_sigmas` of a fit's posterior: its ``free`` parameters with 1σ ``std`` and
    their ``correlation`` matrix. Left out: parameters whose 1σ is unknown, that are neither
    parameters of ``model`` nor compliances, and those ``drop(name)`` names."""
    from cobot_calib.kinematics.gravity import compliance_joint

    std, R = np.asarray(std, float), np.asarray(correlation, float)
    names = model.parameter_names()
    keep = [i for i, nm in enumerate(free) if np.isfinite(std[i])
            and (nm in names or compliance_joint(nm) is not None) and not drop(nm)]
    return point_sigmas(model, [free[i] for i in keep], covariance(std[keep], R[np.ix_(keep, keep)]), q,
                        rigid_free=rigid_free, groups=groups)


def correction_rms(start: RobotModel, model: RobotModel, q: np.ndarray, rigid_free: bool = False) -> float:
    """RMS over ``q`` (m) of the change of every predicted tool point from ``start`` to
    ``model``; ``rigid_free``: after the best rigid alignment of the two prediction sets."""
    a = tool_points(model, q).reshape(-1, 3)
    b = tool_points(start, q).reshape(-1, 3)
    if rigid_free:
        T, _ = fit_rigid_transform(a, b)
        a = transform_points(T, a)
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


def expected_improvement(sigma: float, correction: float) -> float:
    """Expected ratio of the start model's error to the identified model's, both RMS over the
    joint range: the observed correction is the true one plus the estimation error, so
    ``E[correction²] = e_start² + σ²`` and ``e_start ≈ sqrt(correction² − σ²)``, while the
    identified model's error is about σ. ≤ 1: no better than the start model; ``inf`` for σ = 0."""
    if sigma <= 0:
        return float("inf")
    return float(np.sqrt(max(correction ** 2 - sigma ** 2, 0.0)) / sigma)
