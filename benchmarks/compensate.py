"""Compensation speed and accuracy on one core (issue 16 deliverable 2): 10 000 Panda targets
solved on a calibrated model (the simulator's DH error scale: 0.5 mm, 0.05°) with the batched
DLS / LM inverse kinematics of ``cobot_calib.kinematics.ik``.

Cases (full pose targets: position of the Franka Hand TCP and orientation of the tool frame):
- ``program``: a joint program taught with the nominal model, corrected so that the
  calibrated robot reaches the nominal poses (``correct_program``; seeds = the program). Poses
  the nominal reaches at a workspace fold may be out of the calibrated robot's reach: counted.
- ``targets_seeded``: targets reachable by construction (calibrated FK of random
  configurations), seeded 0.05 rad off the truth (a nominal controller's IK, a previous way
  point).
- ``targets_unseeded``: the same targets without any seed (the solver's own starts and
  restarts).
- ``position_only``: the seeded targets without orientation (4-D self-motion).
Target: every reachable target solved to ≤ 1e-6 m / 1e-5 rad, ≤ 2 s per case on one core.
"""
from _common import ROOT, print_table, single_core, timed, write_json

import sys

import numpy as np

sys.path.insert(0, str(ROOT / "tests"))
from synthetic import perturbed  # noqa: E402

from cobot_calib.io.models import load_model  # noqa: E402
from cobot_calib.kinematics import fk, tool_points  # noqa: E402
from cobot_calib.kinematics.ik import correct_program, pose_residuals, solve_ik, tool_pose  # noqa: E402

N = 10_000
TOL_POS, TOL_ROT = 1e-6, 1e-5
TARGET_S = 2.0


def main():
    nominal = load_model("panda").with_tool_points([[0.0, 0.0, 0.1034]])
    cal = perturbed(nominal, seed=16, tool_sigma=0.0)
    rng = np.random.default_rng(0)
    q_prog = nominal.random_configurations(N, rng=1, margin=0.05)
    q_true = cal.random_configurations(N, rng=2, margin=0.05)
    p, R = tool_points(cal, q_true), fk(cal, q_true)[:, :3, :3]
    seed = np.clip(q_true + rng.normal(0, 0.05, q_true.shape), cal.q_min, cal.q_max)
    cases = {
        "program": lambda: correct_program(nominal, cal, q_prog),
        "targets_seeded": lambda: solve_ik(cal, p, R, seed),
        "targets_unseeded": lambda: solve_ik(cal, p, R),
        "position_only": lambda: solve_ik(cal, p, None, seed),
    }
    rows, out = [], {}
    with single_core():
        for name, fn in cases.items():
            t, r = timed(fn)
            # residuals re-computed independently of the solver, by FK of its answer
            if name == "program":
                pt, Rt = tool_pose(nominal, q_prog)
            else:
                pt, Rt = p, (None if name == "position_only" else R)
            pe, re = pose_residuals(cal, r.q, pt, Rt)
            ok = (pe <= TOL_POS) & (np.isnan(re) | (re <= TOL_ROT)) & cal.within_limits(r.q)
            assert np.array_equal(ok, r.solved), name      # the solver's flag is the truth
            reachable = name != "program"
            out[name] = {"seconds": t, "solved_share": float(ok.mean()), "unsolved": int((~ok).sum()),
                         "max_pos_residual_m": float(pe[ok].max()),
                         "max_rot_residual_rad": None if np.isnan(re).all() else float(np.nanmax(re[ok])),
                         "median_iterations": float(np.median(r.iterations)),
                         "restarted": int((r.start > 0).sum()),      # Panda: one start, then restarts
                         "reachable_by_construction": reachable,
                         "met": bool(t <= TARGET_S and (ok.all() or not reachable))}
            rows.append({"case": name, "solved": f"{100 * ok.mean():.2f} %", "unsolved": int((~ok).sum()),
                         "max_pos_m": f"{pe[ok].max():.1e}",
                         "max_rot_rad": "-" if np.isnan(re).all() else f"{np.nanmax(re[ok]):.1e}",
                         "median_iter": int(np.median(r.iterations)), "time_s": f"{t:.2f}",
                         "target_s": TARGET_S, "ok": "yes" if out[name]["met"] else "NO"})
    print(f"Panda, {N} targets per case, calibrated model with 0.5 mm / 0.05° DH errors, "
          f"tolerance {TOL_POS:g} m / {TOL_ROT:g} rad, one BLAS thread, best of 3")
    print_table(rows, ["case", "solved", "unsolved", "max_pos_m", "max_rot_rad", "median_iter",
                       "time_s", "target_s", "ok"])
    write_json("compensate", {"n_targets": N, "tolerance": {"pos_m": TOL_POS, "rot_rad": TOL_ROT},
                              "target_seconds": TARGET_S, "cases": out,
                              "met": all(c["met"] for c in out.values())})


if __name__ == "__main__":
    main()
