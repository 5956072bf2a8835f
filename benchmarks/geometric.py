"""Geometric identification accuracy (issue 5) against a simulated true Panda.

Truth: the nominal Panda with seeded errors (``tests/synthetic.perturbed``: ~0.5 mm lengths,
~0.05° angles and joint offsets) and a base frame F0 tilted by ~0.3° and offset by ~2 mm from
the robot's own base; one tool point [0.05, 0.03, 0.15] m in frame 7. C-trajectory: each joint
sweeps its limits less 0.1 rad at 10 % of its maximum velocity, sampled at 240 Hz (no
subsampling: 3 100–6 200 samples per joint, ~33 000 in all), the other joints holding a
non-zero configuration. Marker noise: Gaussian per coordinate on the tool points, σ = 0, 0.05,
0.1, 0.3 mm; ``TRIALS`` seeded trials per level (new truth, new noise).

Reported per level (mean over trials; "max" = worst trial): axis direction error (deg) and
axis position error (mm, distance of the true axis' DH origin from the identified line) at
q = 0, worst over the joints, and the predicted 1σ of the direction; DH errors in the nominal's
representation (rows 1–6 against the truth's axes put through the same routine; row 7 is not
observable from tool points and kept nominal in both); tool point error; workspace position
error of the tool point over 5 000 random configurations (mean / max). Targets at 0.1 mm:
axis direction ≤ 0.05° (worst trial), workspace mean ≤ 0.3 mm (worst trial). Also the time of
one identification (one BLAS thread)."""
from _common import ROOT, best_time, print_table, single_core, write_json

import sys
import warnings

import numpy as np

sys.path.insert(0, str(ROOT / "tests"))
from synthetic import perturbed  # noqa: E402

from cobot_calib.geometry import make_transform, rodrigues  # noqa: E402
from cobot_calib.identify.geometric import (GeometricWarning, JointSegment, circle_sweeps,  # noqa: E402
                                         identify_geometric, model_from_zero_axes)
from cobot_calib.kinematics import joint_axes, to_standard, tool_points  # noqa: E402
from cobot_calib.io.models import load_model  # noqa: E402

NOISE_MM = [0.0, 0.05, 0.1, 0.3]
TRIALS = 10
N_WORKSPACE = 5000
TOOL = [[0.05, 0.03, 0.15]]
Q_HOLD = np.array([0.3, -0.4, 0.2, -1.9, 0.25, 1.6, 0.5])
TARGETS = {"axis_direction_deg": 0.05, "workspace_mean_mm": 0.3}  # at 0.1 mm noise


def true_robot(nominal, seed):
    """Seeded true robot in the marker base frame F0 (F0 tilted and offset from its base)."""
    rng = np.random.default_rng(10_000 + seed)
    tilt = rodrigues(np.append(rng.normal(size=2), 0.0), np.radians(0.3))
    return perturbed(nominal, seed).replace(T_world_base=make_transform(tilt, rng.normal(0, 2e-3, 3)))


def trial(nominal, sweeps, q_ws, noise, seed):
    truth = true_robot(nominal, seed)
    rng = np.random.default_rng(seed)
    segs = [JointSegment(j, tool_points(truth, q) + rng.normal(0, noise, (len(q), 3)), q)
            for j, q in enumerate(sweeps)]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", GeometricWarning)
        model, diag = identify_geometric(segs, nominal)
    zero = np.zeros(nominal.n_joints)
    P, D = (v[0] for v in joint_axes(truth, zero))
    dir_err = np.degrees(np.arccos(np.clip(np.sum(diag.axis_directions * D, axis=1), -1, 1)))
    pos_err = 1e3 * np.linalg.norm(np.cross(P - diag.axis_points, diag.axis_directions), axis=1)
    ref, _ = model_from_zero_axes(nominal, P, D, tool_points(truth, zero))  # truth, same representation
    rows = slice(0, nominal.n_joints - 1)
    dh = {k: np.abs(getattr(model, k) - getattr(ref, k))[rows] for k in ("a", "d", "alpha", "theta")}
    ws = 1e3 * np.linalg.norm(tool_points(model, q_ws) - tool_points(truth, q_ws), axis=1)
    return {"axis_direction_deg": float(dir_err.max()), "axis_position_mm": float(pos_err.max()),
            "direction_std_deg": float(np.degrees(max(f.direction_std for f in diag.axes))),
            "dh_length_mm": float(1e3 * max(dh["a"].max(), dh["d"].max())),
            "dh_angle_deg": float(np.degrees(max(dh["alpha"].max(), dh["theta"].max()))),
            "dh_abs": {k: (v * (1e3 if k in ("a", "d") else np.degrees(1))).tolist() for k, v in dh.items()},
            "tool_mm": float(1e3 * np.linalg.norm(model.tool_points[0] - ref.tool_points[0])),
            "workspace_mean_mm": float(ws.mean()), "workspace_max_mm": float(ws.max()),
            "flags": sorted(diag.flags), "warnings": len(caught)}


def summarise(trials):
    keys = [k for k, v in trials[0].items() if isinstance(v, float)]
    return {k: {"mean": float(np.mean([t[k] for t in trials])), "max": float(np.max([t[k] for t in trials]))}
            for k in keys}


def plot(levels, summary, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 3, figsize=(13, 3.8))
    panels = [("axis_direction_deg", "axis direction error (deg)", TARGETS["axis_direction_deg"]),
              ("axis_position_mm", "axis position error (mm)", None),
              ("workspace_mean_mm", "workspace position error (mm)", TARGETS["workspace_mean_mm"])]
    for ax, (key, label, target) in zip(axs, panels):
        ax.plot(levels, [s[key]["mean"] for s in summary], "o-", label="mean over trials")
        ax.plot(levels, [s[key]["max"] for s in summary], "s--", label="worst trial")
        if key == "workspace_mean_mm":
            ax.plot(levels, [s["workspace_max_mm"]["mean"] for s in summary], "^:", label="max over workspace")
        if key == "axis_direction_deg":
            ax.plot(levels, [s["direction_std_deg"]["mean"] for s in summary], "x:", label="predicted 1σ (worst axis)")
        if target is not None:
            ax.axhline(target, color="r", lw=0.8, label="target (at 0.1 mm noise)")
        ax.set_xlabel("marker noise σ (mm)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("Geometric identification (C-trajectories, 240 Hz, 10 % speed) vs simulated Panda")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")


def main():
    nominal = load_model("panda").with_tool_points(TOOL)
    sweeps = circle_sweeps(nominal, Q_HOLD, margin=0.1, speed=0.1, rate=240.0)
    q_ws = nominal.random_configurations(N_WORKSPACE, rng=12345)
    n_samples = [len(q) for q in sweeps]
    with single_core():
        per_level = [[trial(nominal, sweeps, q_ws, 1e-3 * s, seed) for seed in range(TRIALS)] for s in NOISE_MM]
        truth = true_robot(nominal, 0)
        rng = np.random.default_rng(0)
        segs = [JointSegment(j, tool_points(truth, q) + rng.normal(0, 1e-4, (len(q), 3)), q)
                for j, q in enumerate(sweeps)]
        seconds = best_time(lambda: identify_geometric(segs, nominal), repeat=3)
    summary = [summarise(t) for t in per_level]
    base_truth = [to_standard(true_robot(nominal, s)) for s in range(TRIALS)]
    nominal_ws = [1e3 * np.linalg.norm(tool_points(nominal, q_ws) - tool_points(t, q_ws), axis=1).mean()
                  for t in base_truth]

    rows = []
    for s, sm in zip(NOISE_MM, summary):
        rows.append({"noise_mm": f"{s:.2f}",
                     "axis_dir_deg": f"{sm['axis_direction_deg']['mean']:.4f} / {sm['axis_direction_deg']['max']:.4f}",
                     "1σ_dir_deg": f"{sm['direction_std_deg']['mean']:.4f}",
                     "axis_pos_mm": f"{sm['axis_position_mm']['mean']:.4f} / {sm['axis_position_mm']['max']:.4f}",
                     "dh_len_mm": f"{sm['dh_length_mm']['mean']:.4f}",
                     "dh_ang_deg": f"{sm['dh_angle_deg']['mean']:.4f}",
                     "tool_mm": f"{sm['tool_mm']['mean']:.4f}",
                     "ws_mean_mm": f"{sm['workspace_mean_mm']['mean']:.4f} / {sm['workspace_mean_mm']['max']:.4f}",
                     "ws_max_mm": f"{sm['workspace_max_mm']['mean']:.4f} / {sm['workspace_max_mm']['max']:.4f}"})
    at = summary[NOISE_MM.index(0.1)]
    met = {"axis_direction_deg": at["axis_direction_deg"]["max"] <= TARGETS["axis_direction_deg"],
           "workspace_mean_mm": at["workspace_mean_mm"]["max"] <= TARGETS["workspace_mean_mm"]}
    print(f"Panda, {TRIALS} trials per noise level, samples per joint {n_samples} (240 Hz, 10 % speed), "
          f"{N_WORKSPACE} workspace configurations; 'a / b' = mean over trials / worst trial; "
          f"errors worst over joints (axes) or rows 1–6 (DH)")
    print(f"nominal model (true tool point) workspace mean error: {np.mean(nominal_ws):.3f} mm")
    print_table(rows, list(rows[0]))
    print(f"identification time (≈{sum(n_samples)} samples, one core): {seconds:.3f} s")
    print("targets at 0.1 mm: " + ", ".join(f"{k} ≤ {v}: {'yes' if met[k] else 'NO'}" for k, v in TARGETS.items()))
    write_json("geometric", {
        "noise_mm": NOISE_MM, "trials": TRIALS, "samples_per_joint": n_samples,
        "n_workspace": N_WORKSPACE, "tool_point": TOOL, "q_hold": Q_HOLD.tolist(),
        "summary": dict(zip(map(str, NOISE_MM), summary)),
        "trials_detail": dict(zip(map(str, NOISE_MM), per_level)),
        "nominal_workspace_mean_mm": float(np.mean(nominal_ws)),
        "identification_seconds": seconds, "targets": TARGETS, "met": met})
    plot(NOISE_MM, summary, ROOT / "reports" / "benchmarks" / "geometric.png")


if __name__ == "__main__":
    main()
