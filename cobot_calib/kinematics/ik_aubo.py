"""Closed-form inverse kinematics of the AUBO-i5 [1.10–1.11] (METHOD.md §1, §8), vectorised
over poses.

The chain (modified DH, row *i* = ``a_{i-1}, α_{i-1}, d_i, θ_i``) has α = (0, −90°, 180°,
180°, −90°, 90°), ``a_0 = a_1 = a_4 = a_5 = 0`` and ``d_3 = d_4 = 0``: joints 2, 3, 4 are
parallel, the shoulder is offset by ``d_2`` along their common axis and the wrist centre
``o_5`` lies ``d_6`` behind the flange along the approach vector ``a = z_6``. With
``t_i = θ_i + q_i`` (the DH angle, offset included) the matrix-inversion chain is:

1. Wrist centre ``o_5 = p − d_6 a``. Every frame from 2 on moves in the plane normal to
   ``z_2 = (−sin t_1, cos t_1, 0)`` through ``o_2 = o_1 + d_2 z_2``, so ``z_2 · o_5 = d_2``:
   ``t_1 = atan2(o_5y, o_5x) − atan2(d_2, ±R_1)``, ``R_1 = √(o_5x² + o_5y² − d_2²)``.
   With the thesis's ``A_1 = d_6 a_y − p_y = −o_5y``, ``B_1 = d_6 a_x − p_x = −o_5x`` and
   ``θ_1 = 180°`` this is exactly [1.10–1.11]: ``q_1 = atan2(A_1, B_1) − atan2(d_2, ±R_1)``
   (the 180° offset is absorbed by the sign flip of A_1, B_1; verified against FK).
2. ``z_4 = z_2`` and ``z_6 = (sin t_5, 0, cos t_5)`` in frame 4, so ``cos t_5 = z_2 · a`` and,
   since ``z_2 = (−s_5 c_6, s_5 s_6, c_5)`` in frame 6, ``|sin t_5| = ‖(z_2·n, z_2·o)‖``
   (accurate near the wrist singularity); ``t_5 = atan2(±|s_5|, c_5)``.
3. ``t_6 = atan2(z_2·o / s_5, −z_2·n / s_5)`` (undefined at the wrist singularity s_5 = 0:
   there q_6 is set to a given value and joint 4 absorbs the rest).
4. ``M = Rx(90°) · ^1T_0 · ^0T_6 · (^4T_6)^{-1} = Rz(t_2) Tz(d_2) Tx(a_2) Rz(−t_3) Tx(a_3)
   Rz(t_4)`` (the two 180° twists cancel), a planar 3R chain:
   ``cos t_3 = (x² + y² − a_2² − a_3²) / (2 a_2 a_3)``, ``t_3 = ±acos``,
   ``t_2 = atan2(y, x) − atan2(−a_3 sin t_3, a_2 + a_3 cos t_3)``,
   ``t_4 = atan2(M_10, M_00) − t_2 + t_3``.

The 2 × 2 × 2 sign choices give the (up to) 8 solutions; ``q = t − θ`` wrapped into the joint
limits. Every solution is verified by forward kinematics; singular poses are reported:
wrist (``|sin θ5| ≈ 0``), shoulder (``R_1 ≈ 0``, the two shoulder branches merge) and elbow
(``|sin θ3| ≈ 0``, arm at full stretch or folded).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from cobot_calib.geometry import TWO_PI, invert_transform, wrap_angle
from cobot_calib.kinematics.dh import dh_transform
from cobot_calib.kinematics.fk import fk
from cobot_calib.kinematics.model import RobotModel
from cobot_calib.kinematics.pose_error import pose_error, pose_errors

__all__ = ["IKResult", "ik", "check_structure", "equivalent_near", "nearest_solution", "follow_path",
           "singularity_measures", "pose_errors", "wrap_angle", "N_BRANCHES", "BRANCH_SIGNS"]

N_BRANCHES = 8
#: (shoulder, wrist, elbow) sign of each branch; branch k has bits (k & 1, k & 2, k & 4).
BRANCH_SIGNS = np.array([[1 - 2 * ((k >> b) & 1) for b in range(3)] for k in range(N_BRANCHES)], float)
AUBO_ALPHA = np.array([0.0, -np.pi / 2, np.pi, np.pi, -np.pi / 2, np.pi / 2])
SINGULAR_TOL = 1e-6
WRIST_ZERO = 1e-12    # |sin θ5| below this: θ4 and θ6 turn about one axis, q6_singular is used
REACH_SLACK = 1e-8    # relative slack before a pose counts as out of reach (rounding, amplified near
                      # the wrist singularity); the FK check of every solution stays the arbiter


class IKResult(NamedTuple):
    """All inverse-kinematics branches of ``N`` poses.

    ``q``: ``(N, 8, 6)`` joint angles (NaN where a branch does not exist); ``valid``:
    ``(N, 8)`` — real, within the joint limits and reproducing the pose (FK check);
    ``pos_err`` (m) / ``rot_err`` (rad): ``(N, 8)`` FK residuals; ``sin5`` / ``sin3``:
    ``(N, 8)`` |sin θ5| and |sin θ3|; ``r1``: ``(N,)`` R_1 (m). Singularity flags compare those
    with ``tol_singular``.
    """

    q: np.ndarray
    valid: np.ndarray
    pos_err: np.ndarray
    rot_err: np.ndarray
    sin5: np.ndarray
    sin3: np.ndarray
    r1: np.ndarray
    tol_singular: float = SINGULAR_TOL

    @property
    def reachable(self) -> np.ndarray:
        """``(N,)``: at least one valid solution."""
        return self.valid.any(axis=1)

    @property
    def n_solutions(self) -> np.ndarray:
        return self.valid.sum(axis=1)

    @property
    def wrist_singular(self) -> np.ndarray:
        return self.sin5 < self.tol_singular

    @property
    def elbow_singular(self) -> np.ndarray:
        return self.sin3 < self.tol_singular

    @property
    def shoulder_singular(self) -> np.ndarray:
        return self.r1 < self.tol_singular

    def solutions(self, i: int) -> np.ndarray:
        """``(k, 6)`` the valid solutions of pose ``i``."""
        return self.q[i][self.valid[i]]


def check_structure(model: RobotModel, tol: float = 1e-9) -> None:
    """Raise ``ValueError`` unless ``model`` has the AUBO-i5 structure the closed form needs."""
    if model.convention != "modified_dh" or model.n_joints != 6 or any(
            t != "revolute" for t in model.joint_types):
        raise ValueError(f"{model.name}: closed-form AUBO IK needs a 6R modified-DH model")
    bad = []
    if np.abs(wrap_angle(model.alpha - AUBO_ALPHA)).max() > tol:
        bad.append(f"alpha = {np.round(np.degrees(model.alpha), 6).tolist()} deg")
    if np.abs(model.a[[0, 1, 4, 5]]).max() > tol or np.abs(model.d[[2, 3]]).max() > tol:
        bad.append("a_0, a_1, a_4, a_5, d_3, d_4 must be 0")
    if bad:
        raise ValueError(f"{model.name}: not an AUBO-i5-type chain ({'; '.join(bad)})")


def _into_limits(q: np.ndarray, model: RobotModel) -> np.ndarray:
    """Each angle shifted by a multiple of 2π into the limits (the lowest one there), or
    left wrapped into [−π, π) when no representative is inside (then rejected)."""
    lo = model.q_min
    k = np.ceil((lo - q) / TWO_PI)
    shifted = q + k * TWO_PI
    return np.where(shifted <= model.q_max, shifted, wrap_angle(q))


def ik(model: RobotModel, T_world_tool, *, q6_singular=0.0, tol: float = 1e-9,
       tol_singular: float = SINGULAR_TOL) -> IKResult:
    """All closed-form IK solutions [1.10–1.11] of tool poses ``T_world_tool`` ``(N, 4, 4)``
    or ``(4, 4)`` (the model's ``T_world_base`` and ``T_last_tool`` are undone first).

    ``q6_singular``: q_6 (scalar or ``(N,)``) used where the wrist is exactly singular
    (|sin θ5| < ``WRIST_ZERO``: θ4 and θ6 turn about the same axis); ``tol_singular``: below it
    a pose is reported as wrist singular; ``tol``: FK acceptance threshold in m and rad.
    """
    check_structure(model)
    T = np.asarray(T_world_tool, dtype=float)
    T = T[None] if T.ndim == 2 else T
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"expected poses of shape (N, 4, 4), got {T.shape}")
    with np.errstate(invalid="ignore"):      # out-of-reach poses give NaN branches
        return _ik(model, T, q6_singular, tol, tol_singular)


def _ik(model: RobotModel, T: np.ndarray, q6_singular, tol: float, tol_singular: float) -> IKResult:
    N = len(T)
    Tb = invert_transform(model.T_world_base) @ T @ invert_transform(model.T_last_tool)
    th, d, a, al = model.theta, model.d, model.a, model.alpha
    n_, o_, a_, p = Tb[:, :3, 0], Tb[:, :3, 1], Tb[:, :3, 2], Tb[:, :3, 3]
    sh, wr, el = (BRANCH_SIGNS[:, j] for j in range(3))          # (8,) each

    # 1. shoulder [1.10–1.11]
    w = p - d[5] * a_                                            # wrist centre o_5
    rho2 = w[:, 0] ** 2 + w[:, 1] ** 2
    r1sq = rho2 - d[1] ** 2
    r1sq = np.where((r1sq < 0) & (r1sq > -REACH_SLACK * max(d[1] ** 2, 1e-300)), 0.0, r1sq)
    r1 = np.sqrt(r1sq)                                           # NaN when out of reach
    t1 = np.arctan2(w[:, 1], w[:, 0])[:, None] - np.arctan2(d[1], sh[None] * r1[:, None])
    s1, c1 = np.sin(t1), np.cos(t1)                              # (N, 8)
    z2 = np.stack([-s1, c1, np.zeros_like(s1)], axis=-1)         # (N, 8, 3)

    # 2–3. wrist
    zn = np.einsum("nkj,nj->nk", z2, n_)
    zo = np.einsum("nkj,nj->nk", z2, o_)
    za = np.einsum("nkj,nj->nk", z2, a_)
    s5abs = np.hypot(zn, zo)
    t5 = np.arctan2(wr * s5abs, za)
    # q_6 is free only where sin θ5 vanishes to round-off; between that and ``tol_singular`` the
    # pose is flagged singular but still determines t_6 (choosing q6_singular there would miss it
    # by ~|sin θ5|·Δq_6, beyond the FK check; the closed form, polished below, does not)
    free6 = s5abs < WRIST_ZERO
    t6_ref = np.broadcast_to(np.asarray(q6_singular, float), (N,))[:, None] + th[5]
    t6 = np.where(free6, t6_ref, np.arctan2(wr * zo, -wr * zn))

    # 4. planar 3R chain of joints 2–4
    T01 = dh_transform("modified_dh", a[0], al[0], d[0], t1)                  # [1.1], batched
    T46 = dh_transform("modified_dh", a[4], al[4], d[4], t5) @ dh_transform("modified_dh", a[5], al[5], d[5], t6)
    M = dh_transform("modified_dh", 0.0, -al[1], 0.0, 0.0) @ invert_transform(T01) @ Tb[:, None] @ invert_transform(T46)
    x, y = M[..., 0, 3], M[..., 1, 3]
    c3 = (x ** 2 + y ** 2 - a[2] ** 2 - a[3] ** 2) / (2.0 * a[2] * a[3])
    c3 = np.where(np.abs(c3) - 1.0 < REACH_SLACK, np.clip(c3, -1.0, 1.0), np.nan)
    t3 = el * np.arccos(c3)
    s3 = np.sin(t3)
    t2 = np.arctan2(y, x) - np.arctan2(-a[3] * s3, a[2] + a[3] * c3)
    t4 = np.arctan2(M[..., 1, 0], M[..., 0, 0]) - t2 + t3

    t = np.stack([t1, t2, t3, t4, t5, t6], axis=-1)              # (N, 8, 6)
    q = _into_limits(t - th, model)
    finite = np.isfinite(q).all(axis=-1)
    q = np.where(finite[..., None], q, np.nan)
    pos_err = np.full((N, N_BRANCHES), np.inf)
    rot_err = np.full((N, N_BRANCHES), np.inf)
    if finite.any():
        target = np.broadcast_to(T[:, None], q.shape[:2] + (4, 4))[finite]
        qf = q[finite]
        pe, re = pose_errors(fk(model, qf), target)
        miss = (pe > tol) | (re > tol)            # rounding near a singularity: polish those
        if miss.any():
            qf[miss] = _polish(model, qf[miss], target[miss])
            pe[miss], re[miss] = pose_errors(fk(model, qf[miss]), target[miss])
        q[finite] = qf
        pos_err[finite], rot_err[finite] = pe, re
    within = model.within_limits(q.reshape(-1, 6)).reshape(N, N_BRANCHES)
    valid = finite & within & (pos_err <= tol) & (rot_err <= tol)
    return IKResult(q=q, valid=valid, pos_err=pos_err, rot_err=rot_err, sin5=s5abs,
                    sin3=np.abs(s3), r1=r1, tol_singular=tol_singular)


def _polish(model: RobotModel, q: np.ndarray, target: np.ndarray, iters: int = 3,
            damping: float = 1e-6) -> np.ndarray:
    """Newton steps on the pose error, ``Δq = Jᵀ(JJᵀ + λ²I)⁻¹ e``, batched over candidates.

    The closed form is exact in exact arithmetic, but near the wrist singularity (sin θ5 → 0)
    its rounding errors are amplified by 1/sin θ5 and an otherwise valid branch misses the
    1e-9 FK check; two damped Newton steps from it recover the pose to round-off. A step is
    kept only where it reduces the error.
    """
    from cobot_calib.kinematics.jacobian import frame_jacobian

    def err(qq):                                 # [4.3, 4.4] of the target against FK
        return np.concatenate(pose_error(target, fk(model, qq)), axis=1)

    e = err(q)
    for _ in range(iters):
        J = frame_jacobian(model, q)
        A = J @ np.swapaxes(J, 1, 2) + damping ** 2 * np.eye(6)
        dq = np.einsum("nji,nj->ni", J, np.linalg.solve(A, e[..., None])[..., 0])
        q_new = q + dq
        e_new = err(q_new)
        better = np.linalg.norm(e_new, axis=1) < np.linalg.norm(e, axis=1)
        q = np.where(better[:, None], q_new, q)
        e = np.where(better[:, None], e_new, e)
    return q


# --------------------------------------------------------------------------- continuity
def equivalent_near(q: np.ndarray, reference: np.ndarray, q_min: np.ndarray,
                    q_max: np.ndarray) -> np.ndarray:
    """The representative of ``q`` (mod 2π per joint) inside ``[q_min, q_max]`` nearest to
    ``reference`` (broadcast); NaN where none lies inside. With ±175° limits there is at most
    one; wider limits (±360°, common on cobots) offer two and the nearer one is kept."""
    q, reference = np.asarray(q, float), np.asarray(reference, float)
    k0 = np.round((reference - q) / TWO_PI)
    best, best_d = np.full(np.broadcast_shapes(q.shape, reference.shape), np.nan), np.inf
    for dk in (-1.0, 0.0, 1.0):
        cand = q + (k0 + dk) * TWO_PI
        dist = np.where((cand >= q_min) & (cand <= q_max), np.abs(cand - reference), np.inf)
        take = dist < best_d
        best = np.where(take, cand, best)
        best_d = np.where(take, dist, best_d)
    return best


def nearest_solution(solutions: np.ndarray, valid: np.ndarray, reference: np.ndarray,
                     model: RobotModel, weights=None) -> tuple[int, np.ndarray, float]:
    """The valid solution (``(8, 6)`` with mask ``(8,)``) nearest to ``reference`` in the
    weighted joint distance ``√Σ w_j (q_j − r_j)²`` after angle wrapping within the limits
    (METHOD.md §8: pick the solution nearest the previous configuration). Returns
    ``(branch, q, distance)``; branch −1 (q NaN) when nothing is valid."""
    w = np.ones(model.n_joints) if weights is None else np.asarray(weights, float)
    cand = equivalent_near(solutions, reference[None], model.q_min, model.q_max)
    dist = np.sqrt(np.einsum("kj,j->k", (cand - reference) ** 2, w))
    dist = np.where(valid & np.isfinite(dist), dist, np.inf)
    k = int(np.argmin(dist))
    if not np.isfinite(dist[k]):
        return -1, np.full(model.n_joints, np.nan), np.inf
    return k, cand[k], float(dist[k])


def follow_path(result: IKResult, q_start: np.ndarray, model: RobotModel,
                weights=None) -> tuple[np.ndarray, np.ndarray, int]:
    """Continuous joint path through the poses of ``result``: at each pose the valid solution
    nearest the previous configuration (the first one nearest ``q_start``). Returns
    ``(q (N, 6), branch (N,), first_failure)``; ``first_failure`` is the index of the first
    pose without any valid solution, −1 when every pose is solved."""
    N = len(result.q)
    out = np.full((N, model.n_joints), np.nan)
    branch = np.full(N, -1)
    prev = np.asarray(q_start, float)
    for i in range(N):
        k, qi, _ = nearest_solution(result.q[i], result.valid[i], prev, model, weights)
        if k < 0:
            return out, branch, i
        out[i], branch[i], prev = qi, k, qi
    return out, branch, -1


def singularity_measures(model: RobotModel, q) -> dict[str, np.ndarray]:
    """Distances to the three singularities at configurations ``q`` ``(N, 6)``:
    ``sin5`` = |sin θ5| (wrist), ``sin3`` = |sin θ3| (elbow stretch), ``r1`` (m) = R_1
    (shoulder; wrist centre on the cylinder of radius d_2 about axis 1)."""
    q = np.atleast_2d(np.asarray(q, float))
    T = fk(model, q)
    Tb = invert_transform(model.T_world_base) @ T @ invert_transform(model.T_last_tool)
    w = Tb[:, :3, 3] - model.d[5] * Tb[:, :3, 2]
    r1 = np.sqrt(np.maximum(w[:, 0] ** 2 + w[:, 1] ** 2 - model.d[1] ** 2, 0.0))
    t = q + model.theta
    return {"sin5": np.abs(np.sin(t[:, 4])), "sin3": np.abs(np.sin(t[:, 2])), "r1": r1}
