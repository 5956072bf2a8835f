"""``pipeline check``: recording reports without identification (cobot_calib.report.check)."""
from __future__ import annotations

from pathlib import Path

import click


@click.command(name="check")
@click.argument("sessions", nargs=-1, required=True)
@click.option("--raw", type=click.Path(path_type=Path), default=None, help="Raw sessions folder (default raw/).")
@click.option("--config", type=click.Path(path_type=Path), default=None,
              help="Pipeline config, for dataset names (default configs/pipeline.yaml).")
@click.option("--reports", type=click.Path(path_type=Path), default=None, help="Where the check reports go (default reports/check/).")
def check_command(sessions, raw, config, reports):
    """Check recordings (session names) or a dataset's pooled joint coverage (dataset names)
    without identifying anything; exit 1 when there are warnings."""
    from cobot_calib.report.check import check

    written, any_warn = check(list(sessions), raw, config, reports)
    for _, lines, path in written:
        click.echo("\n".join(lines))
        click.echo(f"(written to {path})\n")
    raise SystemExit(1 if any_warn else 0)
