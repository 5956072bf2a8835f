"""Parquet outputs with units, source hashes and provenance in the schema metadata
(DESIGN.md §3), written atomically."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.errors import CorruptOutputError, MissingOutputError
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
    """``(DataFrame, metadata dict)`` of a file written by :func:`write_parquet`.

    A truncated or otherwise unreadable file (or one whose ``pipeline`` metadata is not JSON)
    raises :class:`~pipeline.errors.CorruptOutputError` naming it, a missing one
    :class:`~pipeline.errors.MissingOutputError` (also a ``FileNotFoundError``): these files are
    the pipeline's own outputs, so the task that writes one can run again."""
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
    return table.to_pandas(), meta
