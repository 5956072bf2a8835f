"""Joint motions of the recording sessions (METHOD.md §3), as pure functions.

- C (circles), R (random stops) and G (grid) are **plans**: piecewise joint-space segments
  with C³-smooth time profiles, evaluated exactly at any time (so the mocap and robot-clock
  samples of one session come from the same continuous motion).
- G's grid points are reached by damped-least-squares IK with null-space joint-limit
  avoidance (:func:`ik_position`).
- Sphere sessions integrate the null-space self-motion [3.18]
  ``q̇ = J⁺ K_p (p_B − p) + N q̇_r``, ``N = I − J⁺J``, with a random ``q̇_r`` redrawn every
  ``redraw_s`` (:func:`sphere_self_motion`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from cobot_calib.kinematics import RobotModel, point_jacobian, tool_points
from cobot_calib.simulate.config import Circles, Grid, Random, Sphere
from cobot_calib.simulate.world import smooth_noise

SEPTIC_PEAK = 35.0 / 16.0       # peak of ds/dτ of the septic smoothstep
MOVE = 0
CRUISE = 1


# --------------------------------------------------------------------------- profiles
def smoothstep7(tau: np.ndarray) -> np.ndarray:
    """Septic smoothstep ``35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷`` on [0, 1]: zero velocity, acceleration
    and jerk at both ends (C³)."""
    t = np.clip(tau, 0.0, 1.0)
    return t ** 4 * (35 + t * (-84 + t * (70 - 20 * t)))


def _smoothstep7_integral(tau: np.ndarray) -> np.ndarray:
    """∫₀^τ smoothstep7 = 7τ⁵ − 14τ⁶ + 10τ⁷ − 2.5τ⁸ (equals 1/2 at τ = 1)."""
    return tau ** 5 * (7 + tau * (-14 + tau * (10 - 2.5 * tau)))


def cruise_profile(t: np.ndarray, T: np.ndarray, ramp: np.ndarray) -> np.ndarray:
    """Normalised position (0 → 1) of a constant-speed move of duration ``T`` whose speed
    ramps up and down smoothly over ``ramp`` seconds (velocity = smoothstep7, C³)."""
    t = np.clip(t, 0.0, T)
    v = 1.0 / (T - ramp)
    up = v * ramp * _smoothstep7_integral(np.clip(t / ramp, 0, 1))
    mid = v * (t - 0.5 * ramp)
    down = 1.0 - v * ramp * _smoothstep7_integral(np.clip((T - t) / ramp, 0, 1))
    return np.where(t < ramp, up, np.where(t > T - ramp, down, mid))


# --------------------------------------------------------------------------- plans
@dataclass(frozen=True)
class Plan:
    """Piecewise joint trajectory: segment ``s`` runs from ``q_from[s]`` to ``q_to[s]`` during
    ``[t_start[s], t_start[s] + duration[s]]`` with profile ``kind[s]`` (MOVE = septic
    point-to-point, CRUISE = constant speed with ramps of ``ramp[s]``). ``stops`` lists the
    (start, end) of the static windows."""

    t_start: np.ndarray
    duration: np.ndarray
    q_from: np.ndarray
    q_to: np.ndarray
    kind: np.ndarray
    ramp: np.ndarray
    stops: np.ndarray

    @property
    def end(self) -> float:
        return float(self.t_start[-1] + self.duration[-1])


class PlanBuilder:
    """Accumulates segments; ``build()`` returns the immutable :class:`Plan`."""

    def __init__(self, q0, v_max):
        self.q = np.asarray(q0, float).copy()
        self.v_max = np.asarray(v_max, float)
        self.t = 0.0
        self.rows: list[tuple] = []
        self.stops: list[tuple[float, float]] = []

    def _add(self, q_to, T, kind, ramp=0.0):
        q_to = np.asarray(q_to, float)
        self.rows.append((self.t, T, self.q.copy(), q_to.copy(), kind, ramp))
        self.t += T
        self.q = q_to.copy()

    def hold(self, T: float):
        if T > 0:
            if self.stops and self.stops[-1][1] == self.t:     # extend an adjacent stop
                self.stops[-1] = (self.stops[-1][0], self.t + T)
            else:
                self.stops.append((self.t, self.t + T))
            self._add(self.q, T, MOVE)

    def move(self, q_to, speed_fraction: float, min_duration: float = 0.5):
        """Septic point-to-point move, peak joint speed ≤ ``speed_fraction · v_max``."""
        dq = np.abs(np.asarray(q_to, float) - self.q)
        T = max(min_duration, float(np.max(SEPTIC_PEAK * dq / (speed_fraction * self.v_max))))
        self._add(q_to, T, MOVE)

    def cruise(self, q_to, speed_fraction: float, ramp: float):
        """Constant-speed move at ``speed_fraction · v_max`` of the slowest-bound joint."""
        dq = np.abs(np.asarray(q_to, float) - self.q)
        T = float(np.max(dq / (speed_fraction * self.v_max))) + ramp
        self._add(q_to, max(T, 2 * ramp + 1e-3), CRUISE, ramp)

    def build(self) -> Plan:
        t0, T, qf, qt, kind, ramp = zip(*self.rows)
        return Plan(np.array(t0), np.array(T), np.array(qf), np.array(qt), np.array(kind),
                    np.array(ramp), np.array(self.stops).reshape(-1, 2))


def evaluate(plan: Plan, t) -> np.ndarray:
    """``(N, n)`` joint angles at times ``t`` (held constant before and after the plan)."""
    t = np.asarray(t, float)
    s = np.clip(np.searchsorted(plan.t_start, t, side="right") - 1, 0, len(plan.t_start) - 1)
    T = plan.duration[s]
    local = np.clip(t - plan.t_start[s], 0.0, T)
    frac = smoothstep7(local / T)
    c = plan.kind[s] == CRUISE
    frac[c] = cruise_profile(local[c], T[c], plan.ramp[s][c])
    return plan.q_from[s] + (plan.q_to[s] - plan.q_from[s]) * frac[:, None]


def _v_max(model: RobotModel) -> np.ndarray:
    return model.v_max if model.v_max is not None else np.full(model.n_joints, 2.0)


def circles_plan(model: RobotModel, cfg: Circles, pre_roll: float, post_roll: float) -> Plan:
    """C-trajectory: from ``home``, each listed joint alone sweeps ``range_fraction`` of its
    range at ``speed_fraction`` of its maximum speed, the others holding ``home``."""
    home = np.asarray(cfg.home, float)
    b = PlanBuilder(home, _v_max(model))
    b.hold(pre_roll)
    centre = 0.5 * (model.q_min + model.q_max)
    half = 0.5 * cfg.range_fraction * (model.q_max - model.q_min)
    for j in (k - 1 for k in cfg.joints):
        start, stop = home.copy(), home.copy()
        start[j], stop[j] = centre[j] - half[j], centre[j] + half[j]
        b.move(start, cfg.transfer_speed_fraction)
        b.hold(cfg.pause_s)
        b.cruise(stop, cfg.speed_fraction, cfg.ramp_s)
        b.hold(cfg.pause_s)
        b.move(home, cfg.transfer_speed_fraction)
        b.hold(cfg.pause_s)
    b.hold(post_roll)
    return b.build()


def random_configurations(model: RobotModel, cfg: Random, rng: np.random.Generator) -> np.ndarray:
    """``cfg.count`` random configurations inside the shrunk limits whose tool point stays
    ``min_height`` above the base plane and ``min_radius`` from the joint-1 axis (rejection
    sampling, vectorised)."""
    margin = cfg.margin_fraction * (model.q_max - model.q_min)
    out = []
    while sum(len(o) for o in out) < cfg.count:
        q = model.q_min + margin + (model.q_max - model.q_min - 2 * margin) * rng.random((4 * cfg.count, model.n_joints))
        p = tool_points(model, q)
        ok = (p[:, 2] > cfg.min_height) & (np.hypot(p[:, 0], p[:, 1]) > cfg.min_radius)
        out.append(q[ok])
    return np.concatenate(out)[: cfg.count]


def nearest_neighbour_order(start: np.ndarray, q: np.ndarray, v_max: np.ndarray) -> np.ndarray:
    """Greedy visiting order minimising each move's time (max over joints of |Δq| / v_max)."""
    left = list(range(len(q)))
    order, cur = [], start
    while left:
        cost = np.max(np.abs(q[left] - cur) / v_max, axis=1)
        k = left.pop(int(np.argmin(cost)))
        order.append(k)
        cur = q[k]
    return np.array(order, dtype=int)


def stops_plan(home, configs: np.ndarray, v_max, speed_fraction: float, stop_s: float,
               pre_roll: float, post_roll: float) -> Plan:
    """Visit ``configs`` in order from ``home`` and back, stopping ``stop_s`` at each."""
    b = PlanBuilder(home, v_max)
    b.hold(pre_roll)
    for q in configs:
        b.move(q, speed_fraction)
        b.hold(stop_s)
    b.move(home, speed_fraction)
    b.hold(post_roll)
    return b.build()


def random_plan(model: RobotModel, cfg: Random, home, rng: np.random.Generator,
                pre_roll: float, post_roll: float) -> Plan:
    """R-trajectory: ``cfg.count`` random configurations, nearest-neighbour order, stops."""
    q = random_configurations(model, cfg, rng)
    q = q[nearest_neighbour_order(np.asarray(home, float), q, _v_max(model))]
    return stops_plan(home, q, _v_max(model), cfg.speed_fraction, cfg.stop_s, pre_roll, post_roll)


def grid_points(cfg: Grid) -> np.ndarray:
    """The Cartesian grid (base frame), serpentine order so that neighbours follow."""
    pts = []
    for iz, z in enumerate(cfg.z):
        for ix, x in enumerate(cfg.x if iz % 2 == 0 else cfg.x[::-1]):
            ys = cfg.y if (ix + iz) % 2 == 0 else cfg.y[::-1]
            pts.extend((x, y, z) for y in ys)
    pts = np.array(pts, float)
    return pts[: cfg.limit] if cfg.limit else pts


def grid_plan(model: RobotModel, cfg: Grid, home, pre_roll: float, post_roll: float) -> tuple[Plan, np.ndarray]:
    """G-trajectory: IK (``model``'s tool point, i.e. the controller's nominal model) for every
    grid point, warm-started from ``home``; returns the plan and the grid points."""
    pts = grid_points(cfg)
    q, ok = ik_position(model, pts, np.broadcast_to(np.asarray(home, float), (len(pts), model.n_joints)))
    if not ok.all():
        bad = ", ".join(str(tuple(np.round(p, 3))) for p in pts[~ok])
        raise ValueError(f"grid points not reachable by IK: {bad}")
    return stops_plan(home, q, _v_max(model), cfg.speed_fraction, cfg.stop_s, pre_roll, post_roll), pts


# --------------------------------------------------------------------------- IK / null space
def dls_pinv(J: np.ndarray, damping: float = 0.0) -> np.ndarray:
    """``(N, n, 3)`` damped pseudo-inverse ``Jᵀ (J Jᵀ + λ² I)⁻¹`` of ``(N, 3, n)`` Jacobians."""
    JT = np.swapaxes(J, 1, 2)
    A = J @ JT + damping ** 2 * np.eye(J.shape[1])
    return np.swapaxes(np.linalg.solve(A, J), 1, 2)


def null_project(J: np.ndarray, Jp: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``N v = v − J⁺ (J v)``, the projection onto the null space of the position Jacobian."""
    return v - np.einsum("nij,nj->ni", Jp, np.einsum("nij,nj->ni", J, v))


def centring_gradient(model: RobotModel, q: np.ndarray) -> np.ndarray:
    """``−∂H/∂q`` of ``H = Σ ((q_i − q̄_i) / range_i)²``: pulls joints towards mid-range."""
    rng_ = model.q_max - model.q_min
    return -2.0 * (q - 0.5 * (model.q_min + model.q_max)) / rng_ ** 2


def limit_barrier(model: RobotModel, q: np.ndarray, margin_fraction: float) -> np.ndarray:
    """Repulsion from the joint limits inside a margin (C²): ``(1 − d/m)³`` pushing inwards,
    zero farther than ``m = margin_fraction · range`` from a limit."""
    m = margin_fraction * (model.q_max - model.q_min)
    lo = np.clip(1.0 - (q - model.q_min) / m, 0.0, None) ** 3
    hi = np.clip(1.0 - (model.q_max - q) / m, 0.0, None) ** 3
    return lo - hi


def ik_position(model: RobotModel, targets: np.ndarray, q0: np.ndarray, iterations: int = 150,
                tol: float = 1e-10, damping: float = 1e-2, centring_gain: float = 0.3,
                max_step: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    """Damped-least-squares position IK of tool point 0, batched over targets.

    ``Δq = J⁺_λ e + N (k ∇)`` with the centring gradient in the null space (joint-limit
    avoidance), steps clipped to ``max_step``, limits enforced; a few undamped Newton steps
    polish the result. Returns ``(q, converged)``.
    """
    q = np.array(q0, float, copy=True)
    for it in range(iterations + 5):
        polish = it >= iterations
        e = targets - tool_points(model, q)
        J = point_jacobian(model, q)
        Jp = dls_pinv(J, 0.0 if polish else damping)
        dq = np.einsum("nij,nj->ni", Jp, e)
        if not polish:
            dq += null_project(J, Jp, centring_gain * centring_gradient(model, q))
            dq *= np.minimum(1.0, max_step / np.maximum(np.abs(dq).max(axis=1), 1e-300))[:, None]
        q = np.clip(q + dq, model.q_min, model.q_max)
    err = np.linalg.norm(targets - tool_points(model, q), axis=1)
    return q, err < tol


def project_to_points(model: RobotModel, q: np.ndarray, targets: np.ndarray, iterations: int = 1) -> np.ndarray:
    """Minimum-norm Newton corrections ``q ← q + J⁺ (p_target − p(q))`` (vectorised)."""
    for _ in range(iterations):
        e = targets - tool_points(model, q)
        q = q + np.einsum("nij,nj->ni", dls_pinv(point_jacobian(model, q)), e)
    return q


LIMIT_GUARD = 1e-4      # rad kept from a joint limit by the self-motion


def _self_motion_step(model, q, J, e, v, free, speed, dt, margin_fraction):
    """One step of [3.18] with the joints where ``free == 0`` locked (their columns removed
    from the Jacobian, so the others keep the ball in the socket)."""
    Jw = J * free[:, None, :]
    Jp = dls_pinv(Jw, 1e-6)
    u = null_project(Jw, Jp, v * free)
    u *= (speed / np.maximum(np.abs(u).max(axis=1), 1e-12))[:, None]
    u += null_project(Jw, Jp, 2.0 * max(speed, 1e-3) * limit_barrier(model, q, margin_fraction) * free)
    return dt * u + np.einsum("nij,nj->ni", Jp, e)


def sphere_self_motion(model: RobotModel, sockets: np.ndarray, q0: np.ndarray, cfg: Sphere,
                       rngs: list[np.random.Generator]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Null-space self-motion [3.18] of ``B`` arms in lockstep, each holding tool point 0 in
    its socket (``sockets`` ``(B, 3)``, plus socket play).

    ``q̇ = J⁺ K_p (p_B − p) + N q̇_r`` integrated at ``cfg.integration_rate`` with
    ``K_p = 1/dt`` (the task error left by one step is removed by the next). The random joint
    velocity ``q̇_r ~ N(0, diag(range²))`` is redrawn every ``redraw_s`` and blended from the
    previous one over ``blend_s``; its null-space projection is scaled so that the fastest
    joint moves at ``speed_rad_s`` (faded in and out over the first and last second), plus
    the null-space joint-limit barrier; a joint that
    would cross its limit is locked for the step. ``rngs``: one generator per arm. Returns
    ``(t, q, target)``: times ``(K,)``, joint angles ``(B, K, n)`` and the ball targets
    ``(B, K, 3)`` (socket + play).
    """
    B, n = q0.shape
    dt = 1.0 / cfg.integration_rate
    K = int(np.ceil(cfg.duration_s / dt)) + 1
    t = np.arange(K) * dt
    play = np.stack([smooth_noise(r, K, 3, cfg.integration_rate, cfg.socket_play_time_constant_s)
                     for r in rngs]) * cfg.socket_play_sigma
    target = sockets[:, None, :] + play
    span = model.q_max - model.q_min
    window = np.floor(t / cfg.redraw_s).astype(int)
    fade = smoothstep7(t / 1.0) * smoothstep7((t[-1] - t) / 1.0)
    q = np.array(q0, float, copy=True)
    v_old = v_new = np.zeros((B, n))
    out = np.empty((K, B, n))
    for i in range(K):
        out[i] = q
        if i == 0 or window[i] != window[i - 1]:
            v_old = v_new                 # blend_s <= redraw_s: the last draw was reached
            v_new = np.stack([r.normal(0.0, 1.0, n) for r in rngs]) * span
        blend = smoothstep7((t[i] - window[i] * cfg.redraw_s) / max(cfg.blend_s, 1e-9))
        J = point_jacobian(model, q)
        e = target[:, min(i + 1, K - 1)] - tool_points(model, q)
        v = v_old + (v_new - v_old) * blend
        free = np.ones((B, n))
        for _ in range(n - 3):          # lock joints that would cross a limit, redo the step
            dq = _self_motion_step(model, q, J, e, v, free, cfg.speed_rad_s * fade[i], dt, cfg.limit_margin_fraction)
            nxt = q + dq
            crossing = ((nxt < model.q_min + LIMIT_GUARD) | (nxt > model.q_max - LIMIT_GUARD)) & (free > 0)
            if not crossing.any():
                break
            free[crossing] = 0.0
        q = np.clip(nxt, model.q_min, model.q_max)
    return t, np.swapaxes(out, 0, 1), target


def resample_self_motion(model: RobotModel, t: np.ndarray, q: np.ndarray, target: np.ndarray,
                         t_new: np.ndarray, iterations: int = 1) -> np.ndarray:
    """Interpolate one self-motion ``(K, n)`` to ``t_new`` (cubic spline, clamped to the
    ends) and put the ball back on its target by minimum-norm Newton steps."""
    tc = np.clip(t_new, t[0], t[-1])
    qi = CubicSpline(t, q, axis=0)(tc)
    pi = CubicSpline(t, target, axis=0)(tc)
    return project_to_points(model, qi, pi, iterations)
