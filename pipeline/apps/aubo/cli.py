"""``pipeline plan``: parse the arguments, run both planners, print the comparison table."""
from __future__ import annotations

from pathlib import Path

import click

from pipeline import catalog
from pipeline.apps.aubo.run import run_plan


@click.command(name="plan")
@click.option("--robot", default="aubo_i5", show_default=True, help="Robot name in configs/robots/ or a robot YAML.")
@click.option("--plan", "plan_path", default="configs/plans/screws.yaml", show_default=True,
              type=click.Path(dir_okay=False), help="Plan file (scene, screws, order; docs/plan.md).")
@click.option("--out", default="reports/plan/", show_default=True, type=click.Path(file_okay=False),
              help="Output folder.")
@click.option("--seeds", default=10, show_default=True, type=click.IntRange(min=1),
              help="Number of RRTConnect seeds (repeatability).")
def command(robot, plan_path, out, seeds):
    """Straight-line Cartesian planning with closed-form IK vs OMPL RRTConnect (METHOD.md §8)."""
    plan_path = Path(plan_path)
    if not plan_path.is_absolute() and not plan_path.exists():
        plan_path = catalog.project_root() / plan_path      # e.g. run outside the checkout
    summary = run_plan(robot, plan_path, out, seeds, echo=click.echo)
    click.echo(Path(out, "report.md").read_text(encoding="utf-8").split("\n\nSpread:")[0])
    tm = summary["timing"]
    rrt_ms = "" if tm["rrt_segment_s"] is None else f", RRTConnect {1000 * tm['rrt_segment_s']:.1f} ms"
    click.echo(f"\nplanning time per segment: straight line {1000 * tm['line_segment_s']:.1f} ms{rrt_ms}")
    click.echo(f"wrote {out} in {tm['run_s']:.1f} s")
    if summary["failures"]:
        click.echo(f"{len(summary['failures'])} RRTConnect run(s) failed (see report.md)", err=True)
        click.get_current_context().exit(1)
