"""``pipeline design``: parse the arguments, call :func:`cobot_calib.apps.design.run.run`, print the
summary."""
from __future__ import annotations

import click


@click.command(name="design")
@click.option("--config", "config_path", required=True, type=click.Path(dir_okay=False),
              help="design.yaml (docs/design.md; examples in configs/examples/design/).")
@click.option("--out", required=True, type=click.Path(file_okay=False),
              help="Output folder: trajectory.csv, configs.csv, design.json, design.md.")
@click.option("--n", type=click.IntRange(min=1), default=None, help="Override n (configurations).")
@click.option("--candidates", type=click.IntRange(min=1), default=None, help="Override candidates.")
@click.option("--seed", type=int, default=None, help="Override the seed.")
def command(config_path, out, n, candidates, seed):
    """D-optimal configurations for a mocap or socket (self-motion) session, exported as an
    executable joint trajectory (csv joint log) and a configs file. Exit 1 when a check fails
    (limits, velocities, camera volume, coverage below the threshold of `pipeline check`)."""
    from cobot_calib.apps.design.run import run

    s = run(config_path, out, n=n, candidates=candidates, seed=seed)
    click.echo(s["text"])
    if s["warnings"]:
        for w in s["warnings"]:
            click.echo(f"warning: {w}", err=True)
        raise SystemExit(1)
