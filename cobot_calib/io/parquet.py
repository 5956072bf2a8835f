"""Parquet outputs that third-party tools read well (DESIGN.md §3), written atomically.

Every file written by :func:`write_parquet` carries

- **the unit of each column as Arrow field metadata** (``field.metadata[b"unit"]``, e.g. ``m``,
  ``rad``, ``s (mocap clock)``), which pyarrow, polars and duckdb show without knowing this
  project. A writer may name columns by glob patterns (``"q_*": "rad"``, ``"*": "m"``): they are
  resolved against the real columns when writing (an exact name beats a pattern, a longer
  pattern beats a shorter one), and a key that matches no column is an error, so the units
  always name real columns;
- **provenance under the schema-level key** ``pipeline``: one JSON object with ``units`` (the
  same resolved column → unit map), ``sources`` (file → sha256 of what the writing task read:
  the raw files relative to ``raw/`` for ingest; the Parquet files read, relative to
  ``processed/``, for every later task — see :func:`recording_reads`) and the writer's own
  JSON values (session, clock sync, rejection counts, …). Values are real JSON: numpy scalars
  and arrays become numbers and lists; anything else that is not JSON is rejected instead of
  being written as a Python repr.

Column names of the pipeline's own tables are SQL identifiers (``[A-Za-z_][A-Za-z0-9_]*``, see
:func:`sql_name`), so ``SELECT q_joint1, p1_x FROM 'base.parquet'`` needs no quoting in duckdb.
"""
from __future__ import annotations

import datetime as _dt
import fnmatch
import hashlib
import json
import os
import re
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from cobot_calib.errors import CorruptOutputError, MissingOutputError
from cobot_calib.io.files import atomic_path

META_KEY = b"pipeline"
UNIT_KEY = b"unit"
_PATTERN_CHARS = set("*?[")
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def file_hash(path: str | Path, chunk: int = 1 << 20) -> str:
    """sha256 of a file's bytes (or of every file in a folder, in name order)."""
    path = Path(path)
    h = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for f in files:
        with open(f, "rb") as fh:
            while block := fh.read(chunk):
                h.update(block)
    return h.hexdigest()


def sql_name(*parts: str) -> str:
    """A column name that needs no quoting in SQL: the ``parts`` joined by ``_``, every character
    outside ``[A-Za-z0-9_]`` replaced by ``_`` (a leading digit gets a ``_`` in front).
    ``sql_name("q", "joint1") == "q_joint1"``, ``sql_name("Tool:Marker 1", "x") == "Tool_Marker_1_x"``.
    Writers and readers of a column build its name with the same call."""
    name = re.sub(r"[^0-9A-Za-z_]", "_", "_".join(str(p) for p in parts))
    return "_" + name if not name or name[0].isdigit() else name


def is_sql_name(name: str) -> bool:
    """True for a column name that is a plain SQL identifier (no quoting needed)."""
    return _IDENTIFIER.fullmatch(name) is not None


def resolve_units(columns, units: dict[str, str] | None, path: str | Path | None = None) -> dict[str, str]:
    """Column → unit for ``columns`` from ``units``, whose keys are column names or glob patterns
    (``fnmatch``: ``*``, ``?``, ``[…]``). An exact name wins over a pattern, a longer pattern
    over a shorter one. A key that matches no column raises ``ValueError`` naming it (a writer's
    mistake: the units must describe the file's real columns)."""
    columns = [str(c) for c in columns]
    out: dict[str, str] = {}
    rank: dict[str, int] = {}
    for key, unit in (units or {}).items():
        is_pattern = bool(_PATTERN_CHARS & set(key))
        hits = fnmatch.filter(columns, key) if is_pattern else [key] if key in columns else []
        if not hits:
            raise ValueError(f"{path or 'write_parquet'}: units key {key!r} matches no column "
                             f"(columns: {columns})")
        score = 1 << 30 if not is_pattern else len(key.replace("*", ""))
        for c in hits:
            if score >= rank.get(c, -1):
                out[c], rank[c] = str(unit), score
    return {c: out[c] for c in columns if c in out}


def _jsonable(value, key: str = ""):
    """``value`` as plain JSON types; numpy scalars/arrays become numbers/lists, paths and dates
    strings. Anything else raises ``TypeError`` naming the key (never a truncated repr)."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist(), key)
    if isinstance(value, dict):
        return {str(k): _jsonable(v, f"{key}.{k}" if key else str(k)) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v, f"{key}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, (set, frozenset)):
        return sorted(_jsonable(v, key) for v in value)
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if isinstance(value, (_dt.datetime, _dt.date, _dt.time)):
        return value.isoformat()
    raise TypeError(f"Parquet metadata '{key}': {type(value).__name__} is not JSON "
                    "(pass numbers, strings, lists or dicts)")


def _finite(value):
    """JSON has no NaN/inf: they become ``null`` so every JSON parser reads the metadata."""
    if isinstance(value, float):
        return value if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return value


# -- sources: the Parquet files a task read -----------------------------------------------------
_READS: ContextVar[dict | None] = ContextVar("pipeline_parquet_reads", default=None)


@contextmanager
def recording_reads(root: str | Path):
    """Within this block (one task: the DAG runner opens it around every task) every
    :func:`read_parquet` records the file's sha256, and :func:`write_parquet` without explicit
    ``sources`` writes those as its ``sources``, named relative to ``root`` (``processed/``).
    Yields the ``{name: sha256}`` dict. Context-local, so tasks in parallel threads do not mix."""
    reads: dict = {"root": Path(root), "files": {}}
    token = _READS.set(reads)
    try:
        yield reads["files"]
    finally:
        _READS.reset(token)


def _record_read(path: Path) -> None:
    reads = _READS.get()
    if reads is None:
        return
    try:
        name = Path(os.path.relpath(path.resolve(), reads["root"].resolve())).as_posix()
    except ValueError:          # another drive (Windows)
        name = path.resolve().as_posix()
    reads["files"][name] = file_hash(path)


def read_sources() -> dict[str, str]:
    """The ``{name: sha256}`` of the Parquet files read so far in the current
    :func:`recording_reads` block (empty outside one)."""
    reads = _READS.get()
    return dict(reads["files"]) if reads else {}


def hash_sources(paths, root: str | Path) -> dict[str, str]:
    """``{path relative to root: sha256}`` of the existing files among ``paths``: the ``sources``
    of an output built from what a task was handed rather than what it read."""
    root = Path(root).resolve()
    return {Path(os.path.relpath(Path(p).resolve(), root)).as_posix(): file_hash(p)
            for p in paths if Path(p).is_file()}


# -- write / read -------------------------------------------------------------------------------
def with_field_units(table: pa.Table, units: dict[str, str] | None, path: str | Path | None = None,
                     metadata: dict | None = None) -> pa.Table:
    """``table`` with each column's unit (keys resolved by :func:`resolve_units`) in its Arrow
    field metadata (``unit``), and the schema metadata ``metadata`` when given (else kept)."""
    return _set_units(table, resolve_units(table.column_names, units, path), metadata)


def _set_units(table: pa.Table, resolved: dict[str, str], metadata: dict | None) -> pa.Table:
    fields = [f.with_metadata({**(f.metadata or {}), UNIT_KEY: resolved[f.name].encode()})
              if f.name in resolved else f for f in table.schema]
    meta = table.schema.metadata if metadata is None else metadata
    return pa.Table.from_arrays(table.columns, schema=pa.schema(fields, metadata=meta))


def write_parquet(df: pd.DataFrame, path: str | Path, *, units: dict[str, str] | None = None,
                  sources: dict[str, str] | None = None, **extra) -> Path:
    """Write ``df`` to ``path`` atomically. ``units`` (column names or glob patterns → unit,
    resolved by :func:`resolve_units`) go into each column's Arrow field metadata (``unit``) and,
    resolved, into the schema-level ``pipeline`` JSON together with ``sources`` (name → sha256;
    by default the Parquet files read so far by the current task, :func:`read_sources`) and
    any JSON-able ``extra``."""
    table = pa.Table.from_pandas(df, preserve_index=False)
    resolved = resolve_units(table.column_names, units, path)
    if sources is None:
        sources = read_sources()
    payload = _finite(_jsonable({"units": resolved, "sources": dict(sources), **extra}))
    meta = dict(table.schema.metadata or {})
    meta[META_KEY] = json.dumps(payload, allow_nan=False).encode()
    table = _set_units(table, resolved, meta)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return Path(path)


def field_units(path: str | Path) -> dict[str, str]:
    """Column → unit from a Parquet file's Arrow field metadata (what any Arrow reader sees)."""
    schema = pq.read_schema(path)
    return {f.name: f.metadata[UNIT_KEY].decode() for f in schema if f.metadata and UNIT_KEY in f.metadata}


def read_parquet(path: str | Path) -> tuple[pd.DataFrame, dict]:
    """``(DataFrame, metadata dict)`` of a file written by :func:`write_parquet`.

    A truncated or otherwise unreadable file (or one whose ``pipeline`` metadata is not JSON)
    raises :class:`~cobot_calib.errors.CorruptOutputError` naming it, a missing one
    :class:`~cobot_calib.errors.MissingOutputError` (also a ``FileNotFoundError``): these files are
    the pipeline's own outputs, so the task that writes one can run again. Inside
    :func:`recording_reads` the file's sha256 is recorded as a source of the task's outputs."""
    path = Path(path)
    if not path.is_file():
        raise MissingOutputError("output file is missing (deleted?)", file=path,
                                 expected="the file written by an earlier stage: rerun it")
    try:
        table = pq.read_table(path)
        raw = (table.schema.metadata or {}).get(META_KEY)
        meta = json.loads(raw) if raw else {}
    except (pa.ArrowException, OSError, ValueError) as exc:
        why = "truncated" if "magic bytes" in str(exc) or path.stat().st_size < 12 else "corrupt"
        raise CorruptOutputError(f"not a readable Parquet file ({why}: {type(exc).__name__}, "
                                 f"{path.stat().st_size} bytes)", file=path,
                                 expected="a complete Parquet file written by the pipeline: rerun "
                                          "the stage that writes it (or `pipeline run --force`)") from None
    _record_read(path)
    return table.to_pandas(), meta
