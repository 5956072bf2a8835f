"""The task graph: sessions → datasets → validations → reports, declared as data and run on
dask (DESIGN.md §2, §8, §9).

Every task is a pure-ish function of its upstream results and its input files, identified by a
**fingerprint**: the hash of the code version, the task's own config entry, the content of its
input files and its upstream fingerprints. A task whose fingerprint matches the one recorded in
``processed/_manifest/<task>.json`` (written only after all its outputs were renamed into
place) and whose outputs exist is skipped. A task that fails is reported and its dependants are
skipped; every other branch completes. A run killed at any moment leaves either a complete,
recorded task or one without a manifest entry, which the next run redoes.
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
import time
import traceback
from dataclasses import dataclass, field
from functools import lru_cache, partial
from pathlib import Path
from typing import Callable

from pipeline.catalog import Catalog
from pipeline.errors import InputError
from pipeline.io.files import atomic_write_text
from pipeline.io.parquet import file_hash


@dataclass
class Task:
    key: str                                  # "session/rsa/ingest", "dataset/P1/identify", …
    func: Callable                            # func(ctx, task, *upstream_payloads) -> payload dict
    deps: list[str] = field(default_factory=list)
    inputs: list[Path] = field(default_factory=list)   # files hashed into the fingerprint
    params: dict = field(default_factory=dict)         # config entry hashed into the fingerprint
    outputs: list[Path] = field(default_factory=list)  # must exist for a cache hit
    kind: str = "stage"                       # stage | dataset | validation | report
    # report tasks run even when some upstream failed and receive the upstream *records*
    # (status, error, payload) instead of the payloads


@dataclass(frozen=True)
class Context:
    """What every task may use: the catalog, the parsed pipeline config, run options."""

    catalog: Catalog
    config: object
    force: bool = False
    verbose: bool = True


@lru_cache(maxsize=1)
def code_version() -> str:
    """Hash of the package's source: any code change reruns everything downstream of it."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(p.relative_to(root).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def _manifest_path(ctx: Context, key: str) -> Path:
    return ctx.catalog.manifest_dir() / (key.replace("/", "__") + ".json")


def fingerprint(task: Task, upstream: list[dict]) -> str:
    h = hashlib.sha256()
    h.update(code_version().encode())
    h.update(task.key.encode())
    h.update(json.dumps(task.params, sort_keys=True, default=str).encode())
    for p in task.inputs:
        h.update(str(p).encode())
        h.update(file_hash(p).encode() if Path(p).exists() else b"<missing>")
    for u in upstream:
        h.update(str(u.get("fingerprint")).encode())
    return h.hexdigest()


def execute(ctx: Context, task: Task, *upstream: dict) -> dict:
    """Run one task with caching and failure isolation; returns a small result record."""
    t0 = time.perf_counter()
    bad = [u["key"] for u in upstream if u["status"] in ("failed", "skipped")]
    if task.kind == "report":      # reports are written from whatever succeeded
        bad = []
    if bad:
        why = "; ".join(f"{u['key']}: {u.get('error', '')}" for u in upstream
                        if u["status"] == "failed")
        return _report(ctx, {"key": task.key, "kind": task.kind, "status": "skipped",
                             "error": f"upstream failed: {', '.join(bad)}" + (f" ({why})" if why else ""),
                             "seconds": 0.0})
    fp = fingerprint(task, list(upstream))
    mpath = _manifest_path(ctx, task.key)
    if not ctx.force and mpath.exists() and all(Path(o).exists() for o in task.outputs):
        try:
            rec = json.loads(mpath.read_text())
        except (OSError, json.JSONDecodeError):
            rec = {}
        if rec.get("fingerprint") == fp:
            return _report(ctx, {"key": task.key, "kind": task.kind, "status": "cached", "fingerprint": fp,
                                 "payload": rec.get("payload", {}), "seconds": time.perf_counter() - t0})
    if mpath.exists():
        mpath.unlink()      # the outputs are about to change: never trust the old record
    try:
        args = upstream if task.kind == "report" else [u.get("payload", {}) for u in upstream]
        payload = task.func(ctx, task, *args) or {}
    except InputError as exc:
        return _report(ctx, {"key": task.key, "kind": task.kind, "status": "failed", "error": str(exc),
                             "seconds": time.perf_counter() - t0})
    except Exception as exc:  # noqa: BLE001 - one broken dataset must not stop the others
        tb = traceback.format_exc(limit=3)
        return _report(ctx, {"key": task.key, "kind": task.kind, "status": "failed",
                             "error": f"{type(exc).__name__}: {exc}", "traceback": tb,
                             "seconds": time.perf_counter() - t0})
    rec = {"key": task.key, "kind": task.kind, "status": "ran", "fingerprint": fp, "payload": payload,
           "seconds": time.perf_counter() - t0}
    atomic_write_text(mpath, json.dumps({"fingerprint": fp, "payload": payload, "code": code_version(),
                                         "outputs": [str(o) for o in task.outputs]}, default=str, indent=1))
    return _report(ctx, rec)


def _report(ctx: Context, rec: dict) -> dict:
    if ctx.verbose:
        status = rec["status"]
        extra = f" - {rec['error']}" if rec.get("error") else ""
        print(f"  [{status:>7}] {rec['seconds']:6.2f} s  {rec['key']}{extra}", flush=True)
    return rec


# --------------------------------------------------------------------------- running
def to_dask(ctx: Context, tasks: dict[str, Task]) -> dict:
    """The low-level dask graph: ``{key: (execute, ctx, task, *dep_keys)}``."""
    return {k: (partial(execute, ctx, t), *t.deps) for k, t in tasks.items()}


def limit_worker_threads() -> None:
    """One BLAS thread per worker (our matrices are small; dask provides the parallelism)."""
    from threadpoolctl import threadpool_limits
    threadpool_limits(1)


def run_graph(ctx: Context, tasks: dict[str, Task], scheduler: str = "threads", workers: int | None = None) -> dict[str, dict]:
    """Run every task on the chosen scheduler; returns ``{key: result record}``."""
    missing = {d for t in tasks.values() for d in t.deps if d not in tasks}
    if missing:
        raise ValueError(f"tasks depend on unknown tasks: {sorted(missing)}")
    graph = to_dask(ctx, tasks)
    keys = list(tasks)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    if scheduler.startswith("tcp://") or scheduler == "local-cluster":
        from distributed import Client, LocalCluster
        cluster = None
        if scheduler == "local-cluster":
            cluster = LocalCluster(n_workers=workers or 2, threads_per_worker=1, processes=True,
                                   dashboard_address=None)
            address = cluster.scheduler_address
        else:
            address = scheduler
        with Client(address) as client:
            client.run(limit_worker_threads)
            values = client.get(graph, keys)
        if cluster is not None:
            cluster.close()
    else:
        import dask
        get = {"sync": dask.get, "synchronous": dask.get}.get(scheduler)
        if get is None:
            if scheduler == "threads":
                from dask.threaded import get
            elif scheduler == "processes":
                from dask.multiprocessing import get
            else:
                raise InputError(f"unknown scheduler '{scheduler}'",
                                 expected="sync, threads, processes, local-cluster or tcp://host:port")
        kw = {"num_workers": workers} if workers and scheduler in ("threads", "processes") else {}
        values = get(graph, keys, **kw)
    return dict(zip(keys, values))


def summarise(results: dict[str, dict]) -> tuple[list[str], int]:
    """Run summary lines and the exit code (0 all datasets fine, 1 some failed)."""
    counts: dict[str, int] = {}
    for r in results.values():
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    secs = sum(r.get("seconds", 0.0) for r in results.values() if r["status"] == "ran")
    lines = [f"{len(results)} tasks: " + ", ".join(f"{v} {k}" for k, v in sorted(counts.items()))
             + f"; {secs:.1f} s of task time"]
    failed = [r for r in results.values() if r["status"] in ("failed", "skipped")]
    for r in failed:
        lines.append(f"  {r['status']}: {r['key']}: {r.get('error', '')}")
    return lines, (1 if failed else 0)


def clean_stale_temporaries(catalog: Catalog) -> int:
    """Remove temporary files left by a killed run (they were never renamed into place)."""
    n = 0
    for root in (catalog.processed, catalog.reports):
        if root.is_dir():
            for p in root.rglob(".*.tmp"):
                p.unlink(missing_ok=True)
                n += 1
    return n


def echo(*lines: str) -> None:
    for line in lines:
        print(line, file=sys.stdout, flush=True)
