"""General inverse kinematics on any serial chain: damped least squares / Levenberg–Marquardt,
batched over targets (METHOD.md §8 for the AUBO-i5 closed form that seeds it).

A target is the world position ``p*`` of one tool point (``tool_points[point]``, last-frame
coordinates) and, optionally, the world orientation ``R*`` of the tool frame
(``T_last_tool``). The error is the pose error of [4.3, 4.4] taken from the model to the
target, ``e = (p* − p(q), log(R* R(q)ᵀ))``, and the step solves the linearised task
``J Δq = e`` with the geometric Jacobian (rows v; ω, world frame; a revolute column is
``(u × (p − c); u)``, a prismatic one ``(u; 0)``):

    Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e  +  (I − J⁺J) k (q_ref − q)

- **Levenberg–Marquardt damping** ``λ`` per target: halved after a step that lowered the
  error, quadrupled (and the step undone) after one that did not; near the solution the step
  is Gauss–Newton, so convergence is quadratic.
- **Redundancy** (7-DoF on a 6-D task, any chain on a position-only task): the second term
  moves in the null space of the task towards the reference configuration (the seed): at the
  fixed point ``(I − J⁺J)(q_ref − q) = 0``, the first-order condition of the solution nearest
  to the seed. ``J⁺`` is damped with a small constant; the pull starts once the task error is
  below ``PULL`` (it may then grow the error a little, which the next Newton step removes), its
  gain ``k`` adapts like ``λ``, and it stops after half the iterations so the task always
  finishes. Without a seed there is no pull (any solution will do).
- **Joint limits**: every iterate is clamped into ``[q_min, q_max]``; a joint at a limit whose
  descent direction ``Jᵀe`` points outwards drops out of the step, and so (second pass) does
  one the step would still push outwards (projected / active-set steps): the other joints
  finish the task. Revolute joints with a range of 2π or more wrap.
- **Batching**: all targets × all starting points iterate together as arrays; a converged
  target leaves the active set, and so does a start that crawls (squared error down by less
  than ``STALL_RATIO`` in ``STALL_WINDOW`` iterations, far from the target). No Python loop
  over targets.
- **Starts**: the given seeds; for an AUBO-i5-like chain with orientation targets also the 8
  closed-form branches [1.10–1.11] of the chain projected onto the nominal AUBO structure
  (so a calibrated model is never refused; a target just outside the projected structure's
  reach is nudged onto it for the seeds only); otherwise the middle of the joint ranges.
  Targets still unsolved get ``restarts`` random starts each, all in one batch, for up to
  :data:`RESTART_ROUNDS` rounds (deterministic); the kept solution is the acceptable one nearest
  to the seed.
- **Joint map** (e.g. compliance ``q_eff = q + c·τ(q)``): FK and Jacobian are evaluated at
  ``joint_map(q)``, limits apply to the commanded ``q``; the step uses ``J(q_eff) ·
  ∂q_eff/∂q`` when ``joint_map_jacobian`` is given, else ``J(q_eff)`` (a contraction for a
  small compliance: the residual is always the exact one).
"""
from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from scipy.spatial.transform import Rotation

from cobot_calib.kinematics.fk import as_joint_array, frames
from cobot_calib.kinematics.model import RobotModel

TWO_PI = 2.0 * np.pi
ROT_LENGTH = 0.2          # m per rad: weight of the orientation rows against the position rows
LAMBDA0 = 1e-3            # m: initial damping
LAMBDA_MIN = 1e-6         # m: keeps J Jᵀ + λ²I invertible when joints drop out (a 1e-12 relative step change)
LAMBDA_MAX = 1e3          # beyond: stalled (a local minimum or an unreachable target)
NULL_DAMPING = 1e-6       # m: damping of J⁺ in the null-space projector
MAX_STEP = 0.5            # rad (or m): largest joint change per iteration
FINE = 1e-3               # iterate until the residual is FINE × the acceptance tolerance
PULL = 1e-4               # m (weighted): the null-space pull acts once the task error is below
STALL_WINDOW = 15         # iterations: a start whose squared error fell by less than …
STALL_RATIO = 0.7         # … this factor over the window, still above PULL, is abandoned

JointMap = Callable[[np.ndarray], np.ndarray]


class IKResult(NamedTuple):
    """Per target: ``q`` ``(N, n)`` (the commanded joints), ``pos_residual`` (m) and
    ``rot_residual`` (rad, NaN for position-only targets) ``(N,)``, ``solved`` ``(N,)`` —
    both residuals within tolerance and ``q`` within the limits — ``iterations`` ``(N,)`` of
    the start that was kept and ``start`` ``(N,)``: which start it was (0 … given seed /
    closed-form branches / middle of the ranges, then the restarts)."""

    q: np.ndarray
    pos_residual: np.ndarray
    rot_residual: np.ndarray
    solved: np.ndarray
    iterations: np.ndarray
    start: np.ndarray


# --------------------------------------------------------------------------- targets
def targets_to_world(model: RobotModel, position, rotation=None, frame: str = "world"):
    """Targets given in the model's base frame (DH frame 0, ``frame="base"``) or its world
    frame → world frame: ``(N, 3)`` and ``(N, 3, 3)`` or ``None``."""
    p = np.atleast_2d(np.asarray(position, dtype=float))
    R = None if rotation is None else np.asarray(rotation, dtype=float).reshape(-1, 3, 3)
    if frame == "world":
        return p, R
    if frame != "base":
        raise ValueError(f"frame must be 'world' or 'base', got {frame!r}")
    T = model.T_world_base
    return p @ T[:3, :3].T + T[:3, 3], None if R is None else T[:3, :3] @ R


def tool_pose(model: RobotModel, q, point: int = 0, joint_map: JointMap | None = None):
    """World position of tool point ``point`` and world rotation of the tool frame at ``q``
    (after ``joint_map``): ``(N, 3)``, ``(N, 3, 3)``."""
    q = as_joint_array(model, q)
    fr = frames(model, q if joint_map is None else joint_map(q))
    p, R, *_ = _pose_from_frames(model, fr, point)
    return p, R


def pose_residuals(model: RobotModel, q, position, rotation=None, point: int = 0,
                   joint_map: JointMap | None = None):
    """``(pos_residual (N,), rot_residual (N,))`` of configurations against world targets
    [4.3, 4.4] (``rot_residual`` NaN without ``rotation``)."""
    p, R = tool_pose(model, q, point, joint_map)
    dp = np.linalg.norm(np.asarray(position, float) - p, axis=-1)
    if rotation is None:
        return dp, np.full(len(dp), np.nan)
    return dp, np.linalg.norm(_log_rotation(np.asarray(rotation, float) @ np.swapaxes(R, 1, 2)), axis=-1)


def _log_rotation(R: np.ndarray) -> np.ndarray:
    """Rotation vectors ``log(R)`` of ``(M, 3, 3)`` rotation matrices: ``θ / sin θ · vee(R −
    Rᵀ) / 2`` with ``θ = atan2(‖vee‖, (tr R − 1) / 2)`` — exact and accurate for small angles;
    rows beyond 3 rad (where 1 / sin θ loses digits) go to scipy."""
    s = 0.5 * np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    sn = np.linalg.norm(s, axis=1)
    c = 0.5 * (R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2] - 1.0)
    th = np.arctan2(sn, c)
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.where(sn > 1e-300, th / sn, 1.0)
    out = f[:, None] * s
    big = th > 3.0
    if big.any():
        out[big] = Rotation.from_matrix(R[big]).as_rotvec()
    return out


def _pose_from_frames(model: RobotModel, fr, point: int):
    """Tool point, tool rotation, and the joint screws (unit axis, point) at each sample."""
    t = model.tool_points[point]
    xn, yn, zn, on = fr.x[-1], fr.y[-1], fr.z[-1], fr.o[-1]                  # (N, 3)
    p = on + t[0] * xn + t[1] * yn + t[2] * zn
    R_last = np.stack([xn, yn, zn], axis=-1)                                  # (N, 3, 3)
    R = R_last @ model.T_last_tool[:3, :3]
    if model.convention == "standard_dh":
        u, c = fr.z[:-1], fr.o[:-1]
    else:
        u, c = fr.z[1:], fr.o[1:]
    return p, R, u, c                                                         # u, c: (n, N, 3)


def _evaluate(model, q, p_t, R_t, point, joint_map, joint_map_jacobian, want_jacobian=True):
    """Weighted error ``(M, m)`` and, with ``want_jacobian``, the weighted Jacobian ``(M, m, n)``."""
    fr = frames(model, q if joint_map is None else joint_map(q))
    p, R, u, c = _pose_from_frames(model, fr, point)
    e_p = p_t - p
    if R_t is None:
        e = e_p
    else:
        e = np.concatenate([e_p, ROT_LENGTH * _log_rotation(R_t @ np.swapaxes(R, 1, 2))], axis=1)
    if not want_jacobian:
        return e, None
    prism = model.prismatic
    lin = np.cross(u, p[None] - c)                                            # (n, M, 3)
    lin[prism] = u[prism]
    if R_t is None:
        J = np.moveaxis(lin, 0, -1)                                           # (M, 3, n)
    else:
        ang = ROT_LENGTH * u
        ang[prism] = 0.0
        J = np.moveaxis(np.concatenate([lin, ang], axis=-1), 0, -1)           # (M, 6, n)
    if joint_map_jacobian is not None:
        J = J @ joint_map_jacobian(q)
    return e, J


def _residuals(e: np.ndarray, has_rot: bool):
    pos = np.linalg.norm(e[:, :3], axis=1)
    rot = np.linalg.norm(e[:, 3:], axis=1) / ROT_LENGTH if has_rot else np.zeros(len(e))
    return pos, rot


# --------------------------------------------------------------------------- the iteration
def _step(J, e, lam, delta, blocked, redundant):
    """``Δq = J̃ᵀ(J̃J̃ᵀ + λ²I)⁻¹ e + (I − J̃⁺J̃) δ`` with the blocked joints' columns (and pull)
    removed from ``J̃`` (batched)."""
    Jm = np.where(blocked[:, None, :], 0.0, J)
    JJt = Jm @ np.swapaxes(Jm, 1, 2)
    eye = np.eye(J.shape[1])
    y = np.linalg.solve(JJt + (lam ** 2)[:, None, None] * eye, e[..., None])[..., 0]
    dq = np.einsum("amn,am->an", Jm, y)
    if redundant:
        delta = np.where(blocked, 0.0, delta)
        Jd = np.einsum("amn,an->am", Jm, delta)
        z = np.linalg.solve(JJt + NULL_DAMPING ** 2 * eye, Jd[..., None])[..., 0]
        dq = dq + delta - np.einsum("amn,am->an", Jm, z)
    return dq


def _into_range(model: RobotModel, q: np.ndarray) -> np.ndarray:
    lo, hi = model.q_min, model.q_max
    wrap = (~model.prismatic) & (hi - lo >= TWO_PI - 1e-12)
    if wrap.any():
        w = lo[wrap] + np.mod(q[:, wrap] - lo[wrap], TWO_PI)
        q = q.copy()
        q[:, wrap] = w
    return np.clip(q, lo, hi)


def refine(model: RobotModel, q0, position, rotation=None, q_ref=None, *, point: int = 0,
           tol_pos: float = 1e-6, tol_rot: float = 1e-5, max_iter: int = 100,
           joint_map: JointMap | None = None, joint_map_jacobian=None):
    """Damped least-squares iterations from ``q0`` ``(M, n)`` on world targets ``position``
    ``(M, 3)`` / ``rotation`` ``(M, 3, 3)`` or ``None``, all at once (see the module
    docstring). ``q_ref`` ``(M, n)``: the configuration the null-space motion pulls towards
    (``None``: no pull). Returns ``(q, pos_residual, rot_residual, iterations)``."""
    q = _into_range(model, as_joint_array(model, q0).copy())
    M, n = q.shape
    p_t = np.asarray(position, dtype=float).reshape(M, 3)
    R_t = None if rotation is None else np.asarray(rotation, dtype=float).reshape(M, 3, 3)
    has_rot = R_t is not None
    # the null-space pull runs whenever there is a reference (its projector is ~0 for a
    # full-rank non-redundant task, but planar chains, singular poses and short chains have a
    # null space with fewer than m joints too); without one, any solution will do
    redundant = q_ref is not None
    q_ref = q if q_ref is None else as_joint_array(model, q_ref)
    lo, hi = model.q_min, model.q_max
    lam = np.full(M, LAMBDA0)
    gain = np.ones(M)
    iters = np.zeros(M, dtype=int)
    e, J = _evaluate(model, q, p_t, R_t, point, joint_map, joint_map_jacobian)
    cost = np.einsum("ij,ij->i", e, e)
    fine_p, fine_r = FINE * tol_pos, FINE * tol_rot
    active = np.arange(M)
    last_step = np.full(M, np.inf)
    done = np.zeros(M, dtype=bool)
    checkpoint = cost.copy()
    for k in range(max_iter):
        pos, rot = _residuals(e[active], has_rot)
        task = (pos <= fine_p) & (rot <= fine_r)
        # converged: the task to FINE × tolerance and (redundant chains) the null-space motion
        # settled; stalled: damping beyond LAMBDA_MAX
        settled = (last_step[active] < 1e-9) & (gain[active] >= 0.99)   # an unthrottled pull, no motion
        done[active] |= task & ((not redundant) | settled | (k >= max_iter // 2))
        active = active[~done[active] & (lam[active] < LAMBDA_MAX)]
        if active.size == 0:
            break
        qa, ea, Ja, la = q[active], e[active], J[active], lam[active]
        at_lo, at_hi = qa <= lo + 1e-12, qa >= hi - 1e-12
        # the null-space pull only inside the region where the task is nearly met
        pulling = redundant & (cost[active] <= PULL ** 2) & (k < max_iter // 2)
        delta = np.where(pulling[:, None], gain[active, None] * (q_ref[active] - qa), 0.0)
        # projected steps: a joint at a limit whose descent direction points outwards drops
        # out; a second pass drops those the whole step would still push outwards
        g = np.einsum("amn,am->an", Ja, ea)
        blocked = (at_lo & (g < 0)) | (at_hi & (g > 0))
        dq = _step(Ja, ea, la, delta, blocked, redundant)
        more = (at_lo & (dq < 0)) | (at_hi & (dq > 0))
        if more.any():
            rows = np.flatnonzero(more.any(axis=1))
            blocked[rows] |= more[rows]
            dq[rows] = _step(Ja[rows], ea[rows], la[rows], delta[rows], blocked[rows], redundant)
        big = np.abs(dq).max(axis=1)
        dq *= np.minimum(1.0, MAX_STEP / np.maximum(big, 1e-300))[:, None]
        q_new = _into_range(model, qa + dq)
        e_new, J_new = _evaluate(model, q_new, p_t[active], None if R_t is None else R_t[active],
                                 point, joint_map, joint_map_jacobian)
        c_new = np.einsum("ij,ij->i", e_new, e_new)
        # accept a lower error; near convergence also a null-space step that keeps it small
        # (at most 4× the error before, or 0.1 PULL: the next Newton step removes it)
        ok = (c_new < cost[active]) | (c_new <= (0.1 * fine_p) ** 2) \
            | (pulling & (c_new <= np.minimum(PULL ** 2, np.maximum(4.0 * cost[active], (0.1 * PULL) ** 2))))
        acc = active[ok]
        q[acc], e[acc], J[acc], cost[acc] = q_new[ok], e_new[ok], J_new[ok], c_new[ok]
        last_step[acc] = np.abs(q_new[ok] - qa[ok]).max(axis=1)
        lam[acc] = np.maximum(lam[acc] * 0.5, LAMBDA_MIN)
        gain[acc] = np.minimum(gain[acc] * 2.0, 1.0)
        rej = active[~ok]
        lam[rej] *= 4.0
        gain[rej] *= 0.25
        pos_a, rot_a = _residuals(ea[~ok], has_rot)
        done[rej] |= (pos_a <= fine_p) & (rot_a <= fine_r)     # at round-off: nothing to gain
        iters[active] += 1
        if STALL_WINDOW and (k + 1) % STALL_WINDOW == 0:
            # no real progress over the window while far from the target: a start that crawls
            # along a singular valley or into a limit; give up on it (restarts try others)
            crawl = (cost[active] > STALL_RATIO * checkpoint[active]) & (cost[active] > PULL ** 2)
            done[active[crawl]] = True
            checkpoint[active] = cost[active]
    pos, rot = _residuals(e, has_rot)
    return q, pos, rot if has_rot else np.full(M, np.nan), iters


# --------------------------------------------------------------------------- starts
def aubo_like(model: RobotModel, tol: float = 0.2) -> RobotModel | None:
    """The model projected onto the AUBO-i5 structure (α = nominal, ``a_0, a_1, a_4, a_5,
    d_3, d_4`` = 0; everything else, base and tool included, kept) when it is within ``tol``
    (rad / m) of it, else ``None``. Its closed-form IK seeds the refinement on the model."""
    from cobot_calib.kinematics.dh import convert
    from cobot_calib.kinematics.ik_aubo import AUBO_ALPHA, check_structure

    if model.n_joints != 6 or any(t != "revolute" for t in model.joint_types):
        return None
    m = convert(model, "modified_dh")
    dalpha = np.abs(np.angle(np.exp(1j * (m.alpha - AUBO_ALPHA))))
    zero_a, zero_d = m.a[[0, 1, 4, 5]], m.d[[2, 3]]
    if dalpha.max() > tol or np.abs(zero_a).max() > tol or np.abs(zero_d).max() > tol:
        return None
    a, d = m.a.copy(), m.d.copy()
    a[[0, 1, 4, 5]] = 0.0
    d[[2, 3]] = 0.0
    out = m.replace(alpha=AUBO_ALPHA.copy(), a=a, d=d)
    try:
        check_structure(out)
    except ValueError:
        return None
    return out


def aubo_branches(model: RobotModel, position, rotation, point: int = 0) -> np.ndarray | None:
    """``(N, 8, 6)`` closed-form branches [1.10–1.11] of the targets on :func:`aubo_like`
    (NaN where a branch does not exist), or ``None`` when the model is not AUBO-like."""
    from cobot_calib.kinematics.ik_aubo import ik as aubo_ik

    approx = aubo_like(model)
    if approx is None:
        return None
    R_t = np.asarray(rotation, float).reshape(-1, 3, 3)
    p_t = np.asarray(position, float).reshape(-1, 3)
    lt = approx.T_last_tool
    R_last = R_t @ lt[:3, :3].T
    o_last = p_t - np.einsum("nij,j->ni", R_last, approx.tool_points[point])
    # a calibrated robot reaches a little inside the shoulder cylinder (wrist centre nearer
    # than d_2 to axis 1) where the projected structure has no solution: for the seeds only,
    # move such a wrist centre radially onto the cylinder
    Tb = approx.T_world_base
    w = (o_last - approx.d[5] * R_last[:, :, 2] - Tb[:3, 3]) @ Tb[:3, :3]   # o_5 in the base frame
    rho = np.hypot(w[:, 0], w[:, 1])
    r_min = abs(approx.d[1]) * (1.0 + 1e-6)
    inside = rho < r_min
    if inside.any():
        ux = np.where(rho[inside] > 1e-12, w[inside, 0] / np.maximum(rho[inside], 1e-300), 1.0)
        uy = np.where(rho[inside] > 1e-12, w[inside, 1] / np.maximum(rho[inside], 1e-300), 0.0)
        shift = np.zeros((int(inside.sum()), 3))
        shift[:, 0], shift[:, 1] = (r_min - rho[inside]) * ux, (r_min - rho[inside]) * uy
        o_last = o_last.copy()
        o_last[inside] += shift @ Tb[:3, :3].T
    T_last = np.zeros((len(p_t), 4, 4))
    T_last[:, :3, :3], T_last[:, :3, 3], T_last[:, 3, 3] = R_last, o_last, 1.0
    q = aubo_ik(approx, T_last @ lt, tol=np.inf).q      # seeds only: no FK acceptance here
    # the elbow stretched (or folded) a little beyond the projected structure's reach: retry
    # those targets pulled towards (pushed away from) the base
    for scale in (0.999, 1.001, 0.995, 1.005, 0.98, 1.02):
        none = np.flatnonzero(np.isnan(q).all(axis=(1, 2)))
        if none.size == 0:
            break
        T = T_last[none].copy()
        T[:, :3, 3] = Tb[:3, 3] + scale * (T[:, :3, 3] - Tb[:3, 3])
        q[none] = aubo_ik(approx, T @ lt, tol=np.inf).q
    return q


def _nearest(cands: np.ndarray, ok: np.ndarray, ref: np.ndarray, err: np.ndarray) -> np.ndarray:
    """Index per target ``(N,)`` of the candidate ``(N, S, n)``: the acceptable one nearest to
    ``ref`` ``(N, n)``, else the one with the smallest error."""
    dist = np.linalg.norm(cands - ref[:, None], axis=-1)
    dist = np.where(ok, dist, np.inf)
    best_ok = np.argmin(dist, axis=1)
    best_err = np.argmin(np.where(np.isfinite(err), err, np.inf), axis=1)
    return np.where(ok.any(axis=1), best_ok, best_err)


RESTART_ROUNDS = 8          # rounds of ``restarts`` random starts for the targets still unsolved


def solve_ik(model: RobotModel, position, rotation=None, seed=None, *, point: int = 0,
             frame: str = "world", tol_pos: float = 1e-6, tol_rot: float = 1e-5,
             max_iter: int = 100, restarts: int = 8, rng: int | np.random.Generator | None = 0,
             joint_map: JointMap | None = None, joint_map_jacobian=None) -> IKResult:
    """Joint configurations with which ``model`` puts tool point ``point`` at ``position``
    ``(N, 3)`` and, if given, the tool frame at ``rotation`` ``(N, 3, 3)`` — in the model's
    ``world`` or ``base`` frame (``frame``). ``seed`` ``(n,)`` or ``(N, n)``: the starting
    configurations and, for redundant chains, the configurations the solution stays nearest
    to. Without a seed the starts are the AUBO closed-form branches (AUBO-like chains,
    orientation given) or the middle of the joint ranges, and the kept solution is the one
    nearest to that start. See the module docstring for the method. A target counts as
    ``solved`` when both residuals are within ``tol_pos`` (m) / ``tol_rot`` (rad) and ``q`` is
    within the limits; the caller decides what an unsolved target means (never silently)."""
    p_t, R_t = targets_to_world(model, position, rotation, frame)
    N, n = len(p_t), model.n_joints
    if R_t is not None and len(R_t) != N:
        raise ValueError(f"{len(R_t)} rotations for {N} positions")
    if not 0 <= point < model.n_tool_points:
        raise ValueError(f"point {point}: the model has {model.n_tool_points} tool point(s)")
    mid = 0.5 * (model.q_min + model.q_max)
    if seed is not None:
        ref = np.broadcast_to(np.asarray(seed, float), (N, n)).copy()
        starts = [ref]
    else:
        ref = np.broadcast_to(mid, (N, n)).copy()
        starts = []
    if R_t is not None:
        branches = aubo_branches(model, p_t, R_t, point)
        if branches is not None:
            if seed is None:
                ref = np.broadcast_to(np.zeros(n) if np.all(model.q_min < 0) & np.all(model.q_max > 0)
                                      else mid, (N, n)).copy()
            starts += [np.where(np.isfinite(branches[:, k]), branches[:, k], ref) for k in range(8)]
    if not starts:
        starts = [ref]
    S = len(starts)
    kw = dict(point=point, tol_pos=tol_pos, tol_rot=tol_rot, max_iter=max_iter,
              joint_map=joint_map, joint_map_jacobian=joint_map_jacobian)
    Q0 = np.concatenate(starts)                                  # start s of target i: row s*N + i
    tile = lambda a: None if a is None else np.concatenate([a] * S)
    # the null-space pull goes to the seed; without one there is none
    q, pe, re, it = refine(model, Q0, tile(p_t), tile(R_t), tile(ref) if seed is not None else None, **kw)
    shape = (S, N)
    q, pe, re, it = q.reshape(S, N, n).swapaxes(0, 1), pe.reshape(shape).T, re.reshape(shape).T, it.reshape(shape).T
    ok = _ok(model, q.reshape(-1, n), pe.ravel(), re.ravel(), tol_pos, tol_rot).reshape(N, S)
    err = pe / tol_pos + np.nan_to_num(re, nan=0.0) / tol_rot
    k = _nearest(q, ok, ref, err)
    take = lambda a: a[np.arange(N), k]
    q_best, pe_best, re_best, it_best = take(q), take(pe), take(re), take(it)
    solved, start = take(ok), k.copy()
    gen = np.random.default_rng(rng)
    progress = True
    for _ in range(RESTART_ROUNDS if restarts > 0 else 0):
        # all restarts of the still unsolved targets in one batch (R random starts each); a
        # target that none of them solves gets R new ones in the next round, as long as the
        # rounds still solve something (unreachable targets do not take every round)
        todo = np.flatnonzero(~solved)
        if not todo.size or not progress:
            break
        T_ = todo.size
        q0 = model.random_configurations(restarts * T_, gen)           # restart r of target j: row r*T_ + j
        rep = lambda a: None if a is None else np.concatenate([a[todo]] * restarts)
        qr, pr, rr, ir = refine(model, q0, rep(p_t), rep(R_t), rep(ref) if seed is not None else None, **kw)
        qr = qr.reshape(restarts, T_, n).swapaxes(0, 1)
        pr, rr, ir = (a.reshape(restarts, T_).T for a in (pr, rr, ir))
        okr = _ok(model, qr.reshape(-1, n), pr.ravel(), rr.ravel(), tol_pos, tol_rot).reshape(T_, restarts)
        kr = _nearest(qr, okr, ref[todo], pr / tol_pos + np.nan_to_num(rr, nan=0.0) / tol_rot)
        j = np.arange(T_)
        q1, p1, r1, i1, ok1 = qr[j, kr], pr[j, kr], rr[j, kr], ir[j, kr], okr[j, kr]
        better = ok1 | (p1 / tol_pos + np.nan_to_num(r1, nan=0.0) / tol_rot
                        < pe_best[todo] / tol_pos + np.nan_to_num(re_best[todo], nan=0.0) / tol_rot)
        idx = todo[better]
        q_best[idx], pe_best[idx], re_best[idx], it_best[idx] = q1[better], p1[better], r1[better], i1[better]
        solved[idx], start[idx] = ok1[better], S + kr[better]
        progress = bool(ok1.any())
    return IKResult(q_best, pe_best, re_best, solved, it_best, start)


def _ok(model, q, pe, re, tol_pos, tol_rot) -> np.ndarray:
    return ((pe <= tol_pos) & (np.isnan(re) | (re <= tol_rot)) & model.within_limits(q, 1e-12)
            & np.isfinite(q).all(axis=1))


# --------------------------------------------------------------------------- joint programs
def correct_program(nominal: RobotModel, calibrated: RobotModel, q_program, *, point: int = 0,
                    orientation: bool = True, tool: str = "calibrated", frame: str = "world",
                    **kwargs) -> IKResult:
    """Corrected joint program: for each configuration of ``q_program`` ``(N, n)`` (taught or
    planned with the nominal model) the configuration whose *calibrated* pose equals the
    *nominal* pose intended — tool point ``point`` and, with ``orientation``, the tool frame.
    ``tool``: whose tool points / tool frame define the intended pose (``calibrated``: the
    identified tool on both sides, so only the robot's geometry is compensated; ``nominal``:
    the nominal model's own tool). ``frame``: the poses are compared in the shared world frame
    or each model's own base frame. Seeded from (and, for redundant chains, staying nearest
    to) the program itself; ``kwargs`` go to :func:`solve_ik` (``joint_map`` for a compliant
    calibrated model, tolerances…)."""
    if tuple(nominal.joint_names) != tuple(calibrated.joint_names):
        raise ValueError(f"the nominal joints {list(nominal.joint_names)} are not the calibrated "
                         f"model's {list(calibrated.joint_names)}")
    q_program = as_joint_array(nominal, q_program)
    if tool == "calibrated":
        nom = nominal.replace(tool_points=calibrated.tool_points, T_last_tool=calibrated.T_last_tool)
    elif tool == "nominal":
        nom = nominal
    else:
        raise ValueError(f"tool must be 'calibrated' or 'nominal', got {tool!r}")
    p, R = tool_pose(nom, q_program, point)
    if frame == "base":
        Tinv = np.linalg.inv(nom.T_world_base)
        p, R = p @ Tinv[:3, :3].T + Tinv[:3, 3], Tinv[:3, :3] @ R
    return solve_ik(calibrated, p, R if orientation else None, q_program, point=point,
                    frame=frame, **kwargs)
