"""AUBO-i5 planning (METHOD.md §8, issue 9) on one core: closed-form IK of 10 000 poses and
the full `pipeline plan` run on the shipped plan (10 RRTConnect seeds), with the comparison
metrics of both planners. JSON to reports/benchmarks/plan.json."""
from _common import best_time, print_table, single_core, write_json

import tempfile
import time

import numpy as np

from cobot_calib.apps.aubo.report import METRIC_ROWS, format_value
from cobot_calib.catalog import packaged
from cobot_calib.apps.aubo.run import run_plan
from cobot_calib.geometry import wrap_angle
from cobot_calib.io.models import load_model
from cobot_calib.kinematics import fk
from cobot_calib.kinematics.ik_aubo import ik

N_POSES = 10_000
SEEDS = 10
TARGETS = {"ik_10k": 1.0, "plan_run": 10.0}     # s: "well under a few seconds", "in seconds"


def ik_accuracy(model, q, res) -> dict:
    d = np.where(res.valid, np.abs(wrap_angle(res.q - q[:, None])).max(axis=-1), np.inf).min(axis=1)
    return {"solutions_per_pose": float(res.n_solutions.mean()),
            "max_pos_err_m": float(res.pos_err[res.valid].max()),
            "max_rot_err_rad": float(res.rot_err[res.valid].max()),
            "generator_found": float((d < 1e-7).mean())}


def main():
    model = load_model("aubo_i5")
    q = model.random_configurations(N_POSES, rng=2024)
    T = fk(model, q)
    with single_core(), tempfile.TemporaryDirectory() as tmp:
        t_ik = best_time(lambda: ik(model, T), repeat=5)
        t0 = time.perf_counter()
        summary = run_plan("aubo_i5", packaged("plans", "screws.yaml"), tmp, SEEDS)
        t_plan = time.perf_counter() - t0
    acc = ik_accuracy(model, q, ik(model, T))
    seconds = {"ik_10k": t_ik, "plan_run": t_plan}
    print(f"AUBO-i5, one BLAS thread: IK {1e6 * t_ik / N_POSES:.1f} µs/pose, "
          f"{acc['solutions_per_pose']:.2f} solutions/pose, max error {acc['max_pos_err_m']:.1e} m / "
          f"{acc['max_rot_err_rad']:.1e} rad, generating configuration found in "
          f"{100 * acc['generator_found']:.2f} %")
    print_table([{"case": k, "time_s": f"{v:.3f}", "target_s": f"{TARGETS[k]:.0f}",
                  "ok": "yes" if v <= TARGETS[k] else "NO"} for k, v in seconds.items()],
                ["case", "time_s", "target_s", "ok"])
    print()
    L, R = summary["line"], summary["rrt"]
    rows = [{"metric": label, "straight_line": format_value(L[k]["mean"], s),
             "rrtconnect": f"{format_value(R[k]['mean'], s)} ± {format_value(R[k]['std'], s)}"}
            for label, k, s in METRIC_ROWS]
    rows += [{"metric": "tool-path spread over runs (mm)", "straight_line": f"{1e3 * L['cart_spread']:.3g}",
              "rrtconnect": f"{1e3 * R['cart_spread']:.3g}"},
             {"metric": "planning time per segment (ms)",
              "straight_line": f"{1e3 * summary['timing']['line_segment_s']:.2f}",
              "rrtconnect": f"{1e3 * summary['timing']['rrt_segment_s']:.2f}"},
             {"metric": "same input / seed -> same path", "straight_line": str(L["repeatable"]),
              "rrtconnect": str(R["same_seed_repeatable"])}]
    print_table(rows, ["metric", "straight_line", "rrtconnect"])
    write_json("plan", {"seconds": seconds, "targets_seconds": TARGETS, "ik": acc, "seeds": SEEDS,
                        "timing": summary["timing"], "line": L, "rrt": R,
                        "met": all(seconds[k] <= v for k, v in TARGETS.items())})


if __name__ == "__main__":
    main()
