"""Marker cleaning and static windows (issue 4, deliverable 3; METHOD.md §2–§3).

Pure functions: arrays in, arrays and dataclasses out, no I/O. Positions are metres, samples
first: one marker is ``(N, 3)``, NaN where Motive has no position. ``rate`` is the mocap frame
rate (Hz).

:func:`clean_markers` runs, per session, in this order:

1. **label swaps** (groups of ≥ 3 markers on one rigid body): at every sample, exchanging two
   markers' positions is tried; when the exchange turns an inconsistent set of inter-marker
   distances into a consistent one, the labels were swapped — they are swapped back (or
   rejected, ``swap_back=False``). Counted per marker (samples) and as events.
2. **inter-marker distances** (rigid groups): the distances between the markers of one rigid
   body must stay at their reference (the given layout, else the per-pair median over the
   session). A pair deviates when ``|d − d_ref| > clip(k·σ_pair, min_tol, max_tol)``
   (σ_pair = 1.4826·MAD of the pair's deviations); at each sample the marker in most
   deviating pairs is rejected, repeatedly, until the remaining pairs agree.
3. **velocity spikes** (every marker): the per-sample displacement ``v_i = p_i − p_{i−1}`` is
   compared with the local median displacement (window ``spike_window``); a jump larger than
   ``max(k·σ, min_jump)`` (σ = 1.4826·MAD of the jump residuals of that marker) that comes back
   (an opposite jump) within ``max_spike`` samples marks an excursion: its samples are rejected.
4. **gaps**: interior runs of NaN of at most ``max_gap`` samples are interpolated linearly;
   longer gaps and gaps at the ends stay NaN.
5. optional zero-phase **low-pass** (Butterworth, ``scipy.signal.filtfilt``) on each finite run.

Every changed sample is counted per marker and reason in :class:`CleanReport`.

Static windows (robot still) are found on any signal — joint angles from the joint log, or
marker positions — by :func:`static_windows` and averaged by :func:`average_windows`; the
segmentation stage uses the same functions.
"""
from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from numpy.lib.stride_tricks import sliding_window_view

from cobot_calib.stages.filters import zero_phase_lowpass

__all__ = [
    "REASONS", "CleanParams", "CleanEvent", "CleanReport", "CleanResult", "clean_markers",
    "runs", "fill_gaps", "pair_distances", "reference_distances", "pair_tolerances",
    "detect_label_swaps", "distance_outliers", "velocity_spikes", "zero_phase_lowpass", "lowpass",
    "half_width",
    "central_speed", "adjust_edges", "still_mask", "windows_from_mask",
    "static_windows", "average_windows", "Window", "WindowAverages",
]

MAD_TO_SIGMA = 1.4826
#: reasons counted by :class:`CleanReport` (samples per marker)
REASONS = ("missing", "label_swap", "distance", "velocity", "interpolated", "unfilled")


# --------------------------------------------------------------------------- parameters, report
@dataclass(frozen=True)
class CleanParams:
    """Knobs of :func:`clean_markers` (SI; sample counts at the mocap rate)."""

    max_gap: int = 12                  # samples: gaps up to this long are interpolated (50 ms @ 240 Hz)
    distance_k_sigma: float = 6.0      # pair deviation threshold in robust σ …
    distance_min_tol: float = 0.5e-3   # m … but never tighter than this …
    distance_max_tol: float = 3e-3     # m … nor looser than this
    swap_back: bool = True             # True: swap detected labels back; False: reject them
    spike_k_sigma: float = 8.0         # jump threshold in robust σ of the jump residuals …
    spike_min_jump: float = 1e-3       # m … and at least this
    spike_window: int = 9              # samples of the local median displacement (odd)
    max_spike: int = 5                 # samples: longest excursion treated as a spike
    lowpass_hz: float | None = None    # cutoff of the optional zero-phase low-pass (off)
    lowpass_order: int = 2             # Butterworth order (filtfilt doubles it)


@dataclass(frozen=True)
class CleanEvent:
    """One artefact: ``reason`` (``label_swap``, ``velocity``, ``gap``), ``marker``, samples
    ``[start, end)`` and the swap partner in ``other``."""

    reason: str
    marker: str
    start: int
    end: int
    other: str = ""


@dataclass
class CleanReport:
    """Counts of :func:`clean_markers`: ``counts[marker][reason]`` = samples affected (reasons
    in :data:`REASONS`: input NaN, swapped back, rejected by distance, rejected as velocity
    spike, interpolated, left NaN after cleaning) and the events behind them."""

    n_samples: int
    counts: dict[str, dict[str, int]] = field(default_factory=dict)
    events: list[CleanEvent] = field(default_factory=list)

    def add(self, marker: str, reason: str, n: int) -> None:
        c = self.counts.setdefault(marker, dict.fromkeys(REASONS, 0))
        c[reason] = c.get(reason, 0) + int(n)

    def total(self, reason: str) -> int:
        return sum(c.get(reason, 0) for c in self.counts.values())

    def n_events(self, reason: str, marker: str | None = None) -> int:
        return sum(e.reason == reason and (marker is None or marker in (e.marker, e.other))
                   for e in self.events)

    def rows(self) -> list[dict]:
        """One row per marker and reason (tidy, for a table or Parquet): ``samples`` and the
        ``events`` behind them (swaps, spikes, gaps left unfilled)."""
        event_of = {"label_swap": "label_swap", "velocity": "velocity", "unfilled": "gap"}
        return [{"marker": m, "reason": r, "samples": n,
                 "events": self.n_events(event_of[r], m) if r in event_of else 0}
                for m, c in self.counts.items() for r, n in c.items()]


@dataclass(frozen=True)
class CleanResult:
    markers: dict[str, np.ndarray]     # cleaned (N, 3) per marker, same keys as the input
    report: CleanReport


# --------------------------------------------------------------------------- runs and gaps
def runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Starts and (exclusive) ends of the runs of True in a 1-D boolean array."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(np.int8))
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def fill_gaps(x: np.ndarray, max_gap: int) -> tuple[np.ndarray, np.ndarray]:
    """Linear interpolation over interior NaN runs of at most ``max_gap`` samples.

    ``x``: ``(N,)`` or ``(N, d)`` (a row is missing when any coordinate is NaN). Returns the
    filled copy and the boolean mask of the filled rows. Gaps touching either end are not
    extrapolated.
    """
    x = np.array(x, dtype=float)
    rows = x if x.ndim == 2 else x[:, None]
    bad = ~np.isfinite(rows).all(axis=1)
    filled = np.zeros(len(x), bool)
    s, e = runs(bad)
    keep = (s > 0) & (e < len(x)) & (e - s <= max_gap)
    for a, b in zip(s[keep], e[keep]):              # loop over gaps, not samples
        w = (np.arange(a, b) - (a - 1)) / (b - (a - 1))
        rows[a:b] = rows[a - 1] + w[:, None] * (rows[b] - rows[a - 1])
        filled[a:b] = True
    return x, filled


# --------------------------------------------------------------------------- rigid groups
def _pairs(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pair indices ``(I, J)`` (i < j) of k markers and the ``(P, k)`` pair–marker incidence."""
    I, J = np.triu_indices(k, 1)
    inc = np.zeros((len(I), k), int)
    inc[np.arange(len(I)), I] = inc[np.arange(len(I)), J] = 1
    return I, J, inc


def pair_distances(p: np.ndarray) -> np.ndarray:
    """``(N, P)`` distances of the marker pairs (i < j, ``np.triu_indices`` order) of
    ``(N, k, 3)`` positions; NaN where one of the two is missing."""
    I, J, _ = _pairs(p.shape[1])
    return np.linalg.norm(p[:, I] - p[:, J], axis=-1)


def reference_distances(p: np.ndarray, layout: np.ndarray | None = None) -> np.ndarray:
    """``(P,)`` reference pair distances: of ``layout`` ``(k, 3)`` if given, else the per-pair
    median over the samples where both markers are seen."""
    if layout is not None:
        return pair_distances(np.asarray(layout, float)[None])[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)     # a pair never seen together → NaN
        return np.nanmedian(pair_distances(p), axis=0)


def pair_tolerances(p: np.ndarray, ref: np.ndarray, params: CleanParams = CleanParams()) -> np.ndarray:
    """``(P,)`` tolerance per pair: ``clip(k·σ, min_tol, max_tol)`` with σ = 1.4826·MAD of the
    pair's deviations from ``ref`` over the session."""
    dev = pair_distances(p) - ref
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        sigma = MAD_TO_SIGMA * np.nanmedian(np.abs(dev - np.nanmedian(dev, axis=0)), axis=0)
    return np.clip(np.nan_to_num(params.distance_k_sigma * sigma, nan=0.0),
                   params.distance_min_tol, params.distance_max_tol)


def _bad_pairs(p: np.ndarray, ref: np.ndarray, tol: np.ndarray) -> np.ndarray:
    """``(N, P)`` True where a seen pair's distance deviates beyond its tolerance."""
    with np.errstate(invalid="ignore"):
        return np.abs(pair_distances(p) - ref) > tol


def detect_label_swaps(p: np.ndarray, ref: np.ndarray, tol: np.ndarray) -> np.ndarray:
    """Per sample, the pair of markers whose labels are swapped.

    ``p``: ``(N, k, 3)`` one rigid body's markers; ``ref``, ``tol``: ``(P,)`` reference pair
    distances and tolerances. Returns ``(N, 2)`` int marker indices, ``-1`` where no swap is
    detected. A swap (a, c) is detected at a sample where some seen pairs deviate, exchanging
    a and c leaves **none** deviating, and a third marker is seen (the distance a–c itself is
    symmetric; two markers alone cannot tell). A swap of two markers whose exchange preserves
    every distance (a mirror-symmetric layout) is undetectable this way.
    """
    N, k, _ = p.shape
    out = np.full((N, 2), -1, dtype=int)
    if k < 3:
        return out
    todo = np.flatnonzero(_bad_pairs(p, ref, tol).any(axis=1))
    if todo.size == 0:
        return out
    sub = p[todo]
    seen = np.isfinite(sub).all(axis=2)
    n_seen = seen.sum(axis=1)
    for a in range(k):                              # loop over marker pairs (k ≤ ~10)
        for c in range(a + 1, k):
            perm = np.arange(k)
            perm[a], perm[c] = c, a
            ok = ~_bad_pairs(sub[:, perm], ref, tol).any(axis=1)
            hit = ok & seen[:, a] & seen[:, c] & (n_seen >= 3) & (out[todo, 0] < 0)
            out[todo[hit]] = (a, c)
    return out


def distance_outliers(p: np.ndarray, ref: np.ndarray, tol: np.ndarray) -> np.ndarray:
    """``(N, k)`` True for the markers rejected by inter-marker distance consistency.

    Repeatedly, at every sample that still has a deviating pair, the marker taking part in the
    most deviating pairs is rejected (all tied markers when the count ties — with two markers
    left, neither can be trusted), until no seen pair deviates. Vectorised over samples; the
    loop runs at most ``k`` times.
    """
    N, k, _ = p.shape
    _, _, inc = _pairs(k)
    reject = np.zeros((N, k), bool)
    rows = np.flatnonzero(_bad_pairs(p, ref, tol).any(axis=1))     # only these can change
    cur = p[rows].copy()
    sub = np.zeros((len(rows), k), bool)
    for _ in range(k):
        count = _bad_pairs(cur, ref, tol).astype(int) @ inc     # (M, k) deviating pairs per marker
        worst = count.max(axis=1)
        if not worst.any():
            break
        hit = (count == worst[:, None]) & (worst[:, None] > 0)
        sub |= hit
        cur[hit] = np.nan
    reject[rows] = sub
    return reject


# --------------------------------------------------------------------------- velocity spikes
def _sliding_nanmedian(v: np.ndarray, w: int) -> np.ndarray:
    """Centred running median over ``w`` (odd) samples along axis 0, ignoring NaN (NaN where a
    window has no finite value). Sort-based: NaN sorts last, the median is read at the middle
    of each window's finite count."""
    h = w // 2
    pad = np.pad(v, ((h, h), (0, 0)), constant_values=np.nan)
    win = np.sort(sliding_window_view(pad, w, axis=0), axis=-1)        # (N, d, w)
    n = np.isfinite(win).sum(axis=-1, keepdims=True)
    lo = np.take_along_axis(win, np.maximum((n - 1) // 2, 0), axis=-1)
    hi = np.take_along_axis(win, np.minimum(n // 2, w - 1), axis=-1)
    med = (0.5 * (lo + hi))[..., 0]
    med[n[..., 0] == 0] = np.nan
    return med


def velocity_spikes(x: np.ndarray, params: CleanParams = CleanParams()) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Samples of short excursions (spikes) in one marker track ``(N, 3)``.

    Jump residual ``r_i = v_i − median(v_{i−w/2 … i+w/2})`` with ``v_i = x_i − x_{i−1}``; a
    jump is ``|r_i| > max(k·σ, min_jump)`` with σ = 1.4826·MAD of the residual components
    (robust: the motion itself and rare spikes do not inflate it). A jump followed within
    ``max_spike`` samples by a jump back (``|r_i + r_e| < ½|r_i|``) brackets an excursion
    ``[i, e)`` that is rejected. Returns the boolean mask and the excursions.
    """
    x = np.asarray(x, float)
    N = len(x)
    mask = np.zeros(N, bool)
    if N < params.spike_window + 2:
        return mask, []
    v = np.full_like(x, np.nan)
    v[1:] = x[1:] - x[:-1]
    r = v - _sliding_nanmedian(v, params.spike_window | 1)
    comp = r[np.isfinite(r)]
    if comp.size == 0:
        return mask, []
    sigma = MAD_TO_SIGMA * np.median(np.abs(comp - np.median(comp)))
    thr = max(params.spike_k_sigma * sigma, params.spike_min_jump)
    mag = np.linalg.norm(r, axis=1)
    jumps = np.flatnonzero(np.nan_to_num(mag, nan=0.0) > thr)
    spans, used = [], np.zeros(N, bool)
    for i in jumps:                                 # a handful of jumps per take
        if used[i]:
            continue
        for e in jumps[(jumps > i) & (jumps <= i + params.max_spike)]:
            if not used[e] and np.linalg.norm(r[i] + r[e]) < 0.5 * mag[i]:
                spans.append((int(i), int(e)))
                mask[i:e] = True
                used[i] = used[e] = True
                break
    return mask, spans


# --------------------------------------------------------------------------- low-pass
def lowpass(x: np.ndarray, rate: float, cutoff_hz: float, order: int = 2) -> np.ndarray:
    """:func:`cobot_calib.stages.filters.zero_phase_lowpass` (ends padded about a fitted line)
    applied to each finite run of ``x`` (``(N,)`` or ``(N, d)``) separately; NaN stays NaN."""
    if not 0 < cutoff_hz < 0.5 * rate:
        raise ValueError(f"lowpass: cutoff {cutoff_hz} Hz must be in (0, {0.5 * rate}) Hz")
    x = np.array(x, dtype=float)
    rows = x if x.ndim == 2 else x[:, None]
    for s, e in zip(*runs(np.isfinite(rows).all(axis=1))):    # loop over finite runs
        rows[s:e] = zero_phase_lowpass(rows[s:e], rate, cutoff_hz, order)
    return x


# --------------------------------------------------------------------------- driver
def clean_markers(markers: Mapping[str, np.ndarray], rate: float,
                  groups: Mapping[str, Sequence[str]] | None = None,
                  layouts: Mapping[str, np.ndarray] | None = None,
                  params: CleanParams = CleanParams()) -> CleanResult:
    """Clean marker tracks (steps 1–5 of the module docstring).

    ``markers``: name → ``(N, 3)`` positions (m), all of one take. ``groups``: rigid body name →
    names of its markers (e.g. the tool markers, the base plate M1–M6); swap and distance checks
    run within a group of ≥ 3 markers. ``layouts``: optional group name → ``(k, 3)`` marker
    layout in the body frame (reference distances; default: the session medians). Returns the
    cleaned tracks (new arrays, same keys) and the :class:`CleanReport`.
    """
    groups = dict(groups or {})
    layouts = dict(layouts or {})
    names = list(markers)
    if not names:
        return CleanResult({}, CleanReport(0))
    N = len(next(iter(markers.values())))
    out = {}
    for n in names:
        a = np.array(markers[n], dtype=float)
        if a.shape != (N, 3):
            raise ValueError(f"clean_markers: marker '{n}' has shape {a.shape}, expected ({N}, 3)")
        out[n] = a
    report = CleanReport(N)
    for n in names:
        report.add(n, "missing", int((~np.isfinite(out[n]).all(axis=1)).sum()))
    for g, members in groups.items():
        unknown = [m for m in members if m not in out]
        if unknown:
            raise ValueError(f"clean_markers: group '{g}' names unknown markers {unknown}")
        if len(members) >= 3:
            _clean_group(g, list(members), out, layouts.get(g), params, report)
    for n in names:
        bad, spans = velocity_spikes(out[n], params)
        out[n][bad] = np.nan
        report.add(n, "velocity", int(bad.sum()))
        report.events += [CleanEvent("velocity", n, s, e) for s, e in spans]
        missing = ~np.isfinite(out[n]).all(axis=1)
        s, e = runs(missing)
        report.events += [CleanEvent("gap", n, int(a), int(b)) for a, b in zip(s, e)
                          if b - a > params.max_gap or a == 0 or b == N]
        out[n], filled = fill_gaps(out[n], params.max_gap)
        report.add(n, "interpolated", int(filled.sum()))
        report.add(n, "unfilled", int((~np.isfinite(out[n]).all(axis=1)).sum()))
        if params.lowpass_hz:
            out[n] = lowpass(out[n], rate, params.lowpass_hz, params.lowpass_order)
    return CleanResult(out, report)


def _clean_group(group: str, members: list[str], out: dict[str, np.ndarray], layout,
                 params: CleanParams, report: CleanReport) -> None:
    """Swap detection and distance rejection within one rigid group (in place on ``out``)."""
    p = np.stack([out[m] for m in members], axis=1)          # (N, k, 3)
    ref = reference_distances(p, layout)
    tol = pair_tolerances(p, ref, params)
    swaps = detect_label_swaps(p, ref, tol)
    k = len(members)
    for a in range(k):
        for c in range(a + 1, k):
            hit = (swaps[:, 0] == a) & (swaps[:, 1] == c)
            if not hit.any():
                continue
            if params.swap_back:
                p[hit, a], p[hit, c] = p[hit, c].copy(), p[hit, a].copy()
            else:
                p[hit, a] = p[hit, c] = np.nan
            for m in (a, c):
                report.add(members[m], "label_swap", int(hit.sum()))
            report.events += [CleanEvent("label_swap", members[a], int(s), int(e), members[c])
                              for s, e in zip(*runs(hit))]
    rej = distance_outliers(p, ref, tol) & np.isfinite(p).all(axis=2)
    p[rej] = np.nan
    for i, m in enumerate(members):
        out[m] = p[:, i]
        report.add(m, "distance", int(rej[:, i].sum()))


# --------------------------------------------------------------------------- static windows
@dataclass(frozen=True)
class Window:
    """A run of samples ``[start_index, end_index)`` (exclusive end); times of its first and
    last sample."""

    start_index: int
    end_index: int
    start_time: float
    end_time: float

    @property
    def duration(self) -> float:
        return self.end_time - self.start_time


@dataclass(frozen=True)
class WindowAverages:
    """Per window: ``mean`` and ``std`` over the samples used (NaN-aware), ``count`` of finite
    samples; shapes ``(W, ...)`` like one sample of the averaged values."""

    mean: np.ndarray
    std: np.ndarray
    count: np.ndarray


def half_width(t: np.ndarray, window: float) -> int:
    """Samples in half of ``window`` seconds at the median sample spacing of ``t`` (≥ 1)."""
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    return max(1, int(round(0.5 * window / dt)))


def central_speed(t: np.ndarray, x: np.ndarray, window: float) -> np.ndarray:
    """``(N, d)`` speed of each column by a central difference over ±``window``/2
    (``(x[i+h] − x[i−h]) / (t[i+h] − t[i−h])``, indices clamped at the ends)."""
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    x = x[:, None] if x.ndim == 1 else x.reshape(len(x), -1)
    h = half_width(t, window)
    idx = np.arange(len(t))
    hi, lo = np.minimum(idx + h, len(t) - 1), np.maximum(idx - h, 0)
    dt = np.where(hi > lo, t[hi] - t[lo], np.inf)
    return (x[hi] - x[lo]) / dt[:, None]


def adjust_edges(starts: np.ndarray, ends: np.ndarray, x: np.ndarray, band: float, h: int,
                 grow: bool) -> tuple[np.ndarray, np.ndarray]:
    """Refine the edges of runs ``[s, e)`` by up to ``h`` samples: ``grow=True`` extends still
    runs outwards over samples within ``band`` (every column) of the run's edge sample;
    ``grow=False`` trims moving runs inwards while the next sample is still within ``band`` of
    the run's edge sample (it has not moved yet / any more).

    A central difference over ±h samples widens moving stretches by h on each side; this
    undoes it, so that edges are exact to a sample on clean data. With ``band = threshold ·
    window / 2`` (the displacement a still signal may show over half the window) it is
    robust to sensor noise, unlike single-sample speeds."""
    xs = np.asarray(x, float).reshape(len(x), -1)
    N = len(xs)

    def near(i, j):
        with np.errstate(invalid="ignore"):
            return bool(np.all(np.abs(xs[i] - xs[j]) <= band))

    s_out, e_out = np.array(starts, int), np.array(ends, int)
    for k, (a, b) in enumerate(zip(starts, ends)):            # loop over runs
        lo, hi = int(a), int(b)
        if grow:
            while lo > 0 and a - lo < h and near(lo - 1, a):
                lo -= 1
            while hi < N and hi - b < h and near(hi, b - 1):
                hi += 1
        else:
            while lo + 1 < hi and lo - a < h and near(lo + 1, a):
                lo += 1
            while hi - 1 > lo + 1 and b - hi < h and near(hi - 2, b - 1):
                hi -= 1
        s_out[k], e_out[k] = lo, hi
    return s_out, e_out


def still_mask(t: np.ndarray, x: np.ndarray, threshold: float, window: float = 0.05) -> np.ndarray:
    """``(N,)`` True where every column of ``x`` moves slower than ``threshold`` (units of x
    per second): central-difference speed over ``window`` below the threshold, each still run
    then extended by :func:`adjust_edges` (a stop's boundaries exact to one sample on clean
    data). NaN counts as moving."""
    t = np.asarray(t, float)
    v = central_speed(t, x, window)
    with np.errstate(invalid="ignore"):
        still = np.abs(v).max(axis=1) < threshold
    still &= np.isfinite(v).all(axis=1)
    s, e = adjust_edges(*runs(still), x, 0.5 * threshold * window, half_width(t, window), grow=True)
    for a, b in zip(s, e):                                      # loop over windows
        still[a:b] = True
    return still


def windows_from_mask(t: np.ndarray, mask: np.ndarray, min_duration: float = 0.0) -> list[Window]:
    """The runs of True in ``mask`` lasting at least ``min_duration`` (first to last sample)."""
    t = np.asarray(t, float)
    return [Window(int(a), int(b), float(t[a]), float(t[b - 1]))
            for a, b in zip(*runs(mask)) if t[b - 1] - t[a] >= min_duration]


def static_windows(t: np.ndarray, x: np.ndarray, threshold: float = 0.005, min_duration: float = 0.5,
                   window: float = 0.05, also: np.ndarray | None = None) -> list[Window]:
    """Static windows: the robot still for at least ``min_duration`` seconds.

    ``x``: ``(N, n)`` joint angles (rad, threshold in rad/s — the default 0.005 rad/s is far
    above the 1σ speed noise of 5 µrad encoder noise over 50 ms) or marker positions (m,
    threshold in m/s). ``also``: an optional ``(N,)`` mask ANDed in (e.g. marker stillness on
    the same time line). See :func:`still_mask` for the boundaries.
    """
    mask = still_mask(t, x, threshold, window)
    if also is not None:
        mask &= np.asarray(also, bool)
    return windows_from_mask(t, mask, min_duration)


def average_windows(t: np.ndarray, windows: Sequence[Window], values: np.ndarray,
                    trim: float = 0.1) -> WindowAverages:
    """NaN-aware mean, std and count of ``values`` ``(N, ...)`` over each window, leaving out
    ``trim`` seconds at both ends (settling; a window shorter than ``2·trim`` uses its middle
    sample). Tool points and base markers of R/G sessions are averaged this way."""
    t = np.asarray(t, float)
    values = np.asarray(values, float)
    W = len(windows)
    mean = np.full((W,) + values.shape[1:], np.nan)
    std = np.full_like(mean, np.nan)
    count = np.zeros((W,) + values.shape[1:], int)
    for k, w in enumerate(windows):                 # loop over windows
        seg_t = t[w.start_index:w.end_index]
        use = (seg_t >= seg_t[0] + trim) & (seg_t <= seg_t[-1] - trim)
        if not use.any():
            use = np.zeros(len(seg_t), bool)
            use[len(seg_t) // 2] = True
        seg = values[w.start_index:w.end_index][use]
        ok = np.isfinite(seg)
        count[k] = ok.sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            s = np.where(ok, seg, 0.0).sum(axis=0)
            mean[k] = np.where(count[k] > 0, s / np.maximum(count[k], 1), np.nan)
            dev = np.where(ok, seg - mean[k], 0.0)
            std[k] = np.where(count[k] > 0, np.sqrt((dev ** 2).sum(axis=0) / np.maximum(count[k], 1)), np.nan)
    return WindowAverages(mean, std, count)
