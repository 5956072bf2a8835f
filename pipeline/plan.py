"""AUBO-i5 motion planning simulation (METHOD.md §8): straight-line Cartesian interpolation
with closed-form IK [1.10–1.11, 2.18–2.20] compared with OMPL's RRTConnect in joint space.

Functional core (pure numpy, no I/O): :func:`straight_line`, :func:`plan_line`,
:func:`robot_points`, :func:`in_collision`, :func:`densify`, :func:`time_law`,
:func:`segment_metrics`, :func:`spread`. Imperative shell: :func:`rrt_connect` (OMPL),
:func:`run_plan` (config → planners → Parquet, PNG, ``.rrd``, ``report.md``) and the click
``command`` (``pipeline plan``). The plan file format is documented in ``docs/plan.md``.
"""
from __future__ import annotations

import gc
import hashlib
import json
import math
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import click
import numpy as np
from pydantic import Field, field_validator, model_validator
from scipy.spatial.transform import Rotation

from pipeline import catalog
from pipeline.config import Strict, load_yaml
from pipeline.errors import InputError
from pipeline.geometry import make_transform
from pipeline.io.files import atomic_path, atomic_write_text
from pipeline.kinematics import frames
from pipeline.io.models import load_model
from pipeline.kinematics.fk import fk
from pipeline.kinematics.ik_aubo import check_structure, follow_path, ik, nearest_solution, singularity_measures
from pipeline.kinematics.model import RobotModel

Vec3 = tuple[float, float, float]
LINE, RRT = "line", "rrt"
PLANNER_TITLES = {LINE: "straight line + IK", RRT: "OMPL RRTConnect"}


# =========================================================================== plan file
class BoxSpec(Strict):
    """Axis-aligned box in the robot base frame (m)."""

    min: Vec3
    max: Vec3

    @model_validator(mode="after")
    def _ordered(self):
        if any(lo >= hi for lo, hi in zip(self.min, self.max)):
            raise ValueError(f"box min {list(self.min)} must be below max {list(self.max)} on every axis")
        return self


class SceneSpec(Strict):
    table: BoxSpec
    part: BoxSpec
    obstacles: dict[str, BoxSpec] = Field(default_factory=dict)   # e.g. the mobile platform


class ToolSpec(Strict):
    offset: Vec3 = (0.0, 0.0, 0.0)            # tool tip in the flange frame (m)
    rpy: Vec3 = (math.pi, 0.0, 0.0)           # fixed tool orientation in the base frame (rad, xyz)
    approach_height: float = Field(0.05, ge=0.0)   # tip height above the screw plane while moving


class CollisionSpec(Strict):
    link_radius: float = Field(0.05, gt=0)    # capsule radius of the arm links (m)
    tool_radius: float = Field(0.02, gt=0)    # capsule radius of the tool (m)
    spacing: float = Field(0.02, gt=0)        # sample spacing along each link (m)
    check_step: float = Field(0.01, gt=0)     # joint-space step of path / edge checks (rad)


class RRTSpec(Strict):
    timeout: float = Field(2.0, gt=0)         # s per segment
    range: float | None = Field(None, gt=0)   # RRTConnect step (rad); OMPL default when null


class SpeedSpec(Strict):
    cartesian: float = Field(0.1, gt=0)       # m/s tool speed cap
    joint_fraction: float = Field(0.25, gt=0, le=1)   # fraction of each joint's max velocity
    sample_dt: float = Field(0.01, gt=0)      # s, resampling for the smoothness metrics
    render_dt: float = Field(0.05, gt=0)      # s, frame interval of the .rrd animation


class PlanFile(Strict):
    """``configs/plans/*.yaml`` (docs/plan.md)."""

    description: str | None = None
    scene: SceneSpec
    screws: dict[int, Vec3]
    order: list[int] = Field(min_length=2)
    tool: ToolSpec = Field(default_factory=ToolSpec)
    step: float = Field(0.01, gt=0)
    home: list[float]
    weights: list[float] | None = None
    collision: CollisionSpec = Field(default_factory=CollisionSpec)
    rrt: RRTSpec = Field(default_factory=RRTSpec)
    speed: SpeedSpec = Field(default_factory=SpeedSpec)

    @field_validator("screws")
    @classmethod
    def _one_plane(cls, v):
        z = [p[2] for p in v.values()]
        if not z:
            raise ValueError("at least two screws are needed")
        if max(z) - min(z) > 1e-9:
            raise ValueError(f"screws must lie on one horizontal plane (z from {min(z)} to {max(z)} m)")
        return v

    @model_validator(mode="after")
    def _order_known(self):
        unknown = [k for k in self.order if k not in self.screws]
        if unknown:
            raise ValueError(f"order names unknown screws {unknown}; known: {sorted(self.screws)}")
        if len(set(self.order)) != len(self.order):
            raise ValueError(f"order visits a screw twice: {self.order}")
        if self.weights is not None and any(w <= 0 for w in self.weights):
            raise ValueError("weights must be positive")
        return self


def tool_rotation(spec: ToolSpec) -> np.ndarray:
    """Fixed tool orientation (tool perpendicular to the work surface for rpy = (π, 0, 0))."""
    return Rotation.from_euler("xyz", spec.rpy).as_matrix()


def with_tool(model: RobotModel, spec: ToolSpec) -> RobotModel:
    """The model with the tool tip as tool frame (``T_last_tool`` = translation ``offset``)."""
    T = model.T_last_tool @ make_transform(np.eye(3), np.asarray(spec.offset, float))
    return model.replace(T_last_tool=T, tool_points=T[:3, 3][None])


# =========================================================================== scene / collisions
@dataclass(frozen=True)
class Scene:
    """Axis-aligned boxes ``lo``, ``hi`` ``(B, 3)`` with ``names``."""

    names: tuple[str, ...]
    lo: np.ndarray
    hi: np.ndarray

    @classmethod
    def from_spec(cls, spec: SceneSpec) -> "Scene":
        boxes = {"table": spec.table, "part": spec.part, **spec.obstacles}
        return cls(tuple(boxes), np.array([b.min for b in boxes.values()], float),
                   np.array([b.max for b in boxes.values()], float))


@dataclass(frozen=True)
class LinkSamples:
    """Points sampled on the link segments: segment ``k`` joins chain point ``k`` and ``k+1``
    (chain points: joint origins o_1 … o_6 and the tool tip), at fractions ``frac``."""

    seg: np.ndarray
    frac: np.ndarray
    radius: np.ndarray


def link_samples(model: RobotModel, spec: CollisionSpec) -> LinkSamples:
    """Sample fractions along each link; link lengths are configuration-independent."""
    chain = chain_points(model, np.zeros((1, model.n_joints)))[0]
    seg, frac, rad = [], [], []
    for k in range(len(chain) - 1):
        length = float(np.linalg.norm(chain[k + 1] - chain[k]))
        m = max(2, int(math.ceil(length / spec.spacing)) + 1)
        r = spec.tool_radius if k == len(chain) - 2 else spec.link_radius
        seg += [k] * m
        frac += list(np.linspace(0.0, 1.0, m))
        rad += [r] * m
    return LinkSamples(np.array(seg), np.array(frac), np.array(rad))


def chain_points(model: RobotModel, q) -> np.ndarray:
    """``(N, 7, 3)``: joint origins o_1 … o_6 and the tool tip (the robot skeleton; the fixed
    base column o_0 → o_1 is left out)."""
    fr = frames(model, q)
    tip = fk(model, q)[:, :3, 3]
    return np.concatenate([np.swapaxes(fr.o[1:], 0, 1), tip[:, None]], axis=1)


def robot_points(model: RobotModel, q, samples: LinkSamples) -> np.ndarray:
    """``(N, P, 3)`` points sampled on the link segments."""
    c = chain_points(model, q)
    a, b = c[:, samples.seg], c[:, samples.seg + 1]
    return a + samples.frac[None, :, None] * (b - a)


def in_collision(model: RobotModel, q, scene: Scene, samples: LinkSamples) -> np.ndarray:
    """``(N,)``: any link capsule touches a scene box. Each sampled point is tested against
    the box inflated by the capsule radius (conservative at box edges; spacing ≤ radius keeps
    the samples dense enough). Self-collisions are not modelled."""
    p = robot_points(model, q, samples)[:, :, None, :]                    # (N, P, 1, 3)
    r = samples.radius[None, :, None, None]
    inside = (p >= scene.lo - r) & (p <= scene.hi + r)                    # (N, P, B, 3)
    return inside.all(axis=-1).any(axis=(1, 2))


# =========================================================================== straight line
class Unreachable(ValueError):
    """A waypoint or an interpolated pose has no valid IK solution; ``key`` names it in the
    plan file (e.g. ``screws.5``)."""

    def __init__(self, message: str, key: str):
        super().__init__(message)
        self.key = key


def straight_line(P_s: np.ndarray, P_g: np.ndarray, step: float) -> np.ndarray:
    """``(N + 1, 3)`` points ``p_i = P_s + (P_g − P_s)·i/N``, ``N = ⌈L / step⌉`` [2.18–2.20]
    (the closed form; METHOD.md §8 notes the thesis's recurrence accumulates wrongly)."""
    P_s, P_g = np.asarray(P_s, float), np.asarray(P_g, float)
    N = max(1, int(math.ceil(np.linalg.norm(P_g - P_s) / step - 1e-12)))
    return P_s + (P_g - P_s) * (np.arange(N + 1) / N)[:, None]


def poses(points: np.ndarray, R: np.ndarray) -> np.ndarray:
    """``(N, 4, 4)`` tool poses at ``points`` with fixed orientation ``R``."""
    return make_transform(np.broadcast_to(R, (len(points), 3, 3)), points)


def _mm(p) -> str:
    return "(" + ", ".join(f"{1000 * v:.1f}" for v in p) + ") mm"


def solve_waypoint(model: RobotModel, p: np.ndarray, R: np.ndarray, reference: np.ndarray,
                   label: str, key: str, weights=None) -> np.ndarray:
    """The IK solution [1.10–1.11] at one waypoint nearest ``reference``; raises
    :class:`Unreachable` naming the waypoint."""
    res = ik(model, poses(np.asarray(p, float)[None], R), q6_singular=reference[5])
    k, q, _ = nearest_solution(res.q[0], res.valid[0], reference, model, weights)
    if k < 0:
        why = "no IK solution" if not np.isfinite(res.q[0]).all(-1).any() else "no IK solution within the joint limits"
        raise Unreachable(f"{label} at {_mm(p)} is out of reach of {model.name} with the fixed "
                          f"tool orientation ({why})", key)
    return q


@dataclass
class LinePath:
    """Straight-line result of one segment: Cartesian targets, joint path, IK branches."""

    points: np.ndarray
    q: np.ndarray
    branch: np.ndarray


def plan_line(model: RobotModel, P_s, P_g, R: np.ndarray, q_start: np.ndarray, step: float,
              label: str, key: str, weights=None) -> LinePath:
    """Straight-line Cartesian interpolation [2.18–2.20] with IK at every step, each step
    taking the solution nearest the previous configuration (METHOD.md §8). All steps of the
    segment are solved in one vectorised IK call."""
    pts = straight_line(P_s, P_g, step)
    res = ik(model, poses(pts, R), q6_singular=q_start[5])
    q, branch, fail = follow_path(res, q_start, model, weights)
    if fail >= 0:
        raise Unreachable(f"{label}: step {fail} of {len(pts) - 1} at {_mm(pts[fail])} has no IK "
                          f"solution within the joint limits", key)
    return LinePath(pts, q, branch)


# =========================================================================== trajectories & metrics
def densify(q: np.ndarray, max_step: float) -> tuple[np.ndarray, np.ndarray]:
    """Joint-space linear interpolation so no joint moves more than ``max_step`` per sample;
    returns ``(q_dense, is_waypoint)``."""
    q = np.asarray(q, float)
    dq = np.diff(q, axis=0)
    m = np.maximum(1, np.ceil(np.abs(dq).max(axis=1) / max_step).astype(int))
    parts = [q[i] + dq[i] * (np.arange(m[i]) / m[i])[:, None] for i in range(len(dq))]
    dense = np.concatenate(parts + [q[-1:]])
    way = np.zeros(len(dense), bool)
    way[np.concatenate([[0], np.cumsum(m)])] = True
    return dense, way


def time_law(q: np.ndarray, p: np.ndarray, v_joint: np.ndarray, v_cart: float) -> np.ndarray:
    """Time stamps of a path: each step takes ``max(max_j |Δq_j| / v_j, ‖Δp‖ / v_cart)`` (the
    same velocity-limited law for both planners)."""
    dt = np.maximum((np.abs(np.diff(q, axis=0)) / v_joint).max(axis=1),
                    np.linalg.norm(np.diff(p, axis=0), axis=1) / v_cart)
    return np.concatenate([[0.0], np.cumsum(dt)])


def resample(t: np.ndarray, y: np.ndarray, t_new: np.ndarray) -> np.ndarray:
    """Linear interpolation of the columns of ``y`` ``(K, m)`` at ``t_new``."""
    return np.column_stack([np.interp(t_new, t, y[:, j]) for j in range(y.shape[1])])


def segment_deviation(p: np.ndarray, P_s: np.ndarray, P_g: np.ndarray) -> np.ndarray:
    """Distances of points ``p`` ``(K, 3)`` from the segment ``P_s P_g``."""
    d = P_g - P_s
    s = np.clip((p - P_s) @ d / max(float(d @ d), 1e-300), 0.0, 1.0)
    return np.linalg.norm(p - (P_s + s[:, None] * d), axis=1)


def segment_metrics(q: np.ndarray, p: np.ndarray, t: np.ndarray, P_s, P_g, sample_dt: float) -> dict:
    """Metrics of one densified, time-stamped segment (SI units):
    joint and Cartesian path length, max deviation from the straight segment, duration,
    ``accel_sq`` ≈ ∫‖q̈‖² dt and ``max_jerk`` = max |Δ³q| / dt³ on the trajectory resampled
    every ``sample_dt``."""
    n = max(2, int(math.ceil(t[-1] / sample_dt)) + 1)
    dt = t[-1] / (n - 1) if t[-1] > 0 else sample_dt
    qs = resample(t, q, np.linspace(0.0, t[-1], n))
    d2 = np.diff(qs, 2, axis=0)
    d3 = np.diff(qs, 3, axis=0)
    return {
        "joint_length": float(np.linalg.norm(np.diff(q, axis=0), axis=1).sum()),
        "cart_length": float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()),
        "max_deviation": float(segment_deviation(p, np.asarray(P_s, float), np.asarray(P_g, float)).max()),
        "duration": float(t[-1]),
        "accel_sq": float((d2 ** 2).sum() / dt ** 3),
        "max_jerk": float(np.abs(d3).max() / dt ** 3) if len(d3) else 0.0,
    }


def arclength_resample(q: np.ndarray, m: int = 101) -> np.ndarray:
    """``(m, n)`` joint path resampled uniformly in normalised joint-space arc length."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(q, axis=0), axis=1))])
    s = s / s[-1] if s[-1] > 0 else np.linspace(0.0, 1.0, len(q))
    return resample(s, q, np.linspace(0.0, 1.0, m))


def spread(runs: list[np.ndarray]) -> tuple[float, float]:
    """Repeatability of runs of one segment (same shape, e.g. from :func:`arclength_resample`):
    mean and max over the path of the RMS distance of the runs from their mean path."""
    X = np.stack(runs)
    rms = np.sqrt(((X - X.mean(axis=0)) ** 2).sum(axis=-1).mean(axis=0))
    return float(rms.mean()), float(rms.max())


# =========================================================================== RRTConnect (OMPL)
_VALIDATOR_CLASS = None


def _edge_validator_class():
    """A Python ``ompl.base.MotionValidator`` that checks a whole edge in one vectorised call."""
    global _VALIDATOR_CLASS
    if _VALIDATOR_CLASS is None:
        from ompl import base as ob

        class EdgeValidator(ob.MotionValidator):
            def __init__(self, si, collides, n, step):
                super().__init__(si)
                self.collides, self.n, self.step = collides, n, step

            def checkMotion(self, s1, s2):
                a, b = _state_array(s1, self.n), _state_array(s2, self.n)
                m = max(1, int(math.ceil(np.abs(b - a).max() / self.step)))
                qs = a + (b - a) * (np.arange(1, m + 1) / m)[:, None]
                return not bool(self.collides(qs).any())

        _VALIDATOR_CLASS = EdgeValidator
    return _VALIDATOR_CLASS


def _state_array(state, n: int) -> np.ndarray:
    return np.array([state[i] for i in range(n)])


@dataclass
class RRTResult:
    q: np.ndarray | None      # (K, n) waypoints, None when no exact solution
    status: str
    seconds: float


def rrt_connect(q_start: np.ndarray, q_goal: np.ndarray, collides: Callable[[np.ndarray], np.ndarray],
                q_min: np.ndarray, q_max: np.ndarray, *, seed: int, timeout: float,
                step: float, range_: float | None = None) -> RRTResult:
    """Plan ``q_start → q_goal`` with OMPL's RRTConnect in joint space (bounds = joint limits).

    ``collides(q (N, n)) -> (N,) bool``; edges are checked every ``step`` rad (max joint
    change). ``seed`` seeds OMPL's global RNG before the planner and its samplers are created:
    with the same seed the same path comes back (checked by :func:`run_plan`); OMPL's warning
    that "random number generation already started" is silenced — the reseeding works."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    n = len(q_start)
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        ou.RNG.setSeed(int(seed))
        space = ob.RealVectorStateSpace(n)
        bounds = ob.RealVectorBounds(n)
        for j in range(n):
            bounds.setLow(j, float(q_min[j]))
            bounds.setHigh(j, float(q_max[j]))
        space.setBounds(bounds)
        ss = og.SimpleSetup(space)
        ss.setStateValidityChecker(lambda s: not bool(collides(_state_array(s, n)[None])[0]))
        si = ss.getSpaceInformation()
        validator = _edge_validator_class()(si, collides, n, step)
        si.setMotionValidator(validator)
        planner = og.RRTConnect(si)
        if range_ is not None:
            planner.setRange(float(range_))
        ss.setPlanner(planner)
        start, goal = space.allocState(), space.allocState()
        for j in range(n):
            start[j], goal[j] = float(q_start[j]), float(q_goal[j])
        ss.setStartAndGoalStates(start, goal)
        t0 = time.perf_counter()
        status = str(ss.solve(float(timeout)))
        seconds = time.perf_counter() - t0
        q = None
        if ss.haveExactSolutionPath():
            q = np.array([_state_array(s, n) for s in ss.getSolutionPath().getStates()])
        del ss, si, validator, planner, space, bounds, start, goal
        gc.collect()      # break the Python ↔ C++ reference cycles (nanobind leak warnings)
    finally:
        ou.setLogLevel(level)
    return RRTResult(q, status, seconds)


# =========================================================================== the run
@dataclass
class Trajectory:
    """One planner run over the whole screw sequence; per-segment densified arrays."""

    planner: str
    seed: int
    q: list[np.ndarray] = field(default_factory=list)          # (K, 6) densified
    waypoint: list[np.ndarray] = field(default_factory=list)   # (K,) planner waypoint flags
    p: list[np.ndarray] = field(default_factory=list)          # (K, 3) tool tip
    t: list[np.ndarray] = field(default_factory=list)          # (K,) s, from segment start
    metrics: list[dict] = field(default_factory=list)
    seconds: list[float] = field(default_factory=list)         # planning time per segment
    collision_free: bool = True
    failures: list[str] = field(default_factory=list)          # segments the planner did not solve

    @property
    def solved(self) -> bool:
        return not self.failures


@dataclass
class PlanSetup:
    """Everything the planners need, derived from the plan file and the robot."""

    model: RobotModel
    plan: PlanFile
    path: Path
    scene: Scene
    samples: LinkSamples
    R: np.ndarray
    targets: dict[int, np.ndarray]        # tool-tip waypoint per screw (m)
    v_joint: np.ndarray
    weights: np.ndarray | None

    def collides(self, q: np.ndarray) -> np.ndarray:
        return in_collision(self.model, q, self.scene, self.samples)

    def segments(self) -> list[tuple[int, int]]:
        return list(zip(self.plan.order[:-1], self.plan.order[1:]))


def make_setup(robot: str | Path, plan_path: str | Path) -> PlanSetup:
    """Load and validate the robot and the plan file (errors name the file and key)."""
    plan_path = Path(plan_path)
    plan = load_yaml(PlanFile, plan_path)
    base = load_model(robot)
    try:
        check_structure(base)
    except ValueError as exc:
        raise InputError(str(exc), file=catalog.robot_config(robot),
                         expected="an AUBO-i5-type modified-DH chain (--robot)") from None
    if len(plan.home) != base.n_joints:
        raise InputError(f"home has {len(plan.home)} values", file=plan_path, key="home",
                         expected=f"{base.n_joints} joint angles (rad)")
    if plan.weights is not None and len(plan.weights) != base.n_joints:
        raise InputError(f"weights has {len(plan.weights)} values", file=plan_path, key="weights",
                         expected=f"{base.n_joints} positive numbers")
    model = with_tool(base, plan.tool)
    lift = np.array([0.0, 0.0, plan.tool.approach_height])
    vmax = base.v_max if base.v_max is not None else np.ones(base.n_joints)
    return PlanSetup(model=model, plan=plan, path=plan_path, scene=Scene.from_spec(plan.scene),
                     samples=link_samples(model, plan.collision), R=tool_rotation(plan.tool),
                     targets={k: np.asarray(v, float) + lift for k, v in plan.screws.items()},
                     v_joint=plan.speed.joint_fraction * vmax,
                     weights=None if plan.weights is None else np.asarray(plan.weights, float))


def _finish_segment(setup: PlanSetup, traj: Trajectory, q: np.ndarray, a: int, b: int, seconds: float):
    """Densify, time-stamp, collision-check and measure one planned segment."""
    qd, way = densify(q, setup.plan.collision.check_step)
    p = fk(setup.model, qd)[:, :3, 3]
    t = time_law(qd, p, setup.v_joint, setup.plan.speed.cartesian)
    traj.q.append(qd)
    traj.waypoint.append(way)
    traj.p.append(p)
    traj.t.append(t)
    traj.seconds.append(seconds)
    traj.metrics.append(segment_metrics(qd, p, t, setup.targets[a], setup.targets[b], setup.plan.speed.sample_dt))
    traj.collision_free &= not bool(setup.collides(qd).any())


def plan_straight(setup: PlanSetup) -> tuple[Trajectory, list[LinePath], dict[int, np.ndarray]]:
    """The straight-line planner over the screw sequence; also returns the per-segment IK
    results and the configuration chosen at each screw (the RRT's start/goal states)."""
    plan, model = setup.plan, setup.model
    try:
        first = plan.order[0]
        q = solve_waypoint(model, setup.targets[first], setup.R, np.asarray(plan.home, float),
                           f"screw {first}", f"screws.{first}", setup.weights)
        configs = {first: q}
        for k in plan.order[1:]:      # every waypoint reachable at all, before interpolating
            solve_waypoint(model, setup.targets[k], setup.R, q, f"screw {k}", f"screws.{k}", setup.weights)
        traj, lines = Trajectory(LINE, -1), []
        for a, b in setup.segments():
            t0 = time.perf_counter()
            lp = plan_line(model, setup.targets[a], setup.targets[b], setup.R, configs[a], plan.step,
                           f"segment screw {a} → screw {b}", "order", setup.weights)
            seconds = time.perf_counter() - t0
            configs[b] = lp.q[-1]
            lines.append(lp)
            _finish_segment(setup, traj, lp.q, a, b, seconds)
    except Unreachable as exc:
        raise InputError(str(exc), file=setup.path, key=exc.key) from None
    for k, qk in configs.items():
        if setup.collides(qk[None])[0]:
            raise InputError(f"screw {k}: the robot at this waypoint touches the scene "
                             f"(tool tip {_mm(setup.targets[k])})", file=setup.path, key=f"screws.{k}",
                             expected="a larger tool.approach_height or a collision-free layout")
    return traj, lines, configs


def plan_rrt(setup: PlanSetup, configs: dict[int, np.ndarray], seed: int) -> Trajectory:
    """RRTConnect over the screw sequence between the same joint configurations; segment
    ``s`` uses OMPL seed ``1000·seed + s + 1`` (OMPL rejects seed 0)."""
    m, plan = setup.model, setup.plan
    traj = Trajectory(RRT, seed)
    for s, (a, b) in enumerate(setup.segments()):
        res = rrt_connect(configs[a], configs[b], setup.collides, m.q_min, m.q_max,
                          seed=1000 * seed + s + 1, timeout=plan.rrt.timeout,
                          step=plan.collision.check_step, range_=plan.rrt.range)
        if res.q is None:
            traj.failures.append(f"RRTConnect seed {seed}: no path for screw {a} → screw {b} "
                                 f"({res.status} after {res.seconds:.2f} s; raise rrt.timeout)")
            break
        _finish_segment(setup, traj, res.q, a, b, res.seconds)
    return traj


def _line_singularities(setup: PlanSetup, lines: list[LinePath]) -> list[dict]:
    out = []
    for lp in lines:
        s = singularity_measures(setup.model, lp.q)
        out.append({k: float(v.min()) for k, v in s.items()}
                   | {"max_joint_step": float(np.abs(np.diff(lp.q, axis=0)).max()),
                      "steps": len(lp.points) - 1,
                      "max_waypoint_deviation": float(segment_deviation(
                          fk(setup.model, lp.q)[:, :3, 3], lp.points[0], lp.points[-1]).max())})
    return out


def summarize(setup: PlanSetup, line: list[Trajectory], rrt: list[Trajectory]) -> dict:
    """Aggregate metrics per planner: totals over segments, then mean/std over runs."""
    def totals(tr: Trajectory) -> dict:
        ms = tr.metrics
        return {"joint_length": sum(m["joint_length"] for m in ms),
                "cart_length": sum(m["cart_length"] for m in ms),
                "max_deviation": max(m["max_deviation"] for m in ms),
                "duration": sum(m["duration"] for m in ms),
                "accel_sq": sum(m["accel_sq"] for m in ms),
                "max_jerk": max(m["max_jerk"] for m in ms)}

    out = {}
    for name, runs in ((LINE, line), (RRT, rrt)):
        if not runs:
            continue
        tot = [totals(r) for r in runs]
        agg = {k: {"mean": float(np.mean([t[k] for t in tot])), "std": float(np.std([t[k] for t in tot]))}
               for k in tot[0]}
        joint_sp, cart_sp = [], []
        for s in range(len(runs[0].q)):
            qs = [arclength_resample(r.q[s]) for r in runs]
            joint_sp.append(spread(qs)[0])
            cart_sp.append(spread([fk(setup.model, x)[:, :3, 3] for x in qs])[0])
        agg["joint_spread"] = float(np.mean(joint_sp))
        agg["cart_spread"] = float(np.mean(cart_sp))
        agg["runs"] = len(runs)
        agg["collision_free_runs"] = sum(r.collision_free for r in runs)
        out[name] = agg
    return out


def run_plan(robot: str | Path, plan_path: str | Path, out: str | Path, seeds: int = 10,
             echo: Callable[[str], None] = lambda s: None) -> dict:
    """Plan the shipped sequence with both planners, measure, and write every output to
    ``out``: ``trajectories.parquet``, ``joints.png``, ``paths3d.png``, ``plan.rrd``,
    ``metrics.json``, ``report.md``. Returns the summary dict (also in metrics.json)."""
    t_start = time.perf_counter()
    setup = make_setup(robot, plan_path)
    line, lines, configs = plan_straight(setup)
    line_again, _, _ = plan_straight(setup)        # determinism of the straight-line planner
    line_repeatable = all(np.array_equal(a, b) for a, b in zip(line.q, line_again.q))
    echo(f"straight line: {len(line.q)} segments, {sum(len(lp.points) for lp in lines)} IK steps")
    attempts = []
    for seed in range(seeds):
        attempts.append(plan_rrt(setup, configs, seed))
        echo(f"RRTConnect seed {seed}: {sum(attempts[-1].seconds):.2f} s planning"
             + "".join(f"; {f}" for f in attempts[-1].failures))
    rrt = [tr for tr in attempts if tr.solved]
    summary = summarize(setup, [line, line_again], rrt)
    summary["line"]["repeatable"] = line_repeatable
    summary["failures"] = [f for tr in attempts for f in tr.failures]
    summary["rrt_runs_attempted"] = seeds
    if rrt:
        again = plan_rrt(setup, configs, rrt[0].seed)     # does seeding make RRTConnect repeatable?
        summary["rrt"]["same_seed_repeatable"] = again.solved and all(
            np.array_equal(a, b) for a, b in zip(rrt[0].q, again.q))
    summary["segments"] = [{"from": a, "to": b, **lm, **sg} for (a, b), lm, sg in
                           zip(setup.segments(), line.metrics, _line_singularities(setup, lines))]
    summary["source_sha256"] = hashlib.sha256(Path(plan_path).read_bytes()).hexdigest()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_trajectories(out / "trajectories.parquet", setup, [line] + rrt, summary["source_sha256"])
    plot_joints(out / "joints.png", setup, line, rrt[0] if rrt else None)
    plot_paths(out / "paths3d.png", setup, line, rrt)
    write_rrd(out / "plan.rrd", setup, line, rrt, summary["source_sha256"])
    atomic_write_text(out / "metrics.json", json.dumps(summary, indent=2, sort_keys=True) + "\n")
    atomic_write_text(out / "report.md", report_markdown(setup, summary))
    # wall-clock numbers are kept out of the files so that equal inputs give equal outputs
    summary["timing"] = {"line_segment_s": float(np.mean(line.seconds)),
                         "rrt_segment_s": float(np.mean([x for tr in rrt for x in tr.seconds])) if rrt else None,
                         "run_s": time.perf_counter() - t_start}
    return summary


# =========================================================================== outputs
def write_trajectories(path: Path, setup: PlanSetup, runs: list[Trajectory], source: str) -> None:
    """Joint trajectories of every run (densified, time-stamped) as one Parquet table with
    units and the plan file's hash in the schema metadata."""
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    frames_ = []
    names = list(setup.model.joint_names)
    for tr in runs:
        for s, (a, b) in enumerate(setup.segments()):
            df = pd.DataFrame(tr.q[s], columns=names)
            df.insert(0, "time", tr.t[s])
            df.insert(0, "index", np.arange(len(df)))
            df.insert(0, "to_screw", b)
            df.insert(0, "from_screw", a)
            df.insert(0, "segment", s)
            df.insert(0, "seed", tr.seed)
            df.insert(0, "planner", tr.planner)
            df["waypoint"] = tr.waypoint[s]
            df[["x", "y", "z"]] = tr.p[s]
            frames_.append(df)
    table = pa.Table.from_pandas(pd.concat(frames_, ignore_index=True), preserve_index=False)
    units = {"time": "s", **{n: "rad" for n in names}, "x": "m", "y": "m", "z": "m"}
    meta = dict(table.schema.metadata or {})
    meta.update({b"units": json.dumps(units).encode(), b"source_sha256": source.encode(),
                 b"robot": setup.model.name.encode()})
    with atomic_path(path) as tmp:
        pq.write_table(table.replace_schema_metadata(meta), tmp)


def _concat_time(tr: Trajectory) -> tuple[np.ndarray, np.ndarray, list[float]]:
    """Segments back to back in time: ``(t, q, segment end times)``."""
    ts, qs, ends, t0 = [], [], [], 0.0
    for t, q in zip(tr.t, tr.q):
        ts.append(t + t0)
        qs.append(q)
        t0 += t[-1]
        ends.append(t0)
    return np.concatenate(ts), np.concatenate(qs), ends


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save_figure(fig, path: Path) -> None:
    import matplotlib.pyplot as plt
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def plot_joints(path: Path, setup: PlanSetup, line: Trajectory, rrt: Trajectory | None) -> None:
    """Joint angles over time for both planners (thesis Fig. 2.4, left)."""
    plt = _pyplot()
    runs = [line] + ([rrt] if rrt is not None else [])
    fig, axes = plt.subplots(len(runs), 1, figsize=(10, 3.6 * len(runs)), squeeze=False)
    for ax, tr in zip(axes[:, 0], runs):
        t, q, ends = _concat_time(tr)
        for j, name in enumerate(setup.model.joint_names):
            ax.plot(t, np.degrees(q[:, j]), label=name, lw=1.2)
        for e, k in zip(ends, setup.plan.order[1:]):
            ax.axvline(e, color="0.7", lw=0.6, ls="--")
            ax.text(e, ax.get_ylim()[1], f" {k}", fontsize=7, va="top", color="0.4")
        title = PLANNER_TITLES[tr.planner] + ("" if tr.planner == LINE else f" (seed {tr.seed})")
        ax.set(title=title, xlabel="time (s)", ylabel="joint angle (deg)")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(ncol=6, fontsize=8, loc="lower left")
    _save_figure(fig, path)


def _box_edges(lo: np.ndarray, hi: np.ndarray) -> list[np.ndarray]:
    c = np.array([[lo[0] if i & 1 == 0 else hi[0], lo[1] if i & 2 == 0 else hi[1],
                   lo[2] if i & 4 == 0 else hi[2]] for i in range(8)])
    return [c[[i, j]] for i in range(8) for j in range(i + 1, 8) if bin(i ^ j).count("1") == 1]


def plot_paths(path: Path, setup: PlanSetup, line: Trajectory, rrt: list[Trajectory]) -> None:
    """End-effector paths of both planners in 3-D with the scene (thesis Fig. 2.4, right)."""
    plt = _pyplot()
    fig = plt.figure(figsize=(9, 7.5))
    ax = fig.add_subplot(projection="3d")
    for lo, hi, name in zip(setup.scene.lo, setup.scene.hi, setup.scene.names):
        color = {"part": "tab:brown", "table": "0.5"}.get(name, "0.75")
        for e in _box_edges(lo, hi):
            ax.plot(*(1000 * e.T), color=color, lw=0.8)
    for i, tr in enumerate(rrt):
        for p in tr.p:
            ax.plot(*(1000 * p.T), color="tab:orange", lw=0.7, alpha=0.5,
                    label="RRTConnect (%d seeds)" % len(rrt) if i == 0 and p is tr.p[0] else None)
    for s, p in enumerate(line.p):
        ax.plot(*(1000 * p.T), color="tab:blue", lw=2.2, label="straight line + IK" if s == 0 else None)
    scr = np.array([setup.plan.screws[k] for k in setup.plan.order])
    ax.scatter(*(1000 * scr.T), color="k", s=14)
    for k in setup.plan.order:
        ax.text(*(1000 * np.asarray(setup.plan.screws[k])), f" {k}", fontsize=8)
    ax.set(xlabel="x (mm)", ylabel="y (mm)", zlabel="z (mm)",
           title="tool-tip paths, order " + " → ".join(map(str, setup.plan.order)))
    ax.legend(loc="upper left", fontsize=8)
    lo, hi = np.array([ax.get_xlim(), ax.get_ylim(), ax.get_zlim()]).T
    ax.set_box_aspect(hi - lo)
    _save_figure(fig, path)


def write_rrd(path: Path, setup: PlanSetup, line: Trajectory, rrt: list[Trajectory], source: str) -> None:
    """Rerun recording: scene boxes, screw points, tool paths (all RRT seeds) and the robot
    skeleton moving along the straight-line path and the first RRT path (timeline ``time``)."""
    import rerun as rr

    rec = rr.RecordingStream("cobot-calib-plan", recording_id=uuid.uuid5(uuid.NAMESPACE_URL, source),
                             send_properties=False)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    with atomic_path(path) as tmp:
        rec.save(tmp)
        sc = setup.scene
        rec.log("world/scene", rr.Boxes3D(mins=sc.lo, sizes=sc.hi - sc.lo, labels=list(sc.names),
                                          fill_mode="majorwireframe"), static=True)
        keys = list(setup.plan.screws)
        rec.log("world/screws", rr.Points3D([setup.plan.screws[k] for k in keys], radii=0.008,
                                            labels=[f"screw {k}" for k in keys]), static=True)
        rec.log("world/line/tool_path", rr.LineStrips3D(line.p, colors=[40, 110, 220], radii=0.004), static=True)
        for tr in rrt:
            rec.log(f"world/rrt/tool_path/seed_{tr.seed}",
                    rr.LineStrips3D(tr.p, colors=[240, 140, 30], radii=0.002), static=True)
        for name, tr, color in ((LINE, line, [40, 110, 220]), (RRT, rrt[0] if rrt else None, [240, 140, 30])):
            if tr is None:
                continue
            t, q, _ = _concat_time(tr)
            tg = np.append(np.arange(0.0, t[-1], setup.plan.speed.render_dt), t[-1])
            keep = np.unique(np.searchsorted(t, tg).clip(0, len(t) - 1))
            skel = chain_points(setup.model, q[keep])
            base = np.broadcast_to(setup.model.T_world_base[:3, 3], (len(skel), 1, 3))
            skel = np.concatenate([base, skel], axis=1)      # the base origin o_0 first
            n = len(keep)
            times = [rr.TimeColumn("time", duration=t[keep])]
            rec.send_columns(f"world/{name}/robot", indexes=times, columns=rr.LineStrips3D.columns(
                strips=list(skel), colors=np.tile(color, (n, 1)), radii=np.full(n, 0.02)))
            rec.send_columns(f"world/{name}/tool", indexes=times, columns=rr.Points3D.columns(
                positions=skel[:, -1], colors=np.tile(color, (n, 1)), radii=np.full(n, 0.01)))
            for j, jn in enumerate(setup.model.joint_names):
                rec.send_columns(f"joints/{name}/{jn}", indexes=times,
                                 columns=rr.Scalars.columns(scalars=np.degrees(q[keep, j])))
        rec.flush()
        rec.disconnect()


#: rows of the comparison table: (label in report units, summary key, SI → report scale)
METRIC_ROWS = [
    ("joint path length (rad)", "joint_length", 1.0),
    ("tool path length (mm)", "cart_length", 1000.0),
    ("max deviation from the straight segment (mm)", "max_deviation", 1000.0),
    ("execution time (s)", "duration", 1.0),
    ("∫‖q̈‖² dt (rad²/s³), sum of segments", "accel_sq", 1.0),
    ("max jerk (rad/s³)", "max_jerk", 1.0),
]


def format_value(x: float, scale: float = 1.0) -> str:
    """A metric in report units: 4 significant digits, whole numbers from 1000 on."""
    v = x * scale
    return f"{v:.0f}" if abs(v) >= 1000 else f"{v:.4g}"


def report_markdown(setup: PlanSetup, summary: dict) -> str:
    """The Markdown comparison table (report units: mm, degrees)."""
    L, R = summary["line"], summary.get("rrt")

    def row(label: str, line_cell: str, rrt_cell: Callable[[dict], str]) -> str:
        return f"| {label} | {line_cell} |" + (f" {rrt_cell(R)} |" if R else "")

    order = " → ".join(map(str, setup.plan.order))
    lines = [f"# Motion planning: {setup.model.name}, screw order {order}", "",
             f"Plan file `{setup.path}` (sha256 `{summary['source_sha256'][:12]}`); METHOD.md §8. "
             f"Step {setup.plan.step * 1000:.0f} mm, tool tip {setup.plan.tool.approach_height * 1000:.0f} mm "
             f"above the screw plane, fixed tool orientation. Both planners join the same joint "
             f"configurations; metrics are totals over the {len(setup.segments())} segments.", "",
             row("metric", PLANNER_TITLES[LINE], lambda r: f"{PLANNER_TITLES[RRT]} ({r['runs']} seeds, mean ± std)"),
             "|---|---|" + ("---|" if R else "")]
    for label, key, sc in METRIC_ROWS:
        lines.append(row(label, format_value(L[key]["mean"], sc),
                         lambda r: f"{format_value(r[key]['mean'], sc)} ± {format_value(r[key]['std'], sc)}"))
    lines += [
        row("runs solving every segment", f"{L['runs']}/{L['runs']}",
            lambda r: f"{r['runs']}/{summary['rrt_runs_attempted']}"),
        row("collision-free runs", f"{L['collision_free_runs']}/{L['runs']}",
            lambda r: f"{r['collision_free_runs']}/{r['runs']}"),
        row("repeatability: joint spread (rad)", f"{L['joint_spread']:.3g}", lambda r: f"{r['joint_spread']:.3g}"),
        row("repeatability: tool-path spread (mm)", f"{1000 * L['cart_spread']:.3g}",
            lambda r: f"{1000 * r['cart_spread']:.3g}"),
        row("same input → identical path", "yes" if L["repeatable"] else "NO",
            lambda r: ("yes" if r["same_seed_repeatable"] else "NO") + " (same seed)"),
    ]
    lines += ["", "Spread: RMS distance of the runs from their mean path, the paths resampled at equal "
              "normalised joint-space arc length, averaged over the path and the segments (straight "
              "line: two runs; RRTConnect: one run per seed). Smoothness on the velocity-limited "
              f"trajectory resampled every {setup.plan.speed.sample_dt * 1000:.0f} ms.", "",
              "## Straight-line segments", "",
              "| segment | steps | length (mm) | max joint step (deg) | max deviation at the IK points (mm) "
              "| min abs sin θ5 | min abs sin θ3 | min R1 (mm) |", "|---|---|---|---|---|---|---|---|"]
    for s in summary["segments"]:
        lines.append(f"| {s['from']} → {s['to']} | {s['steps']} | {1000 * s['cart_length']:.1f} | "
                     f"{math.degrees(s['max_joint_step']):.2f} | {1000 * s['max_waypoint_deviation']:.2e} | "
                     f"{s['sin5']:.3f} | {s['sin3']:.3f} | {1000 * s['r1']:.1f} |")
    if summary["failures"]:
        lines += ["", "## Failures", ""] + [f"- {f}" for f in summary["failures"]]
    lines += ["", "Outputs: `trajectories.parquet` (joint trajectories, both planners), `joints.png`, "
              "`paths3d.png`, `plan.rrd` (open with `rerun plan.rrd`), `metrics.json`.", ""]
    return "\n".join(lines)


# =========================================================================== CLI
@click.command(name="plan")
@click.option("--robot", default="aubo_i5", show_default=True, help="Robot name in configs/robots/ or a robot YAML.")
@click.option("--plan", "plan_path", default="configs/plans/screws.yaml", show_default=True,
              type=click.Path(dir_okay=False), help="Plan file (scene, screws, order; docs/plan.md).")
@click.option("--out", default="reports/plan/", show_default=True, type=click.Path(file_okay=False),
              help="Output folder.")
@click.option("--seeds", default=10, show_default=True, type=click.IntRange(min=1),
              help="Number of RRTConnect seeds (repeatability).")
def command(robot, plan_path, out, seeds):
    """Straight-line Cartesian planning with closed-form IK vs OMPL RRTConnect (METHOD.md §8)."""
    plan_path = Path(plan_path)
    if not plan_path.is_absolute() and not plan_path.exists():
        plan_path = catalog.project_root() / plan_path      # e.g. run outside the checkout
    summary = run_plan(robot, plan_path, out, seeds, echo=click.echo)
    click.echo(Path(out, "report.md").read_text(encoding="utf-8").split("\n\nSpread:")[0])
    tm = summary["timing"]
    rrt_ms = "" if tm["rrt_segment_s"] is None else f", RRTConnect {1000 * tm['rrt_segment_s']:.1f} ms"
    click.echo(f"\nplanning time per segment: straight line {1000 * tm['line_segment_s']:.1f} ms{rrt_ms}")
    click.echo(f"wrote {out} in {tm['run_s']:.1f} s")
    if summary["failures"]:
        click.echo(f"{len(summary['failures'])} RRTConnect run(s) failed (see report.md)", err=True)
        click.get_current_context().exit(1)
