"""Markdown tables for every report (``reports/summary.md``, ``reports/<dataset>/report.md``,
the dual-robot and planning reports): one writer, so every table escapes and formats alike."""
from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

MISSING = "–"     # a NaN cell when floats are formatted


def cell(value, floatfmt: str | None = None) -> str:
    """One cell: ``format(value, floatfmt)`` for a float when ``floatfmt`` is given (NaN shown
    as ``–``), else ``str(value)``; a ``|`` is escaped so it cannot split the row."""
    if floatfmt is not None and isinstance(value, (float, np.floating)):
        return MISSING if np.isnan(value) else format(value, floatfmt)
    return str(value).replace("|", "\\|")


def table(header: Sequence, rows: Iterable[Sequence], floatfmt: str | None = None) -> list[str]:
    """A Markdown table as a list of lines: the header row, the ``|---|`` rule and one line per
    row (cells by :func:`cell`). Rows may be any sequences, e.g. ``df.itertuples(index=False)``."""
    out = ["| " + " | ".join(cell(h) for h in header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(cell(v, floatfmt) for v in row) + " |" for row in rows]
    return out


def frame_table(df, floatfmt: str | None = ".3f") -> list[str]:
    """:func:`table` of a DataFrame's columns and rows (index left out)."""
    return table(list(df.columns), df.itertuples(index=False), floatfmt)
