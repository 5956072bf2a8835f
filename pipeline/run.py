"""``pipeline run``: build the task graph from ``configs/pipeline.yaml`` and run it on dask."""
from __future__ import annotations

import time
from pathlib import Path

import click

from pipeline import catalog as C
from pipeline import dag
from pipeline.config import PipelineFile, load_yaml


def run_pipeline(config=None, raw=None, processed=None, reports=None, scheduler="threads",
                 workers=None, only=None, force=False, verbose=True) -> int:
    """Run the whole pipeline (or ``only`` one dataset / session); returns the exit code
    (0: everything succeeded, 1: some sessions/datasets failed, the others completed)."""
    t0 = time.perf_counter()
    cat = C.Catalog.default(raw, processed, reports, config)
    cfg = load_yaml(PipelineFile, cat.config)
    ctx = dag.Context(cat, cfg, force=force, verbose=verbose)
    from pipeline import graph
    removed = dag.clean_stale_temporaries(cat)
    tasks = graph.build(ctx, only=only)
    if verbose:
        print(f"pipeline run: {len(tasks)} tasks ({sum(t.kind == 'stage' for t in tasks.values())} session stages, "
              f"{sum(t.kind == 'dataset' for t in tasks.values())} identifications, "
              f"{sum(t.kind == 'validation' for t in tasks.values())} validations) on scheduler '{scheduler}'"
              + (f"; removed {removed} stale temporary files" if removed else ""), flush=True)
    results = dag.run_graph(ctx, tasks, scheduler=scheduler, workers=workers)
    lines, code = dag.summarise(results)
    if verbose:
        dag.echo(*lines, f"wall time {time.perf_counter() - t0:.1f} s; summary: {cat.summary_file()}")
    return code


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
@click.option("--quiet", is_flag=True, help="No per-task progress lines.")
def run_command(config, raw, processed, reports, scheduler, workers, only, force, quiet):
    """Run the calibration pipeline DAG; unchanged tasks are skipped (exit 1 if any dataset failed)."""
    code = run_pipeline(config, raw, processed, reports, scheduler, workers, only, force, not quiet)
    raise SystemExit(code)


def run_default() -> None:
    """What `make all` runs after the recordings exist."""
    code = run_pipeline()
    if code:
        raise SystemExit(code)
