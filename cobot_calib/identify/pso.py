"""Particle swarm optimisation — the thesis's identification method, kept as a baseline for
comparison (METHOD.md §5). Same objective and same identifiable parameters as the least-squares
method; bounds around the start (nominal) values; seeded; the swarm is evaluated in one
vectorised call (:func:`cobot_calib.kinematics.fk.tool_points_swarm`).

For closed chains each particle's socket centres are eliminated in closed form (the mean of its
predicted ball positions per socket — the least-squares optimum for that particle), and known
distances enter as the same weighted penalty as in the least-squares method.
"""
from __future__ import annotations

import time

import numpy as np

from cobot_calib.identify.identifiability import RTOL
from cobot_calib.identify.least_squares import Identification, Measurements, check_plausible, prepare
from cobot_calib.kinematics.fk import tool_points_swarm

LENGTH_BOUND = 0.002          # m, ± around the start value
ANGLE_BOUND = np.radians(0.3)  # rad


def _bounds(names: list[str]) -> np.ndarray:
    return np.array([ANGLE_BOUND if nm.startswith(("alpha", "theta", "base_r")) else LENGTH_BOUND
                     for nm in names])


def _cost(start, meas: Measurements, X_full: np.ndarray, ws: float, wd: float) -> tuple[np.ndarray, np.ndarray | None]:
    """Weighted sum of squares for every particle ``(S,)`` (and the sockets, closed chain)."""
    P = tool_points_swarm(start, meas.q, X_full)        # (S, N, k, 3)
    if meas.kind == "mocap":
        d = P - meas.points[None]
        d = np.where(np.isfinite(d), d, 0.0)
        return ws ** 2 * np.einsum("snkc,snkc->s", d, d), None
    p = P[:, :, 0]                                      # (S, N, 3)
    n_sock = int(meas.socket.max()) + 1
    onehot = np.eye(n_sock)[meas.socket]                # (N, n_sock)
    counts = onehot.sum(axis=0)
    centres = np.einsum("snc,nm->smc", p, onehot) / counts[None, :, None]  # (S, n_sock, 3)
    d = p - centres[:, meas.socket]
    cost = ws ** 2 * np.einsum("snc,snc->s", d, d)
    for a, b, D in meas.distances:
        cost = cost + wd ** 2 * (np.linalg.norm(centres[:, a] - centres[:, b], axis=-1) - D) ** 2
    return cost, centres


def identify_pso(start, meas: Measurements, *, fix=(), identify_base: bool = False, n_particles: int = 64,
                 iterations: int = 300, seed: int = 0, inertia: float = 0.7, c_personal: float = 1.5,
                 c_global: float = 1.5, point_sigma: float = 1e-4, distance_sigma: float = 1e-5,
                 rtol: float = RTOL) -> Identification:
    """PSO over the identifiable parameters (from the same analysis as :func:`identify`),
    inside ± bounds around the start values (2 mm, 0.3°). Deterministic for a given ``seed``."""
    t0 = time.perf_counter()
    prob, full0, ident = prepare(start, meas, fix=fix, identify_base=identify_base, rtol=rtol,
                                 point_sigma=point_sigma, distance_sigma=distance_sigma)
    names = start.parameter_names()
    idx = np.array([names.index(nm) for nm in ident.kept], int)
    x0 = start.parameter_vector()
    half = _bounds(ident.kept)
    lo, hi = x0[idx] - half, x0[idx] + half
    rng = np.random.default_rng(seed)
    dim = len(idx)
    pos = lo + (hi - lo) * rng.random((n_particles, dim))
    pos[0] = x0[idx]                                    # the start is one particle
    vel = 0.1 * (hi - lo) * rng.uniform(-1, 1, (n_particles, dim))
    ws, wd = 1 / point_sigma, 1 / distance_sigma

    def evaluate(pts):
        X = np.repeat(x0[None], len(pts), axis=0)
        X[:, idx] = pts
        return _cost(start, meas, X, ws, wd)

    cost, _ = evaluate(pos)
    best_pos, best_cost = pos.copy(), cost.copy()
    g = int(np.argmin(best_cost))
    cost_start = float(cost[0])
    nfev = n_particles
    for _ in range(iterations):
        r1, r2 = rng.random((2, n_particles, dim))
        vel = inertia * vel + c_personal * r1 * (best_pos - pos) + c_global * r2 * (best_pos[g] - pos)
        pos = np.clip(pos + vel, lo, hi)
        cost, _ = evaluate(pos)
        nfev += n_particles
        better = cost < best_cost
        best_pos[better], best_cost[better] = pos[better], cost[better]
        g = int(np.argmin(best_cost))
    X = x0.copy()
    X[idx] = best_pos[g]
    model = start.with_parameter_vector(X)
    _, centres = evaluate(best_pos[g][None])
    full = np.concatenate([X, centres[0].ravel()]) if centres is not None else X
    res = prob.point_residuals(full)
    res0 = prob.point_residuals(np.concatenate([x0, centres[0].ravel()]) if centres is not None else x0)
    at_bound = [nm for nm, v, l, h in zip(ident.kept, best_pos[g], lo, hi) if np.isclose(v, l) or np.isclose(v, h)]
    out = Identification(
        method="pso", model=model, start=start, free=list(ident.kept),
        std={nm: None for nm in names}, correlation=np.full((dim, dim), np.nan), identifiability=ident,
        residuals=res, sockets=None if centres is None else centres[0], socket_names=meas.socket_names,
        rms_start=float(np.sqrt(np.nanmean(res0 ** 2))), rms=float(np.sqrt(np.nanmean(res ** 2))),
        n_samples=len(meas.q), nfev=nfev, seconds=time.perf_counter() - t0, success=True,
        message=f"{iterations} iterations × {n_particles} particles; best cost {best_cost[g]:.4g} "
                f"(start {cost_start:.4g})")
    if at_bound:
        out.warnings.append(f"parameters at the PSO bounds: {', '.join(at_bound)}")
    out.warnings.extend(check_plausible(start, model, ident, out))
    return out
