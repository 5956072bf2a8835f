"""``pipeline run``: the calibration DAG (:func:`cobot_calib.dag.run.run_pipeline`)."""
from __future__ import annotations

from pathlib import Path

import click


@click.command(name="run")
@click.option("--config", type=click.Path(path_type=Path), default=None, help="Pipeline config (default configs/pipeline.yaml).")
@click.option("--raw", type=click.Path(path_type=Path), default=None, help="Raw sessions folder (default raw/).")
@click.option("--processed", type=click.Path(path_type=Path), default=None, help="Stage outputs (default processed/).")
@click.option("--reports", type=click.Path(path_type=Path), default=None, help="Reports (default reports/).")
@click.option("--scheduler", default="threads", show_default=True,
              help="sync | threads | processes | local-cluster | tcp://host:port of a running dask scheduler.")
@click.option("--workers", type=int, default=None, help="Worker count for threads/processes/local-cluster.")
@click.option("--only", default=None, help="Run only what one dataset or session needs.")
@click.option("--force", is_flag=True, help="Ignore the cache and rerun every task.")
@click.option("--dry-run", is_flag=True,
              help="List the tasks that would run and why (code version, config slice, input file, "
                   "upstream task, missing or altered output); run nothing, write nothing.")
@click.option("--wait", is_flag=True, help="Wait for another run on the same processed folder instead of exit 2.")
@click.option("--allow-untrusted", is_flag=True, help="Exit 0 even when a dataset's pooled model is untrusted.")
@click.option("-q", "--quiet", is_flag=True, help="No progress output (same as `pipeline -q run`).")
@click.option("-v", "--verbose", count=True, help="Also why each task runs and the traceback of failures; "
                                                   "with --dry-run, the cached tasks too (same as `pipeline -v run`).")
def run_command(config, raw, processed, reports, scheduler, workers, only, force, dry_run, wait,
                allow_untrusted, quiet, verbose):
    """Run the calibration pipeline DAG; unchanged tasks are skipped (exit 1 if any dataset failed
    or a pooled model is untrusted).

    On a terminal a live line shows the tasks done / running / left, the ETA and the task that
    runs longest; piped or logged, each finished task prints one line
    (`  [    ran]   0.03 s  session/grid/base`)."""
    from cobot_calib.dag import progress
    from cobot_calib.dag.run import run_pipeline

    level = progress.QUIET if quiet else progress.VERBOSE if verbose else True
    code = run_pipeline(config, raw, processed, reports, scheduler, workers, only, force, level,
                        wait=wait, allow_untrusted=allow_untrusted, dry_run=dry_run)
    raise SystemExit(code)
