"""Write the shipped dual-robot base-calibration example (deterministic, seeded).

    python configs/examples/dualbase/make_example.py

Ground truth (``ground_truth()``): two robot bases facing each other about 3.1 m apart, like
the thesis's H_{B2}^{B1} ≈ [[−1, 0, 0, 3124], [0, −1, 0, −178], [0, 0, 1, 145]] mm
(METHOD.md §7), and the calibration tool {G} on the plate between them. For each robot and
calibration point, 14 teach points in two groups of 7 (A: 1–7, B: 8–14); wire-sensor noise
σ = 0.05 mm + 0.1 mm per metre of rope (≈ 0.07–0.15 mm), pendant positions with 0.02 mm
noise, both rounded to 0.01 mm as a pendant and a sensor display show them; one gross error
(robot kuka, point p2, teach 5: the cable snagged, +6.4 mm). Also writes ``tool_poses.csv``
for the optional tool-centre-frame calibration.

The second example, ``pendant_measurements.csv`` for ``pendant.yaml``, follows the thesis's
own protocol: the same two bases, but kuka's teach points were taught on the pendant at one
x (coplanar: its config gives ``near_mm``, rough CAD positions of the points, to pick the
side), and a third robot, ``ur``, beside the plate, reached only p1 and p2 (its points, no
{G}). Its seed is ``SEED + 1``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from cobot_calib.apps.dualbase.frames import nominal_points, pose_zyx
from cobot_calib.apps.dualbase.multilateration import MM
from cobot_calib.apps.dualbase.synthetic import synthetic_table
from cobot_calib.geometry import euler_zyx, make_transform, rotation_zyx

HERE = Path(__file__).resolve().parent
SEED = 20230714
GEOMETRY_MM = {"z1_mm": 450.0, "z2_mm": 150.0, "x3_mm": 300.0}
GROSS = {"robot": "kuka", "point": "p2", "teach": "5", "error_mm": 6.4}


def ground_truth() -> dict[str, np.ndarray]:
    """True transforms (metres): ``T_abb_G``, ``T_kuka_G``, ``T_kuka_abb``, and the tools'
    ``T_E_T`` per robot."""
    T_kuka_abb = make_transform(rotation_zyx(np.deg2rad([180.137, 0.021, -0.034])),
                                np.array([3124.42, -178.31, 145.27]) * MM)
    T_abb_G = make_transform(rotation_zyx(np.deg2rad([8.6, 0.04, -0.025])),
                             np.array([1545.8, -88.4, -151.2]) * MM)
    return {"T_abb_G": T_abb_G, "T_kuka_G": T_kuka_abb @ T_abb_G, "T_kuka_abb": T_kuka_abb,
            "T_E_T/abb": pose_zyx(np.array([0.62, -1.15, 152.4]) * MM,
                                  np.deg2rad([0.12, -0.2, 0.05])),
            "T_E_T/kuka": pose_zyx(np.array([-0.4, 0.85, 186.9]) * MM,
                                   np.deg2rad([-0.3, 0.08, 0.15]))}


def make_measurements(rng: np.random.Generator) -> pd.DataFrame:
    """The measurement table in millimetres, as the wire sensor and the pendant give it."""
    truth = ground_truth()
    nominal = nominal_points(*(GEOMETRY_MM[k] * MM for k in ("z1_mm", "z2_mm", "x3_mm")))
    tab = synthetic_table({"abb": truth["T_abb_G"], "kuka": truth["T_kuka_G"]}, nominal, rng,
                          n_teach=14, groups=("A", "B"), length_noise=0.05 * MM,
                          length_noise_per_m=0.1 * MM, position_noise=0.02 * MM)
    out = pd.DataFrame({"robot": tab["robot"], "point": tab["point"], "teach": tab["teach"],
                        "group": tab["group"]})
    for col in ("length", "x", "y", "z"):
        out[f"{col}_mm"] = (tab[col] / MM).round(2)
    gross = ((out["robot"] == GROSS["robot"]) & (out["point"] == GROSS["point"])
             & (out["teach"] == GROSS["teach"]))
    out.loc[gross, "length_mm"] += GROSS["error_mm"]
    return out[["robot", "point", "teach", "group", "length_mm", "x_mm", "y_mm", "z_mm"]]


def ground_truth_pendant() -> dict[str, np.ndarray]:
    """True {G} in each base of the pendant example (metres): abb and kuka as in
    :func:`ground_truth`, and ``ur`` beside the plate."""
    truth = ground_truth()
    T_ur_G = make_transform(rotation_zyx(np.deg2rad([-81.3, 0.05, 0.02])),
                            np.array([912.6, 41.9, 18.3]) * MM)
    return {"abb": truth["T_abb_G"], "kuka": truth["T_kuka_G"], "ur": T_ur_G}


def make_pendant_measurements(rng: np.random.Generator) -> pd.DataFrame:
    """The pendant example's table in millimetres: kuka's teach points share one x (as the
    pendant shows it), ur measured only p1 and p2."""
    nominal = nominal_points(*(GEOMETRY_MM[k] * MM for k in ("z1_mm", "z2_mm", "x3_mm")))
    tab = synthetic_table(ground_truth_pendant(), nominal, rng, n_teach=14, groups=("A", "B"),
                          length_noise=0.05 * MM, length_noise_per_m=0.1 * MM,
                          position_noise=0.02 * MM, measured={"ur": ("p1", "p2")},
                          flat={"kuka": "x"})
    out = pd.DataFrame({"robot": tab["robot"], "point": tab["point"], "teach": tab["teach"],
                        "group": tab["group"]})
    for col in ("length", "x", "y", "z"):
        out[f"{col}_mm"] = (tab[col] / MM).round(2)
    return out[["robot", "point", "teach", "group", "length_mm", "x_mm", "y_mm", "z_mm"]]


def make_tool_poses(rng: np.random.Generator, n_poses: int = 6) -> pd.DataFrame:
    """Pendant tool poses and FK flange poses (mm, ZYX Euler deg) for the tool-frame example."""
    truth = ground_truth()
    rows = []
    for robot in ("abb", "kuka"):
        xyz = rng.uniform([0.8, -0.4, 0.3], [1.3, 0.4, 0.9], size=(n_poses, 3))
        abc = np.deg2rad(rng.uniform([-180, -30, 150], [180, 30, 210], size=(n_poses, 3)))
        T_B_E = pose_zyx(xyz, abc)
        T_B_T = T_B_E @ truth[f"T_E_T/{robot}"]
        noisy = pose_zyx(T_B_T[:, :3, 3] + rng.normal(size=(n_poses, 3)) * 0.03 * MM,
                         euler_zyx(T_B_T[:, :3, :3]) + rng.normal(size=(n_poses, 3)) * 1e-4)
        for k in range(n_poses):
            row = {"robot": robot, "pose": k + 1}
            for prefix, T in (("tcp", noisy[k]), ("flange", T_B_E[k])):
                row.update({f"{prefix}_{a}_mm": round(v / MM, 3) for a, v in zip("xyz", T[:3, 3])})
                row.update({f"{prefix}_{a}_deg": round(float(np.rad2deg(v)), 5)
                            for a, v in zip("abc", euler_zyx(T[:3, :3]))})
            rows.append(row)
    return pd.DataFrame(rows)


def main() -> None:
    rng = np.random.default_rng(SEED)
    make_measurements(rng).to_csv(HERE / "measurements.csv", index=False)
    make_tool_poses(rng).to_csv(HERE / "tool_poses.csv", index=False)
    make_pendant_measurements(np.random.default_rng(SEED + 1)).to_csv(
        HERE / "pendant_measurements.csv", index=False)
    print(f"wrote {HERE / 'measurements.csv'}, {HERE / 'tool_poses.csv'} and "
          f"{HERE / 'pendant_measurements.csv'}")


if __name__ == "__main__":
    main()
