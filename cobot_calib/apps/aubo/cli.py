"""``pipeline plan``: parse the arguments, run both planners, print the comparison table."""
from __future__ import annotations

from pathlib import Path

import click

from cobot_calib.catalog import Catalog


@click.command(name="plan")
@click.option("--robot", default="aubo_i5", show_default=True,
              help="Robot name (the project's configs/robots/, else the packaged robots) or a robot YAML.")
@click.option("--plan", "plan_path", default="screws", show_default=True,
              help="Plan file (scene, screws, order; docs/plan.md): a path, or a name in the "
                   "project's configs/plans/, else in the packaged plans.")
@click.option("--out", default=None, type=click.Path(file_okay=False),
              help="Output folder (default: the project's reports/plan/).")
@click.option("--seeds", default=10, show_default=True, type=click.IntRange(min=1),
              help="Number of RRTConnect seeds (repeatability).")
def command(robot, plan_path, out, seeds):
    """Straight-line Cartesian planning with closed-form IK vs OMPL RRTConnect (METHOD.md §8)."""
    import importlib.util

    if importlib.util.find_spec("ompl") is None:
        raise click.UsageError("`pipeline plan` needs OMPL, which is not installed: pip install 'ompl>=2.0,<3' "
                               "(or install the package with its 'plan' extra: pip install '.[plan]' in the checkout)")
    from cobot_calib.apps.aubo.run import run_plan

    cat = Catalog.default()
    plan_path = cat.plan_file(plan_path)
    out = Path(out) if out is not None else cat.plan_reports_dir()
    summary = run_plan(robot, plan_path, out, seeds, echo=click.echo)
    click.echo(Path(out, "report.md").read_text(encoding="utf-8").split("\n\nSpread:")[0])
    tm = summary["timing"]
    rrt_ms = "" if tm["rrt_segment_s"] is None else f", RRTConnect {1000 * tm['rrt_segment_s']:.1f} ms"
    click.echo(f"\nplanning time per segment: straight line {1000 * tm['line_segment_s']:.1f} ms{rrt_ms}")
    click.echo(f"wrote {out} in {tm['run_s']:.1f} s")
    if summary["failures"]:
        click.echo(f"{len(summary['failures'])} RRTConnect run(s) failed (see report.md)", err=True)
        click.get_current_context().exit(1)
