"""Run a dual-robot base calibration end to end: read the config and tables, calibrate, write
every output (``run``), and the short text summary the command prints (``summary_text``)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from cobot_calib.apps.dualbase.calibration import ALL, DualbaseResult, calibrate
from cobot_calib.apps.dualbase.config import load_config
from cobot_calib.apps.dualbase.frames import nominal_points, tool_frame
from cobot_calib.apps.dualbase.multilateration import MM, DegenerateGeometry
from cobot_calib.apps.dualbase.recording import write_rrd
from cobot_calib.apps.dualbase.report import plot_residuals, render_report
from cobot_calib.apps.dualbase.results import result_tables, write_result_tables
from cobot_calib.apps.dualbase.tables import load_measurements, load_tool_poses
from cobot_calib.errors import InputError
from cobot_calib.geometry import euler_zyx
from cobot_calib.io.files import atomic_write_text
from cobot_calib.io.parquet import file_hash


@dataclass
class RunOutput:
    result: DualbaseResult
    tables: dict[str, pd.DataFrame]
    files: dict[str, Path]


def run(config_path: str | Path, table_path: str | Path | None = None,
        out_dir: str | Path = "processed/dualbase", reports_dir: str | Path = "reports/dualbase",
        tool_table: str | Path | None = None) -> RunOutput:
    """Read inputs, calibrate, and write every output: the Parquet tables to ``out_dir``,
    ``report.md``, ``residuals.png`` and ``dualbase.rrd`` to ``reports_dir`` (nothing is written
    if anything fails before the writing starts; each file is replaced atomically)."""
    config_path = Path(config_path)
    cfg = load_config(config_path)
    if table_path is None:
        if cfg.table is None:
            raise InputError("no measurement table: pass --table or set 'table' in the config",
                             file=config_path, key="table")
        table_path = config_path.parent / cfg.table
    table_path = Path(table_path)
    robots = [r.name for r in cfg.robots]
    table = load_measurements(table_path, robots)
    found = sorted(g for g in table["group"].unique() if g)
    for g in cfg.groups or []:
        if g not in found:
            raise InputError(f"group {g!r} is not in the table {table_path.name} "
                             f"(groups found: {', '.join(found) or 'none'})",
                             file=config_path, key="groups")
    g = cfg.geometry
    try:
        result = calibrate(table, robots, nominal_points(g.z1_mm * MM, g.z2_mm * MM, g.x3_mm * MM),
                           cfg.fit.settings(), cfg.groups,
                           {r.name: r.near() for r in cfg.robots if r.near_mm})
    except DegenerateGeometry as exc:
        raise InputError(str(exc), file=table_path) from None
    inputs = {str(table_path): file_hash(table_path), str(config_path): file_hash(config_path)}
    if tool_table is not None:
        tool_table = Path(tool_table)
        for robot, (T_B_T, T_B_E) in load_tool_poses(tool_table, robots).items():
            result.tool_frames[robot] = tool_frame(T_B_T, T_B_E)
        inputs[str(tool_table)] = file_hash(tool_table)

    tables = result_tables(result, table)
    reports_dir = Path(reports_dir)
    files = write_result_tables(tables, Path(out_dir), inputs)
    files["plot"] = plot_residuals(result, tables, reports_dir / "residuals.png")
    report = render_report(result, tables, inputs, files["plot"].name)
    files["report"] = atomic_write_text(reports_dir / "report.md", report)
    files["rrd"] = write_rrd(result, table, reports_dir / "dualbase.rrd",
                             "dualbase:" + ":".join(inputs.values()))
    return RunOutput(result, tables, files)


def summary_text(out: RunOutput) -> str:
    """Short plain-text summary printed by the command."""
    res = out.result
    pts = out.tables["points"]
    pts = pts[pts["group"] == ALL]
    std = out.tables["points_std"]
    std = std[std["group"] == ALL]
    lines = [f"{'robot':<10} {'point':<5} {'x_mm':>10} {'y_mm':>10} {'z_mm':>10} "
             f"{'rms_mm':>7} {'n_used':>6} {'gross':>5}"]
    for p, s in zip(pts.itertuples(), std.itertuples()):
        lines.append(f"{p.robot:<10} {p.point:<5} {p.x_mm:10.3f} {p.y_mm:10.3f} {p.z_mm:10.3f} "
                     f"{p.rms_mm:7.3f} {p.n_used:6d} {s.n_gross:5d}")
    for robot in (r for r in res.robots[1:] if res.has_frame(r, res.robots[0])):
        T = res.frame(robot, res.robots[0])
        a = np.rad2deg(euler_zyx(T[:3, :3]))
        t = T[:3, 3] / MM
        lines.append(f"T_{robot}_{res.robots[0]}: t = ({t[0]:.3f}, {t[1]:.3f}, {t[2]:.3f}) mm, "
                     f"ZYX = ({a[0]:.4f}, {a[1]:.4f}, {a[2]:.4f}) deg")
    rep = out.tables["repeatability"]
    for r in rep[rep["item"].str.startswith("T_")].itertuples():
        lines.append(f"repeatability {r.item} ({r.group_1} vs {r.group_2}): "
                     f"Δp = {r.delta_p_mm:.3f} mm, Δa = {r.delta_a_deg:.4f} deg")
    for robot, tf in res.tool_frames.items():
        lines.append(f"T_E_T {robot}: residual rms {tf.position_rms / MM:.3f} mm, "
                     f"{np.rad2deg(tf.angle_rms):.4f} deg")
    lines += [f"note: {n}" for n in res.notes]
    lines.append(f"wrote {len(out.files)} files: {out.files['report'].parent}/, "
                 f"{out.files['points'].parent}/")
    return "\n".join(lines)
