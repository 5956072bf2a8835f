"""Experiment design (METHOD.md §5, issue 16 item 7): which N configurations to measure so that
the identification [4.5] learns the most, and an executable joint trajectory through them.

- **Criterion (D-optimal).** The Fisher information of the identification is ``M = JᵀJ`` of the
  weighted, column-scaled identification Jacobian [4.5] restricted to the parameters the
  identification estimates (those :func:`~cobot_calib.identify.least_squares.prepare` keeps) and
  the nuisance unknowns (socket centres, always estimated). A configuration ``i`` contributes
  the block ``A_iᵀA_i`` (``A_i``: its ``r`` rows, 3 per measured point). The design maximises
  ``log det M``: the volume of the confidence ellipsoid of the estimate shrinks as
  ``det M^{-1/2}``. Scaling the columns (to unit norm over the candidates, so metres and
  radians compare) adds a constant to ``log det``, so it changes the numbers reported, never
  the design. With a fixed number of configurations per socket, the full determinant equals the
  D_s criterion of the robot parameters alone times a constant (``det M = det S · det BᵀB``,
  S the Schur complement after the socket columns B; ``BᵀB = n_s I`` per socket).
- **Algorithm.** Greedy forward selection (each step adds the candidate with the largest gain
  ``log det(I + A_j M⁻¹ A_jᵀ)``, from a small ridge), then modified Fedorov exchange passes
  (each selected configuration in turn is removed and the best candidate put in its place,
  when that raises ``log det``) until a pass changes nothing. ``M⁻¹``, ``W = A M⁻¹`` and the
  gains ``G_j = A_j M⁻¹ A_jᵀ`` of every candidate are kept up to date by rank-r
  Sherman–Morrison–Woodbury updates, vectorised over the candidates, and recomputed from
  scratch at the start of every pass.
- **Coverage** (the rule of ``pipeline check``: a joint should visit a share of its range):
  :func:`enforce_coverage` exchanges configurations, at the least loss of ``log det``, until
  every joint reaches the threshold or no candidate can raise it.
- **Order.** :func:`path_order`: nearest neighbour then 2-opt on the move time
  ``max_j |Δq_j| / v_max,j`` (joint space).
- **Trajectory.** :func:`trajectory`: stops at each configuration, septic point-to-point moves
  (zero velocity, acceleration and jerk at the ends) at a fraction of the maximum joint
  velocities. At a socket, every sample of a move is projected (minimum-norm Gauss–Newton)
  onto the self-motion manifold ``{q : p(q) = P}`` of [3.18], so the ball stays in the socket
  along the whole path; moves that cannot stay on it (projection fails or leaves the limits)
  are reported.

Pure numpy: the app ``cobot_calib.apps.design`` reads the config and writes the files.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cobot_calib.identify.least_squares import Measurements, prepare
from cobot_calib.identify.validation import joint_coverage
from cobot_calib.kinematics import frames, point_jacobian, tool_points
from cobot_calib.kinematics.model import RobotModel

SEPTIC_PEAK = 35.0 / 16.0      # peak of d/dτ of the septic smoothstep 35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷
MANIFOLD_TOL = 1e-9            # m: a projected sample farther than this from the socket failed
REFRESH = 64                   # greedy steps between exact recomputations of M⁻¹
JUMP = 4.0                     # a projected path step this many times the line's is a jump


# ----------------------------------------------------------------------------- information
@dataclass(frozen=True)
class Information:
    """Per-candidate rows of the scaled identification Jacobian: ``blocks`` ``(Nc, r, p)``,
    ``fixed`` ``(p, p)`` information that does not depend on the choice (known distances),
    ``names`` the ``p`` columns (kept parameters, then nuisance), ``scale`` ``(p,)`` the column
    norms divided out."""

    blocks: np.ndarray
    fixed: np.ndarray
    names: list[str]
    scale: np.ndarray


def information(model: RobotModel, meas: Measurements, *, fix=(), identify_base: bool = False,
                point_sigma: float = 1e-4) -> Information:
    """The D-optimal design's rows for the candidate configurations ``meas.q``: the identification
    problem of :func:`~cobot_calib.identify.least_squares.prepare` (same parameters kept, same
    socket nuisance, same weights), its Jacobian [4.5] at the start model, restricted to the
    kept and nuisance columns and scaled to unit column norm over the candidates.

    ``meas``: closed chain (``socket``) or mocap (``points``: any finite values, e.g. the
    model's own predictions; only the Jacobian is used)."""
    prob, full0, ident = prepare(model, meas, fix=fix, identify_base=identify_base, point_sigma=point_sigma)
    _, J = prob.evaluate(full0)
    Nc = len(meas.q)
    keep = [prob.names.index(nm) for nm in ident.kept] + list(range(prob.P, J.shape[1]))
    names = list(ident.kept) + [f"socket{s}_{ax}" for s in range(prob.S) for ax in "xyz"]
    J = J[:, keep]
    n_rows = (J.shape[0] - len(meas.distances)) if meas.kind == "closed_chain" else J.shape[0]
    if n_rows % Nc:
        raise ValueError("the design needs every candidate to measure every point (no NaN)")
    data, extra = J[:n_rows], J[n_rows:]
    scale = np.linalg.norm(data, axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    blocks = (data / scale).reshape(Nc, n_rows // Nc, len(keep))
    e = extra / scale
    return Information(blocks, e.T @ e, names, scale)


def log_det(info: Information, index) -> float:
    """``log det`` of the scaled Fisher matrix of the configurations ``index`` (−inf when singular)."""
    A = info.blocks[np.asarray(index, int)]
    M = np.einsum("nrp,nrq->pq", A, A) + info.fixed
    sign, val = np.linalg.slogdet(M)
    return float(val) if sign > 0 else -np.inf


# ----------------------------------------------------------------------------- D-optimal
@dataclass(frozen=True)
class Design:
    """A D-optimal selection: ``index`` (sorted candidate indices), ``log_det`` of its scaled
    Fisher matrix, the greedy value before the exchanges, and how many exchanges were made."""

    index: np.ndarray
    log_det: float
    log_det_greedy: float
    exchanges: int
    passes: int


class _State:
    """``M⁻¹``, ``W = A M⁻¹`` and the gains ``G_j = A_j M⁻¹ A_jᵀ`` of every candidate, kept up
    to date under rank-r additions and removals (Woodbury)."""

    def __init__(self, A: np.ndarray, fixed: np.ndarray, chosen: np.ndarray, ridge: float):
        self.A, self.fixed, self.ridge = A, fixed, ridge
        self.refresh(chosen)

    def refresh(self, chosen: np.ndarray) -> None:
        A = self.A
        M = np.einsum("nrp,nrq->pq", A[chosen], A[chosen]) + self.fixed + self.ridge * np.eye(A.shape[2])
        self.Minv = np.linalg.inv(M)
        self.W = A @ self.Minv                                  # (Nc, r, p)
        self.G = np.einsum("nrp,nsp->nrs", self.W, A)          # (Nc, r, r)

    def update(self, j: int, sign: float) -> None:
        """Add (``sign`` +1) or remove (−1) candidate ``j``: ``M ← M + sign·A_jᵀA_j``."""
        r = self.A.shape[1]
        S = np.eye(r) + sign * self.G[j]                       # I ± A_j M⁻¹ A_jᵀ
        Sinv = np.linalg.inv(S)
        U = self.W[j]                                          # A_j M⁻¹   (r, p)
        X = np.einsum("nrp,sp->nrs", self.W, self.A[j])         # A M⁻¹ A_jᵀ (Nc, r, r)
        XS = X @ Sinv
        self.Minv -= sign * U.T @ Sinv @ U
        self.W -= sign * XS @ U
        self.G -= sign * XS @ np.swapaxes(X, 1, 2)

    def gains(self, sign: float = 1.0) -> np.ndarray:
        """``log det(I ± G_j)`` for every candidate (−inf where not positive)."""
        r = self.A.shape[1]
        s, v = np.linalg.slogdet(np.eye(r) + sign * self.G)
        return np.where(s > 0, v, -np.inf)


def d_optimal(info: Information, n: int, *, start=None, max_passes: int = 10, tol: float = 1e-9,
              ridge: float | None = None) -> Design:
    """Choose ``n`` of the candidates maximising ``log det`` of the scaled Fisher matrix
    (greedy forward selection from ``start`` (indices, optional) or from nothing, then modified
    Fedorov exchange passes until no exchange raises ``log det`` by more than ``tol``)."""
    A = info.blocks
    Nc, r, p = A.shape
    if not 0 < n <= Nc:
        raise ValueError(f"cannot choose {n} of {Nc} candidates")
    if ridge is None:   # small against the information n configurations bring (unit-norm columns)
        ridge = 1e-6 * n / Nc
    chosen = np.zeros(Nc, bool)
    if start is not None:
        chosen[np.asarray(start, int)] = True
    st = _State(A, info.fixed, chosen, ridge)
    steps = 0
    while chosen.sum() < n:
        g = st.gains()
        g[chosen] = -np.inf
        j = int(np.argmax(g))
        chosen[j] = True
        st.update(j, +1.0)
        steps += 1
        if steps % REFRESH == 0:
            st.refresh(chosen)
    greedy = log_det(info, np.flatnonzero(chosen))
    exchanges, passes = 0, 0
    for passes in range(1, max_passes + 1):
        st.refresh(chosen)
        changed = 0
        for i in np.flatnonzero(chosen):
            loss = st.gains(-1.0)[i]                          # log det(I − G_i): removing i
            if not np.isfinite(loss):
                continue
            st.update(i, -1.0)
            chosen[i] = False
            g = st.gains()
            g[chosen] = -np.inf
            j = int(np.argmax(g))
            if j != i and g[j] > g[i] + tol:
                changed += 1
            else:
                j = i
            chosen[j] = True
            st.update(j, +1.0)
        exchanges += changed
        if not changed:
            break
    idx = np.flatnonzero(chosen)
    return Design(idx, log_det(info, idx), greedy, exchanges, passes)


def enforce_coverage(info: Information, index, q: np.ndarray, q_min, q_max, threshold: float,
                     bins: int = 20, max_swaps: int | None = None) -> tuple[np.ndarray, list[str]]:
    """Exchange selected configurations for candidates in unvisited bins (of
    :func:`~cobot_calib.identify.validation.joint_coverage`) until every joint covers
    ``threshold`` of its range: each swap brings in, for the least-covered joint, the
    candidate of an unvisited bin with the largest information gain and removes the selected
    configuration whose removal costs the least ``log det`` without emptying a bin of any
    joint. Returns the new (sorted) indices and a note per joint that could not reach it."""
    q = np.asarray(q, float)
    q_min, q_max = np.asarray(q_min, float), np.asarray(q_max, float)
    span = np.where(q_max > q_min, q_max - q_min, 1.0)
    b = np.clip(((q - q_min) / span * bins).astype(int), 0, bins - 1)      # (Nc, n) bin per joint
    chosen = np.zeros(len(q), bool)
    chosen[np.asarray(index, int)] = True
    st = _State(info.blocks, info.fixed, chosen, 1e-6 * chosen.sum() / len(q))
    notes: list[str] = []
    n_j = q.shape[1]
    stuck = np.zeros(n_j, bool)
    for _ in range(max_swaps if max_swaps is not None else len(q)):
        counts = np.stack([np.bincount(b[chosen, j], minlength=bins) for j in range(n_j)])  # (n, bins)
        cover = (counts > 0).mean(axis=1)
        low = np.flatnonzero((cover < threshold - 1e-12) & ~stuck)
        if not low.size:
            break
        j = int(low[np.argmin(cover[low])])
        new = ~chosen & (counts[j, b[:, j]] == 0)                # candidates in an empty bin of joint j
        if not new.any():
            stuck[j] = True
            notes.append(f"joint {j + 1}: the candidates cover only "
                         f"{np.unique(b[:, j]).size / bins:.2f} of its range")
            continue
        g = st.gains()
        g[~new] = -np.inf
        k = int(np.argmax(g))
        # removable: every bin it occupies keeps another configuration (on every joint)
        removable = chosen & (counts[np.arange(n_j), b].min(axis=1) > 1)
        if not removable.any():
            stuck[j] = True
            notes.append(f"joint {j + 1}: no configuration can be exchanged without emptying a bin")
            continue
        chosen[k] = True
        st.update(k, +1.0)
        loss = st.gains(-1.0)
        loss[~removable] = -np.inf
        i = int(np.argmax(loss))
        chosen[i] = False
        st.update(i, -1.0)
    return np.flatnonzero(chosen), notes


# ----------------------------------------------------------------------------- candidates
def project_to_point(model: RobotModel, q: np.ndarray, target, point: int = 0,
                     iterations: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-norm Gauss–Newton ``q ← q + J⁺ (P − p(q))`` of tool point ``point`` onto
    ``target`` (the self-motion manifold of a socket, [3.18]); batched. Returns ``(q, error)``
    with the remaining distance to the target per sample (m)."""
    q = np.array(q, float, copy=True)
    target = np.broadcast_to(np.asarray(target, float), (len(q), 3))
    pts = model.tool_points[point:point + 1]
    for _ in range(iterations):
        e = target - tool_points(model, q, pts).reshape(len(q), 3)
        J = point_jacobian(model, q, point)                                  # (N, 3, n)
        JJt = J @ np.swapaxes(J, 1, 2)
        q += np.einsum("nji,nj->ni", J, np.linalg.solve(JJt + 1e-12 * np.eye(3), e[..., None])[..., 0])
    err = np.linalg.norm(target - tool_points(model, q, pts).reshape(len(q), 3), axis=1)
    return q, err


def socket_candidates(model: RobotModel, centre, n: int, rng: np.random.Generator, *, point: int = 0,
                      margin: float = 0.0, max_rounds: int = 50) -> np.ndarray:
    """``n`` configurations with tool point ``point`` at the socket ``centre``: uniform random
    starts within the limits (shrunk by ``margin``, rad) projected onto the socket's
    self-motion manifold, kept when converged and within the limits."""
    out, have = [], 0
    for _ in range(max_rounds):
        q, err = project_to_point(model, model.random_configurations(4 * n, rng=rng, margin=margin), centre, point)
        ok = (err < MANIFOLD_TOL) & model.within_limits(q)
        out.append(q[ok])
        have += int(ok.sum())
        if have >= n:
            return np.vstack(out)[:n]
    raise ValueError(f"socket {np.round(centre, 4).tolist()}: only {have} of {n} configurations reachable "
                     "within the joint limits")


def in_volume(model: RobotModel, q: np.ndarray, box_min, box_max, floor_z: float | None = None) -> np.ndarray:
    """Boolean ``(N,)``: every tool point inside the box ``[box_min, box_max]`` (model base
    frame, m) and, with ``floor_z``, every joint frame origin after the first above it."""
    fr = frames(model, q)
    o = np.einsum("ij,knj->kni", model.T_world_base[:3, :3].T, fr.o - model.T_world_base[:3, 3])   # base frame
    pts = tool_points(model, q).reshape(len(q), -1, 3)
    pts = np.einsum("ij,nkj->nki", model.T_world_base[:3, :3].T, pts - model.T_world_base[:3, 3])
    ok = np.all((pts >= np.asarray(box_min)) & (pts <= np.asarray(box_max)), axis=(1, 2))
    if floor_z is not None:
        ok &= np.all(o[2:, :, 2] > floor_z, axis=0) & np.all(pts[..., 2] > floor_z, axis=1)
    return ok


def volume_candidates(model: RobotModel, n: int, rng: np.random.Generator, box_min, box_max, *,
                      floor_z: float | None = 0.0, margin: float = 0.0, max_rounds: int = 200) -> np.ndarray:
    """``n`` uniform random configurations within the limits (shrunk by ``margin``) whose tool
    points lie in the camera volume and whose links stay above ``floor_z`` (rejection)."""
    out, have = [], 0
    for _ in range(max_rounds):
        q = model.random_configurations(4 * n, rng=rng, margin=margin)
        q = q[in_volume(model, q, box_min, box_max, floor_z)]
        out.append(q)
        have += len(q)
        if have >= n:
            return np.vstack(out)[:n]
    raise ValueError(f"only {have} of {n} random configurations put the tool in the camera volume")


# ----------------------------------------------------------------------------- order
def move_times(q: np.ndarray, v_max) -> np.ndarray:
    """``(N, N)`` move-time metric ``max_j |q_a,j − q_b,j| / v_max,j`` (s at full speed)."""
    return np.max(np.abs(q[:, None] - q[None]) / np.asarray(v_max, float), axis=-1)


def blocked_moves(model: RobotModel, start, q: np.ndarray, box_min, box_max, floor_z: float | None = None,
                  samples: int = 8) -> np.ndarray:
    """``(N+1, N+1)`` boolean: the straight joint-space move between nodes ``[start, *q]`` takes
    the tool out of the camera volume or a link below the floor at one of ``samples`` interior
    points (:func:`in_volume`; a coarse check, the trajectory is checked densely)."""
    pts = np.vstack([np.asarray(start, float)[None], np.asarray(q, float)])
    M = len(pts)
    a, b = np.triu_indices(M, 1)
    s = (np.arange(1, samples + 1) / (samples + 1))[None, :, None]
    line = pts[a][:, None] + (pts[b] - pts[a])[:, None] * s                    # (pairs, samples, n)
    ok = in_volume(model, line.reshape(-1, pts.shape[1]), box_min, box_max, floor_z).reshape(len(a), samples).all(axis=1)
    out = np.zeros((M, M), bool)
    out[a, b] = out[b, a] = ~ok
    return out


def path_order(start, q: np.ndarray, v_max, max_passes: int = 100, blocked: np.ndarray | None = None,
               penalty: float = 1e3) -> np.ndarray:
    """Visiting order of ``q`` from ``start`` (an open path): nearest neighbour, then 2-opt
    (segment reversals) until no reversal shortens the total move time [``move_times``].
    ``blocked`` ``(N+1, N+1)`` (nodes ``[start, *q]``, :func:`blocked_moves`): moves that
    cost ``penalty`` seconds more, so the order avoids them where it can. Vectorised over the
    second edge of each candidate reversal."""
    q = np.asarray(q, float)
    N = len(q)
    pts = np.vstack([np.asarray(start, float)[None], q])
    D = np.zeros((N + 2, N + 2))                    # node 0 = start, 1..N = q, N+1 = free end
    D[: N + 1, : N + 1] = move_times(pts, v_max) + (penalty * blocked if blocked is not None else 0.0)
    left = np.ones(N + 1, bool)
    left[0] = False
    tour, cur = [0], 0
    for _ in range(N):
        c = np.where(left, D[cur, : N + 1], np.inf)
        cur = int(np.argmin(c))
        left[cur] = False
        tour.append(cur)
    tour.append(N + 1)
    tour = np.array(tour)
    for _ in range(max_passes):
        improved = False
        for i in range(0, N):                        # edge (t[i], t[i+1]) with (t[j], t[j+1]), j > i
            a, b = tour[i], tour[i + 1]
            c, d = tour[i + 2:-1], tour[i + 3:]
            if not len(c):
                break
            delta = D[a, c] + D[b, d] - D[a, b] - D[c, d]
            k = int(np.argmin(delta))
            if delta[k] < -1e-12:
                j = i + 2 + k
                tour[i + 1: j + 1] = tour[i + 1: j + 1][::-1]
                improved = True
        if not improved:
            break
    return tour[1:-1] - 1


# ----------------------------------------------------------------------------- trajectory
@dataclass(frozen=True)
class Trajectory:
    """A joint trajectory through stops: samples ``t`` ``(K,)``, ``q`` ``(K, n)``; ``stops``
    ``(N, 2)`` the start and end time of the stop at each configuration; ``stop_index`` the
    sample in the middle of each stop; ``move_ok`` ``(N,)`` whether the move into each stop
    stayed on the socket's manifold (always true without a socket)."""

    t: np.ndarray
    q: np.ndarray
    stops: np.ndarray
    stop_index: np.ndarray
    move_ok: np.ndarray
    on_manifold: np.ndarray | None = None     # (K,) samples on the socket's manifold (None: no socket)

    def free_moves(self) -> np.ndarray:
        """``(m, 2)`` start and end times of the moves that leave the socket's manifold (the
        ball must be taken out of the socket and put back): empty without a socket."""
        if self.on_manifold is None:
            return np.zeros((0, 2))
        off = ~self.on_manifold
        edges = np.diff(np.r_[0, off.astype(int), 0])
        a, b = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
        return np.column_stack([self.t[a], self.t[b]])


def smoothstep7(tau):
    t = np.clip(tau, 0.0, 1.0)
    return t ** 4 * (35 + t * (-84 + t * (70 - 20 * t)))


def _path(model, qa, qb, s, socket, point, free=None):
    """Joint positions at path parameters ``s`` (per sample) of the moves ``qa → qb`` (per
    sample): the straight line, projected onto the socket's manifold when there is one
    (except the samples flagged ``free``); and the distance of each sample from the socket
    (0 without one or where free)."""
    q = qa + (qb - qa) * s[:, None]
    err = np.zeros(len(q))
    if socket is None:
        return q, err
    on = np.ones(len(q), bool) if free is None else ~free
    q[on], err[on] = project_to_point(model, q[on], socket, point)
    return q, err


def _fine(model, qa, qb, socket, point, fine):
    """Every move sampled at ``fine + 1`` path parameters: ``(M, fine+1, n)`` and whether it
    is usable — on the manifold everywhere, within the limits, and continuous (no fine step
    longer than ``JUMP`` × the straight line's)."""
    M, n = qa.shape
    s = np.linspace(0.0, 1.0, fine + 1)
    qs, err = _path(model, np.repeat(qa, fine + 1, 0), np.repeat(qb, fine + 1, 0), np.tile(s, M), socket, point)
    ok = (err.reshape(M, fine + 1) <= MANIFOLD_TOL).all(axis=1) & model.within_limits(qs).reshape(M, fine + 1).all(axis=1)
    qs = qs.reshape(M, fine + 1, n)
    step = np.abs(np.diff(qs, axis=1)).max(axis=(1, 2))
    line = np.abs(qb - qa).max(axis=1) / fine
    return qs, ok & (step <= JUMP * np.maximum(line, 1e-6))


def manifold_moves(model: RobotModel, qa: np.ndarray, qb: np.ndarray, socket, point: int = 0,
                   fine: int = 64, depth: int = 5):
    """Split the moves ``qa[k] → qb[k]`` (both ends on the socket's manifold) until each
    straight line, projected sample by sample onto the manifold, is a continuous path within
    the limits: a move that is not is replaced by two through its projected midpoint (down to
    ``depth`` halvings). Returns ``(starts, ends, move, ok)``: the sub-moves in order, the
    index of the original move each belongs to, and whether it is usable."""
    starts, ends, owner = qa.copy(), qb.copy(), np.arange(len(qa))
    for level in range(depth + 1):
        _, ok = _fine(model, starts, ends, socket, point, fine)
        if ok.all() or level == depth:
            return starts, ends, owner, ok
        bad = np.flatnonzero(~ok)
        mid, err = project_to_point(model, 0.5 * (starts[bad] + ends[bad]), socket, point)
        split = (err <= MANIFOLD_TOL) & model.within_limits(mid)
        rows_s, rows_e, rows_o = [], [], []
        mids = dict(zip(bad[split].tolist(), mid[split]))
        for k in range(len(starts)):        # (moves, not samples: a few hundred)
            if k in mids:
                rows_s += [starts[k], mids[k]]
                rows_e += [mids[k], ends[k]]
                rows_o += [owner[k], owner[k]]
            else:
                rows_s.append(starts[k])
                rows_e.append(ends[k])
                rows_o.append(owner[k])
        if not split.any():
            return starts, ends, owner, ok
        starts, ends, owner = np.array(rows_s), np.array(rows_e), np.array(rows_o)
    return starts, ends, owner, ok    # pragma: no cover (the loop returns)


def trajectory(model: RobotModel, start, q: np.ndarray, *, speed_fraction: float = 0.2, stop_s: float = 1.0,
               rate: float = 100.0, socket=None, point: int = 0, v_max=None, min_move_s: float = 0.5,
               fine: int = 64) -> Trajectory:
    """Executable trajectory from ``start`` through the configurations ``q`` (in that order),
    holding ``stop_s`` at each: septic point-to-point moves whose peak joint speed is at most
    ``speed_fraction · v_max`` (the robot's maximum velocities; 2 rad/s when unknown). With a
    ``socket`` (``start`` and ``q`` on its manifold), every sample of a move is projected onto
    the manifold so the ball stays at the socket (moves split by :func:`manifold_moves` where
    needed; the robot passes the split points without a stop); a move's duration accounts
    for the projected path's speed (measured on ``fine`` points, with a 10 % margin)."""
    q = np.atleast_2d(np.asarray(q, float))
    n = model.n_joints
    v = np.asarray(v_max if v_max is not None else (model.v_max if model.v_max is not None else np.full(n, 2.0)), float)
    qa = np.vstack([np.asarray(start, float)[None], q[:-1]])
    N = len(q)
    if socket is None:
        qa, qb, owner, ok = qa, q, np.arange(N), np.ones(N, bool)
        dqds = np.abs(qb - qa)
    else:
        qa, qb, owner, ok = manifold_moves(model, qa, q, socket, point, fine)
        qs, _ = _fine(model, qa, qb, socket, point, fine)
        dqds = np.where(ok[:, None], np.abs(np.diff(qs, axis=1)).max(axis=1) * fine * 1.1, np.abs(qb - qa))
    last = np.r_[owner[1:] != owner[:-1], True]                 # the sub-move that ends at a stop
    T = np.maximum(min_move_s, np.max(SEPTIC_PEAK * dqds / (speed_fraction * v), axis=1))
    T = np.ceil(T * rate) / rate
    hold = np.where(last, np.ceil(stop_s * rate) / rate, 0.0)
    seg_start = np.concatenate([[0.0], np.cumsum(T + hold)[:-1]])
    total = seg_start[-1] + T[-1] + hold[-1]
    t = np.arange(int(round(total * rate)) + 1) / rate
    k = np.clip(np.searchsorted(seg_start, t + 1e-9, side="right") - 1, 0, len(T) - 1)
    tau = (t - seg_start[k]) / T[k]
    moving = tau < 1.0
    out = qb[k].copy()
    km = k[moving]
    qm, e = _path(model, qa[km], qb[km], smoothstep7(tau[moving]), socket, point, free=~ok[km])
    out[moving] = qm
    bad = ~ok
    np.logical_or.at(bad, km, e > MANIFOLD_TOL)
    np.logical_or.at(bad, k, ~model.within_limits(out))
    move_ok = np.ones(N, bool)
    np.logical_and.at(move_ok, owner, ~bad)
    end = seg_start[last] + T[last]
    stops = np.column_stack([end, end + hold[last]])
    stop_index = np.minimum(np.searchsorted(t, stops.mean(axis=1) - 1e-9), len(t) - 1)
    on = np.ones(len(t), bool)
    on[moving] = ok[km]
    return Trajectory(t, out, stops, stop_index, move_ok, on if socket is not None else None)


# ----------------------------------------------------------------------------- checks
def trajectory_checks(model: RobotModel, traj: Trajectory, v_max=None, socket=None, point: int = 0,
                      box=None, floor_z: float | None = None, tol_limits: float = 0.0) -> dict:
    """What the robot controller and the measurement need of a trajectory: worst limit
    violation (rad / m), peak |q̇| / v_max (finite differences), the ball's largest distance
    from the socket (m), samples outside the camera volume / below the floor."""
    n = model.n_joints
    v = np.asarray(v_max if v_max is not None else (model.v_max if model.v_max is not None else np.full(n, 2.0)), float)
    qd = np.abs(np.diff(traj.q, axis=0)) / np.diff(traj.t)[:, None]
    over = np.maximum(model.q_min - traj.q, traj.q - model.q_max).max()
    out = {"samples": len(traj.t), "duration_s": float(traj.t[-1]),
           "limit_violation": float(max(over, 0.0)),
           "within_limits": bool(over <= tol_limits),
           "peak_speed_fraction": float((qd / v).max()) if len(qd) else 0.0,
           "moves_off_manifold": int((~traj.move_ok).sum())}
    out["within_velocity"] = out["peak_speed_fraction"] <= 1.0
    if socket is not None:
        pts = model.tool_points[point:point + 1]
        d = np.linalg.norm(tool_points(model, traj.q, pts).reshape(-1, 3) - np.asarray(socket), axis=1)
        on = traj.on_manifold if traj.on_manifold is not None else np.ones(len(d), bool)
        out["ball_distance_max_m"] = float(d[on].max()) if on.any() else float("nan")
        out["ball_distance_at_stops_max_m"] = float(d[traj.stop_index].max())
        out["free_moves"] = traj.free_moves().tolist()
    if box is not None:
        ok = in_volume(model, traj.q, box[0], box[1], floor_z)
        out["samples_outside_volume"] = int((~ok).sum())
    return out


def coverage(q: np.ndarray, model: RobotModel) -> np.ndarray:
    """Fraction of each joint's range visited (20 bins, as ``pipeline check``)."""
    return joint_coverage(q, model.q_min, model.q_max)[0]
