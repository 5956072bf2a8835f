"""``pipeline design``: D-optimal configurations for a session and their executable trajectory
(issue 16 item 7; docs/design.md).

:func:`design_session` is the Python API (a model and a :class:`DesignConfig` in, a
:class:`SessionDesign` out); :func:`run` is what the command does (config in; ``trajectory.csv``
(``csv`` joint log), ``configs.csv`` (``configs`` format), ``design.json`` and ``design.md``
out, both logs read back through the pipeline's joint-log reader). The maths is
:mod:`cobot_calib.identify.design`.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cobot_calib.apps.design.config import DesignConfig, load_config
from cobot_calib.errors import InputError
from cobot_calib.identify import design as D
from cobot_calib.identify.least_squares import Measurements
from cobot_calib.kinematics import tool_points
from cobot_calib.kinematics.model import RobotModel


@dataclass(frozen=True)
class SessionDesign:
    model: RobotModel
    candidates: np.ndarray         # (Nc, n)
    info: D.Information
    design: D.Design
    q: np.ndarray                  # (N, n) designed configurations in visiting order
    trajectory: D.Trajectory
    checks: dict
    coverage: np.ndarray           # (n,) of the design
    coverage_candidates: np.ndarray
    coverage_notes: list[str]
    log_det_random: float          # mean over random selections of the same size
    threshold: float


def _measurements(model: RobotModel, q: np.ndarray, kind: str) -> Measurements:
    if kind == "socket":
        return Measurements(q, socket=np.zeros(len(q), int), socket_names=("P",))
    return Measurements(q, points=tool_points(model, q).reshape(len(q), -1, 3))


def design_session(model: RobotModel, cfg: DesignConfig, threshold: float) -> SessionDesign:
    """Candidates (random within the limits: on the socket's manifold, or with the tool in the
    camera volume and the links above the floor), the D-optimal choice of ``cfg.n``
    (:func:`~cobot_calib.identify.design.d_optimal`; with ``coverage.enforce`` also
    :func:`~cobot_calib.identify.design.enforce_coverage`), the visiting order (nearest neighbour
    + 2-opt) and the trajectory with its checks."""
    rng = np.random.default_rng(cfg.seed)
    margin = cfg.margin_fraction * (model.q_max - model.q_min)
    socket = np.asarray(cfg.socket, float) if cfg.kind == "socket" else None
    try:
        if socket is not None:
            cand = D.socket_candidates(model, socket, cfg.candidates, rng, margin=margin)
        else:
            vol = cfg.camera_volume
            cand = D.volume_candidates(model, cfg.candidates, rng, vol.min, vol.max, floor_z=cfg.floor_z,
                                       margin=margin)
    except ValueError as exc:
        raise InputError(str(exc), key="socket" if socket is not None else "camera_volume",
                         expected="a socket / volume the robot reaches within its joint limits") from None
    info = D.information(model, _measurements(model, cand, cfg.kind))
    des = D.d_optimal(info, cfg.n, max_passes=cfg.max_passes)
    idx, notes = des.index, []
    if cfg.coverage.enforce:
        idx, notes = D.enforce_coverage(info, idx, cand, model.q_min, model.q_max, threshold)
        des = D.Design(idx, D.log_det(info, idx), des.log_det_greedy, des.exchanges, des.passes)
    q = cand[idx]
    v = model.v_max if model.v_max is not None else np.full(model.n_joints, 2.0)
    if cfg.trajectory.start is not None:
        start = np.asarray(cfg.trajectory.start, float)
        if start.shape != (model.n_joints,) or not model.within_limits(start)[0]:
            raise InputError("the start configuration must have one value per joint, within the limits",
                             key="trajectory.start", expected=f"{model.n_joints} angles (rad)")
        if socket is not None:   # the ball is in the socket: begin at the design point nearest to it
            start = q[int(np.argmin(D.move_times(np.vstack([start[None], q]), v)[0, 1:]))]
    else:
        start = q[0]
    box = None if socket is not None else (cfg.camera_volume.min, cfg.camera_volume.max)
    blocked = None if box is None else D.blocked_moves(model, start, q, box[0], box[1], cfg.floor_z)
    q = q[D.path_order(start, q, v, blocked=blocked)]
    tc = cfg.trajectory
    traj = D.trajectory(model, start, q, speed_fraction=tc.speed_fraction, stop_s=tc.stop_s, rate=tc.rate_hz,
                        socket=socket, v_max=v)
    checks = D.trajectory_checks(model, traj, v_max=v, socket=socket, box=box,
                                 floor_z=cfg.floor_z if socket is None else None)
    rand = [D.log_det(info, rng.choice(len(cand), cfg.n, replace=False)) for _ in range(5)]
    return SessionDesign(model, cand, info, des, q, traj, checks, D.coverage(q, model),
                         D.coverage(cand, model), notes, float(np.mean(rand)), threshold)


def warnings_of(s: SessionDesign) -> list[str]:
    """What makes the design unfit to run or to calibrate (exit 1)."""
    c, names, out = s.checks, s.model.joint_names, []
    if not c["within_limits"]:
        out.append(f"the trajectory leaves the joint limits by {c['limit_violation']:.3g}")
    if not c["within_velocity"]:
        out.append(f"peak joint speed {c['peak_speed_fraction']:.2f} × the maximum velocity")
    if c.get("samples_outside_volume"):
        out.append(f"{c['samples_outside_volume']} trajectory samples put the tool outside the camera volume "
                   "or a link below the floor on straight joint moves between configurations the order could not "
                   "avoid (widen the volume, or add via configurations)")
    poor = [f"{names[j]} {100 * f:.0f} %" for j, f in enumerate(s.coverage) if f < s.threshold - 1e-12]
    if poor:
        out.append(f"joint coverage below {100 * s.threshold:.0f} % (the rule of `pipeline check`): "
                   + ", ".join(poor) + "; the candidates reach "
                   + ", ".join(f"{100 * f:.0f} %" for f in s.coverage_candidates))
    return out


def summary(s: SessionDesign, cfg: DesignConfig) -> dict:
    d = s.design
    return {
        "robot": s.model.name, "kind": cfg.kind, "n": len(s.q), "candidates": len(s.candidates),
        "seed": cfg.seed, "socket_m": list(cfg.socket) if cfg.socket else None,
        "parameters": s.info.names,
        "log_det": d.log_det, "log_det_greedy": d.log_det_greedy, "log_det_random_mean": s.log_det_random,
        "exchanges": d.exchanges, "passes": d.passes,
        "variance_ratio_per_parameter_vs_random": float(np.exp(-(d.log_det - s.log_det_random) / len(s.info.names))),
        "coverage": dict(zip(s.model.joint_names, map(float, s.coverage))),
        "coverage_candidates": dict(zip(s.model.joint_names, map(float, s.coverage_candidates))),
        "coverage_threshold": s.threshold, "coverage_notes": s.coverage_notes,
        "trajectory": s.checks, "warnings": warnings_of(s),
    }


def _markdown(sm: dict) -> str:
    t = sm["trajectory"]
    lines = [f"# Experiment design: {sm['robot']}, {sm['kind']}", "",
             f"{sm['n']} D-optimal configurations of {sm['candidates']} candidates (seed {sm['seed']})"
             + (f" at the socket {sm['socket_m']} m" if sm["socket_m"] else "") + ".", "",
             "| quantity | value |", "|---|---|",
             f"| log det (scaled Fisher matrix, {len(sm['parameters'])} unknowns) | {sm['log_det']:.2f} |",
             f"| log det, greedy only | {sm['log_det_greedy']:.2f} |",
             f"| log det, random selections (mean of 5) | {sm['log_det_random_mean']:.2f} |",
             f"| geometric-mean variance vs random | ×{sm['variance_ratio_per_parameter_vs_random']:.3f} |",
             f"| trajectory | {t['duration_s']:.1f} s, {t['samples']} samples |",
             f"| peak joint speed / max velocity | {t['peak_speed_fraction']:.3f} |",
             f"| worst joint-limit violation | {t['limit_violation']:.3g} |"]
    if "ball_distance_max_m" in t:
        lines.append(f"| ball distance from the socket on the manifold moves (max) | {t['ball_distance_max_m']:.2g} m |")
        lines.append(f"| moves that leave the socket (take the ball out) | {len(t['free_moves'])} |")
    if "samples_outside_volume" in t:
        lines.append(f"| samples outside the camera volume / below the floor | {t['samples_outside_volume']} |")
    lines += ["", "| joint | design coverage | candidates |", "|---|---|---|"]
    for j, f in sm["coverage"].items():
        lines.append(f"| {j} | {100 * f:.0f} % | {100 * sm['coverage_candidates'][j]:.0f} % |")
    if sm["trajectory"].get("free_moves"):
        lines += ["", "Moves between components of the self-motion manifold (the ball leaves the socket; "
                  "take it out, let the robot move, put it back): "
                  + ", ".join(f"{a:.1f}–{b:.1f} s" for a, b in sm["trajectory"]["free_moves"])]
    lines += [""] + [f"- warning: {w}" for w in sm["warnings"]]
    return "\n".join(lines) + "\n"


def run(config_path: str | Path, out: str | Path, *, n: int | None = None, candidates: int | None = None,
        seed: int | None = None) -> dict:
    """Read the config, design, write ``out``/``trajectory.csv``, ``configs.csv``,
    ``design.json``, ``design.md``; read both joint files back through
    :func:`cobot_calib.io.joint_logs.read_joint_log` (their round trip is in the summary)."""
    from cobot_calib.io.files import atomic_write_text
    from cobot_calib.io.joint_log_writer import write_joint_csv
    from cobot_calib.io.joint_logs import read_joint_log
    from cobot_calib.io.models import load_model
    from cobot_calib.report.check import COVERAGE_THRESHOLD

    cfg = load_config(config_path)
    upd = {k: v for k, v in (("n", n), ("candidates", candidates), ("seed", seed)) if v is not None}
    if upd:
        cfg = DesignConfig.model_validate({**cfg.model_dump(), **upd})
    model = load_model(cfg.robot)
    if cfg.tool is not None:
        model = model.with_tool_points(np.asarray(cfg.tool, float))
    elif cfg.kind == "socket" and model.n_tool_points != 1:
        raise InputError("kind socket: the robot has several tool points; give the ball as 'tool: [[x, y, z]]'",
                         file=config_path, key="tool")
    threshold = cfg.coverage.threshold if cfg.coverage.threshold is not None else COVERAGE_THRESHOLD
    s = design_session(model, cfg, threshold)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    names = list(model.joint_names)
    traj_path = write_joint_csv(out / "trajectory.csv", s.trajectory.t, s.trajectory.q, names)
    cfg_path = out / "configs.csv"
    atomic_write_text(cfg_path, "".join(",".join(f"{x:.9f}" for x in row) + "\n" for row in s.q))
    limits = (model.q_min, model.q_max, model.prismatic)
    back_t = read_joint_log(traj_path, "csv", joints=names, limits=limits)
    back_c = read_joint_log(cfg_path, "configs", joints=names, limits=limits)
    sm = summary(s, cfg)
    sm["read_back_max_error"] = float(max(np.abs(back_t.q - s.trajectory.q).max(), np.abs(back_c.q - s.q).max()))
    sm["files"] = {"trajectory": str(traj_path), "configs": str(cfg_path)}
    atomic_write_text(out / "design.json", json.dumps(sm, indent=2))
    atomic_write_text(out / "design.md", _markdown(sm))
    t = sm["trajectory"]
    text = (f"{sm['kind']}: {sm['n']} of {sm['candidates']} configurations, log det {sm['log_det']:.2f} "
            f"(random {sm['log_det_random_mean']:.2f}); trajectory {t['duration_s']:.0f} s, peak speed "
            f"{t['peak_speed_fraction']:.2f} × v_max; wrote {traj_path}, {cfg_path}, design.json, design.md")
    return {**sm, "text": text}
