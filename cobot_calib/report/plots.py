"""The report figures (``reports/<dataset>/*.png``, described in ``docs/reports.md``).

Two halves: the *data* functions read what a figure shows from ``processed/`` (per-sample
errors, the identification joint samples, predicted and measured tool positions) and return
plain arrays; the *figure* functions take those arrays and write one PNG each, headless
(matplotlib's Agg canvas through :class:`matplotlib.figure.Figure`, never pyplot, so nothing is
global and nothing needs a display), atomically (:mod:`cobot_calib.report.figures`).

Units in the figures: mm for positions and errors, degrees for revolute joints (mm for
prismatic ones). Colours as in the Rerun recordings: nominal orange, calibrated blue, measured
green. Long series are reduced before drawing (binned mean with a min–max band) so that a figure
costs the same for 80 samples as for 300 000.
"""
from __future__ import annotations

import contextlib
import os
import threading
import time
from pathlib import Path

import numpy as np

from cobot_calib.report.figures import new_figure, save_figure

MM = 1e3
DPI = 90
NOMINAL = "#eb8228"
CALIBRATED = "#286edc"
MEASURED = "#3cb44b"
GROUP_COLORS = ("#286edc", "#e6194b", "#3cb44b", "#911eb4", "#f58231", "#42d4f4", "#808000", "#9a6324")
MAX_LINE_POINTS = 1500     # a longer series is drawn as binned mean + min–max band …
ENVELOPE_BINS = 600        # … over this many bins
MAX_PATH_SAMPLES = 400     # samples drawn in the tool-path figure
STRONG_CORRELATION = 0.9   # |ρ| above which a pair is "strongly correlated" (marked, listed)
MAX_WORKERS = 2            # figure-drawing processes (PIPELINE_PLOT_WORKERS overrides; 0: draw here)
STYLE = {"font.size": 8, "axes.titlesize": 9, "axes.labelsize": 8, "legend.fontsize": 7,
         "xtick.labelsize": 7, "ytick.labelsize": 7, "axes.grid": True, "grid.alpha": 0.3,
         "figure.titlesize": 10}


# --------------------------------------------------------------------------- drawing in parallel
def _usable_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:       # not on Linux
        return os.cpu_count() or 1


def _draw(fn, args) -> float:
    t0 = time.perf_counter()
    fn(*args)
    return time.perf_counter() - t0


_WARM: list = []                 # worker processes started ahead of a Renderer (:func:`prestart`)
_WARM_LOCK = threading.Lock()


def default_workers() -> int:
    env = os.environ.get("PIPELINE_PLOT_WORKERS")
    return int(env) if env not in (None, "") else min(MAX_WORKERS, _usable_cpus())


def prestart(workers: int | None = None) -> int:
    """Start the figure workers now, so that their Python and matplotlib start-up (~0.35 s each)
    overlaps the rest of a run instead of delaying the report; the next :class:`Renderer` of
    this process takes them. ``pipeline run`` calls it when its report task will run for
    sure (no record of it yet, or ``--force``). Returns how many are waiting."""
    workers = default_workers() if workers is None else workers
    with _WARM_LOCK:
        while len(_WARM) < (workers if workers >= 2 else 0):
            proc = _start_worker()
            if proc is None:
                break
            _WARM.append(proc)
        return len(_WARM)


def release_prestarted() -> None:
    """Stop the prestarted workers no Renderer took (their report task was cached)."""
    with _WARM_LOCK:
        procs, _WARM[:] = list(_WARM), []
    for proc in procs:
        Renderer._close(proc)


def _take_prestarted():
    with _WARM_LOCK:
        return _WARM.pop(0) if _WARM else None


def job_digest(fn, args) -> str:
    """What a figure job draws: the function, its arguments but the output path (the last), and
    the code version — equal digests draw identical PNGs."""
    import hashlib
    import pickle

    from cobot_calib.dag.runner import code_version

    blob = pickle.dumps((getattr(fn, "__module__", ""), getattr(fn, "__qualname__", repr(fn)), args[:-1],
                         code_version()), protocol=4)
    return hashlib.sha256(blob).hexdigest()


class Renderer:
    """Draws figure jobs ``(key, fn, *args)`` — ``fn`` a figure function of this module, the
    output path its last argument — in worker processes while the caller goes on gathering data.

    matplotlib costs ~20 ms per axes, nearly all of it Python holding the GIL, so threads do
    not help. The workers are plain ``python -m cobot_calib.report.plots`` subprocesses (no
    multiprocessing: nothing is forked from the pipeline's threaded process, no ``__main__`` is
    re-imported, and they work inside daemonic dask workers too), started at construction so
    that their matplotlib import overlaps the caller's data reading; jobs and results travel as
    pickles over their stdin / stdout, one feeder thread per worker. With fewer than two usable
    CPUs, with ``PIPELINE_PLOT_WORKERS=0`` or when no worker starts, the jobs are drawn in this
    process. A job that raises yields its error message; a job whose worker dies while drawing
    it is reported so (not retried here: it could take this process down too) and the other
    jobs go on.

    Workers are started at the first job that must be drawn (or taken from :func:`prestart`).
    ``state`` (a JSON file): figures only for what changed — a job whose :func:`job_digest` and
    output file (sha256) are those recorded there by the last Renderer is not drawn again
    (``unchanged`` lists their keys); the file is rewritten by :meth:`results`. ``reuse=False``
    draws every job but still records them (``pipeline run --force``)."""

    def __init__(self, workers: int | None = None, state: str | Path | None = None, reuse: bool = True):
        import queue

        self.workers = default_workers() if workers is None else workers
        self.jobs: queue.Queue = queue.Queue()
        self.results_: dict = {}
        self.local: list = []
        self.lock = threading.Lock()
        self.threads = []
        self.started = False
        self.was_parallel = False
        self.state = Path(state) if state is not None else None
        self.previous = _read_state(self.state) if reuse else {}
        self.recorded: dict[str, dict] = {}       # output path -> {"digest", "sha256"} of this run
        self.digests: dict = {}                   # key -> (output path, digest) of the jobs sent
        self.unchanged: list = []

    def _start(self) -> None:
        self.started = True
        for _ in range(self.workers if self.workers >= 2 else 0):
            proc = _take_prestarted() or _start_worker()
            if proc is None:
                break
            t = threading.Thread(target=self._feed, args=(proc,), daemon=True)
            t.start()
            self.threads.append(t)
        self.was_parallel = bool(self.threads)

    @property
    def parallel(self) -> bool:
        """Whether jobs go to worker processes (starts them if no job did yet)."""
        if not self.started:
            self._start()
        return bool(self.threads)

    def submit(self, key, fn, *args) -> None:
        args = tuple(str(Path(a).resolve()) if isinstance(a, Path) else a for a in args)  # workers' cwd may differ
        if self.state is not None and args:
            out, digest = str(args[-1]), job_digest(fn, args)
            old = self.previous.get(out)
            if old and old.get("digest") == digest and _sha256(out) == old.get("sha256"):
                self.recorded[out] = old
                self.results_[key] = (None, 0.0)
                self.unchanged.append(key)
                return
            self.digests[key] = (out, digest)
        if not self.started:
            self._start()
        if self.threads:
            self.jobs.put((key, fn, args))
        else:
            self.local.append((key, fn, args))

    def _feed(self, proc) -> None:
        import pickle

        try:
            ready = pickle.load(proc.stdout) == "ready"      # the worker has imported matplotlib
        except Exception:  # noqa: BLE001
            ready = False
        if not ready:            # it did not start: the other workers (or this process) draw
            self._close(proc)
            return
        try:
            while True:
                job = self.jobs.get()
                if job is None:
                    break
                try:
                    pickle.dump(job, proc.stdin)
                    proc.stdin.flush()
                    key, err, seconds = pickle.load(proc.stdout)
                except Exception as exc:  # noqa: BLE001 - it died drawing this job: not retried here
                    with self.lock:
                        self.results_[job[0]] = (f"the drawing process died ({type(exc).__name__}, exit code "
                                                 f"{proc.poll()})", 0.0)
                    break
                with self.lock:
                    self.results_[key] = (err, seconds)
        finally:
            self._close(proc)

    @staticmethod
    def _close(proc) -> None:
        with contextlib.suppress(Exception):
            proc.stdin.close()
        with contextlib.suppress(Exception):
            proc.wait(timeout=10)
        if proc.poll() is None:
            proc.kill()

    def results(self) -> dict:
        """key → ``(error message or None, seconds)``, once every job is done."""
        for _ in self.threads:
            self.jobs.put(None)
        for t in self.threads:
            t.join()
        self.threads = []
        while not self.jobs.empty():          # left behind by dead workers
            job = self.jobs.get()
            if job is not None:
                self.local.append(job)
        for key, fn, args in self.local:
            try:
                self.results_[key] = (None, _draw(fn, args))
            except Exception as exc:  # noqa: BLE001 - one figure must not cost the report
                self.results_[key] = (f"{type(exc).__name__}: {exc}", 0.0)
        out, self.results_, self.local = self.results_, {}, []
        if self.state is not None:
            for key, (path, digest) in self.digests.items():
                if key in out and out[key][0] is None and Path(path).is_file():
                    self.recorded[path] = {"digest": digest, "sha256": _sha256(path)}
            _write_state(self.state, self.recorded)
            self.digests = {}
        return out

    def close(self) -> None:
        if self.threads:
            self.results()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _sha256(path) -> str | None:
    import hashlib

    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def _read_state(path: Path | None) -> dict:
    import json

    if path is None:
        return {}
    try:
        data = json.loads(path.read_text())
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}


def _write_state(path: Path, recorded: dict) -> None:
    import json

    from cobot_calib.io.files import atomic_write_text

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(recorded, indent=1, sort_keys=True))


def _start_worker():
    import subprocess
    import sys

    root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([root] + [p for p in [os.environ.get("PYTHONPATH")] if p]),
               OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", MPLBACKEND="Agg")
    try:
        return subprocess.Popen([sys.executable, "-m", "cobot_calib.report.plots"], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env)
    except OSError:
        return None


def _worker_main() -> None:
    """``python -m cobot_calib.report.plots``: draw pickled jobs from stdin, answer on stdout."""
    import pickle
    import sys

    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)                          # stray prints must not corrupt the answers
    import matplotlib.backends.backend_agg  # noqa: F401 - imported before the first job arrives
    import matplotlib.figure  # noqa: F401

    pickle.dump("ready", out)
    out.flush()
    inp = sys.stdin.buffer
    while True:
        try:
            key, fn, args = pickle.load(inp)
        except EOFError:
            return
        try:
            answer = (key, None, _draw(fn, args))
        except Exception as exc:  # noqa: BLE001
            answer = (key, f"{type(exc).__name__}: {exc}", 0.0)
        pickle.dump(answer, out)
        out.flush()


# --------------------------------------------------------------------------- drawing helpers
@contextlib.contextmanager
def figure(path, width: float, height: float, margins=(0.7, 0.2, 0.55, 0.55), gaps=(0.6, 0.6), **subplots):
    """``(fig, axes)`` with ``axes`` a 2-D array; on exit the figure is written to ``path`` (PNG).

    The layout is fixed (``margins`` left, right, bottom, top and ``gaps`` between columns and
    rows, in inches): matplotlib's automatic layouts draw the figure several times and cost more
    than the drawing itself."""
    import matplotlib

    left, right, bottom, top = margins
    rows, cols = subplots.get("nrows", 1), subplots.get("ncols", 1)
    aw = (width - left - right - gaps[0] * (cols - 1)) / cols
    ah = (height - bottom - top - gaps[1] * (rows - 1)) / rows
    with matplotlib.rc_context(STYLE):
        fig, axes = new_figure(width, height, **subplots)
        fig.subplots_adjust(left=left / width, right=1 - right / width, bottom=bottom / height,
                            top=1 - top / height, wspace=gaps[0] / aw, hspace=gaps[1] / ah)
        yield fig, axes
        save_figure(fig, path, DPI)


def envelope(x: np.ndarray, y: np.ndarray, bins: int = ENVELOPE_BINS):
    """``(x_mid, mean, lo, hi)`` of ``y`` over ``bins`` equal-count bins of ``x`` (NaNs ignored)."""
    edges = np.linspace(0, len(x), bins + 1).astype(int)
    xm, mean, lo, hi = (np.full(bins, np.nan) for _ in range(4))
    for i, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
        seg = y[a:b]
        seg = seg[np.isfinite(seg)]
        if b > a:
            xm[i] = x[(a + b - 1) // 2]
        if len(seg):
            mean[i], lo[i], hi[i] = seg.mean(), seg.min(), seg.max()
    return xm, mean, lo, hi


def series(ax, x, y, color, label, marker=None, lw=1.0):
    """A line (with markers when short), or its binned mean and min–max band when long."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if len(x) <= MAX_LINE_POINTS:
        ax.plot(x, y, color=color, lw=lw, marker=marker, ms=2.5, label=label)
        return
    xm, mean, lo, hi = envelope(x, y)
    ax.fill_between(xm, lo, hi, color=color, alpha=0.25, lw=0)
    ax.plot(xm, mean, color=color, lw=lw, label=f"{label} (binned mean, band min–max)")


def joint_unit(joint_type: str) -> tuple[float, str]:
    """Factor and unit to show a joint value: degrees for revolute, mm for prismatic joints."""
    return (MM, "mm") if joint_type == "prismatic" else (np.degrees(1.0), "°")


# --------------------------------------------------------------------------- data
def read_errors(catalog, name: str):
    """``processed/results/<name>_errors.parquet`` (empty frame when missing)."""
    import pandas as pd

    from cobot_calib.io.parquet import read_parquet

    f = catalog.results_file(f"{name}_errors")
    return read_parquet(f)[0] if f.exists() else pd.DataFrame(columns=["model", "validation", "session", "sample", "error"])


def session_kind(catalog, session: str) -> str:
    from cobot_calib.report.rerun_rec import session_spec

    return session_spec(catalog, session).kind


def sample_times(catalog, session: str, n: int) -> np.ndarray | None:
    """Time (s from the first sample) of each of the ``n`` per-sample errors of a validation
    session: the joint log's clock for sphere sessions, the middle of each static window for
    mocap sessions (``n`` = windows × tool points); ``None`` when the session has no clock."""
    import pandas as pd

    kind = session_kind(catalog, session)
    try:
        if kind == "sphere":
            t = pd.read_parquet(catalog.stage_file(session, "joints"), columns=["time"])["time"].to_numpy()
        elif kind in ("random", "grid"):
            w = pd.read_parquet(catalog.stage_file(session, "segment"), columns=["start_time", "end_time"])
            t = 0.5 * (w.start_time.to_numpy() + w.end_time.to_numpy())
            if len(t) and n % len(t) == 0:
                t = np.repeat(t, n // len(t))
        else:
            return None
    except (OSError, KeyError, ValueError):
        return None
    if len(t) != n or not np.isfinite(t).all():
        return None
    return t - t[0]


JOINT_SOURCES = {"sphere": ("joints", ""), "random": ("segment", "q_"), "grid": ("segment", "q_"),
                 "circle": ("base", "q_")}       # q_<joint>: cobot_calib.tasks.columns.joint_column


def session_joints(catalog, session: str, names) -> np.ndarray:
    """The joint samples a dataset identifies from in one session, ``(N, n)`` rad / m: the joint
    log of a sphere session, the static windows of a random/grid session, the joint angles at
    the mocap frames of a circle session, the poses of a static table."""
    import pandas as pd

    from cobot_calib.tasks.sessions import read_static_table

    kind = session_kind(catalog, session)
    if kind == "static":
        return read_static_table(catalog, session)[0]
    stage, prefix = JOINT_SOURCES[kind]
    from cobot_calib.io.parquet import sql_name

    cols = [sql_name(prefix + nm) if prefix else nm for nm in names]
    return pd.read_parquet(catalog.stage_file(session, stage), columns=cols).to_numpy()


def dataset_coverage(catalog, sessions: list[str], cache: dict | None = None, bins: int = 20) -> dict:
    """Joint-range coverage of every joint sample of the dataset's sessions
    (:func:`cobot_calib.identify.validation.joint_coverage` per session, combined by counts, so a
    session shared by several datasets is read once): ``model`` (the first session's nominal:
    names, types, limits), ``n`` samples, ``frac`` and ``hist`` (% of all samples) as
    ``joint_coverage`` returns them for all samples together, ``groups`` (socket point → its
    sessions' histogram in % of all samples, when there are several points) and the visited
    ``lo`` / ``hi`` per joint."""
    from cobot_calib.identify.validation import joint_coverage
    from cobot_calib.report.rerun_rec import nominal_model, session_spec

    cache = {} if cache is None else cache
    model = nominal_model(catalog, sessions[0])
    counts: dict[str, np.ndarray] = {}
    lo, hi, n = np.full(model.n_joints, np.inf), np.full(model.n_joints, -np.inf), 0
    for s in sessions:
        if s not in cache:
            q = session_joints(catalog, s, model.joint_names)
            _, h = joint_coverage(q, model.q_min, model.q_max, bins=bins)
            cache[s] = (len(q), h * len(q) / 100.0, np.nanmin(q, axis=0, initial=np.inf),
                        np.nanmax(q, axis=0, initial=-np.inf))
        m, c, a, b = cache[s]
        point = session_spec(catalog, s).point or ""
        counts[point] = counts.get(point, 0) + c
        lo, hi, n = np.minimum(lo, a), np.maximum(hi, b), n + m
    total = sum(counts.values())
    hist = 100.0 * total / max(n, 1)
    groups = {g: 100.0 * c / max(n, 1) for g, c in counts.items()} if len(counts) > 1 else {}
    return {"model": model, "n": n, "frac": np.count_nonzero(total, axis=1) / bins, "hist": hist,
            "groups": groups, "lo": lo, "hi": hi}


def tool_paths(entry: str, calibrated, nominal, label: str) -> dict | None:
    """Measured, nominal and calibrated tool positions ``(N, 3)`` (m, first tool point) on one
    mocap validation set, read from the validation errors (``<dataset>_errors.parquet``: the
    predicted and target point of every scored sample — nothing is re-validated here).
    ``None`` when either model was not scored on ``entry``."""
    def first_point(df, lab):
        if df is None or df.empty or "px" not in df:
            return None
        g = df[(df.validation == entry) & (df.model == lab)]
        return g[g["point"] == 0] if "point" in g else g

    cal, nom = first_point(calibrated, label), first_point(nominal, "nominal")
    if cal is None or nom is None or cal.empty or len(cal) != len(nom):
        return None
    points = int(calibrated[(calibrated.validation == entry) & (calibrated.model == label)]["point"].max()) + 1 \
        if "point" in calibrated else 1
    return {"measured": cal[["tx", "ty", "tz"]].to_numpy(), "calibrated": cal[["px", "py", "pz"]].to_numpy(),
            "nominal": nom[["px", "py", "pz"]].to_numpy(), "session": cal["session"].astype(str).tolist(),
            "points": points}


# --------------------------------------------------------------------------- figures
def _log_axis(axis, lo: float, hi: float) -> None:
    """Log-scale ticks labelled as plain numbers (0.01, 0.02, 0.05, 0.1 …), no minor ticks."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullLocator

    decades = np.log10(max(hi, 1e-12) / max(lo, 1e-12))
    subs = (1.0, 2.0, 5.0) if decades <= 2.5 else (1.0, 3.0) if decades <= 4 else (1.0,)
    axis.set_major_locator(LogLocator(base=10, subs=subs))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.6g}"))
    axis.set_minor_locator(NullLocator())


def _model_colors(models: dict) -> list[str]:
    colors, other = [], iter(GROUP_COLORS[1:])
    for i, label in enumerate(models):
        colors.append(NOMINAL if label == "nominal" else CALIBRATED if CALIBRATED not in colors else next(other))
    return colors


def error_distributions(sets: dict[str, dict[str, np.ndarray]], title: str, path) -> None:
    """One panel per validation set: histograms of the per-sample position error of each model
    (``sets[entry][label]``, m) on log-spaced bins — nominal and calibrated errors differ by
    orders of magnitude — with each model's mean as a dashed line."""
    n = max(len(sets), 1)
    cols = min(n, 3)
    rows = -(-n // cols)
    with figure(path, 4.3 * cols, 3.0 * rows + 0.35, margins=(0.6, 0.15, 0.5, 0.6), gaps=(0.6, 0.8),
                nrows=rows, ncols=cols) as (fig, axes):
        for ax in axes.ravel()[n:]:
            ax.set_visible(False)
        for ax, (entry, models) in zip(axes.ravel(), sets.items()):
            finite = [e[np.isfinite(e) & (e > 0)] * MM for e in models.values()]
            allv = np.concatenate(finite) if finite else np.array([])
            if not len(allv):
                ax.set_title(f"{entry}: no errors", y=1.0)
                continue
            hi = float(allv.max())
            lo = min(float(np.percentile(allv, 0.1)), hi / 10)
            bins = np.geomspace(lo, hi * 1.0001, 41)
            top = 0.0
            for (label, e), color in zip(models.items(), _model_colors(models)):
                v = e[np.isfinite(e)] * MM
                h, _ = np.histogram(np.clip(v, lo, None), bins=bins)
                pct = 100.0 * h / max(len(v), 1)
                top = max(top, float(pct.max()))
                ax.stairs(pct, bins, color=color, fill=True, alpha=0.3)
                ax.stairs(pct, bins, color=color, lw=1.2, label=f"{label}: mean {v.mean():.3f}, max {v.max():.3f} mm")
                ax.axvline(v.mean(), color=color, ls="--", lw=1)
            ax.set_xscale("log")
            ax.set_xlim(lo, hi * 1.0001)
            ax.set_ylim(0, top * 1.35)            # room for the legend
            _log_axis(ax.xaxis, lo, hi)
            ax.set_xlabel("position error [mm] (log scale)")
            ax.set_ylabel("% of samples")
            counts = sorted({int(np.isfinite(e).sum()) for e in models.values()})
            ax.set_title(f"validation on {entry} ({' / '.join(map(str, counts))} samples)", y=1.0)
            ax.legend(loc="upper left")
        fig.suptitle(title)


def residuals(sets: dict[str, dict], title: str, path) -> None:
    """One panel per validation set: per-sample position error (mm) of each model along the
    set's sessions, laid back to back (``sets[entry] = {"x": …, "xlabel": …, "models": {label:
    errors}, "bounds": [(x, session)]}``)."""
    n = max(len(sets), 1)
    with figure(path, 9.0, 2.3 * n + 0.35, margins=(0.7, 0.15, 0.5, 0.6), gaps=(0.5, 0.8),
                nrows=n, ncols=1) as (fig, axes):
        for ax, (entry, d) in zip(axes[:, 0], sets.items()):
            vals = []
            for (label, e), color in zip(d["models"].items(), _model_colors(d["models"])):
                y = np.asarray(e, float) * MM
                vals.append(y[np.isfinite(y) & (y > 0)])
                series(ax, d["x"], y, color, label, marker="." if len(e) <= 300 else None)
            for x0, s in d["bounds"]:
                ax.axvline(x0, color="0.4", lw=0.8, ls=":")
                ax.annotate(s, (x0, 1.0), xycoords=("data", "axes fraction"), xytext=(3, -3),
                            textcoords="offset points", va="top", fontsize=7, color="0.3")
            v = np.concatenate(vals) if vals else np.array([])
            if len(v):
                ax.set_yscale("log")
                lo, hi = float(v.min()), float(v.max())
                ax.set_ylim(lo / 1.5, hi * 1.5)
                _log_axis(ax.yaxis, lo, hi)
                ax.set_ylabel("error [mm] (log scale)")
            ax.xaxis.set_major_locator(_locator(8))
            ax.set_xlabel(d["xlabel"])
            ax.set_title(f"validation on {entry}", y=1.0)
            ax.legend(loc="lower right", ncols=2)
        fig.suptitle(title)


def _locator(n: int):
    from matplotlib.ticker import MaxNLocator

    return MaxNLocator(n)


def correlation_heatmap(names: list[str], corr: np.ndarray, title: str, path,
                        threshold: float = STRONG_CORRELATION) -> None:
    """The parameter correlation matrix as a heat map (−1 blue … +1 red); cells with
    |ρ| > ``threshold`` off the diagonal are marked with a black dot."""
    corr = np.asarray(corr, float)
    n = len(names)
    cell = 0.17
    side = cell * n
    with figure(path, side + 0.8 + 1.2, side + 0.8 + 0.5, margins=(0.8, 1.2, 0.8, 0.5), gaps=(0, 0),
                nrows=1, ncols=1) as (fig, axes):
        ax = axes[0, 0]
        im = ax.imshow(corr, cmap="RdBu_r", vmin=-1, vmax=1, interpolation="nearest")
        ax.set_xticks(range(n), names, rotation=90, fontsize=6)
        ax.set_yticks(range(n), names, fontsize=6)
        ax.grid(False)
        i, j = np.nonzero((np.abs(corr) > threshold) & ~np.eye(n, dtype=bool))
        if len(i):
            ax.plot(j, i, "o", ms=3.5, mfc="white", mec="black", mew=0.6)
        cax = fig.add_axes([1 - 1.05 / (side + 2.0), 0.8 / (side + 1.3), 0.12 / (side + 2.0), side / (side + 1.3)])
        fig.colorbar(im, cax=cax, label="correlation ρ" + (f" (dots: |ρ| > {threshold:g})" if len(i) else ""))
        ax.set_title(title, y=1.0)


def joint_axes(model) -> dict:
    """What the coverage figure needs of a robot model: joint names, types and limits."""
    return {"names": list(model.joint_names), "types": list(model.joint_types),
            "q_min": np.asarray(model.q_min, float), "q_max": np.asarray(model.q_max, float)}


def joint_coverage_plot(joints: dict, hist: np.ndarray, frac: np.ndarray, groups: dict[str, np.ndarray],
                        title: str, path) -> None:
    """Thesis Fig. 4.7: per joint, the percentage of the samples in each bin of the joint's range
    (x in degrees, or mm for prismatic joints, from the lower to the upper limit), stacked by
    socket point when the dataset has several (``groups[point]`` = that point's histogram, in %
    of all samples); the title gives the share of the range's bins that were visited. The panels
    share the y scale, labelled on the first column only."""
    from matplotlib.ticker import FixedLocator, NullLocator

    n = len(joints["names"])
    cols = min(n, 4)
    rows = -(-n // cols)
    top = max(float(np.max(hist)) if hist.size else 1.0, 1.0) * 1.08
    yticks = [v for v in _locator(4).tick_values(0, top) if 0 <= v <= top]
    with figure(path, 2.5 * cols + 0.6, 2.0 * rows + 0.75, margins=(0.6, 0.15, 0.45, 0.75), gaps=(0.2, 0.7),
                nrows=rows, ncols=cols) as (fig, axes):
        for ax in axes.ravel()[n:]:
            ax.set_visible(False)
        for j, ax in enumerate(axes.ravel()[:n]):
            f, unit = joint_unit(joints["types"][j])
            edges = np.linspace(joints["q_min"][j] * f, joints["q_max"][j] * f, hist.shape[1] + 1)
            ax.grid(False)
            ax.hlines(yticks[1:], edges[0], edges[-1], color="0.85", lw=0.6, zorder=0)
            if len(groups) > 1:
                base = np.zeros(hist.shape[1])
                for (g, h), color in zip(groups.items(), GROUP_COLORS):
                    ax.stairs(base + h[j], edges, baseline=base, fill=True, color=color, alpha=0.85,
                              label=g if j == 0 else None)
                    base = base + h[j]
            else:
                ax.stairs(hist[j], edges, fill=True, color=CALIBRATED, alpha=0.85)
            ax.set_xlim(edges[0], edges[-1])
            ax.set_ylim(0, top)
            ax.set_title(f"{joints['names'][j]}: {100 * frac[j]:.0f} % of range visited", y=1.0)
            ax.set_xlabel(f"joint angle [{unit}]" if unit == "°" else f"joint position [{unit}]")
            ax.xaxis.set_major_locator(_locator(3))
            if j % cols:
                ax.yaxis.set_major_locator(NullLocator())
            else:
                ax.yaxis.set_major_locator(FixedLocator(yticks))
                ax.set_ylabel("% of samples")
        if len(groups) > 1:
            fig.legend(loc="upper right", ncols=len(groups), title="socket point", frameon=False)
        fig.suptitle(title, x=0.02, ha="left")


def tool_path_plot(paths: dict, title: str, path) -> None:
    """Thesis Fig. 4.10: per coordinate (columns x, y, z), the measured tool position and the
    nominal and calibrated model's predictions over the validation samples (top row, mm), and
    the predictions' deviation from the measurement (bottom row, mm)."""
    from matplotlib.ticker import NullLocator

    n = len(paths["measured"])
    keep = np.unique(np.linspace(0, n - 1, min(n, MAX_PATH_SAMPLES)).round().astype(int)) if n else np.arange(0)
    meas = paths["measured"][keep] * MM
    sessions = list(dict.fromkeys(paths["session"]))
    starts = [paths["session"].index(s) - 0.5 for s in sessions[1:]]
    xlim = (-0.02 * max(n - 1, 1), (n - 1) + 0.02 * max(n - 1, 1))
    with figure(path, 11.0, 5.3, margins=(0.75, 0.15, 0.5, 0.9), gaps=(0.75, 0.2),
                nrows=2, ncols=3) as (fig, axes):
        for c, axis in enumerate("xyz"):
            top, bottom = axes[0, c], axes[1, c]
            top.plot(keep, meas[:, c], "o", color=MEASURED, ms=3.5, label="measured", zorder=3)
            for label, color in (("nominal", NOMINAL), ("calibrated", CALIBRATED)):
                p = paths[label][keep] * MM
                d = p[:, c] - meas[:, c]
                rms = np.sqrt(np.nanmean(d ** 2))
                top.plot(keep, p[:, c], "-", color=color, lw=1.0, label=label if c == 0 else None)
                bottom.plot(keep, d, ".-", color=color, lw=0.8, ms=3, label=f"{label}: RMS {rms:.3f} mm")
            bottom.axhline(0.0, color=MEASURED, lw=1)
            for ax in (top, bottom):
                ax.set_xlim(*xlim)
                ax.yaxis.set_major_locator(_locator(4))
                if starts:
                    ax.vlines(starts, 0, 1, transform=ax.get_xaxis_transform(), color="0.4", lw=0.8, ls=":")
            top.xaxis.set_major_locator(NullLocator())
            bottom.xaxis.set_major_locator(_locator(5))
            top.set_ylabel(f"{axis} [mm]")
            bottom.set_ylabel(f"predicted − measured {axis} [mm]")
            bottom.set_xlabel("validation sample")
            bottom.legend(loc="upper right")
        fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="upper right", ncols=3, frameon=False,
                   bbox_to_anchor=(0.99, 0.945))
        fig.suptitle(title, x=0.02, ha="left")



# --------------------------------------------------------------------------- thesis Fig. 3.3 and 3.9
def base_sway(catalog, sessions: list[str]) -> dict | None:
    """Thesis Fig. 3.3 data: per mocap session with a ``base.parquet``, the base frame's pose in
    the mocap world over time relative to its session mean — ``dpos`` ``(N, 3)`` (m, the origin
    of ``T_world_base`` minus its median) and ``tilt`` ``(N, 3)`` (rad, the rotation vector of
    ``R_world_base · R̄ᵀ`` about the world axes, R̄ the chordal mean; x, y = tilt, z = yaw) —
    from the ``T_<i><j>`` columns (``T_base_world`` per sample). ``None`` when no session has
    base frames."""
    from scipy.spatial.transform import Rotation

    from cobot_calib.geometry import invert_transform
    from cobot_calib.io.parquet import read_parquet

    out = {}
    for s in sessions:
        f = catalog.stage_file(s, "base")
        if not f.exists():
            continue
        df, _ = read_parquet(f)
        cols = [f"T_{i}{j}" for i in range(4) for j in range(4)]
        if not all(c in df for c in cols):
            continue
        T = df[cols].to_numpy(float).reshape(-1, 4, 4)
        ok = np.isfinite(T).all(axis=(1, 2))
        if ok.sum() < 2:
            continue
        T_wb = invert_transform(T[ok])
        rot = Rotation.from_matrix(T_wb[:, :3, :3])
        t = df["time"].to_numpy(float)[ok] if "time" in df else np.flatnonzero(ok).astype(float)
        out[s] = {"t": t - t[0], "dpos": T_wb[:, :3, 3] - np.median(T_wb[:, :3, 3], axis=0),
                  "tilt": (rot * rot.mean().inv()).as_rotvec()}
    return {"sessions": out} if out else None


def _parameter_unit(name: str) -> tuple[float, str] | None:
    """Display scale and unit of a DH / tool parameter (mm, deg); ``None`` for base parameters."""
    if name.startswith("base_"):
        return None
    return (np.degrees(1.0), "deg") if name.startswith(("alpha", "theta")) else (MM, "mm")


def repetition_deviations(params) -> dict | None:
    """Thesis Fig. 3.9 data from a ``<ds>_parameters.parquet`` table: per parameter identified
    in at least one repetition model (``rep<k>`` rows), the repetitions' deviations from nominal
    ``delta`` (NaN where that repetition fixed it) and 1σ ``std``, and the pooled model's Δ and
    1σ; lengths in m, angles in rad. ``None`` without at least two repetition models."""
    if params is None or len(params) == 0 or "model" not in params:
        return None
    reps = params[params["model"].astype(str).str.match(r"rep\d+$")]
    labels = sorted(reps["model"].unique(), key=lambda m: int(m[3:]))
    if len(labels) < 2:
        return None
    ident = reps[reps["status"] == "identified"]
    names = [n for n in dict.fromkeys(params["parameter"]) if n in set(ident["parameter"]) and _parameter_unit(n)]
    if not names:
        return None
    def table(col, frame):
        t = frame[frame["status"] == "identified"].pivot_table(index="parameter", columns="model", values=col,
                                                              aggfunc="first")
        return t.reindex(index=names, columns=labels).to_numpy(float)
    pooled = params[params["model"] == "pooled"].set_index("parameter")
    get = (lambda col: np.array([float(pooled[col].get(n, np.nan)) if n in pooled.index and
                                 pooled.loc[n, "status"] == "identified" else np.nan for n in names]))
    return {"names": names, "reps": labels, "delta": table("delta", reps), "std": table("std", reps),
            "pooled_delta": get("delta") if len(pooled) else np.full(len(names), np.nan),
            "pooled_std": get("std") if len(pooled) else np.full(len(names), np.nan)}


def base_sway_plot(sway: dict, title: str, path) -> None:
    """Thesis Fig. 3.3: per session (columns), the base origin's displacement from its mean
    (top, mm, world x/y/z) and the base frame's tilt about the world x and y axes and its yaw
    (bottom, deg) over the session's time. Long series are drawn as binned mean + min–max band."""
    sessions = list(sway["sessions"])
    cols = len(sessions)
    with figure(path, max(4.6, 3.8 * cols) + 2.6, 5.0, margins=(0.8, 2.15, 0.5, 0.75), gaps=(0.7, 0.35),
                nrows=2, ncols=cols) as (fig, axes):
        for c, s in enumerate(sessions):
            d = sway["sessions"][s]
            for i, axis in enumerate("xyz"):
                for ax, y, lab in ((axes[0, c], d["dpos"][:, i] * MM, f"{axis}"),
                                   (axes[1, c], np.degrees(d["tilt"][:, i]),
                                    {"x": "tilt about x", "y": "tilt about y", "z": "yaw (about z)"}[axis])):
                    series(ax, d["t"], y, GROUP_COLORS[i], lab, lw=0.8)
                    ax.lines[-1].set_label(lab)          # the band is explained once, below
            ptp = np.ptp(d["dpos"], axis=0) * MM
            axes[0, c].set_title(f"{s}: peak-to-peak {ptp.max():.3f} mm", loc="left")
            axes[1, c].set_xlabel("time in session [s]")
            for ax in axes[:, c]:
                ax.yaxis.set_major_locator(_locator(5))
        axes[0, 0].set_ylabel("base origin − mean [mm]")
        axes[1, 0].set_ylabel("base rotation − mean [deg]")
        for ax in axes[:, -1]:
            ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False)
        fig.text(0.99, 0.02, "long series: binned mean, band min–max", ha="right", fontsize=7, color="0.3")
        fig.suptitle(title, x=0.02, ha="left")


def repetitions_plot(dev: dict, title: str, path) -> None:
    """Thesis Fig. 3.9: per identified parameter, the box and whiskers of the repetition
    models' deviations from nominal (box: quartiles, whiskers: range, dots: each repetition),
    and beside it the pooled model's deviation with its 1σ (error bar) and the repetitions'
    mean 1σ (grey bar); lengths in mm (top), angles in deg (bottom)."""
    groups = [(u, [i for i, n in enumerate(dev["names"]) if _parameter_unit(n)[1] == u]) for u in ("mm", "deg")]
    groups = [(u, idx) for u, idx in groups if idx]
    width = max(6.0, 0.42 * max(len(idx) for _, idx in groups) + 1.5)
    with figure(path, width, 2.6 * len(groups) + 0.9, margins=(0.8, 0.15, 0.75, 0.6), gaps=(0.5, 0.75),
                nrows=len(groups), ncols=1) as (fig, axes):
        for ax, (unit, idx) in zip(axes[:, 0], groups):
            scale = _parameter_unit(dev["names"][idx[0]])[0]
            x = np.arange(len(idx), dtype=float)
            data = [dev["delta"][i][np.isfinite(dev["delta"][i])] * scale for i in idx]
            ax.boxplot(data, positions=x - 0.15, widths=0.22, whis=(0, 100), patch_artist=True,
                       boxprops={"facecolor": "#cfe0f7", "edgecolor": CALIBRATED}, medianprops={"color": CALIBRATED},
                       whiskerprops={"color": CALIBRATED}, capprops={"color": CALIBRATED}, showfliers=False)
            for k, (xi, v) in enumerate(zip(x, data)):
                ax.plot(np.full(len(v), xi - 0.15), v, ".", color="0.25", ms=3, label="repetition" if k == 0 else None)
            sd = np.array([np.nanmean(dev["std"][i]) if np.isfinite(dev["std"][i]).any() else np.nan for i in idx]) * scale
            pd_, ps = dev["pooled_delta"][idx] * scale, dev["pooled_std"][idx] * scale
            ax.errorbar(x + 0.15, pd_, yerr=ps, fmt="o", color=NOMINAL, ms=3.5, capsize=3, label="pooled Δ ± 1σ")
            ax.bar(x + 0.15, 2 * sd, bottom=-sd, width=0.08, color="0.6", alpha=0.5, label="mean repetition ±1σ")
            ax.axhline(0.0, color="0.3", lw=0.8)
            ax.set_xticks(x, [dev["names"][i] for i in idx], rotation=60)
            ax.set_xlim(-0.6, len(idx) - 0.4)
            ax.set_ylabel(f"identified − nominal [{unit}]")
            ax.legend(loc="upper right", ncols=3)
        fig.suptitle(title, x=0.02, ha="left")


if __name__ == "__main__":
    _worker_main()
