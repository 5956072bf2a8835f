"""The task runner: tasks declared as data (:mod:`cobot_calib.dag.graph`) run on dask with caching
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

:func:`explain` (``pipeline run --dry-run``) predicts, without running anything, which tasks
would run and why: each record keeps the fingerprint's parts (code version, config-slice hash,
input hashes, upstream fingerprints) and the task's duration (the progress display's ETA).
Tasks print nothing themselves under :func:`run_graph` with a ``progress``: the scheduler's
callbacks report starts and ends in the calling process (:mod:`cobot_calib.dag.progress`), which
prints the one line per task (:func:`task_line`) off a terminal.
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

from cobot_calib.catalog import Catalog
from cobot_calib.errors import InputError
from cobot_calib.io.files import atomic_write_text
from cobot_calib.io.parquet import file_hash, recording_reads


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
    verbose: bool = True      # print one line per finished task (when no progress display runs it)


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


def fingerprint_parts(task: Task, upstream: list[dict]) -> dict:
    """What a fingerprint is made of: the code version, the config slice (as canonical JSON),
    each input file's sha256 (``<missing>``) and each upstream task's fingerprint. Recorded in
    the manifest so that :func:`explain` can say which of them changed."""
    return {"code": code_version(),
            "params": json.dumps(task.params, sort_keys=True, default=str),
            "inputs": {str(p): file_hash(p) if Path(p).exists() else "<missing>" for p in task.inputs},
            "upstream": [[str(u.get("key")), str(u.get("fingerprint"))] for u in upstream]}


def fingerprint_of(task: Task, parts: dict) -> str:
    h = hashlib.sha256()
    h.update(parts["code"].encode())
    h.update(task.key.encode())
    h.update(parts["params"].encode())
    for p, digest in parts["inputs"].items():
        h.update(p.encode())
        h.update(digest.encode())
    for _, fp in parts["upstream"]:
        h.update(fp.encode())
    return h.hexdigest()


def fingerprint(task: Task, upstream: list[dict]) -> str:
    return fingerprint_of(task, fingerprint_parts(task, upstream))


def recorded_parts(parts: dict) -> dict:
    """The parts as the manifest keeps them: the config slice as its hash."""
    return {**parts, "params": hashlib.sha256(parts["params"].encode()).hexdigest()[:16]}


def output_record(path: Path) -> dict:
    st = path.stat()
    return {"path": str(path), "size": st.st_size, "mtime_ns": st.st_mtime_ns, "sha256": file_hash(path)}


def output_problem(recorded: list, outputs: list[Path]) -> str | None:
    """``None`` when every declared output exists and is the file the recorded run wrote (same
    size, and the same sha256 when the modification time moved: cheap when nothing was
    touched); else what is wrong with the first one that is not."""
    by_path = {r.get("path"): r for r in recorded if isinstance(r, dict)}
    for o in outputs:
        o = Path(o)
        r = by_path.get(str(o))
        if r is None:               # not written by that run (a report's failed part): still absent?
            if o.exists():
                return f"output {o} appeared (the recorded run did not write it)"
            continue
        if not o.is_file():
            return f"output {o} is missing"
        st = o.stat()
        if st.st_size != r.get("size"):
            return f"output {o} was altered (size {st.st_size} instead of {r.get('size')} bytes)"
        if st.st_mtime_ns != r.get("mtime_ns") and file_hash(o) != r.get("sha256"):
            return f"output {o} was altered (content changed)"
    return None


def outputs_intact(recorded: list, outputs: list[Path]) -> bool:
    """Every declared output exists and is the file the recorded run wrote (:func:`output_problem`)."""
    return output_problem(recorded, outputs) is None


def _checked_outputs(task: Task, recorded: list) -> list[Path]:
    """The declared outputs and every other file the recorded run wrote (a report's figures)."""
    declared = set(map(Path, task.outputs))
    extra = [Path(r["path"]) for r in recorded if isinstance(r, dict) and Path(r["path"]) not in declared]
    return list(task.outputs) + extra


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
        # the root causes: the failed tasks themselves, not the chain of skips below them
        roots = {}
        for u in upstream:
            if u["key"] in bad:
                roots.update(u.get("roots") or {u["key"]: u.get("error", "")})
        mpath = _manifest_path(ctx, task.key)
        remove_outputs(task, _read_record(mpath).get("outputs") or [])
        mpath.unlink(missing_ok=True)
        why = "; ".join(f"{k}: {v}" for k, v in roots.items())
        return _report(ctx, {"key": task.key, "kind": task.kind, "status": "skipped", "roots": roots,
                             "error": f"upstream failed: {', '.join(roots)}" + (f" ({why})" if why else ""),
                             "seconds": 0.0})
    parts = fingerprint_parts(task, list(upstream))
    fp = fingerprint_of(task, parts)
    mpath = _manifest_path(ctx, task.key)
    rec = _read_record(mpath)
    recorded = rec.get("outputs") or []
    if not ctx.force and rec:
        if rec.get("fingerprint") == fp and outputs_intact(recorded, _checked_outputs(task, recorded)):
            return _report(ctx, {"key": task.key, "kind": task.kind, "status": "cached", "fingerprint": fp,
                                 "payload": rec.get("payload", {}), "seconds": time.perf_counter() - t0})
    mpath.unlink(missing_ok=True)      # the outputs are about to change: never trust the old record
    try:
        args = upstream if task.tolerant else [u.get("payload", {}) for u in upstream]
        with recording_reads(ctx.catalog.processed):     # the Parquet files it reads → its outputs' sources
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
                                         "outputs": outputs, "parts": recorded_parts(parts),
                                         "seconds": round(rec["seconds"], 3)}, default=str, indent=1))
    return _report(ctx, rec)


def task_line(rec: dict) -> str:
    """The one line a finished task prints: ``  [    ran]   0.03 s  session/grid/base``
    (tests and scripts parse these lines; the live display prints the same ones)."""
    extra = f" - {rec['error']}" if rec.get("error") else ""
    return f"  [{rec['status']:>7}] {rec['seconds']:6.2f} s  {rec['key']}{extra}"


def _report(ctx: Context, rec: dict) -> dict:
    if ctx.verbose:
        print(task_line(rec), flush=True)
    return rec


# --------------------------------------------------------------------------- explain (--dry-run)
def _topological(tasks: dict[str, Task]) -> list[str]:
    order, state = [], {}

    def visit(k):
        if state.get(k) == 2:
            return
        if state.get(k) == 1:
            raise ValueError(f"the task graph has a cycle through {k}")
        state[k] = 1
        for d in tasks[k].deps:
            if d in tasks:
                visit(d)
        state[k] = 2
        order.append(k)

    for k in tasks:
        visit(k)
    return order


def _changes(old: dict, new: dict, what: str) -> list[str]:
    out = []
    for k in sorted(set(old) | set(new)):
        if k not in old:
            out.append(f"{what} {k} is new")
        elif k not in new:
            out.append(f"{what} {k} is no longer one")
        elif old[k] != new[k]:
            out.append(f"{what} {k} changed" if what == "input file" or new[k] != "<missing>"
                       else f"{what} {k} is missing")
    return out


def explain(ctx: Context, tasks: dict[str, Task]) -> dict[str, dict]:
    """What a run would do, without running anything: per task (in dependency order) ``status``
    (``run`` or ``cached``), ``reasons`` (why it is not cached: ``--force``, never ran or its
    last run failed / was interrupted, the code version, its config slice, an input file, an
    upstream task that reruns or changed, a missing / altered output) and the ``seconds`` its
    last run took (``None`` when unknown). Fingerprints are computed as the run would (upstream
    ones from their inputs, so the prediction is exact unless a task fails)."""
    out: dict[str, dict] = {}
    fps: dict[str, str] = {}
    for key in _topological(tasks):
        task = tasks[key]
        parts = fingerprint_parts(task, [{"key": d, "fingerprint": fps.get(d)} for d in task.deps])
        fps[key] = fp = fingerprint_of(task, parts)
        rec = _read_record(_manifest_path(ctx, key))
        reasons: list[str] = []
        rerun_up = [d for d in task.deps if out.get(d, {}).get("status") == "run"]
        if ctx.force:
            reasons.append("--force")
        elif not rec:
            reasons.append("no record of a successful run (never ran, failed, or was interrupted)")
        elif rec.get("fingerprint") != fp:
            old = rec.get("parts")
            if rec.get("code") not in (None, parts["code"]):
                reasons.append(f"code version changed ({rec.get('code')} → {parts['code']})")
            if old:
                if old.get("params") != recorded_parts(parts)["params"]:
                    reasons.append("its config slice changed")
                reasons += _changes(old.get("inputs") or {}, parts["inputs"], "input file")
                reasons += [f"upstream task {d} reruns" for d in rerun_up]
                before = {d: f for d, f in old.get("upstream") or []}
                changed_up = [d for d, f in parts["upstream"] if d not in rerun_up and before.get(d) != f]
                reasons += [f"upstream task {d} changed" for d in changed_up]
            elif rerun_up:
                reasons += [f"upstream task {d} reruns" for d in rerun_up]
            if not reasons:
                reasons.append("fingerprint changed (its record keeps no details)")
        if rec and not ctx.force:
            problem = output_problem(rec.get("outputs") or [], _checked_outputs(task, rec.get("outputs") or []))
            if problem:
                reasons.append(problem)
        out[key] = {"key": key, "kind": task.kind, "status": "run" if reasons else "cached",
                    "reasons": reasons, "seconds": rec.get("seconds"), "fingerprint": fp}
    return out


def has_record(ctx: Context, key: str) -> bool:
    """Whether a successful run of ``key`` is recorded (it may still rerun if its inputs changed)."""
    return _manifest_path(ctx, key).is_file()


def last_seconds(ctx: Context, tasks: dict[str, Task]) -> dict[str, float]:
    """How long each task's last successful run took (from its manifest record; for the ETA)."""
    out = {}
    for key in tasks:
        s = _read_record(_manifest_path(ctx, key)).get("seconds")
        if isinstance(s, (int, float)):
            out[key] = float(s)
    return out


# --------------------------------------------------------------------------- running
def to_dask(ctx: Context, tasks: dict[str, Task]) -> dict:
    """The low-level dask graph: ``{key: (execute, ctx, task, *dep_keys)}``."""
    return {k: (partial(execute, ctx, t), *t.deps) for k, t in tasks.items()}


def limit_worker_threads() -> None:
    """One BLAS thread per worker (our matrices are small; dask provides the parallelism)."""
    from threadpoolctl import threadpool_limits
    threadpool_limits(1)


def run_graph(ctx: Context, tasks: dict[str, Task], scheduler: str = "threads", workers: int | None = None,
              progress=None) -> dict[str, dict]:
    """Run every task on the chosen scheduler; returns ``{key: result record}``. ``progress``:
    an object with ``started(key)`` and ``finished(record)`` (:class:`cobot_calib.dag.progress.Progress`),
    called in this process as tasks start and end (on a dask cluster: as results arrive)."""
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
            if progress is None:
                values = client.get(graph, keys)
            else:
                from distributed import as_completed
                futures = client.get(graph, keys, sync=False)
                for f in as_completed(futures):
                    progress.finished(f.result())
                values = [f.result() for f in futures]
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
        if progress is None:
            values = get(graph, keys, **kw)
        else:
            from dask.callbacks import Callback

            def pretask(key, dsk, state):
                progress.started(key)

            def posttask(key, result, dsk, state, worker_id):
                progress.finished(result)

            with Callback(pretask=pretask, posttask=posttask):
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
