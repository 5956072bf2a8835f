"""``pipeline compensate``: parse the arguments, call :func:`cobot_calib.apps.compensate.run.run`,
print one summary line."""
from __future__ import annotations

import click
import numpy as np


@click.command(name="compensate")
@click.option("--model", "model_path", required=True,
              help="Calibrated model: a model.yaml (e.g. reports/Pall/model.yaml) or a robot name / YAML.")
@click.option("--targets", "targets_path", required=True, type=click.Path(dir_okay=False),
              help="Targets CSV: x,y,z [m] (+ qx,qy,qz,qw or roll,pitch,yaw [rad]) [+ seed joint "
                   "columns], or a joint program (the joint columns only).")
@click.option("--out", required=True, type=click.Path(dir_okay=False),
              help="Output CSV (a Parquet file with the same stem is written beside it).")
@click.option("--point", default=1, show_default=True, type=click.IntRange(min=1),
              help="Tool point k of the model that must reach x,y,z.")
@click.option("--frame", type=click.Choice(["base", "world"]), default="base", show_default=True,
              help="Frame of the targets: the model's base frame or its world frame.")
@click.option("--nominal", default=None,
              help="Nominal robot (name or YAML): the model a joint program was taught with "
                   "(default: the robot named in the model file); for Cartesian targets without "
                   "seeds, its IK seeds the solution.")
@click.option("--tool", type=click.Choice(["calibrated", "nominal"]), default="calibrated",
              show_default=True, help="Joint program: whose tool defines the intended pose.")
@click.option("--tol-mm", default=1e-3, show_default=True, type=click.FloatRange(min=0, min_open=True),
              help="Position tolerance of a solved target, mm.")
@click.option("--tol-deg", default=float(np.degrees(1e-5)), show_default=True,
              type=click.FloatRange(min=0, min_open=True), help="Orientation tolerance, degrees.")
@click.option("--partial", is_flag=True,
              help="Write every row even if some targets are unreachable (solved = false; exit 1).")
def command(model_path, targets_path, out, point, frame, nominal, tool, tol_mm, tol_deg, partial):
    """Joint configurations with which the CALIBRATED robot reaches Cartesian targets, or a
    corrected joint program whose calibrated poses equal the nominal ones (docs/compensate.md).
    Unreachable targets: exit 2 with the rows named (nothing written), unless --partial."""
    from cobot_calib.apps.compensate.run import run

    s = run(model_path, targets_path, out, point=point, frame=frame, nominal=nominal, tool=tool,
            tol_pos=tol_mm * 1e-3, tol_rot=float(np.radians(tol_deg)), partial=partial)
    rot = "" if s["max_rot_residual_rad"] is None else f", {np.degrees(s['max_rot_residual_rad']):.2g}°"
    click.echo(f"{s['mode']}: {s['solved']}/{s['rows']} solved, worst residual "
               f"{1e3 * s['max_pos_residual_m']:.2g} mm{rot}; wrote {s['csv']} and {s['parquet']}")
    if s["unsolved"]:
        click.echo(f"error: {s['unsolved']}", err=True)
        raise SystemExit(1)       # (ctx.exit(1) would be swallowed by main: standalone_mode=False)
