"""The planning report: ``report.md`` (the comparison table of both planners and the
straight-line segments; mm and degrees) and the figures ``joints.png`` and ``paths3d.png``
(the thesis's Fig. 2.4)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from cobot_calib.apps.aubo.planners import LINE, RRT, PlanSetup, Trajectory
from cobot_calib.report.figures import new_figure, save_figure
from cobot_calib.report.markdown import table

DPI = 110
PLANNER_TITLES = {LINE: "straight line + IK", RRT: "OMPL RRTConnect"}
#: rows of the comparison table: (label in report units, summary key, SI → report scale)
METRIC_ROWS = [
    ("joint path length (rad)", "joint_length", 1.0),
    ("tool path length (mm)", "cart_length", 1000.0),
    ("max deviation from the straight segment (mm)", "max_deviation", 1000.0),
    ("execution time (s)", "duration", 1.0),
    ("∫‖q̈‖² dt (rad²/s³), sum of segments", "accel_sq", 1.0),
    ("max jerk (rad/s³)", "max_jerk", 1.0),
]
SEGMENT_HEADER = ["segment", "steps", "length (mm)", "max joint step (deg)",
                  "max deviation at the IK points (mm)", "min abs sin θ5", "min abs sin θ3",
                  "min R1 (mm)"]


def format_value(x: float, scale: float = 1.0) -> str:
    """A metric in report units: 4 significant digits, whole numbers from 1000 on."""
    v = x * scale
    return f"{v:.0f}" if abs(v) >= 1000 else f"{v:.4g}"


def comparison_rows(summary: dict) -> list[tuple[str, str, str | None]]:
    """``(label, straight-line cell, RRTConnect cell or None)`` of the comparison table."""
    L, R = summary["line"], summary.get("rrt")

    def pair(label: str, line_cell: str, rrt_cell) -> tuple[str, str, str | None]:
        return label, line_cell, rrt_cell(R) if R else None

    rows = [pair(label, format_value(L[key]["mean"], sc),
                 lambda r, key=key, sc=sc: f"{format_value(r[key]['mean'], sc)} ± "
                                           f"{format_value(r[key]['std'], sc)}")
            for label, key, sc in METRIC_ROWS]
    return rows + [
        pair("runs solving every segment", f"{L['runs']}/{L['runs']}",
             lambda r: f"{r['runs']}/{summary['rrt_runs_attempted']}"),
        pair("collision-free runs", f"{L['collision_free_runs']}/{L['runs']}",
             lambda r: f"{r['collision_free_runs']}/{r['runs']}"),
        pair("repeatability: joint spread (rad)", f"{L['joint_spread']:.3g}",
             lambda r: f"{r['joint_spread']:.3g}"),
        pair("repeatability: tool-path spread (mm)", f"{1000 * L['cart_spread']:.3g}",
             lambda r: f"{1000 * r['cart_spread']:.3g}"),
        pair("same input → identical path", "yes" if L["repeatable"] else "NO",
             lambda r: ("yes" if r["same_seed_repeatable"] else "NO") + " (same seed)"),
    ]


def report_markdown(setup: PlanSetup, summary: dict) -> str:
    """The Markdown comparison table (report units: mm, degrees)."""
    R = summary.get("rrt")
    header = ["metric", PLANNER_TITLES[LINE]]
    if R:
        header.append(f"{PLANNER_TITLES[RRT]} ({R['runs']} seeds, mean ± std)")
    rows = [row if R else row[:2] for row in comparison_rows(summary)]
    order = " → ".join(map(str, setup.plan.order))
    lines = [f"# Motion planning: {setup.model.name}, screw order {order}", "",
             f"Plan file `{setup.path}` (sha256 `{summary['source_sha256'][:12]}`); METHOD.md §8. "
             f"Step {setup.plan.step * 1000:.0f} mm, tool tip {setup.plan.tool.approach_height * 1000:.0f} mm "
             f"above the screw plane, fixed tool orientation. Both planners join the same joint "
             f"configurations; metrics are totals over the {len(setup.segments())} segments.", ""]
    lines += table(header, rows)
    lines += ["", "Spread: RMS distance of the runs from their mean path, the paths resampled at equal "
              "normalised joint-space arc length, averaged over the path and the segments (straight "
              "line: two runs; RRTConnect: one run per seed). Smoothness on the velocity-limited "
              f"trajectory resampled every {setup.plan.speed.sample_dt * 1000:.0f} ms.", "",
              "## Straight-line segments", ""]
    lines += table(SEGMENT_HEADER, [
        [f"{s['from']} → {s['to']}", s["steps"], f"{1000 * s['cart_length']:.1f}",
         f"{math.degrees(s['max_joint_step']):.2f}", f"{1000 * s['max_waypoint_deviation']:.2e}",
         f"{s['sin5']:.3f}", f"{s['sin3']:.3f}", f"{1000 * s['r1']:.1f}"]
        for s in summary["segments"]])
    if summary["failures"]:
        lines += ["", "## Failures", ""] + [f"- {f}" for f in summary["failures"]]
    lines += ["", "Outputs: `trajectories.parquet` (joint trajectories, both planners), `joints.png`, "
              "`paths3d.png`, `plan.rrd` (open with `rerun plan.rrd`), `metrics.json`.", ""]
    return "\n".join(lines)


def plot_joints(path: Path, setup: PlanSetup, line: Trajectory, rrt: Trajectory | None) -> None:
    """Joint angles over time for both planners (thesis Fig. 2.4, left)."""
    runs = [line] + ([rrt] if rrt is not None else [])
    fig, axes = new_figure(10, 3.6 * len(runs), nrows=len(runs), ncols=1)
    for ax, tr in zip(axes[:, 0], runs):
        t, q, ends = tr.concatenated()
        for j, name in enumerate(setup.model.joint_names):
            ax.plot(t, np.degrees(q[:, j]), label=name, lw=1.2)
        for e, k in zip(ends, setup.plan.order[1:]):
            ax.axvline(e, color="0.7", lw=0.6, ls="--")
            ax.text(e, ax.get_ylim()[1], f" {k}", fontsize=7, va="top", color="0.4")
        title = PLANNER_TITLES[tr.planner] + ("" if tr.planner == LINE else f" (seed {tr.seed})")
        ax.set(title=title, xlabel="time (s)", ylabel="joint angle (deg)")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(ncol=6, fontsize=8, loc="lower left")
    save_figure(fig, path, DPI, tight=True)


def _box_edges(lo: np.ndarray, hi: np.ndarray) -> list[np.ndarray]:
    """The 12 edges of an axis-aligned box, each a ``(2, 3)`` pair of corners."""
    c = np.array([[lo[0] if i & 1 == 0 else hi[0], lo[1] if i & 2 == 0 else hi[1],
                   lo[2] if i & 4 == 0 else hi[2]] for i in range(8)])
    return [c[[i, j]] for i in range(8) for j in range(i + 1, 8) if bin(i ^ j).count("1") == 1]


def plot_paths(path: Path, setup: PlanSetup, line: Trajectory, rrt: list[Trajectory]) -> None:
    """End-effector paths of both planners in 3-D with the scene (thesis Fig. 2.4, right)."""
    fig, axes = new_figure(9, 7.5, subplot_kw={"projection": "3d"})
    ax = axes[0, 0]
    for lo, hi, name in zip(setup.scene.lo, setup.scene.hi, setup.scene.names):
        color = {"part": "tab:brown", "table": "0.5"}.get(name, "0.75")
        for e in _box_edges(lo, hi):
            ax.plot(*(1000 * e.T), color=color, lw=0.8)
    for i, tr in enumerate(rrt):
        for p in tr.p:
            ax.plot(*(1000 * p.T), color="tab:orange", lw=0.7, alpha=0.5,
                    label="RRTConnect (%d seeds)" % len(rrt) if i == 0 and p is tr.p[0] else None)
    for s, p in enumerate(line.p):
        ax.plot(*(1000 * p.T), color="tab:blue", lw=2.2, label="straight line + IK" if s == 0 else None)
    scr = np.array([setup.plan.screws[k] for k in setup.plan.order])
    ax.scatter(*(1000 * scr.T), color="k", s=14)
    for k in setup.plan.order:
        ax.text(*(1000 * np.asarray(setup.plan.screws[k])), f" {k}", fontsize=8)
    ax.set(xlabel="x (mm)", ylabel="y (mm)", zlabel="z (mm)",
           title="tool-tip paths, order " + " → ".join(map(str, setup.plan.order)))
    ax.legend(loc="upper left", fontsize=8)
    lo, hi = np.array([ax.get_xlim(), ax.get_ylim(), ax.get_zlim()]).T
    ax.set_box_aspect(hi - lo)
    save_figure(fig, path, DPI, tight=True)
