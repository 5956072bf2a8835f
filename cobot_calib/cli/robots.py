"""Robot commands over the kinematics core — ``fk``, ``robots``, ``export`` — and ``all`` (what
``make all`` runs)."""
from __future__ import annotations

import time
from pathlib import Path

import click
import numpy as np
from scipy.spatial.transform import Rotation

from cobot_calib.catalog import Catalog
from cobot_calib.errors import InputError


def parse_q(text: str, n: int, degrees: bool) -> np.ndarray:
    try:
        q = np.array([float(v) for v in text.replace(" ", "").split(",") if v != ""])
    except ValueError:
        raise InputError(f"--q must be comma-separated numbers, got {text!r}") from None
    if q.shape != (n,):
        raise InputError(f"--q has {q.size} values", expected=f"{n} joint values")
    return np.radians(q) if degrees else q


def format_pose(T: np.ndarray) -> str:
    T = np.where(np.abs(T) < 5e-13, 0.0, T)  # no "-0.000000" from round-off
    rpy = np.degrees(Rotation.from_matrix(T[:3, :3]).as_euler("xyz"))
    quat = Rotation.from_matrix(T[:3, :3]).as_quat()
    rows = ["position [m]     " + "  ".join(f"{v: .6f}" for v in T[:3, 3]),
            "rpy (xyz) [deg]  " + "  ".join(f"{v: .4f}" for v in rpy),
            "quat (x y z w)   " + "  ".join(f"{v: .6f}" for v in quat),
            "T_world_tool:"]
    rows += ["  [" + ", ".join(f"{v: .9f}" for v in r) + "]" for r in T]
    return "\n".join(rows)


@click.command(name="fk")
@click.option("--robot", default="panda", show_default=True,
              help="Robot name in configs/robots/ or a path to a robot YAML / model.yaml.")
@click.option("--q", "q_text", required=True, help='Joint values, comma-separated, e.g. "0,0,0,-1.57,0,1.57,0.785".')
@click.option("--deg", is_flag=True, help="Joint values in degrees (default radians).")
def fk_command(robot, q_text, deg):
    """Print the tool pose (and tool points) of ROBOT at configuration Q."""
    from cobot_calib.kinematics import fk, tool_points
    from cobot_calib.io.models import load_model

    model = load_model(robot)
    q = parse_q(q_text, model.n_joints, deg)
    if not model.within_limits(q, tol=1e-9)[0]:
        click.echo("warning: configuration outside the joint limits", err=True)
    click.echo(f"robot {model.name} ({model.convention}, {model.n_joints} joints)")
    click.echo(format_pose(fk(model, q)[0]))
    pts = np.atleast_2d(tool_points(model, q).reshape(-1, 3))
    for k, p in enumerate(pts):
        click.echo(f"tool point {k + 1} [m]  " + "  ".join(f"{v: .6f}" for v in p))


def export_robots(out: Path) -> list[str]:
    """Validate every robot config and write its nominal model.yaml + model.urdf under ``out``."""
    from cobot_calib.kinematics import fk
    from cobot_calib.io.models import export_model, load_model

    lines = []
    for path in Catalog.default().robot_configs():
        model = load_model(path)
        y, u = export_model(model, out / model.name, source={"from": str(path)})
        p0 = fk(model, np.zeros(model.n_joints))[0, :3, 3]
        lines.append(f"{model.name:<12} {model.convention:<12} {model.n_joints} joints  "
                     f"tool at q=0: ({p0[0]:.4f}, {p0[1]:.4f}, {p0[2]:.4f}) m  -> {y.parent}/")
    return lines


@click.command(name="robots")
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="Output folder (default reports/robots/).")
def robots_command(out):
    """Validate configs/robots/*.yaml and export each nominal model as model.yaml and model.urdf."""
    out = out or Catalog.default().robot_reports_dir()
    for line in export_robots(out):
        click.echo(line)


@click.command(name="export")
@click.argument("model_path")
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Output folder.")
@click.option("--convention", type=click.Choice(["standard_dh", "modified_dh"]), default=None,
              help="Convert to this DH convention first (exact).")
def export_command(model_path, out, convention):
    """Export MODEL_PATH (robot name, robot YAML or model.yaml) as model.yaml + model.urdf."""
    from cobot_calib.kinematics import convert
    from cobot_calib.io.models import export_model, load_model

    model = load_model(model_path)
    if convention:
        model = convert(model, convention)
    for p in export_model(model, out, source={"from": str(model_path)}):
        click.echo(f"wrote {p}")


@click.command(name="all")
def all_command():
    """Everything `make all` does: robot models, the default recordings if raw/ is empty, the DAG."""
    from cobot_calib.dag.run import run_pipeline
    from cobot_calib.simulate.cli import simulate_default

    t0 = time.perf_counter()
    cat = Catalog.default()
    click.echo("[1] robot models: validate configs/robots/*.yaml, export nominal models")
    for line in export_robots(cat.robot_reports_dir()):
        click.echo("    " + line)
    click.echo("[2] simulate default recordings (raw/ empty)")
    simulate_default()
    click.echo("[3] run the pipeline DAG")
    code = run_pipeline()
    click.echo(f"done in {time.perf_counter() - t0:.1f} s; outputs under {cat.reports}/")
    if code:
        raise SystemExit(code)
