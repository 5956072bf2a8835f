"""The two planners over the screw sequence (METHOD.md §8): the set-up they share (robot with
tool, scene, targets, speeds; :func:`make_setup`), the straight line with closed-form IK
(:func:`plan_straight`) and RRTConnect between the same joint configurations
(:func:`plan_rrt`). Each run is a :class:`Trajectory` of densified, time-stamped, measured
segments."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cobot_calib.catalog import Catalog
from cobot_calib.apps.aubo.collision import LinkSamples, Scene, in_collision, link_samples
from cobot_calib.apps.aubo.plan_file import PlanFile, tool_rotation, with_tool
from cobot_calib.apps.aubo.rrt import rrt_connect
from cobot_calib.apps.aubo.straight_line import LinePath, Unreachable, format_mm, plan_line, solve_waypoint
from cobot_calib.apps.aubo.trajectory import densify, segment_metrics, time_law
from cobot_calib.config import load_yaml
from cobot_calib.errors import InputError
from cobot_calib.io.models import load_model
from cobot_calib.kinematics.fk import fk
from cobot_calib.kinematics.ik_aubo import check_structure
from cobot_calib.kinematics.model import RobotModel

LINE, RRT = "line", "rrt"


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

    def concatenated(self) -> tuple[np.ndarray, np.ndarray, list[float]]:
        """Segments back to back in time: ``(t, q, segment end times)``."""
        ts, qs, ends, t0 = [], [], [], 0.0
        for t, q in zip(self.t, self.q):
            ts.append(t + t0)
            qs.append(q)
            t0 += t[-1]
            ends.append(t0)
        return np.concatenate(ts), np.concatenate(qs), ends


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
    robot_file = Catalog.default().robot_config(robot)
    base = load_model(robot_file)
    try:
        check_structure(base)
    except ValueError as exc:
        raise InputError(str(exc), file=robot_file,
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
                             f"(tool tip {format_mm(setup.targets[k])})", file=setup.path, key=f"screws.{k}",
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
