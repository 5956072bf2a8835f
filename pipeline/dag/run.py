"""``pipeline run`` as a library function: lock the processed folder, build the task graph from
the pipeline config, run it on dask, summarise (exit code 0 / 1)."""
from __future__ import annotations

import contextlib
import fcntl
import os
import time

from pipeline.catalog import Catalog
from pipeline.config import PipelineFile, load_yaml
from pipeline.dag import runner
from pipeline.errors import InputError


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


def run_pipeline(config=None, raw=None, processed=None, reports=None, scheduler="threads",
                 workers=None, only=None, force=False, verbose=True, wait=False,
                 allow_untrusted=False) -> int:
    """Run the whole pipeline (or ``only`` one dataset / session); returns the exit code
    (0: everything succeeded; 1: some sessions/datasets failed — the others completed — or a
    dataset's pooled model is untrusted, unless ``allow_untrusted``)."""
    t0 = time.perf_counter()
    cat = Catalog.default(raw, processed, reports, config)
    cfg = load_yaml(PipelineFile, cat.config)
    ctx = runner.Context(cat, force=force, verbose=verbose)
    from pipeline.dag import graph

    with run_lock(cat, wait=wait):
        removed = runner.clean_stale_temporaries(cat)
        tasks = graph.build(ctx, cfg, only=only)
        if verbose:
            kinds = [t.kind for t in tasks.values()]
            print(f"pipeline run: {len(tasks)} tasks ({kinds.count('stage')} session stages, "
                  f"{kinds.count('dataset')} identifications, {kinds.count('validation')} validations) "
                  f"on scheduler '{scheduler}'"
                  + (f"; removed {removed} stale temporary files" if removed else ""), flush=True)
        results = runner.run_graph(ctx, tasks, scheduler=scheduler, workers=workers)
    lines, code = runner.summarise(results)
    untrusted = untrusted_models(results)
    if untrusted:
        lines.append(f"  untrusted: {', '.join(untrusted)} (degenerate data: see their report.md"
                     + ("; allowed by --allow-untrusted)" if allow_untrusted else "; exit 1 — --allow-untrusted keeps 0)"))
        if not allow_untrusted:
            code = max(code, 1)
    if verbose:
        runner.echo(*lines, f"wall time {time.perf_counter() - t0:.1f} s; summary: {cat.summary_file()}")
    return code
