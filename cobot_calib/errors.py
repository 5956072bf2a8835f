"""Error types. An :class:`InputError` always names the file and, where known, the row,
column or key and what was expected; the CLI prints it and exits with code 2. A message
describes what is wrong with the input; it never quotes a file's content (a line, a cell)."""
from __future__ import annotations

from pathlib import Path


class InputError(ValueError):
    """Bad user input (file, config, table) with a precise location."""

    def __init__(self, message: str, *, file: str | Path | None = None, row: int | None = None,
                 column: str | None = None, key: str | None = None, expected: str | None = None):
        self.file, self.row, self.column, self.key, self.expected = file, row, column, key, expected
        where = []
        if file is not None:
            where.append(str(file))
        if row is not None:
            where.append(f"row {row}")
        if column is not None:
            where.append(f"column '{column}'")
        if key is not None:
            where.append(f"key '{key}'")
        text = message
        if expected:
            text += f" (expected {expected})"
        super().__init__(f"{': '.join([', '.join(where)] if where else [])}{': ' if where else ''}{text}")


class CorruptOutputError(InputError):
    """An output the pipeline wrote earlier (a Parquet file under ``processed/``) is missing,
    truncated or not a valid file any more. Unlike other input errors it is repairable without
    the user: the task that writes the file can simply run again (the DAG may decide to)."""


class MissingOutputError(CorruptOutputError, FileNotFoundError):
    """A :class:`CorruptOutputError` for an output that is not there at all; also a
    ``FileNotFoundError``, so code that tolerates a missing optional output keeps doing so."""
