"""Progress of long jobs (``pipeline run``, ``pipeline simulate``, ``make bench``): a live display
on a terminal, plain lines everywhere else.

On a terminal (stdout a TTY, ``TERM`` not ``dumb``) a :mod:`rich` live line shows the items done /
running / left, a bar, the ETA and the item that has been running longest, with the finished
items' lines scrolling above it (cached tasks only with ``-v``). Anywhere else — a pipe, a log
file, CI, pytest's capture — each finished item prints exactly its plain line (for the DAG
``  [    ran]   0.03 s  session/grid/base``, :func:`cobot_calib.dag.runner.task_line`), which scripts
and tests parse. ``NO_COLOR`` (any value) turns colours off; ``-q`` shows nothing, ``-v`` adds
why each task ran and the traceback of a failure.

Verbosity is process-wide (:func:`set_verbosity`, set by the ``pipeline -q/-v`` group options):
0 quiet, 1 normal, 2 verbose.
"""
from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Iterable

QUIET, NORMAL, VERBOSE = 0, 1, 2
_VERBOSITY = NORMAL
STATUS_STYLE = {"ran": "green", "cached": "dim", "failed": "bold red", "skipped": "yellow"}
DEFAULT_SECONDS = 0.5       # expected duration of an item never seen before (until some finish)


def set_verbosity(level: int) -> None:
    """0 quiet, 1 normal, 2 verbose (``pipeline -q`` / ``-v``)."""
    global _VERBOSITY
    _VERBOSITY = max(QUIET, min(VERBOSE, int(level)))


def verbosity() -> int:
    return _VERBOSITY


def no_color() -> bool:
    """https://no-color.org: ``NO_COLOR`` set to any non-empty value disables colour."""
    return bool(os.environ.get("NO_COLOR"))


def is_terminal(stream=None) -> bool:
    stream = sys.stdout if stream is None else stream
    try:
        return bool(stream.isatty()) and os.environ.get("TERM", "") != "dumb"
    except (AttributeError, ValueError):
        return False


def format_seconds(s: float | None) -> str:
    if s is None:
        return "?"
    s = max(0.0, float(s))
    if s < 60:
        return f"{s:.0f} s" if s >= 10 else f"{s:.1f} s"
    m, sec = divmod(int(round(s)), 60)
    return f"{m}:{sec:02d} min" if m < 60 else f"{m // 60}:{m % 60:02d} h"


class Progress:
    """Progress of a known set of items (``keys``), run by up to ``workers`` at a time.

    ``started(key)`` when an item begins (optional: without it, items count as running only
    once some finished), ``finished(record, line=None)`` when it ends (``record``: ``key``,
    ``status``, ``seconds``, optional ``error`` / ``traceback``; ``line``: the plain line to
    print, default :func:`cobot_calib.dag.runner.task_line`), ``echo(text)`` for any other output,
    ``close()`` at the end (also as a context manager). ``expected``: seconds per key from an
    earlier run (the ETA; unknown keys take the mean of the items that ran so far).
    ``track_running=False``: the caller cannot say when an item starts (the status line leaves
    out "running" and "longest"; the ETA assumes ``workers`` items run).
    ``reasons``: why each key will run (printed under its line with ``-v``). ``live``: force the
    live display on or off (default: on a terminal only); ``level``: verbosity (default the
    process-wide one)."""

    def __init__(self, keys: Iterable[str], *, title: str = "", workers: int = 1,
                 expected: dict[str, float] | None = None, reasons: dict[str, list[str]] | None = None,
                 live: bool | None = None, level: int | None = None, stream=None,
                 track_running: bool = True):
        self.keys = list(keys)
        self.track_running = track_running
        self.title = title
        self.workers = max(1, int(workers or 1))
        self.expected = dict(expected or {})
        self.reasons = reasons or {}
        self.level = verbosity() if level is None else level
        self.stream = stream
        self.running: dict[str, float] = {}
        self.done: dict[str, dict] = {}
        self.counts: dict[str, int] = {}
        self.ran_seconds: list[float] = []
        self.t0 = time.perf_counter()
        self.lock = threading.Lock()
        self._live = None
        self._console = None
        if self.level > QUIET and (is_terminal(self.out) if live is None else live):
            self._start_live()

    # ------------------------------------------------------------------ output
    @property
    def out(self):
        return sys.stdout if self.stream is None else self.stream   # looked up late (pytest swaps it)

    @property
    def live(self) -> bool:
        return self._live is not None

    def _start_live(self) -> None:
        try:
            from rich.console import Console
            from rich.live import Live
        except ImportError:           # plain lines without rich
            return
        self._console = Console(file=self.out, no_color=no_color(), highlight=False,
                                force_terminal=True, soft_wrap=True)
        self._live = Live(console=self._console, get_renderable=self._renderable, refresh_per_second=4,
                          transient=True, redirect_stdout=True, redirect_stderr=False)   # stray prints go above
        self._live.start()

    def echo(self, text: str, style: str | None = None) -> None:
        """A line of output (above the live display on a terminal)."""
        if self.level <= QUIET:
            return
        if self._live is not None:
            from rich.text import Text

            self._console.print(Text(text, style=style or ""))
        else:
            print(text, file=self.out, flush=True)

    # ------------------------------------------------------------------ events
    def started(self, key: str) -> None:
        with self.lock:
            self.running.setdefault(str(key), time.perf_counter())

    def finished(self, rec: dict, line: str | None = None) -> None:
        key = str(rec.get("key"))
        status = rec.get("status", "ran")
        with self.lock:
            self.running.pop(key, None)
            self.done[key] = rec
            self.counts[status] = self.counts.get(status, 0) + 1
            if status == "ran":
                self.ran_seconds.append(float(rec.get("seconds") or 0.0))
        if self.level <= QUIET:
            return
        if line is None:
            from cobot_calib.dag.runner import task_line
            line = task_line(rec)
        if self._live is not None and status == "cached" and self.level < VERBOSE:
            return                    # counted in the live line; listed with -v
        self.echo(line, STATUS_STYLE.get(status) if self._live is not None else None)
        if self.level >= VERBOSE:
            if status == "ran" and self.reasons.get(key):
                self.echo("            why: " + "; ".join(self.reasons[key]), "dim" if self._live else None)
            if status == "failed" and rec.get("traceback"):
                for tb in str(rec["traceback"]).rstrip().splitlines():
                    self.echo("            " + tb, "red" if self._live else None)

    def close(self) -> None:
        if self._live is not None:
            self._live.stop()
            self._live = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ------------------------------------------------------------------ state
    def _guess(self, key: str) -> float:
        if key in self.expected:
            return self.expected[key]
        return sum(self.ran_seconds) / len(self.ran_seconds) if self.ran_seconds else DEFAULT_SECONDS

    def snapshot(self) -> dict:
        """``done``, ``running``, ``left`` (not started), ``total``, ``elapsed``, ``eta`` (s) and
        ``longest`` (``(key, seconds)`` of the item running longest, or ``None``)."""
        now = time.perf_counter()
        with self.lock:
            done, running = len(self.done), dict(self.running)
            pending = [k for k in self.keys if k not in self.done and k not in running]
            work = sum(self._guess(k) for k in pending)
            work += sum(max(self._guess(k) - (now - t), 0.0) for k, t in running.items())
        left_items = len(pending) + len(running)
        eta = work / max(1, min(self.workers, left_items)) if left_items else 0.0
        longest = max(running.items(), key=lambda kv: now - kv[1], default=None)
        return {"done": done, "running": len(running), "left": len(pending), "total": len(self.keys),
                "elapsed": now - self.t0, "eta": eta,
                "longest": None if longest is None else (longest[0], now - longest[1])}

    def status_line(self) -> str:
        """``12/40 done · 2 running · 26 left · ETA 14 s · longest: dataset/Pall/identify 8.1 s``."""
        s = self.snapshot()
        parts = [f"{s['done']}/{s['total']} done"] + ([f"{s['running']} running"] if self.track_running else [])
        parts += [f"{s['left']} left", f"{format_seconds(s['elapsed'])} elapsed", f"ETA {format_seconds(s['eta'])}"]
        if s["longest"] is not None:
            parts.append(f"longest: {s['longest'][0]} {format_seconds(s['longest'][1])}")
        return " · ".join(parts)

    def _renderable(self):
        """Two lines: the title, a bar and ``done/total``; then the rest of :meth:`status_line`."""
        from rich.console import Group
        from rich.progress_bar import ProgressBar
        from rich.table import Table
        from rich.text import Text

        s = self.snapshot()
        grid = Table.grid(padding=(0, 1))
        grid.add_row(Text(self.title, style="bold"),
                     ProgressBar(total=max(s["total"], 1), completed=s["done"], width=30),
                     Text(f"{s['done']}/{s['total']}"))
        rest = self.status_line().split(" · ", 1)[1]
        return Group(grid, Text("  " + rest, style="dim", no_wrap=True, overflow="ellipsis"))
