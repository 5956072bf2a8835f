"""``pipeline run`` as a library function: lock the processed folder, build the task graph from
the pipeline config, run it on dask with a progress display (:mod:`cobot_calib.dag.progress`),
summarise (exit code 0 / 1); or, with ``dry_run``, only say what would run and why
(:func:`cobot_calib.dag.runner.explain`)."""
from __future__ import annotations

import contextlib
import fcntl
import os
import time

from cobot_calib.catalog import Catalog
from cobot_calib.config import PipelineFile, load_yaml
from cobot_calib.dag import progress as progress_
from cobot_calib.dag import runner
from cobot_calib.errors import InputError


@contextlib.contextmanager
def run_lock(catalog: Catalog, wait: bool = False):
    """One run at a time on a processed folder (a second one would redo the work and delete
    the first one's in-flight temporaries). ``wait``: block until the other run ends; else an
    :class:`InputError` (exit 2) naming the lock file and the holder's pid."""
    catalog.processed.mkdir(parents=True, exist_ok=True)
    path = catalog.processed / ".pipeline.lock"
    fh = open(path, "a+")
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            fh.seek(0)
            holder = fh.read().strip() or "?"
            raise InputError(f"another pipeline run (pid {holder}) is using this processed folder",
                             file=path, expected="one run at a time; wait for it or pass --wait") from None
        fh.seek(0)
        fh.truncate()
        fh.write(str(os.getpid()))
        fh.flush()
        yield path
    finally:
        with contextlib.suppress(OSError):
            fcntl.flock(fh, fcntl.LOCK_UN)
        fh.close()


def untrusted_models(results: dict[str, dict]) -> list[str]:
    """Datasets whose pooled model was identified but is not trusted (degenerate data)."""
    out = []
    for r in results.values():
        if r.get("kind") != "dataset" or r["status"] not in ("ran", "cached"):
            continue
        p = r.get("payload") or {}
        pooled = [m for m in p.get("models") or [] if m.get("label") == "pooled"]
        if pooled and not pooled[0].get("trusted", True):
            out.append(p.get("dataset", r["key"]))
    return out


def _level(verbose) -> int:
    """``verbose``: True (the process-wide verbosity, normal by default), False (quiet) or a level."""
    if verbose is True:
        return progress_.verbosity()
    if verbose is False or verbose is None:
        return progress_.QUIET
    return int(verbose)


def _workers(scheduler: str, workers: int | None) -> int:
    if scheduler in ("sync", "synchronous"):
        return 1
    return workers or os.cpu_count() or 1


def print_plan(ctx: runner.Context, tasks: dict, level: int) -> int:
    """Print what a run would do and why (nothing runs, nothing is written); exit code 0."""
    plan = runner.explain(ctx, tasks)
    todo = [p for p in plan.values() if p["status"] == "run"]
    known = [p["seconds"] for p in todo if p["seconds"] is not None]
    est = (f"; the last runs of the known ones took {sum(known):.1f} s of task time" if known else "")
    runner.echo(f"pipeline run --dry-run: {len(plan)} tasks, {len(todo)} would run, "
                f"{len(plan) - len(todo)} cached{est}")
    for p in plan.values():
        if p["status"] == "run":
            runner.echo(f"  [would run] {p['key']}: " + "; ".join(p["reasons"]))
        elif level >= progress_.VERBOSE:
            runner.echo(f"  [   cached] {p['key']}")
    return 0


def _prestart_figures(ctx: runner.Context, tasks: dict, scheduler: str) -> bool:
    """Start the report's figure workers at once when the report task will surely run (no
    record of it: a first run, or ``--force``) in this process (threads / sync scheduler): their
    start-up then overlaps the sessions and identifications instead of delaying the report."""
    if "report/summary" not in tasks or scheduler not in ("threads", "sync", "synchronous"):
        return False
    if not ctx.force and runner.has_record(ctx, "report/summary"):
        return False
    from cobot_calib.report import plots
    return plots.prestart() > 0


def run_pipeline(config=None, raw=None, processed=None, reports=None, scheduler="threads",
                 workers=None, only=None, force=False, verbose=True, wait=False,
                 allow_untrusted=False, dry_run=False) -> int:
    """Run the whole pipeline (or ``only`` one dataset / session); returns the exit code
    (0: everything succeeded; 1: some sessions/datasets failed — the others completed — or a
    dataset's pooled model is untrusted, unless ``allow_untrusted``). ``verbose``: True (the
    process-wide verbosity of :mod:`cobot_calib.dag.progress`), False (quiet) or a level 0–2;
    ``dry_run``: list what would run and why, run nothing (no lock taken, nothing written)."""
    t0 = time.perf_counter()
    level = _level(verbose)
    cat = Catalog.default(raw, processed, reports, config)
    cfg = load_yaml(PipelineFile, cat.config)
    ctx = runner.Context(cat, force=force, verbose=False)    # the progress display prints
    from cobot_calib.dag import graph

    if dry_run:
        return print_plan(ctx, graph.build(ctx, cfg, only=only), level)
    with run_lock(cat, wait=wait):
        removed = runner.clean_stale_temporaries(cat)
        tasks = graph.build(ctx, cfg, only=only)
        if level > progress_.QUIET:
            kinds = [t.kind for t in tasks.values()]
            print(f"pipeline run: {len(tasks)} tasks ({kinds.count('stage')} session stages, "
                  f"{kinds.count('dataset')} identifications, {kinds.count('validation')} validations) "
                  f"on scheduler '{scheduler}'"
                  + (f"; removed {removed} stale temporary files" if removed else ""), flush=True)
        reasons = None
        if level >= progress_.VERBOSE:          # why each task runs (hashes the inputs once more)
            reasons = {k: p["reasons"] for k, p in runner.explain(ctx, tasks).items()}
        warm = _prestart_figures(ctx, tasks, scheduler)
        try:
            with progress_.Progress(tasks, title="pipeline run", workers=_workers(scheduler, workers),
                                    expected=runner.last_seconds(ctx, tasks), reasons=reasons,
                                    level=level) as prog:
                results = runner.run_graph(ctx, tasks, scheduler=scheduler, workers=workers, progress=prog)
        finally:
            if warm:
                from cobot_calib.report import plots
                plots.release_prestarted()
    lines, code = runner.summarise(results)
    untrusted = untrusted_models(results)
    if untrusted:
        lines.append(f"  untrusted: {', '.join(untrusted)} (degenerate data: see their report.md"
                     + ("; allowed by --allow-untrusted)" if allow_untrusted else "; exit 1 — --allow-untrusted keeps 0)"))
        if not allow_untrusted:
            code = max(code, 1)
    if level > progress_.QUIET:
        runner.echo(*lines, f"wall time {time.perf_counter() - t0:.1f} s; summary: {cat.summary_file()}")
    return code
