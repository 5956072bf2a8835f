"""Optimisation identification [4.5] (METHOD.md §5): least squares with the analytic
identification Jacobian, for motion-capture data and for closed chains (spherical joints).

- **mocap**: measured tool points ``P_M,k`` (one or several per sample, NaN = missing) in the
  model's world frame (the robot base when ``T_world_base`` is fixed; the mocap frame when the
  six base parameters are identified too).
- **closed chain**: the tool (ball) point stays at a socket centre ``c_s``; every socket centre is
  a nuisance unknown estimated jointly; known distances between sockets enter as extra residuals
  ``(‖c_a − c_b‖ − D)/σ_D``. Without any distance the scale is unobservable and one length is
  pinned (reported); the base pose is always unobservable (absorbed by the sockets).

The objective is the sum of **squares** (METHOD.md §5 note), optionally a robust loss. Residual
rows are weighted by ``1/σ`` so points and distances mix correctly; parameter standard
deviations come from ``s² (JᵀJ)⁻¹`` at the solution.
"""
from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from cobot_calib.identify import uncertainty as U
from cobot_calib.identify.identifiability import RTOL, Identifiability, analyse
from cobot_calib.identify.sockets import socket_centres
from cobot_calib.kinematics import identification_jacobian, tool_points
from cobot_calib.kinematics.model import RobotModel

LENGTH_PARAMS = ("a", "d")
# a step beyond these from the start is not a calibration but a diverged fit
MAX_LENGTH_STEP = 0.01       # m, DH lengths
MAX_ANGLE_STEP = np.radians(3.0)   # DH angles
MAX_TOOL_STEP = 0.05         # m: a tool point moving further means the tool definition is wrong
# a joint offset θ_i beyond MAX_ANGLE_STEP that the data determine to within 1/OFFSET_SIGNIFICANCE
# of its size is an encoder zero, not a slide: real robots are re-mastered by several degrees
# (FIGAROH documents a ~90 mrad shift of TIAGo's arm_5 zero between 2021 and 2023)
OFFSET_SIGNIFICANCE = 5.0
REFINE_LENGTH_STD = 5e-4    # m: a parameter added by the second pass must be this well determined …
REFINE_ANGLE_STD = np.radians(0.05)   # … rad
MIN_IMPROVEMENT = 2.0        # expected start-model / identified error ratio below which a fit is doubtful
MIN_PIN_LENGTH = 1e-3         # m: a fixed length at least this long pins a closed chain's scale
MIN_REDUNDANCY = 3           # residuals per estimated unknown below which a fit is not trusted


@dataclass(frozen=True)
class Measurements:
    """Data for one identification. Give ``points`` (mocap) or ``socket`` (closed chain)."""

    q: np.ndarray                                   # (N, n) joint angles
    points: np.ndarray | None = None                # (N, k, 3) measured tool points, NaN = missing
    socket: np.ndarray | None = None                # (N,) socket index of each sample
    socket_names: tuple[str, ...] = ()
    distances: tuple[tuple[int, int, float], ...] = ()   # (socket a, socket b, metres)
    rotations: np.ndarray | None = None             # (N, 3, 3) mocap: tool-body rotations, NaN = none (e_R [4.4])

    @property
    def kind(self) -> str:
        return "mocap" if self.points is not None else "closed_chain"

    def subset(self, idx: np.ndarray) -> "Measurements":
        return Measurements(self.q[idx], None if self.points is None else self.points[idx],
                            None if self.socket is None else self.socket[idx],
                            self.socket_names, self.distances,
                            None if self.rotations is None else self.rotations[idx])


@dataclass
class Identification:
    """Result of an identification: the model, the nuisance estimates and every diagnostic."""

    method: str
    model: RobotModel
    start: RobotModel
    free: list[str]
    std: dict[str, float | None]
    correlation: np.ndarray
    identifiability: Identifiability
    residuals: np.ndarray                 # (N, k) point residual norms, m
    sockets: np.ndarray | None = None     # (S, 3)
    socket_names: tuple[str, ...] = ()
    socket_std: np.ndarray | None = None  # (S, 3)
    rms_start: float = float("nan")
    rms: float = float("nan")
    n_samples: int = 0
    nfev: int = 0
    seconds: float = 0.0
    success: bool = True
    message: str = ""
    warnings: list[str] = field(default_factory=list)
    std_inflation: float = 1.0            # variance factor for correlated residuals
    prior: dict[str, float] = field(default_factory=dict)   # prior 1σ around the start (MAP), m | rad
    prior_groups: dict[str, float] = field(default_factory=dict)  # prior="evidence": 1σ per group, m | rad
    workspace_sigma: float = float("nan")       # RMS 1σ of the predicted tool points over the joint range, m
    workspace_correction: float = float("nan")  # RMS change of those predictions from the start model, m
    start_from: str = "given"             # where ``start`` came from: "given", or the data (registration)
    compliance: np.ndarray | None = None      # (n,) joint compliances c_i, rad/N·m (identify(compliance=))
    compliance_std: np.ndarray | None = None  # (n,) their 1σ (NaN: not estimated)
    inertials: object | None = None           # the gravity.Inertials the torques came from

    @property
    def trusted(self) -> bool:
        return self.success and not any(w.startswith("untrusted") for w in self.warnings)

    def free_std(self) -> np.ndarray:
        """``(len(free),)`` the 1σ of every free parameter, in the order of ``free`` and of
        ``correlation`` (a compliance ``c<i>`` from ``compliance_std``; NaN where unknown)."""
        from cobot_calib.kinematics.gravity import compliance_joint

        out = []
        for nm in self.free:
            j = compliance_joint(nm)
            if j is not None:
                v = None if self.compliance_std is None else self.compliance_std[j]
            else:
                v = self.std.get(nm)
            out.append(np.nan if v is None else float(v))
        return np.array(out)


# ----------------------------------------------------------------------------------- helpers
def nominal_socket_centres(model: RobotModel, meas: Measurements) -> np.ndarray:
    """Mean of the model's ball positions per socket — the thesis's fixed socket point and a
    sound initial guess for the jointly estimated centres."""
    p = tool_points(model, meas.q)
    return socket_centres(p if p.ndim == 2 else p[:, 0], meas.socket)


def _is_length(name: str) -> bool:
    """A DH length (a_i, d_i) or a tool-point coordinate: a parameter that scales with the robot."""
    return name.rstrip("0123456789") in LENGTH_PARAMS or name.startswith("tool")


def _scale_pin(model: RobotModel, candidates: list[str]) -> str | None:
    """The largest nominal DH length among the candidates (pinning it fixes the scale)."""
    x = dict(zip(model.parameter_names(), model.parameter_vector()))
    lengths = [nm for nm in candidates if nm.rstrip("0123456789") in LENGTH_PARAMS]
    return max(lengths, key=lambda nm: abs(x[nm])) if lengths else None


class _Problem:
    """Residuals and Jacobian of one identification, over the free subset of
    (model parameters ‖ joint compliances ‖ socket centres).

    ``compliance``: ``(joints, torques)`` — 0-based joint indices and their gravity torques
    ``(N, len(joints))`` at the samples; their compliances ``c<i>`` (named by the 1-based
    joint) join the parameters, and the joints read ``q + c·τ`` (METHOD.md §5,
    :mod:`cobot_calib.kinematics.gravity`)."""

    def __init__(self, start: RobotModel, meas: Measurements, point_sigma: float, distance_sigma: float,
                 compliance: tuple[np.ndarray, np.ndarray] | None = None, rotation_sigma: float | None = None):
        self.start, self.meas = start, meas
        self.Pm = len(start.parameter_names())
        joints, tau = compliance if compliance is not None else (np.zeros(0, int), np.zeros((len(meas.q), 0)))
        self.cj, self.tau = np.asarray(joints, int), np.asarray(tau, float)
        # ∂p/∂q_i is joint i's θ column (revolute) or its d column (prismatic)
        self.c_cols = np.array([4 * j + (2 if start.joint_types[j] == "prismatic" else 3) for j in self.cj], int)
        self.names = start.parameter_names() + [f"c{j + 1}" for j in self.cj]
        self.P = len(self.names)
        self.x_model0 = np.concatenate([start.parameter_vector(), np.zeros(len(self.cj))])
        self.ws, self.wd = 1.0 / point_sigma, 1.0 / distance_sigma
        self.distance_sigma = distance_sigma
        # orientation rows e_R/σ_R [4.4] (cobot_calib.identify.orientation), mocap data only
        self.rotation_sigma = rotation_sigma if meas.rotations is not None else None
        if self.rotation_sigma is not None and (meas.kind != "mocap" or len(self.cj)):
            raise ValueError("orientation residuals need mocap points and no joint compliance")
        if meas.kind == "mocap":
            self.mask = np.isfinite(meas.points).all(axis=-1)           # (N, k)
            self.S = 0
        else:
            if start.n_tool_points != 1:
                raise ValueError("closed chain: the model must have exactly one tool (ball) point")
            self.S = int(meas.socket.max()) + 1
        self.free_model = np.ones(self.P, bool)
        self.prior_w = np.zeros(0)            # weights of the prior rows (none until set_prior)
        self.prior_idx = np.zeros(0, int)
        self._cache = (None, None, None)

    def set_prior(self, prior: dict[str, float], s: float) -> None:
        """Gaussian prior rows ``(x − x_start) · s/σ_prior`` for every parameter named in
        ``prior`` (name → 1σ; MAP, METHOD.md §5 "a prior"); ``s``: the point rows' standard
        deviation (they are ``r/point_sigma``), so that data and prior are weighed by their own
        variances; the known-distance rows become ``(L − D) · max(s, 1)/distance_sigma``."""
        self.prior_idx = np.array([self.names.index(nm) for nm in prior], int)
        self.prior_w = s / np.array(list(prior.values()), float)
        # a known distance is never looser than its stated 1σ: when the points are noisier than
        # point_sigma (s > 1) its rows are scaled like the prior's, so that the estimated noise
        # does not loosen it; cleaner points keep its weight relative to them (as without a prior)
        self.wd = max(s, 1.0) / self.distance_sigma
        self._cache = (None, None, None)

    def set_torques(self, tau: np.ndarray) -> None:
        """New gravity torques ``(N, len(joints))`` of the compliant joints."""
        self.tau = np.asarray(tau, float)
        self._cache = (None, None, None)

    @property
    def n_prior(self) -> int:
        return len(self.prior_idx)

    # full vector: model params (Pm) and compliances (together P), then sockets (3S)
    def split(self, full):
        return full[: self.P], full[self.P:].reshape(self.S, 3)

    def model_q(self, xm):
        """The model and the (deflected) joint positions of the parameter part ``xm``."""
        model = self.start.with_parameter_vector(xm[: self.Pm])
        if not len(self.cj):
            return model, self.meas.q
        q = np.array(self.meas.q, float)
        q[:, self.cj] += self.tau * xm[self.Pm:]
        return model, q

    def evaluate(self, full):
        """Weighted residual vector and full Jacobian (all model params + sockets)."""
        key = full.tobytes()
        if self._cache[0] == key:
            return self._cache[1], self._cache[2]
        xm, c = self.split(full)
        model, q = self.model_q(xm)
        p, J = identification_jacobian(model, q)                 # (N,k,3), (N,k,3,Pm)
        if len(self.cj):                                         # ∂p/∂c_i = ∂p/∂q_i · τ_i
            J = np.concatenate([J, J[..., self.c_cols] * self.tau[:, None, None, :]], axis=-1)
        if self.meas.kind == "mocap":
            r = (p - self.meas.points)[self.mask].reshape(-1) * self.ws
            Jf = J[self.mask].reshape(-1, self.P) * self.ws
            if self.rotation_sigma is not None:
                from cobot_calib.identify.orientation import orientation_residuals
                r_rot, J_rot, _ = orientation_residuals(model, q, self.meas.rotations, self.rotation_sigma)
                r, Jf = np.concatenate([r, r_rot]), np.vstack([Jf, J_rot])
        else:
            s = self.meas.socket
            N = len(s)
            r_pts = (p[:, 0] - c[s]).reshape(-1) * self.ws
            Jm = J[:, 0].reshape(-1, self.P) * self.ws
            Jc = np.zeros((N, 3, 3 * self.S))
            for ax in range(3):
                Jc[np.arange(N), ax, 3 * s + ax] = -self.ws
            rows_r, rows_J = [r_pts], [np.hstack([Jm, Jc.reshape(N * 3, -1)])]
            for a, b, D in self.meas.distances:
                v = c[a] - c[b]
                L = np.linalg.norm(v)
                u = v / L
                row = np.zeros(self.P + 3 * self.S)
                row[self.P + 3 * a: self.P + 3 * a + 3] = u * self.wd
                row[self.P + 3 * b: self.P + 3 * b + 3] = -u * self.wd
                rows_r.append(np.array([(L - D) * self.wd]))
                rows_J.append(row[None])
            r, Jf = np.concatenate(rows_r), np.vstack(rows_J)
        if self.n_prior:
            Jp = np.zeros((self.n_prior, Jf.shape[1]))
            Jp[np.arange(self.n_prior), self.prior_idx] = self.prior_w
            r = np.concatenate([r, (xm - self.x_model0)[self.prior_idx] * self.prior_w])
            Jf = np.vstack([Jf, Jp])
        self._cache = (key, r, Jf)
        return r, Jf

    def point_residual_vectors(self, full) -> np.ndarray:
        """``(N, k, 3)`` unweighted point residual vectors (NaN where missing)."""
        xm, c = self.split(full)
        p = tool_points(*self.model_q(xm)).reshape(len(self.meas.q), -1, 3)
        if self.meas.kind == "mocap":
            return p - self.meas.points
        return p[:, :1] - c[self.meas.socket][:, None]

    def point_residuals(self, full) -> np.ndarray:
        xm, c = self.split(full)
        p = tool_points(*self.model_q(xm))
        p = p.reshape(len(self.meas.q), -1, 3)
        if self.meas.kind == "mocap":
            return np.linalg.norm(p - self.meas.points, axis=-1)
        return np.linalg.norm(p[:, :1] - c[self.meas.socket][:, None], axis=-1)


# ----------------------------------------------------------------------------------- API
def _forced(start: RobotModel, meas: Measurements, fix, identify_base: bool, extra=()) -> dict[str, str]:
    """Parameters fixed before any data analysis, each with its reason (METHOD.md §5);
    ``extra``: further parameter names that may be fixed (the joint compliances)."""
    names = start.parameter_names()
    unknown = [nm for nm in fix if nm not in names and nm not in extra]
    if unknown:
        raise ValueError(f"unknown parameters to fix: {unknown}")
    reasons = fix if isinstance(fix, dict) else {}
    forced: dict[str, str] = {nm: reasons.get(nm) or "fixed by the configuration" for nm in fix}
    base = [nm for nm in names if nm.startswith("base_")]
    if meas.kind == "closed_chain":
        for nm in base:
            forced.setdefault(nm, "base pose is not observable in a closed chain (absorbed by the socket centres)")
        # moving the whole chain rigidly about / along the joint-1 axis (and, in modified DH,
        # the constant row-1 transform) is absorbed by the sockets just like the base pose
        first = ("theta1", "d1") if start.convention == "standard_dh" else ("alpha1", "a1", "theta1", "d1")
        for nm in first:
            forced.setdefault(nm, "moves the whole chain rigidly about/along the joint-1 axis: "
                                  "absorbed by the socket centres in a closed chain")
        x = dict(zip(names, start.parameter_vector()))
        # (the joint-1 gauge lengths pin nothing: the sockets absorb them)
        pinned = [nm for nm in fix if nm not in first and _is_length(nm) and abs(x[nm]) > MIN_PIN_LENGTH]
        if not meas.distances and not pinned:
            # a length fixed by the configuration already pins the scale; a second pin would
            # force a wrong value on a length the data determine
            pin = _scale_pin(start, [nm for nm in names if nm not in forced])
            if pin:
                forced[pin] = ("pins the scale: a closed chain without a known distance has no scale "
                               "(shrinking every length and the sockets together lowers the cost)")
    elif not identify_base:
        for nm in base:
            forced.setdefault(nm, "base frame given by the measurement (frame: base)")
    return forced


def _analyse_at(prob: "_Problem", full: np.ndarray, names, forced, rtol) -> Identifiability:
    names = prob.names                       # (model parameters and compliances)
    _, J = prob.evaluate(full)
    J = J[: len(J) - prob.n_prior]          # the data decide what is identifiable, not the prior
    preferred = [nm for nm in names if nm.startswith(("tool", "base_"))]
    return analyse(J[:, : prob.P], names, nuisance=J[:, prob.P:] if prob.S else None,
                   rtol=rtol, forced_fixed=forced, preferred=preferred)


def prepare(start: RobotModel, meas: Measurements, *, fix=(), identify_base: bool = False,
            rtol: float = RTOL, point_sigma: float = 1e-4, distance_sigma: float = 1e-5,
            socket_init: np.ndarray | None = None, compliance=None, rotation_sigma: float | None = None):
    """The problem, its starting vector (model ‖ compliances ‖ sockets) and the
    identifiability analysis at the start: which parameters are estimated and which are fixed,
    and why (METHOD.md §5). ``compliance``: ``(joints, torques)`` of :class:`_Problem`."""
    prob = _Problem(start, meas, point_sigma, distance_sigma, compliance, rotation_sigma)
    names = prob.names
    S = prob.S
    sockets0 = (socket_init if socket_init is not None else nominal_socket_centres(start, meas)) if S else np.zeros((0, 3))
    full0 = np.concatenate([prob.x_model0, np.asarray(sockets0, float).ravel()])
    forced = _forced(start, meas, fix, identify_base, extra=names[prob.Pm:])
    ident = _analyse_at(prob, full0, names, forced, rtol)
    return prob, full0, ident


def identify(start: RobotModel, meas: Measurements, *, fix=(), identify_base: bool = False,
             loss: str = "linear", f_scale: float | None = None, point_sigma: float = 1e-4,
             distance_sigma: float = 1e-5, max_nfev: int = 200, method: str | None = None,
             rtol: float = RTOL, socket_init: np.ndarray | None = None,
             refine: bool = True, prior: dict[str, float] | str | None = None,
             register: str = "auto", compliance=None, compliance_joints=None,
             rotation_sigma: float = np.radians(0.05)) -> Identification:
    """Least-squares identification of the identifiable parameters [4.5].

    ``start``: the starting (nominal) model, also the values of fixed parameters. ``fix``:
    parameter names held at their start value. ``identify_base``: estimate ``T_world_base``
    (mocap data in a world frame). ``loss``: ``linear`` (Levenberg–Marquardt) or a robust loss
    of :func:`scipy.optimize.least_squares` (``soft_l1``, ``huber``, ``cauchy``; trust region)
    with ``f_scale`` in metres. ``point_sigma`` / ``distance_sigma``: the 1σ of a point and of a
    known distance (they weight the two kinds of residual). ``refine``: re-analyse the
    identifiability at the solution and solve again when more parameters are identifiable there.
    ``prior``: parameter name → 1σ (m | rad) of a Gaussian prior around its start value (the
    manufacturing tolerance; :func:`prior_sigmas`); the fit is then the maximum a posteriori
    estimate, the data weighed by the residual variance of the unregularised fit (correlation-inflated), and the
    reported σ are the posterior ones. The identifiability (what is fixed) is still the data's.
    ``prior="evidence"``: the prior 1σ of the DH lengths, twists and joint offsets, and of the
    joint compliances of a compliant fit (one each), are those that maximise the evidence of the
    training data (:mod:`cobot_calib.identify.evidence`); ``res.prior`` holds the per-parameter
    1σ found, ``res.prior_groups`` the one per group.

    ``register`` (mocap with ``identify_base``, no base or tool parameter fixed): the start's
    world→base transform and tool points are found from the data first
    (:func:`cobot_calib.identify.registration.register_start`: closed-form rigid registration of
    the nominal predictions + tool-point least squares, alternated, several starts, the best
    kept) — ``"auto"`` when that registration fits at least twice better than the given start
    (the frames are then clearly unknown: data in a world frame), ``"always"``, ``"never"``. The
    registered model is then ``res.start`` (the "nominal" the identified model is compared to;
    its DH parameters are the given ones) and ``res.start_from`` says so.

    ``rotation_sigma`` (rad): the 1σ of a measured orientation, when ``meas.rotations`` is given
    (mocap with a tool rigid body): each sample adds ``e_R/σ_R`` [4.4] to the residuals, the
    body's unknown rotation on the flange eliminated (:mod:`cobot_calib.identify.orientation`).

    ``compliance``: :class:`cobot_calib.kinematics.gravity.Inertials` — identify the joint
    compliances ``c_i ≥ 0`` (rad/N·m) of ``q_eff = q + c·τ(q)`` with the geometry (METHOD.md §5
    "Non-geometric errors"); τ, the gravity load torques, are computed with the start model,
    then with the identified geometry and the fit solved again with them, up to
    ``TORQUE_UPDATES`` times (the torques every consumer of the model computes).
    ``compliance_joints``: 0-based joints (default all); a joint whose τ has no effect (a
    vertical first axis) is fixed by the rank analysis. Results: ``res.compliance`` /
    ``res.compliance_std`` (n,), 0 / NaN for joints not estimated; ``fix`` accepts ``c<i>``.

    Standard deviations: ``s² (JᵀJ)⁻¹`` inflated by ``(1 + ρ)/(1 − ρ)`` where ρ is the lag-1
    autocorrelation of the point residuals in sample order — time-correlated errors (socket
    play, slow drift) carry less information than independent ones (``std_inflation``).
    """
    t0 = time.perf_counter()
    names = start.parameter_names()
    if isinstance(prior, str) and prior != "evidence":
        raise ValueError(f"prior: a dict of 1σ per parameter or 'evidence', got {prior!r}")
    if prior and not isinstance(prior, str):
        unknown = sorted(set(prior) - set(names))
        bad = {nm: v for nm, v in prior.items() if not (np.isfinite(v) and v > 0)}
        if unknown or bad:
            raise ValueError(f"prior: unknown parameters {unknown}" if unknown else
                             f"prior: every 1σ must be a positive number, got {bad}")
    if compliance is not None:
        start = start.replace(compliance=None)          # identified afresh
    elif start.compliance is not None and np.any(start.compliance):
        # a compliant start: its compliance is held — FK of the joints it makes effective (FK
        # itself is rigid, so the Jacobians below count the deflection once)
        from dataclasses import replace as _replace

        from cobot_calib.kinematics.gravity import effective_joints
        meas = _replace(meas, q=effective_joints(start, meas.q))
    start, start_from = _registered_start(start, meas, fix, identify_base, register)
    comp = None
    if compliance is not None:
        from cobot_calib.kinematics.gravity import gravity_torques
        joints = np.arange(start.n_joints) if compliance_joints is None else np.asarray(compliance_joints, int)

        def torques(model):
            return gravity_torques(model, meas.q, compliance)[:, joints]
        comp = (joints, torques(start))
    prob, full0, ident = prepare(start, meas, fix=fix, identify_base=identify_base, rtol=rtol,
                                 point_sigma=point_sigma, distance_sigma=distance_sigma,
                                 socket_init=socket_init, compliance=comp, rotation_sigma=rotation_sigma)
    names = prob.names
    S = prob.S
    r0, _ = prob.evaluate(full0)
    n_rows = len(r0)
    meth = method or ("lm" if loss == "linear" else "trf")
    kwargs = {} if loss == "linear" else {"loss": loss, "f_scale": (f_scale or 3 * point_sigma) / point_sigma}

    def solve(kept, x_start):
        free_idx = np.array([names.index(nm) for nm in kept] + list(range(prob.P, prob.P + 3 * S)), int)

        def full_of(x):
            f = x_start.copy()
            f[free_idx] = x
            return f

        m = "trf" if meth == "lm" and n_rows < len(free_idx) else meth
        lower = np.where((free_idx >= prob.Pm) & (free_idx < prob.P), 0.0, -np.inf)   # c_i ≥ 0
        bounded = bool(np.isfinite(lower).any())
        if bounded and m == "lm":
            m = "trf"
        x0 = x_start[free_idx]
        sol = least_squares(lambda x: prob.evaluate(full_of(x))[0], np.maximum(x0, lower) if bounded else x0,
                            jac=lambda x: prob.evaluate(full_of(x))[1][:, free_idx], method=m,
                            bounds=(lower, np.inf) if bounded else (-np.inf, np.inf),
                            x_scale="jac", max_nfev=max_nfev, xtol=1e-12, ftol=1e-12, gtol=1e-12, **kwargs)
        return sol, full_of(sol.x), free_idx

    sol, full, free_idx = solve(ident.kept, full0)
    nfev = int(sol.nfev)
    if refine:
        # the start (nominal) model's special geometry — exactly perpendicular or coincident
        # axes — can hide parameters that the real robot makes identifiable: re-analyse at the
        # solution and, if more parameters are identifiable there, solve again from it
        # — but only when the parameters it adds are well determined (1σ below 0.5 mm / 0.05°
        # with the correlation-inflated covariance): with noisy data such weakly identifiable
        # directions would slide, by tens of mm, to fit the noise
        again = _analyse_at(prob, full, names, _forced(start, meas, fix, identify_base, names[prob.Pm:]), rtol)
        added = [nm for nm in again.kept if nm not in ident.kept]
        if added and set(again.kept) > set(ident.kept):
            sol2, full2, idx2 = solve(again.kept, full)
            nfev += int(sol2.nfev)
            sd2 = _std(prob, full2, idx2, n_rows)
            ok = all(sd2[again.kept.index(nm)] < (REFINE_ANGLE_STD if nm.startswith(("alpha", "theta", "base_r"))
                                                  else REFINE_LENGTH_STD) for nm in added)
            if sol2.status > 0 and sol2.cost <= sol.cost and ok:
                sol, full, free_idx, ident = sol2, full2, idx2, again
    if comp is not None:
        # the torques of the identified geometry (what every consumer of the model computes):
        # more solves with them, so the fit and its predictions agree
        for _ in range(TORQUE_UPDATES):
            tau = torques(prob.model_q(prob.split(full)[0])[0])
            if np.abs(tau - prob.tau).max() <= 1e-9 * max(np.abs(prob.tau).max(), 1.0):
                break
            prob.set_torques(tau)
            sol, full, free_idx = solve(ident.kept, full)
            nfev += int(sol.nfev)
    # the data's noise, from the least-squares solution: residual variance and the inflation for
    # correlated residuals (they carry less information)
    dof = max(n_rows - len(free_idx), 1)
    r, _ = prob.evaluate(full)
    s2 = float(r @ r) / dof
    inflation = _correlation_inflation(prob.point_residual_vectors(full))
    prior_groups: dict[str, float] = {}
    s_data = max(np.sqrt(s2 * inflation), 1e-12)      # the data rows' 1σ, against the prior's
    if prior == "evidence":
        prior, prior_groups, sol, full, free_idx, n = _evidence_map(prob, solve, ident.kept, full, s_data)
        nfev += n
    elif prior:
        # MAP from that solution, the data weighed by the noise above against the prior
        prob.set_prior(prior, s_data)
        sol, full, free_idx = solve(ident.kept, full)
        nfev += int(sol.nfev)
    _, J = prob.evaluate(full)
    Jfree = J[:, free_idx]
    # f s² (JᵀJ)⁻¹: with a prior its rows carry √f s/σ, so this is the posterior covariance
    # (J_dᵀJ_d/(f s²) + 1/σ²)⁻¹ — the inflation weakens the data, never the prior
    try:
        cov = inflation * s2 * np.linalg.inv(Jfree.T @ Jfree)
    except np.linalg.LinAlgError:
        cov = np.full((len(free_idx), len(free_idx)), np.nan)
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    corr = cov / np.outer(sd, sd) if np.all(sd > 0) else np.full_like(cov, np.nan)

    xm, c = prob.split(full)
    model = start.with_parameter_vector(xm[: prob.Pm])
    if compliance is not None:
        from cobot_calib.kinematics.gravity import with_compliance
        c_all = np.zeros(start.n_joints)
        c_all[prob.cj] = np.maximum(xm[prob.Pm:], 0.0)
        model = with_compliance(model, c_all, compliance)
    std: dict[str, float | None] = {nm: None for nm in names[: prob.Pm]}
    comp_value, comp_std = np.zeros(start.n_joints), np.full(start.n_joints, np.nan)
    comp_value[prob.cj] = xm[prob.Pm:]
    for j, nm in enumerate(ident.kept):
        if nm in std:
            std[nm] = float(sd[j])
        else:
            comp_std[int(nm[1:]) - 1] = float(sd[j])
    res = prob.point_residuals(full)
    res0 = prob.point_residuals(full0)
    out = Identification(
        method="least_squares" if loss == "linear" else f"least_squares[{loss}]",
        model=model, start=start, free=list(ident.kept), std=std, correlation=corr[: ident.rank, : ident.rank],
        identifiability=ident, residuals=res, sockets=c.copy() if S else None,
        socket_names=meas.socket_names, socket_std=sd[ident.rank:].reshape(S, 3) if S else None,
        rms_start=float(np.sqrt(np.nanmean(res0 ** 2))), rms=float(np.sqrt(np.nanmean(res ** 2))),
        n_samples=len(meas.q), nfev=nfev, seconds=time.perf_counter() - t0,
        success=bool(sol.status > 0), message=str(sol.message), std_inflation=inflation,
        prior=dict(prior or {}), prior_groups=prior_groups, start_from=start_from,
        compliance=comp_value if compliance is not None else None,
        compliance_std=comp_std if compliance is not None else None, inertials=compliance)
    # rigid motions aside whenever the base is not given (closed chain, or identified with the
    # model): the nominal is then scored after registration, so its rigid part is no error
    _workspace_check(out, cov[: ident.rank, : ident.rank], rigid_free=meas.kind == "closed_chain" or identify_base)
    out.warnings.extend(check_plausible(start, model, ident, out))
    if n_rows < MIN_REDUNDANCY * len(free_idx):
        out.warnings.append(f"untrusted: too few measurements ({n_rows} residuals for {len(free_idx)} unknowns, "
                            f"fewer than {MIN_REDUNDANCY}× redundancy): the fit can match them without being right")
    return out


TORQUE_UPDATES = 3            # re-solves with the identified geometry's gravity torques (each gains ~×20)
EVIDENCE_ITERATIONS = 60      # evidence updates at most (they converge in 5–30 on real and simulated data)
EVIDENCE_RTOL = 1e-3          # stop when no group's 1σ changes by more than this fraction


def _evidence_map(prob: "_Problem", solve, kept: list[str], full: np.ndarray, s: float):
    """MAP identification with the prior 1σ per group that maximise the evidence
    (:mod:`cobot_calib.identify.evidence`): alternate MAP solves and evidence updates from 1 mm /
    1 mrad. ``s``: the data rows' 1σ (as :meth:`_Problem.set_prior`). Returns (prior per
    parameter, 1σ per group, last solution, full vector, free indices, function evaluations)."""
    from cobot_calib.identify import evidence as E

    with_prior = [nm for nm in kept if E.prior_group(nm)]
    if not with_prior:
        sol, full, free_idx = solve(kept, full)
        return {}, {}, sol, full, free_idx, int(sol.nfev)
    groups = np.array([E.prior_group(nm) for nm in with_prior])
    idx = np.array([prob.names.index(nm) for nm in with_prior], int)
    cols = np.array([kept.index(nm) for nm in with_prior], int)
    sig = {g: E.SIGMA_START for g in dict.fromkeys(groups.tolist())}
    nfev = 0

    def map_solve():
        nonlocal nfev
        prob.set_prior({nm: sig[g] for nm, g in zip(with_prior, groups)}, s)
        out = solve(kept, full)
        nfev += int(out[0].nfev)
        return out

    for _ in range(EVIDENCE_ITERATIONS):
        sol, full, free_idx = map_solve()
        _, J = prob.evaluate(full)
        Jf = J[:, free_idx]
        try:
            post_var = s ** 2 * np.diag(np.linalg.inv(Jf.T @ Jf))[cols]
        except np.linalg.LinAlgError:
            break
        new = E.update_sigmas(full[idx] - prob.x_model0[idx], post_var, [sig[g] for g in groups], groups)
        done = all(abs(np.log(new[g] / sig[g])) < EVIDENCE_RTOL for g in sig)
        sig = new
        if done:
            break
    sol, full, free_idx = map_solve()
    return ({nm: float(sig[g]) for nm, g in zip(with_prior, groups)}, dict(sig), sol, full, free_idx, nfev)


def _registered_start(start: RobotModel, meas: Measurements, fix, identify_base: bool,
                      register: str) -> tuple[RobotModel, str]:
    """The start of a mocap identification in an unknown world frame (``identify`` ``register``)."""
    if register not in ("auto", "always", "never"):
        raise ValueError(f"register must be 'auto', 'always' or 'never', got {register!r}")
    if (register == "never" or meas.kind != "mocap" or not identify_base
            or any(nm.startswith(("base_", "tool")) for nm in fix)):
        return start, "given"
    from cobot_calib.identify.registration import register_start
    reg = register_start(start, meas.q, meas.points)
    pts = np.asarray(meas.points, float).reshape(len(meas.q), -1, 3)
    if start.n_tool_points != pts.shape[1]:
        return reg.model, f"data: registration ({reg.start} start, RMS {reg.rms * 1e3:.3f} mm)"
    e = np.linalg.norm(tool_points(start, meas.q).reshape(pts.shape) - pts, axis=-1)
    rms_given = float(np.sqrt(np.nanmean(e ** 2)))
    if register == "always" or reg.rms < 0.5 * rms_given:
        return reg.model, (f"data: registration ({reg.start} start, RMS {reg.rms * 1e3:.3f} mm against "
                           f"{rms_given * 1e3:.1f} mm for the given frames)")
    return start, "given"


def _workspace_check(res: Identification, cov: np.ndarray, rigid_free: bool) -> None:
    """The model's position uncertainty over the joint range against the size of its correction
    (``uncertainty``): a correction that is not clearly larger than its own 1σ is not a
    calibration. Sets ``workspace_sigma`` / ``workspace_correction`` and adds the warnings:
    untrusted when the model is expected to be no better than the start model, doubtful when
    the expected improvement is below ``MIN_IMPROVEMENT``."""
    q = U.evaluation_configurations(res.start)
    res.workspace_correction = corr = U.correction_rms(res.start, res.model, q, rigid_free)
    if not np.all(np.isfinite(cov)):
        return
    from cobot_calib.kinematics.gravity import compliance_joint
    geo = [j for j, nm in enumerate(res.free) if compliance_joint(nm) is None]   # no compliances
    res.workspace_sigma = sig = U.prediction_sigma(res.model, [res.free[j] for j in geo], cov[np.ix_(geo, geo)],
                                                   q, rigid_free)
    if res.start_from != "given" and not any(nm.rstrip("0123456789") in ("a", "d", "alpha", "theta")
                                             for nm in res.free):
        return      # a registration only, started from the data's own registration: no robot correction to judge
    k = U.expected_improvement(sig, corr)
    what = (f"expected improvement over the start model ×{k:.2f} (the model's own position uncertainty "
            f"over the joint range is 1σ {sig * 1e3:.3f} mm RMS, its correction {corr * 1e3:.3f} mm RMS)")
    if k <= 1:
        res.warnings.append(f"untrusted: {what}: these data do not determine it better than the start model")
    elif k < MIN_IMPROVEMENT:
        res.warnings.append(f"doubtful: {what}: more data or joint coverage would make it significant")


def prior_sigmas(model: RobotModel, length: float, angle: float, tool: float | None = None) -> dict[str, float]:
    """A prior (for :func:`identify`) of 1σ ``length`` (m) on every a_i, d_i, ``angle`` (rad) on
    every α_i, θ_i and, if given, ``tool`` (m) on every tool-point coordinate."""
    out = {}
    for nm in model.parameter_names():
        kind = nm.rstrip("0123456789")
        if kind in LENGTH_PARAMS:
            out[nm] = float(length)
        elif kind in ("alpha", "theta"):
            out[nm] = float(angle)
        elif tool is not None and nm.startswith("tool"):
            out[nm] = float(tool)
    return out


def _std(prob: "_Problem", full: np.ndarray, free_idx: np.ndarray, n_rows: int) -> np.ndarray:
    """1σ of the free unknowns at ``full`` (residual covariance, correlation-inflated)."""
    r, J = prob.evaluate(full)
    Jf = J[:, free_idx]
    s2 = float(r @ r) / max(n_rows - len(free_idx), 1)
    f = _correlation_inflation(prob.point_residual_vectors(full))
    try:
        return np.sqrt(np.clip(np.diag(f * s2 * np.linalg.inv(Jf.T @ Jf)), 0, None))
    except np.linalg.LinAlgError:
        return np.full(len(free_idx), np.inf)


def _correlation_inflation(res: np.ndarray, cap: float = 100.0) -> float:
    """Variance inflation ``(1 + ρ)/(1 − ρ)`` for residuals with lag-1 autocorrelation ρ > 0
    along the sample order (an AR(1) model of correlated errors); 1 for independent ones."""
    r = res.reshape(len(res), -1)
    ok = np.isfinite(r).all(axis=1)
    a, b = r[:-1], r[1:]
    both = ok[:-1] & ok[1:]
    den = float(np.sum(r[ok] ** 2))
    if both.sum() < 10 or den <= 0:
        return 1.0
    rho = float(np.sum(a[both] * b[both]) / den)
    if rho <= 0:
        return 1.0
    return float(min((1 + rho) / max(1 - rho, 1e-9), cap))


def check_plausible(start: RobotModel, model: RobotModel, ident: Identifiability, res: Identification) -> list[str]:
    """Warnings that make a result untrusted (diverged or implausible) or merely doubtful."""
    msgs = []
    if not res.success:
        msgs.append(f"untrusted: the optimiser did not converge ({res.message})")
    d = dict(zip(start.parameter_names(), model.parameter_vector() - start.parameter_vector()))
    dh = lambda nm: nm.rstrip("0123456789") in ("a", "d", "alpha", "theta")
    big = [f"{nm} moved {v * 1e3:+.1f} mm" for nm, v in d.items()
           if dh(nm) and nm.startswith(("a", "d")) and not nm.startswith("alpha") and abs(v) > MAX_LENGTH_STEP]
    def determined(nm, v):          # a joint offset the data pin down (module constants)
        sd = res.std.get(nm)
        return nm.startswith("theta") and sd is not None and np.isfinite(sd) and abs(v) >= OFFSET_SIGNIFICANCE * sd
    steps = {nm: v for nm, v in d.items() if nm.startswith(("alpha", "theta")) and abs(v) > MAX_ANGLE_STEP}
    big += [f"{nm} moved {np.degrees(v):+.2f}°" for nm, v in steps.items() if not determined(nm, v)]
    zeros = [f"{nm} {np.degrees(v):+.2f}° ± {np.degrees(res.std[nm]):.2f}°" for nm, v in steps.items() if determined(nm, v)]
    if zeros:
        msgs.append("large joint offsets, well determined (" + ", ".join(zeros[:4]) + f"; beyond "
                    f"{np.degrees(MAX_ANGLE_STEP):.0f}° but ≥ {OFFSET_SIGNIFICANCE:g}σ): an encoder zero off by "
                    "that much — check the robot's mastering")
    if big:
        msgs.append("untrusted: implausible DH parameter steps from nominal (" + ", ".join(big[:4])
                    + f"; limits {MAX_LENGTH_STEP * 1e3:.0f} mm, {np.degrees(MAX_ANGLE_STEP):.0f}°)")
    tool = [f"{nm} {v * 1e3:+.1f} mm" for nm, v in d.items() if nm.startswith("tool") and abs(v) > MAX_TOOL_STEP]
    if tool:
        msgs.append("tool point far from its nominal (" + ", ".join(tool[:3]) + "): check the tool definition")
    if res.rms > res.rms_start * (1 + 1e-9) and res.rms > 1e-9:
        msgs.append("untrusted: the fit made the residuals worse than the start model")
    if ident.condition_number > 1e8:
        msgs.append(f"ill-conditioned: condition number {ident.condition_number:.2g}")
    return msgs


def fit_nominal_mean(start: RobotModel, meas: Measurements, **kw) -> Identification:
    """Thesis baseline ``closed_chain_nominal_mean``: each socket point is fixed to the mean of
    the nominal model's ball positions, then the DH parameters are fitted to those fixed points
    (biased: the nominal errors leak into the target; METHOD.md §5)."""
    c = nominal_socket_centres(start, meas)
    pts = c[meas.socket][:, None, :]
    res = identify(start, Measurements(meas.q, points=pts), **kw)
    res.method = "closed_chain_nominal_mean"
    res.sockets, res.socket_names = c, meas.socket_names
    if meas.distances:
        res.warnings.append("known socket distances are not used by the nominal-mean baseline")
    return res


def warn_if_untrusted(res: Identification, label: str) -> None:
    for w in res.warnings:
        warnings.warn(f"{label}: {w}", RuntimeWarning, stacklevel=2)
