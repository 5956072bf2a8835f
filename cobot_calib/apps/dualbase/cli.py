"""``pipeline dualbase``: parse the arguments, run the calibration, print the summary."""
from __future__ import annotations

from pathlib import Path

import click

from cobot_calib.apps.dualbase.run import run, summary_text


@click.command(name="dualbase")
@click.option("--config", "config_path", required=True,
              type=click.Path(dir_okay=False, path_type=Path), help="dualbase.yaml")
@click.option("--table", "table_path", default=None, type=click.Path(dir_okay=False, path_type=Path),
              help="Measurement CSV (mm); default: the config's 'table', relative to the config.")
@click.option("--out", "out_dir", default=Path("processed/dualbase"), show_default=True,
              type=click.Path(file_okay=False, path_type=Path), help="Parquet outputs.")
@click.option("--reports", "reports_dir", default=Path("reports/dualbase"), show_default=True,
              type=click.Path(file_okay=False, path_type=Path), help="report.md, PNG, .rrd.")
@click.option("--tool-table", default=None, type=click.Path(dir_okay=False, path_type=Path),
              help="Optional CSV of pendant and FK poses for the tool-centre frame [3.9, 3.10].")
def command(config_path, table_path, out_dir, reports_dir, tool_table):
    """Dual-robot base calibration from three-point wire-sensor measurements (METHOD.md §7).

    Multilaterates the three calibration points of the tool in every robot base, builds {G}
    in each base and the robot-to-robot transform, with repeatability between groups of teach
    points. See docs/dualbase.md.
    """
    click.echo(summary_text(run(config_path, table_path, out_dir, reports_dir, tool_table)))
