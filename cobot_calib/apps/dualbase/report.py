"""The dual-robot base-calibration report: ``report.md`` (millimetres and degrees) and the
length-residual figure ``residuals.png``."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from cobot_calib.apps.dualbase.calibration import ALL, DualbaseResult
from cobot_calib.apps.dualbase.frames import POINTS
from cobot_calib.apps.dualbase.multilateration import MM
from cobot_calib.apps.dualbase.results import mm_matrix
from cobot_calib.geometry import euler_zyx
from cobot_calib.report.figures import new_figure, save_figure
from cobot_calib.report.markdown import frame_table

DPI = 110


def plot_residuals(result: DualbaseResult, tables: dict[str, pd.DataFrame], path: Path) -> Path:
    """One panel per robot: the length residual ``‖t − p‖ − L`` of every teach point (group
    ``all``), the gross-error thresholds dotted and the flagged teach points in red."""
    res = tables["teach_residuals"]
    res = res[res["group"] == ALL]
    fig, axes = new_figure(8, 2.6 * len(result.robots), nrows=len(result.robots), ncols=1)
    for ax, robot in zip(axes[:, 0], result.robots):
        ticks, labels, start = [], [], 0
        for point in POINTS:
            r = res[(res["robot"] == robot) & (res["point"] == point)]
            if r.empty:                      # a point this robot did not measure
                continue
            x = start + np.arange(len(r))
            start += len(r) + 2
            y = r["residual_mm"].to_numpy()
            bad = r["gross_error"].to_numpy()
            ax.plot(x[~bad], y[~bad], "o", ms=4, label=point)
            ax.plot(x[bad], y[bad], "x", color="red", ms=8)
            for xi, yi, tid in zip(x[bad], y[bad], r["teach"].to_numpy()[bad]):
                ax.annotate(f"{point} teach {tid}", (xi, yi), fontsize=7, color="red",
                            xytext=(4, 0), textcoords="offset points")
            thr = result.point(robot, point).fit.threshold / MM
            ax.hlines([-thr, thr], x[0] - 0.5, x[-1] + 0.5, colors="grey", linestyles=":")
            ticks += list(x)
            labels += [str(v) for v in r["teach"]]
        ax.axhline(0, color="black", lw=0.5)
        ax.set_title(f"{robot}: length residuals ‖t − p‖ − L per teach point (group {ALL}; "
                     "dotted: gross-error threshold, red: flagged)", fontsize=8)
        ax.set_ylabel("mm")
        ax.set_xticks(ticks, labels, fontsize=6)
        ax.legend(fontsize=7, ncol=3, loc="upper right")
    return save_figure(fig, path, DPI, tight=True)


def _table(df: pd.DataFrame) -> str:
    return "\n".join(frame_table(df, ".3f"))


def _matrix_md(T: np.ndarray) -> str:
    M = mm_matrix(T).reshape(4, 4)[:3]
    return "```\n" + "\n".join("  ".join(f"{v:12.6f}" if j < 3 else f"{v:12.3f}"
                                         for j, v in enumerate(row)) for row in M) + "\n```"


def render_report(result: DualbaseResult, tables: dict[str, pd.DataFrame], inputs: dict[str, str],
                  plot_name: str) -> str:
    """The Markdown report (``inputs``: file → sha256; ``plot_name``: the figure's file name)."""
    ref = result.robots[0]
    pts = tables["points"].merge(tables["points_std"], on=["robot", "point", "group"])
    out = ["# Dual-robot base calibration\n",
           "Three-point wire-sensor measurement (METHOD.md §7). Units: mm, degrees. "
           f"`T_a_b` is the pose of frame b in frame a; the reference base is **{ref}**.\n",
           "Inputs: " + ", ".join(f"`{k}` (sha256 {v[:12]})" for k, v in inputs.items()) + "\n"]
    if result.notes:
        out += ["## Notes\n", *(f"- {n}" for n in result.notes), ""]
    out += ["## Calibration points\n",
           "Multilateration per robot, point and group [3.13, 4.6]. 1σ from σ̂²(JᵀJ)⁻¹; rms over "
           "the used teach points; `n_gross` teach points flagged as gross errors "
           "(|residual| > threshold).\n",
           _table(pts[["robot", "point", "group", "x_mm", "y_mm", "z_mm", "std_x_mm",
                       "std_y_mm", "std_z_mm", "rms_mm", "n_used", "n_gross", "threshold_mm"]]),
           "", f"![length residuals]({plot_name})\n", "## Gross errors\n"]
    gross = tables["teach_residuals"].query("gross_error")
    out.append(_table(gross[["robot", "point", "group", "teach", "residual_mm"]])
               if len(gross) else "None flagged.")
    out += ["", "## Frames\n"]
    if not any(f.group == ALL for f in result.frames):
        out.append("None: no robot measured all of p1, p2 and p3 (see the notes).\n")
    for f in (f for f in result.frames if f.group == ALL):
        a = np.rad2deg(euler_zyx(f.T[:3, :3]))
        out += [f"**{f.name}** — {f.child} in {f.parent}; ZYX Euler (α, β, γ) = "
                f"({a[0]:.4f}°, {a[1]:.4f}°, {a[2]:.4f}°)\n", _matrix_md(f.T), ""]
    d = result.distances[result.distances["group"] == ALL].copy()
    for c in ("measured", "nominal", "error"):
        d[f"{c}_mm"] = d.pop(c) / MM
    out += ["## Tool geometry check\n",
            "Distances between the measured calibration points against the nominal geometry "
            "of the config [3.15]; a large error points at a wrong config or a bad point.\n",
            _table(d[["robot", "pair", "measured_mm", "nominal_mm", "error_mm"]]), ""]
    out.append("## Repeatability\n")
    rep = tables["repeatability"]
    if len(rep):
        out += ["Everything is computed from each group of teach points separately; Δ_p is the "
                "distance of the origins (or points), Δ_a the norm of the ZYX Euler-angle "
                "differences [4.7–4.12].\n", _table(rep), ""]
    else:
        out.append("No groups to compare (add a `group` column with two groups).\n")
    if result.tool_frames:
        out.append("## Tool-centre frame\n")
        for robot, tf in result.tool_frames.items():
            out += [f"**T_E_T** of {robot} from {len(tf.position_residuals)} poses [3.9, 3.10]: "
                    f"residual rms {tf.position_rms / MM:.3f} mm, "
                    f"{np.rad2deg(tf.angle_rms):.4f}°\n", _matrix_md(tf.T_E_T), ""]
    return "\n".join(out) + "\n"
