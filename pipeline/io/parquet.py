"""Parquet outputs with units, source hashes and provenance in the schema metadata
(DESIGN.md §3), written atomically."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.io.files import atomic_path

META_KEY = b"pipeline"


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


def write_parquet(df: pd.DataFrame, path: str | Path, *, units: dict[str, str] | None = None,
                  sources: dict[str, str] | None = None, **extra) -> Path:
    """Write ``df`` to ``path`` atomically; ``units`` per column, ``sources`` (name → sha256) and
    any JSON-able ``extra`` go into the schema metadata under the key ``pipeline``."""
    table = pa.Table.from_pandas(df, preserve_index=False)
    meta = dict(table.schema.metadata or {})
    meta[META_KEY] = json.dumps({"units": units or {}, "sources": sources or {}, **extra},
                                default=str).encode()
    table = table.replace_schema_metadata(meta)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return Path(path)


def read_parquet(path: str | Path) -> tuple[pd.DataFrame, dict]:
    """``(DataFrame, metadata dict)`` of a file written by :func:`write_parquet`."""
    table = pq.read_table(path)
    raw = (table.schema.metadata or {}).get(META_KEY)
    return table.to_pandas(), (json.loads(raw) if raw else {})
