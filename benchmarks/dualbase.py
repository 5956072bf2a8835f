"""Dual-robot base calibration: recovered errors against wire-sensor noise (METHOD.md §7).

For each noise level, 20 seeded synthetic set-ups (two bases facing each other ~3.1 m apart,
{G} between them, 14 teach points per robot and calibration point in two groups of 7) are
calibrated; the table gives RMS errors against the truth and the mean A-vs-B repeatability.
A second table runs the thesis's pendant protocol: B2's teach points share one x (coplanar),
and a rough position of each point (the truth plus 30 mm per axis, as from CAD, ``near_mm``)
picks the side; ``wrong side`` counts points that landed on the mirror image.
Writes reports/benchmarks/dualbase.json.
"""
from __future__ import annotations

import json
import time

from _common import ROOT  # noqa: F401  (puts the repository first on sys.path)

import numpy as np

from cobot_calib.apps.dualbase.calibration import calibrate
from cobot_calib.apps.dualbase.frames import POINTS, nominal_points, repeatability
from cobot_calib.apps.dualbase.multilateration import MM, FitSettings
from cobot_calib.apps.dualbase.synthetic import synthetic_table
from cobot_calib.geometry import make_transform, rodrigues, transform_points
from cobot_calib.io.files import atomic_write_text

NOISE_MM = (0.0, 0.05, 0.1, 0.2, 0.5)
TRIALS = 20
NOMINAL = nominal_points(0.45, 0.15, 0.30)
OUT = ROOT / "reports" / "benchmarks" / "dualbase.json"


def truth(rng):
    small = lambda: rodrigues(rng.normal(size=3), rng.normal() * 0.002)  # noqa: E731
    T_B2_B1 = make_transform(rodrigues([0, 0, 1], np.pi + rng.normal() * 0.01) @ small(),
                             [3.124, -0.178, 0.145])
    T_B1_G = make_transform(rodrigues([0, 0, 1], rng.uniform(-0.5, 0.5)) @ small(),
                            [1.55, -0.09, -0.15])
    return {"B1": T_B1_G, "B2": T_B2_B1 @ T_B1_G}, T_B2_B1


def trial(rng, noise_mm, pendant=False):
    bases, T_B2_B1 = truth(rng)
    flat = {"B2": "x"} if pendant else None
    tab = synthetic_table(bases, NOMINAL, rng, length_noise=noise_mm * MM, flat=flat)
    near = ({"B2": {p: transform_points(bases["B2"], NOMINAL[k]) + rng.normal(size=3) * 0.03
                    for k, p in enumerate(POINTS)}} if pendant else None)
    settings = FitSettings(noise=max(noise_mm, 0.01) * MM)
    t0 = time.perf_counter()
    res = calibrate(tab, ["B1", "B2"], NOMINAL, settings, near=near)
    seconds = time.perf_counter() - t0
    point_err = [np.linalg.norm(res.point(r, p).fit.point - transform_points(bases[r], NOMINAL[k]))
                 for r in bases for k, p in enumerate(POINTS)]
    wrong_side = sum(e > 0.05 for e in point_err)            # mirror images are ≥ 0.3 m away
    g = [repeatability(res.frame(r, "G"), bases[r]) for r in bases]
    b = repeatability(res.frame("B2", "B1"), T_B2_B1)
    rep = res.repeatability.set_index("item").loc["T_B2_B1"]
    gross = sum(int(f.fit.gross.sum()) for f in res.fits)
    return dict(point=np.sqrt(np.mean(np.square(point_err))) / MM,
                G_pos=np.sqrt(np.mean([d[0] ** 2 for d in g])) / MM,
                G_ang=np.degrees(np.sqrt(np.mean([d[1] ** 2 for d in g]))),
                B_pos=b[0] / MM, B_ang=np.degrees(b[1]),
                rep_pos=rep["delta_p"] / MM, rep_ang=np.degrees(rep["delta_a"]),
                false_gross=gross, wrong_side=wrong_side, seconds=seconds)


def table(pendant):
    rows = []
    for noise in NOISE_MM:
        rng = np.random.default_rng(int(noise * 1000) + 1 + (7919 if pendant else 0))
        trials = [trial(rng, noise, pendant) for _ in range(TRIALS)]
        agg = {k: float(np.sqrt(np.mean([t[k] ** 2 for t in trials])))
               for k in ("point", "G_pos", "G_ang", "B_pos", "B_ang")}
        agg.update(rep_pos=float(np.mean([t["rep_pos"] for t in trials])),
                   rep_ang=float(np.mean([t["rep_ang"] for t in trials])),
                   false_gross=int(sum(t["false_gross"] for t in trials)),
                   wrong_side=int(sum(t["wrong_side"] for t in trials)),
                   seconds=float(np.median([t["seconds"] for t in trials])))
        rows.append({"noise_mm": noise, "trials": TRIALS, **agg})
    head = (f"{'noise mm':>8} {'point mm':>9} {'G pos mm':>9} {'G ang °':>8} {'B2B1 mm':>8} "
            f"{'B2B1 °':>7} {'rep A/B mm':>10} {'rep A/B °':>9} {'flags':>5} {'wrong':>5} "
            f"{'s/run':>6}")
    print(head)
    for r in rows:
        print(f"{r['noise_mm']:8.2f} {r['point']:9.4f} {r['G_pos']:9.4f} {r['G_ang']:8.4f} "
              f"{r['B_pos']:8.3f} {r['B_ang']:7.4f} {r['rep_pos']:10.3f} {r['rep_ang']:9.4f} "
              f"{r['false_gross']:5d} {r['wrong_side']:5d} {r['seconds']:6.3f}")
    return rows


def main():
    print("dualbase: RMS errors against the truth over", TRIALS, "set-ups per noise level")
    print("teach points over a volume (both robots):")
    rows = table(pendant=False)
    print("pendant protocol (B2's teach points at one x, near_mm 30 mm/axis off):")
    pendant = table(pendant=True)
    text = json.dumps({"benchmark": "dualbase", "units": "mm, deg, s", "rows": rows,
                       "pendant_rows": pendant}, indent=2)
    atomic_write_text(OUT, text + "\n")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
