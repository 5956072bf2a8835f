"""The task runner: tasks declared as data (:mod:`pipeline.dag.graph`) run on dask with caching
and failure isolation (DESIGN.md §2, §8, §9).

Every task is a function of its config slice (``Task.params``), its input files and its upstream
results, identified by a **fingerprint**: the hash of the code version, the task key, the slice,
the content of its input files and its upstream fingerprints. A task is served from the cache
only when the fingerprint recorded in ``processed/_manifest/<task>.json`` matches **and** every
declared output (and every file its payload lists under ``files``) is still the file that task
wrote (size, and the sha256 when the modification time changed); else it reruns. The record is written only after all outputs were renamed into
place, and removed before a task reruns, so a run killed at any moment leaves either a complete,
recorded task or one the next run redoes. A task that fails has its declared outputs removed
(no stale model next to a FAILED verdict) and its dependants skipped; every other branch
completes. Tasks whose ``needs`` is a subset of their ``deps`` (validations, reports) receive
the upstream *records* (status, error, payload) and decide themselves what a failed optional
input means.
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
    func: Callable                            # func(ctx, task, *upstream) -> payload dict
    deps: list[str] = field(default_factory=list)
    inputs: list[Path] = field(default_factory=list)   # files hashed into the fingerprint
    params: dict = field(default_factory=dict)         # the config slice: the task's only config
    outputs: list[Path] = field(default_factory=list)  # verified for a cache hit, removed on failure
    kind: str = "stage"                       # stage | dataset | validation | report
    needs: list[str] | None = None            # deps that must succeed (None: all); with a subset,
    # the function receives every upstream *record* instead of the payloads

    @property
    def tolerant(self) -> bool:
        return self.needs is not None


@dataclass(frozen=True)
class Context:
    """What every task may use besides its own ``params``: the catalog and run options."""

    catalog: Catalog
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


def output_record(path: Path) -> dict:
    st = path.stat()
    return {"path": str(path), "size": st.st_size, "mtime_ns": st.st_mtime_ns, "sha256": file_hash(path)}


def outputs_intact(recorded: list, outputs: list[Path]) -> bool:
    """Every declared output exists and is the file the recorded run wrote: same size, and the
    same sha256 when the modification time moved (cheap when nothing was touched)."""
    by_path = {r.get("path"): r for r in recorded if isinstance(r, dict)}
    for o in outputs:
        o = Path(o)
        r = by_path.get(str(o))
        if r is None:               # not written by that run (a report's failed part): still absent?
            if o.exists():
                return False
            continue
        if not o.is_file():
            return False
        st = o.stat()
        if st.st_size != r.get("size"):
            return False
        if st.st_mtime_ns != r.get("mtime_ns") and file_hash(o) != r.get("sha256"):
            return False
    return True


def remove_outputs(task: Task, recorded: list = ()) -> None:
    """A failed task leaves none of its outputs behind — the declared ones and those its last
    successful run recorded — or the previous run's would be read as this run's result."""
    for o in list(task.outputs) + [r["path"] for r in recorded if isinstance(r, dict) and "path" in r]:
        Path(o).unlink(missing_ok=True)


def _read_record(mpath: Path) -> dict:
    try:
        return json.loads(mpath.read_text()) if mpath.exists() else {}
    except (OSError, json.JSONDecodeError):
        return {}


def execute(ctx: Context, task: Task, *upstream: dict) -> dict:
    """Run one task with caching and failure isolation; returns a small result record."""
    t0 = time.perf_counter()
    needed = task.deps if task.needs is None else task.needs
    bad = [u["key"] for u in upstream if u["key"] in needed and u["status"] in ("failed", "skipped")]
    if bad:
        why = "; ".join(f"{u['key']}: {u.get('error', '')}" for u in upstream
                        if u["key"] in bad and u["status"] == "failed")
        if not why:     # skipped because of a failure further up: carry that error
            why = "; ".join(str(u.get("error", "")) for u in upstream if u["key"] in bad)
        mpath = _manifest_path(ctx, task.key)
        remove_outputs(task, _read_record(mpath).get("outputs") or [])
        mpath.unlink(missing_ok=True)
        return _report(ctx, {"key": task.key, "kind": task.kind, "status": "skipped",
                             "error": f"upstream failed: {', '.join(bad)}" + (f" ({why})" if why else ""),
                             "seconds": 0.0})
    fp = fingerprint(task, list(upstream))
    mpath = _manifest_path(ctx, task.key)
    rec = _read_record(mpath)
    recorded = rec.get("outputs") or []
    if not ctx.force and rec:
        extra = [Path(r["path"]) for r in recorded if isinstance(r, dict) and Path(r["path"]) not in set(map(Path, task.outputs))]
        if rec.get("fingerprint") == fp and outputs_intact(recorded, list(task.outputs) + extra):
            return _report(ctx, {"key": task.key, "kind": task.kind, "status": "cached", "fingerprint": fp,
                                 "payload": rec.get("payload", {}), "seconds": time.perf_counter() - t0})
    mpath.unlink(missing_ok=True)      # the outputs are about to change: never trust the old record
    try:
        args = upstream if task.tolerant else [u.get("payload", {}) for u in upstream]
        payload = task.func(ctx, task, *args) or {}
        missing = [str(o) for o in task.outputs if not Path(o).is_file()]
        if missing and not task.tolerant:      # a report may leave out what failed upstream
            raise RuntimeError(f"task did not write its declared outputs: {missing}")
        written = list(task.outputs) + [Path(f) for f in payload.get("files", [])]   # + what it reported writing
        outputs = [output_record(Path(o)) for o in dict.fromkeys(written) if Path(o).is_file()]
    except InputError as exc:
        remove_outputs(task, recorded)
        return _report(ctx, {"key": task.key, "kind": task.kind, "status": "failed", "error": str(exc),
                             "seconds": time.perf_counter() - t0})
    except Exception as exc:  # noqa: BLE001 - one broken dataset must not stop the others
        remove_outputs(task, recorded)
        tb = traceback.format_exc(limit=3)
        return _report(ctx, {"key": task.key, "kind": task.kind, "status": "failed",
                             "error": f"{type(exc).__name__}: {exc}", "traceback": tb,
                             "seconds": time.perf_counter() - t0})
    rec = {"key": task.key, "kind": task.kind, "status": "ran", "fingerprint": fp, "payload": payload,
           "seconds": time.perf_counter() - t0}
    atomic_write_text(mpath, json.dumps({"fingerprint": fp, "payload": payload, "code": code_version(),
                                         "outputs": outputs}, default=str, indent=1))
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
