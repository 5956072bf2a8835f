"""Simulated recording sessions: compose world, motion, clocks and mocap, write the raw
session folders (DESIGN.md §4) and the ground truth (:mod:`cobot_calib.simulate.truth`).

Session names: ``circles`` (C), ``rsa`` (R), ``grid`` (G) — OptiTrack take + joint log —
and ``sph_<P>_r<k>`` (sphere sessions: joint log only). Each session draws from its own
random stream ``SeedSequence([seed, crc32(name)])``, so a session does not change when
others are added or removed.
"""
from __future__ import annotations

import shutil
import time
import zlib
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from datetime import datetime, timedelta
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from cobot_calib.config import PipelineFile, SessionFile
from cobot_calib.geometry import transform_points
from cobot_calib.io.joint_log_writer import write_joint_csv, write_joint_rosbag
from cobot_calib.io.motive_writer import TakeInfo, write_motive_csv
from cobot_calib.kinematics import RobotModel, tool_points
from cobot_calib.kinematics.gravity import commanded_joints
from cobot_calib.io.models import load_model, write_model_yaml
from cobot_calib.simulate import clocks, mocap, motions, truth
from cobot_calib.simulate.config import SimulationConfig
from cobot_calib.simulate.world import BASE_MARKERS, World, build_world, static_base_pose, sway_motion

WORLD_STREAM = 0
MOCAP_KINDS = {"circles": "circle", "rsa": "random", "grid": "grid"}
SIMULATED_HEADER = "# Simulated session"     # first line of every session.yaml we write


@dataclass(frozen=True)
class SessionSpec:
    name: str
    kind: str                   # circle | random | grid | sphere
    point: str | None = None
    repetition: int | None = None


@dataclass(frozen=True)
class SessionResult:
    name: str
    kind: str
    duration_s: float
    bytes: int
    seconds: float


def session_specs(cfg: SimulationConfig) -> list[SessionSpec]:
    """The sessions the configuration asks for, in writing order."""
    specs = [SessionSpec(name, kind) for name, kind in MOCAP_KINDS.items()
             if getattr(cfg, {"circles": "circles", "rsa": "random", "grid": "grid"}[name]).enabled]
    if cfg.sphere.enabled:
        specs += [SessionSpec(f"sph_{p}_r{r}", "sphere", p, r)
                  for p in cfg.sphere.points for r in range(1, cfg.sphere.repetitions + 1)]
    return specs


def rng_for(seed: int, name: str) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, zlib.crc32(name.encode())]))


def make_world(cfg: SimulationConfig) -> World:
    nominal = load_model(cfg.robot)
    return build_world(nominal, cfg, np.random.default_rng(np.random.SeedSequence([cfg.seed, WORLD_STREAM])))


def _dir_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


# --------------------------------------------------------------------------- robot log
def write_robot_log(folder: Path, cfg: SimulationConfig, model: RobotModel, t_robot: np.ndarray,
                    q: np.ndarray, rng: np.random.Generator) -> tuple[dict, dict]:
    """Encoder noise, dropped samples, joint log file(s). Returns the ``joints`` entry of
    session.yaml and the truth facts."""
    log = cfg.robot_log
    keep = clocks.drop_samples(len(t_robot), float(t_robot[-1] - t_robot[0]), log.dropped_per_minute, rng)
    qn = clocks.encoder_noise(q, log.encoder_noise_rad, rng)[keep]
    tk = t_robot[keep]
    names = model.joint_names
    entries = []
    for fmt in log.formats:
        if fmt == "csv":
            write_joint_csv(folder / "joints.csv", tk, qn, names, decimals=log.decimals)
            entries.append({"file": "joints.csv", "format": "csv"})
        else:
            write_joint_rosbag(folder / "joints_bag", tk, qn, names, topic=log.topic)
            entries.append({"file": "joints_bag", "format": "rosbag", "topic": log.topic})
    facts = {"robot_samples": int(len(t_robot)), "robot_samples_written": int(keep.sum()),
             "robot_first_time": float(tk[0]), "robot_last_time": float(tk[-1]),
             "robot_rate": log.rate, "encoder_noise_rad": log.encoder_noise_rad}
    return entries[0], facts


def _clock_truth(clock: clocks.RobotClock) -> dict:
    return {"offset": clock.offset, "drift": clock.drift,
            "definition": "t_robot = offset + (1 + drift) * t_mocap"}


def _write_session_yaml(folder: Path, data: dict, cfg: SimulationConfig, name: str) -> None:
    SessionFile.model_validate(data)                    # the contract, checked at the source
    header = (f"{SIMULATED_HEADER} '{name}' (pipeline simulate, seed {cfg.seed}).\n"
              "# Ground truth in ../_truth/ (never read by the pipeline).\n")
    truth.write_yaml(folder / "session.yaml", data, header)


# --------------------------------------------------------------------------- mocap sessions
def _plan(world: World, cfg: SimulationConfig, spec: SessionSpec, rng):
    pre, post = cfg.mocap.pre_roll_s, cfg.mocap.post_roll_s
    tool_model = world.nominal.with_tool_points(world.pivot_nominal)
    if spec.kind == "circle":
        return motions.circles_plan(world.nominal, cfg.circles, pre, post)
    if spec.kind == "random":
        return motions.random_plan(tool_model, cfg.random, cfg.circles.home, rng, pre, post)
    return motions.grid_plan(tool_model, cfg.grid, cfg.circles.home, pre, post)[0]


def simulate_mocap_session(cfg: SimulationConfig, raw: Path, spec: SessionSpec, index: int) -> SessionResult:
    """One OptiTrack session (C, R or G): plan → mocap frames → sway → markers → Motive CSV;
    the robot log of the same motion on the robot clock; truth."""
    started = time.perf_counter()
    world = make_world(cfg)
    rng = rng_for(cfg.seed, spec.name)
    folder = raw / spec.name
    folder.mkdir(parents=True, exist_ok=True)
    plan = _plan(world, cfg, spec, rng)
    clock = clocks.draw_clock(cfg.robot_log, rng)
    T0 = static_base_pose(cfg, rng)
    rate = cfg.mocap.rate
    n_frames = int(np.ceil(plan.end * rate)) + 1
    frames = np.arange(n_frames)
    t_m = frames / rate
    q_m = motions.evaluate(plan, t_m)
    T_world_base = T0 @ sway_motion(world.true, q_m, rate, cfg.sway, rng)
    tool_base = tool_points(world.true.replace(T_world_base=np.eye(4)), q_m, world.tool_markers_true)
    tool_world = transform_points(T_world_base[:, None], tool_base)
    base_world = transform_points(T_world_base[:, None], world.base_markers[None])
    occ = cfg.mocap.occlusion
    blocks = mocap.block_spans(n_frames, len(world.base_body.marker_names), occ.base_block_rate,
                               occ.base_block_markers, occ.base_block_duration_s, rate, rng)
    rbs, markers, events = mocap.simulate_take(
        [world.base_body, world.tool_body], [base_world, tool_world],
        [occ.base_rate, occ.tool_rate], cfg.mocap, rng, T0[:3, 3], blocks=[blocks, []])
    start = datetime.fromisoformat(cfg.mocap.capture_start) + timedelta(minutes=7 * index)
    info = TakeInfo(take_name=f"Take {start:%Y-%m-%d %I.%M.%S %p}", capture_start=start,
                    capture_start_frame=int(rng.integers(10_000, 900_000)), frame_rate=rate,
                    time_phase_ms=float(rng.uniform(0.0, 1.0)))
    write_motive_csv(folder / "mocap.csv", info, rbs, markers, length_units=cfg.mocap.length_units,
                     decimals=cfg.mocap.decimals, float32=cfg.mocap.float32,
                     quality_statistics=cfg.mocap.quality_statistics,
                     eol="\r\n" if cfg.mocap.line_ending == "crlf" else "\n")
    lead = rng.uniform(*cfg.robot_log.start_lead_s)
    t_r = clocks.robot_sample_times(clock, -lead, t_m[-1] + lead, cfg.robot_log.rate)
    q_r = motions.evaluate(plan, clock.to_mocap(t_r))
    joints, log_facts = write_robot_log(folder, cfg, world.nominal, t_r, commanded_joints(world.true, q_r), rng)
    sdir = raw / truth.TRUTH_DIR / "sessions"
    truth.write_parquet(sdir / f"{spec.name}_base_pose.parquet",
                        truth.base_pose_frame(frames, t_m, T_world_base, q_m, world.nominal.joint_names),
                        {"t_mocap": "s", "q[xyzw]": "1", "x": "m", "y": "m", "z": "m",
                         **{n: "m" if p else "rad" for n, p in zip(world.nominal.joint_names, world.nominal.prismatic)}})
    ev = pd.DataFrame([e.__dict__ for e in events], columns=["kind", "marker", "frame_start", "frame_end", "other"])
    truth.write_parquet(sdir / f"{spec.name}_events.parquet", ev.astype({"frame_start": int, "frame_end": int}),
                        {"frame_start": "frame", "frame_end": "frame (exclusive)"})
    counts = ev["kind"].value_counts().to_dict()
    truth.write_yaml(sdir / f"{spec.name}.yaml", {
        "name": spec.name, "kind": spec.kind, "clock": _clock_truth(clock),
        "mocap_frames": n_frames, "mocap_rate": rate, "mocap_time_phase_ms": info.time_phase_ms,
        "duration_s": float(t_m[-1]), **log_facts, "T_world_base_static": T0,
        "stops": plan.stops, "events": {k: int(v) for k, v in counts.items()}})
    _write_session_yaml(folder, {
        "robot": cfg.robot, "kind": spec.kind, "tool": np.round(world.pivot_nominal, 12), "joints": joints,
        "mocap": {"file": "mocap.csv", "up_axis": cfg.mocap.up_axis, "tool_body": world.tool_body.name,
                  "base_markers": dict(zip(BASE_MARKERS, world.base_body.marker_names)),
                  "base_body": world.base_body.name},
        "description": f"{spec.kind} motion, OptiTrack {rate:g} Hz + robot log {cfg.robot_log.rate:g} Hz"}, cfg, spec.name)
    return SessionResult(spec.name, spec.kind, float(t_m[-1]), _dir_bytes(folder), time.perf_counter() - started)


# --------------------------------------------------------------------------- sphere sessions
def sphere_start(world: World, cfg: SimulationConfig, socket: np.ndarray, rng, attempts: int = 20) -> np.ndarray:
    """A configuration holding the true ball in ``socket``: DLS IK from the seed pose plus a
    random spread (redrawn until IK converges)."""
    model = world.true.with_tool_points(world.ball_true)
    seed = np.asarray(cfg.sphere.seed_configuration, float)
    for _ in range(attempts):
        q0 = np.clip(seed + rng.normal(0.0, cfg.sphere.start_spread_rad, seed.shape), model.q_min, model.q_max)
        q, ok = motions.ik_position(model, socket[None], q0[None])
        if ok[0]:
            return q[0]
    raise ValueError(f"socket {socket.tolist()} is not reachable with the ball tool")


def simulate_sphere_sessions(cfg: SimulationConfig, raw: Path, specs: list[SessionSpec]) -> list[SessionResult]:
    """All sphere sessions, integrated in lockstep (one batched null-space integration), then
    each resampled to its own robot clock and written."""
    started = time.perf_counter()
    world = make_world(cfg)
    model = world.true.with_tool_points(world.ball_true)
    rngs = [rng_for(cfg.seed, s.name) for s in specs]
    sockets = np.array([world.sockets[s.point] for s in specs])
    q0 = np.array([sphere_start(world, cfg, p, r) for p, r in zip(sockets, rngs)])
    t, q, target = motions.sphere_self_motion(model, sockets, q0, cfg.sphere, rngs)
    shared = (time.perf_counter() - started) / max(len(specs), 1)
    results = []
    for b, (spec, rng) in enumerate(zip(specs, rngs)):
        t0 = time.perf_counter()
        folder = raw / spec.name
        folder.mkdir(parents=True, exist_ok=True)
        clock = clocks.draw_clock(cfg.robot_log, rng)
        lead = rng.uniform(*cfg.robot_log.start_lead_s)
        t_r = clocks.robot_sample_times(clock, -lead, t[-1] + lead, cfg.robot_log.rate)
        q_r = motions.resample_self_motion(model, t, q[b], target[b], clock.to_mocap(t_r))
        joints, log_facts = write_robot_log(folder, cfg, world.nominal, t_r, commanded_joints(world.true, q_r), rng)
        truth.write_yaml(raw / truth.TRUTH_DIR / "sessions" / f"{spec.name}.yaml", {
            "name": spec.name, "kind": "sphere", "point": spec.point, "repetition": spec.repetition,
            "clock": _clock_truth(clock), "duration_s": float(t[-1]), **log_facts,
            "socket": world.sockets[spec.point], "socket_play_sigma": cfg.sphere.socket_play_sigma,
            "start_configuration": q0[b]})
        _write_session_yaml(folder, {
            "robot": cfg.robot, "kind": "sphere", "point": spec.point, "repetition": spec.repetition,
            "tool": np.round(world.ball_nominal, 12), "joints": joints,
            "description": f"ball in socket {spec.point}, null-space self-motion, robot log "
                           f"{cfg.robot_log.rate:g} Hz"}, cfg, spec.name)
        results.append(SessionResult(spec.name, "sphere", float(t[-1]), _dir_bytes(folder),
                                     shared + time.perf_counter() - t0))
    return results


# --------------------------------------------------------------------------- truth + driver
def write_world_truth(cfg: SimulationConfig, raw: Path) -> None:
    """``_truth/model.yaml`` and ``_truth/world.yaml``."""
    world = make_world(cfg)
    root = raw / truth.TRUTH_DIR
    pts = np.vstack([world.pivot_true, world.ball_true, world.tool_markers_true])
    write_model_yaml(world.true.with_tool_points(pts), root / "model.yaml",
                     source={"simulation_seed": cfg.seed,
                             "tool_points": "pivot (tool rigid-body origin), ball, tool markers 1..k"})
    bodies = {rb.name: {"markers": list(rb.marker_names), "layout": rb.layout, "T_parent_body": rb.T_parent_body,
                        "parent": "flange" if rb is world.tool_body else "base"}
              for rb in (world.tool_body, world.base_body)}
    truth.write_yaml(root / "world.yaml", {
        "seed": cfg.seed, "units": "m, rad; points in the base frame unless noted",
        "sockets": world.sockets,
        "socket_distances": [{"points": list(k), "value": v} for k, v in world.socket_distances.items()],
        "base_markers": dict(zip(BASE_MARKERS, world.base_markers)), "b": world.b,
        "hole_spacing": cfg.base.hole_spacing,
        "tool": {"frame": "flange (DH frame n)", "markers_nominal": world.tool_markers_nominal,
                 "markers_true": world.tool_markers_true, "pivot_nominal": world.pivot_nominal,
                 "pivot_true": world.pivot_true, "ball_nominal": world.ball_nominal,
                 "ball_true": world.ball_true},
        "rigid_bodies": bodies, "T_world_base_nominal": world.T_world_base_nominal,
        "up_axis": cfg.mocap.up_axis}, "# Ground truth of the simulated world (see cobot_calib/simulate/truth.py).\n")


def _run_mocap(args):
    return [simulate_mocap_session(*args)]


def _run_sphere(args):
    return simulate_sphere_sessions(*args)


def clear_previous_simulation(raw: Path) -> list[str]:
    """Remove what an earlier ``pipeline simulate`` wrote into ``raw`` (its ``_truth`` and the
    session folders whose session.yaml carries the simulator's header), so truth and sessions
    always belong to one run. Recordings of a lab are never touched. Returns the removed names."""
    removed = []
    for yml in sorted(raw.glob("*/session.yaml")):
        with open(yml, encoding="utf-8") as fh:
            if fh.readline().startswith(SIMULATED_HEADER):
                shutil.rmtree(yml.parent)
                removed.append(yml.parent.name)
    shutil.rmtree(raw / truth.TRUTH_DIR, ignore_errors=True)
    return removed


def simulate_all(cfg: SimulationConfig, raw: str | Path,
                 progress: Callable[[SessionResult], None] | None = None) -> list[SessionResult]:
    """Write every configured session and the truth into ``raw``; ``progress`` is called
    once per finished session. A previous simulation in ``raw`` is replaced
    (:func:`clear_previous_simulation`). With ``cfg.workers > 1`` the jobs run in processes
    (the outputs do not depend on it)."""
    raw = Path(raw)
    raw.mkdir(parents=True, exist_ok=True)
    clear_previous_simulation(raw)
    write_world_truth(cfg, raw)
    specs = session_specs(cfg)
    jobs = [(_run_mocap, (cfg, raw, s, i)) for i, s in enumerate(specs) if s.kind != "sphere"]
    sphere = [s for s in specs if s.kind == "sphere"]
    if sphere:
        jobs.insert(0, (_run_sphere, (cfg, raw, sphere)))
    results = []
    if cfg.workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(max_workers=min(cfg.workers, len(jobs))) as pool:
            futures = [pool.submit(fn, args) for fn, args in jobs]
            for fut in futures:
                for res in fut.result():
                    results.append(res)
                    if progress:
                        progress(res)
    else:
        for fn, args in jobs:
            for res in fn(args):
                results.append(res)
                if progress:
                    progress(res)
    return results


# --------------------------------------------------------------------------- pipeline.yaml
def default_pipeline_config(cfg: SimulationConfig) -> dict:
    """The default ``configs/pipeline.yaml`` for the simulated sessions (DESIGN.md §5): P1…
    (closed chain per socket), Pall (all sockets + the known socket distances), RSA (mocap),
    GEO (geometric), validated on RSA, the grid and the full sphere data set Pall (the thesis's
    Table 4.4 layout: every model on every socket)."""
    world_sockets = {k: np.asarray(v, float) for k, v in cfg.sphere.points.items()}
    reps = range(1, cfg.sphere.repetitions + 1)
    datasets = {p: {"method": "closed_chain", "sessions": [f"sph_{p}_r{r}" for r in reps],
                    "repeat_by": "repetition"} for p in cfg.sphere.points}
    names = sorted(world_sockets)
    distances = [{"points": [a, c], "value": round(float(np.linalg.norm(world_sockets[a] - world_sockets[c])), 9)}
                 for i, a in enumerate(names) for c in names[i + 1:]]
    datasets["Pall"] = {"method": "closed_chain",
                        "sessions": [s for p in cfg.sphere.points for s in datasets[p]["sessions"]],
                        "repeat_by": "repetition", "distances": distances}
    datasets["RSA"] = {"method": "mocap", "sessions": ["rsa"]}
    datasets["GEO"] = {"method": "geometric", "sessions": ["circles"]}
    data = {"robot": cfg.robot, "datasets": datasets, "validation": ["RSA", "grid", "Pall"]}
    PipelineFile.model_validate(data)
    return data


def pipeline_config_text(cfg: SimulationConfig, source: str = "configs/simulation.yaml") -> str:
    """``configs/pipeline.yaml`` as text (flow-style lists, distances in m)."""
    data = default_pipeline_config(cfg)
    lines = ["# Default pipeline config (DESIGN.md §5) for the recordings of `pipeline simulate`.",
             f"# Generated from {source} (seed {cfg.seed}) by",
             "#   pipeline simulate --config configs/simulation.yaml --pipeline-config configs/pipeline.yaml",
             "# The socket distances are the simulator's true ones (m); a test checks them.",
             f"robot: {data['robot']}", "datasets:"]
    for name, ds in data["datasets"].items():
        lines.append(f"  {name}:")
        for key, val in ds.items():
            if key == "distances":
                lines.append("    distances:")
                lines += [f"      - {{points: [{d['points'][0]}, {d['points'][1]}], value: {d['value']!r}}}"
                          for d in val]
            else:
                lines.append(f"    {key}: {'[' + ', '.join(val) + ']' if isinstance(val, list) else val}")
    lines.append(f"validation: [{', '.join(data['validation'])}]")
    return "\n".join(lines) + "\n"
