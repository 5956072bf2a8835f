"""Clock-sync accuracy on simulated sessions (issue 4): offset error ≤ 1 ms and drift error
≤ 5 ppm against the simulator's truth (``raw/_truth/sessions/<name>.yaml``, convention
``t_robot = offset + (1 + drift) · t_mocap``).

The simulator (configs/simulation.yaml, default preset; sphere sessions off — they have no
mocap) writes the C, R and G sessions of a few seeds into a temporary folder; each is read
with the pipeline's readers (Motive CSV, joint log) and synchronised by
:func:`cobot_calib.stages.sync.estimate_clock` on the tool rigid body vs nominal FK of the
session's tool point. ``--small`` uses the small preset, ``--raw DIR`` keeps the data.
"""
from _common import print_table, single_core, write_json

import argparse
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cobot_calib.catalog import packaged
from cobot_calib.config import SessionFile, load_yaml
from cobot_calib.io.joint_logs import read_joints
from cobot_calib.io.motive import MotiveTake, read_mocap
from cobot_calib.kinematics import RobotModel
from cobot_calib.io.models import load_model
from cobot_calib.simulate.config import load_simulation_config
from cobot_calib.simulate.sessions import simulate_all
from cobot_calib.simulate.truth import Truth, load_truth
from cobot_calib.stages.sync import estimate_clock

TARGETS = {"offset_ms": 1.0, "drift_ppm": 5.0}
MOCAP_SESSIONS = ("circles", "rsa", "grid")


@dataclass
class Session:
    """One simulated mocap session as the pipeline reads it, with its truth."""

    seed: int
    name: str
    spec: SessionFile
    take: MotiveTake
    t_robot: np.ndarray
    q: np.ndarray
    model: RobotModel           # nominal robot, tool point = session.yaml's tool
    truth: Truth


def simulate(raw: Path, seed: int, small: bool) -> Truth:
    cfg = load_simulation_config(packaged("simulation.yaml"), ["small"] if small else [], seed)
    cfg = cfg.model_copy(update={"sphere": cfg.sphere.model_copy(update={"enabled": False}), "workers": 2})
    simulate_all(cfg, raw)
    return load_truth(raw)


def simulated_sessions(seeds, small: bool = False, raw: Path | None = None):
    """Yield :class:`Session` for every mocap session of every seed (generated on the fly
    into ``raw/seed<k>`` or a temporary folder)."""
    with tempfile.TemporaryDirectory(prefix="bench_sim_") as tmp:
        root = Path(raw) if raw else Path(tmp)
        for seed in seeds:
            folder = root / f"seed{seed}"
            truth = load_truth(folder) if (folder / "_truth" / "world.yaml").exists() else simulate(folder, seed, small)
            for name in MOCAP_SESSIONS:
                spec = load_yaml(SessionFile, folder / name / "session.yaml")
                model = load_model(spec.robot)
                model = model.with_tool_points([spec.tool]) if spec.tool is not None else model
                take = read_mocap(spec.mocap, folder / name)
                log = read_joints(spec.joints, folder / name, model.joint_names)
                yield Session(seed, name, spec, take, log.time, log.q, model, truth)


def parse_args(doc: str) -> argparse.Namespace:
    """The options of the simulated-session benchmarks (seeds, preset, data folder)."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[20240514, 1, 2])
    ap.add_argument("--small", action="store_true", help="small preset (a few seconds per session)")
    ap.add_argument("--raw", type=Path, default=None, help="keep / reuse the simulated data here")
    return ap.parse_args()


def finish(name: str, title: str, rows: list[dict], verdict: str, met: bool, payload: dict,
           args: argparse.Namespace) -> None:
    """Print the table and the verdict line; write ``reports/benchmarks/<name>.json``."""
    print(title)
    print_table(rows, list(rows[0]))
    print(f"{verdict}: {'met' if met else 'NOT MET'}")
    write_json(name, {**payload, "met": met, "preset": "small" if args.small else "default",
                      "seeds": args.seeds})


def main():
    args = parse_args(__doc__)
    rows, results = [], []
    with single_core():
        for s in simulated_sessions(args.seeds, args.small, args.raw):
            body = s.take.rigid_body(s.spec.mocap.tool_body)
            t0 = time.perf_counter()
            res = estimate_clock(s.take.time, body.position, s.t_robot, s.q, s.model)
            dt = time.perf_counter() - t0
            true = s.truth.sessions[s.name]["clock"]
            e_off = 1e3 * (res.offset - true["offset"])
            e_drift = 1e6 * (res.drift - true["drift"])
            results.append({"seed": s.seed, "session": s.name, "duration_s": float(s.take.time[-1]),
                            "offset_true_s": true["offset"], "drift_true_ppm": 1e6 * true["drift"],
                            "offset_error_ms": e_off, "drift_error_ppm": e_drift,
                            "offset_std_ms": 1e3 * res.offset_std, "drift_std_ppm": 1e6 * res.drift_std,
                            "peak_correlation": res.peak_correlation, "correlation": res.correlation,
                            "ok": res.ok, "warnings": list(res.warnings), "seconds": dt})
            rows.append({"seed": s.seed, "session": s.name, "duration_s": f"{s.take.time[-1]:.0f}",
                         "offset_s": f"{true['offset']:.4f}", "drift_ppm": f"{1e6 * true['drift']:+.1f}",
                         "err_offset_ms": f"{e_off:+.4f}", "err_drift_ppm": f"{e_drift:+.3f}",
                         "1σ_ms": f"{1e3 * res.offset_std:.4f}", "1σ_ppm": f"{1e6 * res.drift_std:.3f}",
                         "corr": f"{res.correlation:.5f}", "ok": "yes" if res.ok else "NO",
                         "time_s": f"{dt:.2f}"})
    worst_off = max(abs(r["offset_error_ms"]) for r in results)
    worst_drift = max(abs(r["drift_error_ppm"]) for r in results)
    met = worst_off <= TARGETS["offset_ms"] and worst_drift <= TARGETS["drift_ppm"] and all(r["ok"] for r in results)
    finish("sync", f"Clock sync on {len(results)} simulated sessions (t_robot = offset + (1 + drift) · t_mocap)",
           rows, f"worst |offset error| {worst_off:.4f} ms (target {TARGETS['offset_ms']} ms), "
                 f"worst |drift error| {worst_drift:.3f} ppm (target {TARGETS['drift_ppm']} ppm)", met,
           {"targets": TARGETS, "sessions": results, "worst_offset_error_ms": worst_off,
            "worst_drift_error_ppm": worst_drift}, args)


if __name__ == "__main__":
    main()
