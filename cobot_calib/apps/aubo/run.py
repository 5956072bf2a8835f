"""Run the planning comparison end to end (``pipeline plan``): both planners on the plan
file's screw sequence, the metrics, and every output file (:func:`run_plan`)."""
from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path
from typing import Callable

import numpy as np

from cobot_calib.apps.aubo.planners import LINE, RRT, PlanSetup, Trajectory, make_setup, plan_rrt, plan_straight
from cobot_calib.apps.aubo.recording import write_rrd
from cobot_calib.apps.aubo.report import plot_joints, plot_paths, report_markdown
from cobot_calib.apps.aubo.results import write_trajectories
from cobot_calib.apps.aubo.straight_line import LinePath
from cobot_calib.apps.aubo.trajectory import arclength_resample, segment_deviation, spread
from cobot_calib.io.files import atomic_write_text
from cobot_calib.kinematics.fk import fk
from cobot_calib.kinematics.ik_aubo import singularity_measures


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
