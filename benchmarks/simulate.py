"""Recording simulator benchmark (issue 3).

- Time and disk size of the default set (`configs/simulation.yaml`, 2 worker processes) and
  of the small preset; targets: default <= 60 s and <= 300 MB on 2 cores.
- Joint coverage of the sphere sessions: per point (5 repetitions pooled) the percentage of
  samples in 20 bins of each joint's range (thesis Fig. 4.7) -> PNG; the covered fraction
  of each range per session (P3 is meant to be visibly worse on q2 / q3).

Writes reports/benchmarks/simulate.json and reports/benchmarks/simulate_coverage.png.
Run: python benchmarks/simulate.py [--keep DIR]
"""
from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from _common import ROOT, print_table, write_json

TARGET_S, TARGET_MB = 60.0, 300.0
BINS = 20


def run(presets, raw: Path) -> tuple[float, float, list]:
    from cobot_calib.catalog import packaged
    from cobot_calib.simulate.config import load_simulation_config
    from cobot_calib.simulate.sessions import simulate_all

    cfg = load_simulation_config(packaged("simulation.yaml"), presets)
    t0 = time.perf_counter()
    results = simulate_all(cfg, raw)
    seconds = time.perf_counter() - t0
    size = sum(p.stat().st_size for p in raw.rglob("*") if p.is_file()) / 1e6
    return seconds, size, results


def coverage(raw: Path):
    import numpy as np
    import pandas as pd

    from cobot_calib.simulate.truth import load_truth

    truth = load_truth(raw)
    model = truth.model
    span = model.q_max - model.q_min
    per_session, pooled = {}, {}
    for name, info in truth.sessions.items():
        if info["kind"] != "sphere":
            continue
        q = pd.read_csv(raw / name / "joints.csv").to_numpy()[:, 1:]
        per_session[name] = ((q.max(0) - q.min(0)) / span).tolist()
        pooled.setdefault(info["point"], []).append(q)
    hist = {}
    for point, qs in sorted(pooled.items()):
        q = np.concatenate(qs)
        hist[point] = [(np.histogram(q[:, j], BINS, (model.q_min[j], model.q_max[j]))[0] / len(q) * 100).tolist()
                       for j in range(model.n_joints)]
    return per_session, hist, model


def plot(hist: dict, model, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    n = model.n_joints
    fig, axes = plt.subplots(len(hist), n, figsize=(2.2 * n, 1.9 * len(hist)), sharey="row", squeeze=False)
    for r, (point, per_joint) in enumerate(hist.items()):
        for j in range(n):
            ax = axes[r, j]
            edges = np.rad2deg(np.linspace(model.q_min[j], model.q_max[j], BINS + 1))
            ax.bar(edges[:-1], per_joint[j], width=np.diff(edges), align="edge", color=f"C{r}")
            covered = 100 * np.mean(np.asarray(per_joint[j]) > 0)
            ax.set_title(f"{point} q{j + 1}: {covered:.0f} % bins", fontsize=8)
            ax.tick_params(labelsize=6)
            if j == 0:
                ax.set_ylabel("% of samples", fontsize=7)
            if r == len(hist) - 1:
                ax.set_xlabel("deg", fontsize=7)
    fig.suptitle("Joint coverage of the sphere sessions (5 repetitions pooled per socket)", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", type=Path, default=None, help="write the default set here and keep it")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="simbench."))
    try:
        raw = args.keep or tmp / "default"
        if raw.exists():
            shutil.rmtree(raw)
        small_s, small_mb, _ = run(["small"], tmp / "small")
        default_s, default_mb, results = run([], raw)
        per_session, hist, model = coverage(raw)
    finally:
        if args.keep is None:
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            shutil.rmtree(tmp / "small", ignore_errors=True)
    png = ROOT / "reports" / "benchmarks" / "simulate_coverage.png"
    plot(hist, model, png)

    rows = [{"set": "default", "sessions": len(results), "seconds": f"{default_s:.1f}",
             "MB": f"{default_mb:.1f}", "target": f"<= {TARGET_S:.0f} s, <= {TARGET_MB:.0f} MB",
             "ok": default_s <= TARGET_S and default_mb <= TARGET_MB},
            {"set": "small", "sessions": 6, "seconds": f"{small_s:.1f}", "MB": f"{small_mb:.1f}",
             "target": "a few seconds", "ok": small_s <= 10}]
    print_table(rows, ["set", "sessions", "seconds", "MB", "target", "ok"])
    print()
    srows = [{"session": r.name, "kind": r.kind, "recorded s": f"{r.duration_s:.0f}",
              "MB": f"{r.bytes / 1e6:.1f}", "seconds": f"{r.seconds:.1f}"} for r in results]
    print_table(srows, ["session", "kind", "recorded s", "MB", "seconds"])
    print()
    crows = [{"session": name, **{f"q{j + 1}": f"{100 * c:.0f}" for j, c in enumerate(cov)},
              ">=50%": sum(c >= 0.5 for c in cov)} for name, cov in sorted(per_session.items())]
    print("covered fraction of each joint range (%), sphere sessions:")
    print_table(crows, ["session"] + [f"q{j + 1}" for j in range(model.n_joints)] + [">=50%"])
    means = {}
    for name, cov in per_session.items():
        means.setdefault(name.split("_")[1], []).append(cov)
    mean_q23 = {p: [sum(c[j] for c in v) / len(v) for j in (1, 2)] for p, v in sorted(means.items())}
    print("mean q2 / q3 coverage per socket:", {p: [f"{100 * x:.0f} %" for x in v] for p, v in mean_q23.items()})
    print(f"wrote {png}")
    write_json("simulate", {
        "targets": {"seconds": TARGET_S, "megabytes": TARGET_MB},
        "default": {"seconds": default_s, "megabytes": default_mb, "sessions": len(results),
                    "ok": rows[0]["ok"]},
        "small": {"seconds": small_s, "megabytes": small_mb},
        "per_session": [{"name": r.name, "kind": r.kind, "recorded_s": r.duration_s,
                         "bytes": r.bytes, "seconds": r.seconds} for r in results],
        "coverage_fraction": per_session, "coverage_histogram_percent": hist,
        "mean_q2_q3_coverage": mean_q23, "png": str(png.relative_to(ROOT))})


if __name__ == "__main__":
    main()
