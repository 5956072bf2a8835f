"""Figure set-up for every PNG the pipeline writes: headless and atomic.

Figures are :class:`matplotlib.figure.Figure` objects, never pyplot: nothing is global (no
``matplotlib.use("Agg")``, no figure registry to close), so drawing works without a display
and in threads; saving renders through the Agg canvas. :func:`save_figure` writes through a
temporary file and a rename (:func:`cobot_calib.io.files.atomic_path`) and leaves out the
``Software`` text chunk, so the bytes depend on the drawing only, not on the matplotlib
version string.
"""
from __future__ import annotations

from pathlib import Path

from cobot_calib.io.files import atomic_path

PNG_METADATA = {"Software": None}


def new_figure(width: float, height: float, **subplots):
    """``(fig, axes)``: a ``width`` × ``height`` inch figure and its axes as a 2-D array
    (``fig.subplots(squeeze=False, **subplots)``, e.g. ``nrows=2, sharex=True`` or
    ``subplot_kw={"projection": "3d"}``)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height))
    return fig, fig.subplots(squeeze=False, **subplots)


def save_figure(fig, path: str | Path, dpi: float, tight: bool = False) -> Path:
    """Write ``fig`` to ``path`` as PNG at ``dpi`` atomically (``tight``: apply
    ``fig.tight_layout()`` first); returns ``path``."""
    if tight:
        fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi, metadata=PNG_METADATA)
    return Path(path)
