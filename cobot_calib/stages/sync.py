"""Clock synchronisation of the robot joint log and the mocap take from the motion itself
(issue 4, deliverable 2; METHOD.md §2–§3).

**Clock convention** (the simulator's, :mod:`cobot_calib.simulate.clocks`)::

    t_robot = offset + (1 + drift) · t_mocap

``t_mocap`` is the take's time (s, Motive's ``Frame / rate``), ``t_robot`` the joint log's
time stamps (s, robot controller clock); ``offset`` (s) is the robot-clock reading at mocap
time 0, ``drift`` (dimensionless; 1e-6 = 1 ppm) how much faster the robot clock runs.

Method (:func:`estimate_clock`):

1. Tool speed on each clock's own uniform grid (``grid_rate``): mocap — the tool rigid-body
   position, interpolated over short gaps, zero-phase low-passed (``smooth_hz``), central
   differences, norm; robot — the same from the nominal FK tool point
   (:func:`cobot_calib.kinematics.tool_points`) of the joint log. The speed is independent of the
   unknown world→base transform.
2. Coarse offset: normalised cross-correlation (Pearson over the overlap, masked for gaps,
   FFT for all lags, ``scipy.signal.correlate``); the peak, refined by a parabola through
   the three best lags; ``peak_correlation`` = its height.
3. Drift guess: the same, locally, in ``n_windows`` windows along the take (lag search
   ±``window_search`` around the coarse offset); a line through the window lags
   (lag = offset + drift·t).
4. Refinement: Gauss–Newton on ``s_mocap(t) ≈ g·s_robot(offset + (1 + drift)·t) + c``
   (offset, drift, gain g, bias c; analytic Jacobian; samples beyond 5 robust σ dropped),
   with 1σ from the residual; ``correlation`` = Pearson of the aligned speeds.

A session with no motion (robot tool speed below ``min_speed``) returns NaN offset and drift;
a low correlation returns the numbers with ``ok = False`` and a warning — never a silent
number. :func:`resample_joints` then gives the joint angles at the mocap time stamps.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cobot_calib.geometry import lstsq
from cobot_calib.kinematics import RobotModel, tool_points
from cobot_calib.stages.filters import zero_phase_lowpass

__all__ = ["ClockModel", "SyncParams", "SyncResult", "SpeedSignal", "tool_speed",
           "estimate_clock", "estimate_clock_from_speeds", "resample_joints"]


@dataclass(frozen=True)
class ClockModel:
    """``t_robot = offset + (1 + drift) · t_mocap`` (offset in s, drift dimensionless)."""

    offset: float
    drift: float = 0.0

    def to_robot(self, t_mocap):
        return self.offset + (1.0 + self.drift) * np.asarray(t_mocap, float)

    def to_mocap(self, t_robot):
        return (np.asarray(t_robot, float) - self.offset) / (1.0 + self.drift)


@dataclass(frozen=True)
class SyncParams:
    """Knobs of :func:`estimate_clock` (SI)."""

    grid_rate: float = 200.0          # Hz, common uniform grid of both speed signals
    smooth_hz: float = 4.0            # Hz, zero-phase low-pass of the positions
    max_gap: float = 0.1              # s, longer mocap gaps are masked out of the correlation
    offset_range: tuple[float, float] | None = None   # s, coarse search bounds (None: any overlap)
    min_overlap: float = 0.5          # fraction of the shorter signal the overlap must cover
    n_windows: int = 8                # windows for the drift guess …
    window_min_s: float = 10.0        # … each at least this long
    window_search: float = 0.1        # s, ± lag search per window around the coarse offset
    min_speed: float = 0.01           # m/s, 95th-percentile robot tool speed below → no motion
    min_quality: float = 0.9          # correlation below → ok = False, warning
    iterations: int = 10              # Gauss–Newton iterations of the refinement


@dataclass(frozen=True)
class SyncResult:
    """Clock estimate and its quality.

    ``clock``: the estimate (NaN when there is no motion); ``offset_std``/``drift_std``: 1σ of
    the refinement; ``coarse_offset``: the cross-correlation peak's offset (drift 0);
    ``peak_correlation``: height of the normalised cross-correlation peak; ``correlation``:
    Pearson correlation of the aligned speeds after refinement; ``window_offsets``:
    ``(W, 3)`` rows (mocap time, local offset, local peak correlation) of the windows used;
    ``residual_rms`` (m/s) and ``n_samples`` (grid samples) of the refinement; ``ok``;
    ``warnings``.
    """

    clock: ClockModel
    offset_std: float
    drift_std: float
    coarse_offset: float
    peak_correlation: float
    correlation: float
    window_offsets: np.ndarray
    residual_rms: float
    n_samples: int
    ok: bool
    warnings: tuple[str, ...]

    @property
    def offset(self) -> float:
        return self.clock.offset

    @property
    def drift(self) -> float:
        return self.clock.drift


@dataclass(frozen=True)
class SpeedSignal:
    """Tool speed on a uniform grid ``t0 + k / rate`` (its own clock): ``speed`` (m/s) and
    ``valid`` (False inside long gaps and outside the data)."""

    t0: float
    rate: float
    speed: np.ndarray
    valid: np.ndarray

    @property
    def t(self) -> np.ndarray:
        return self.t0 + np.arange(len(self.speed)) / self.rate


# --------------------------------------------------------------------------- speed signals
def tool_speed(t: np.ndarray, p: np.ndarray, rate: float = 200.0, smooth_hz: float = 4.0,
               max_gap: float = 0.1) -> SpeedSignal:
    """Speed of a point track ``p`` ``(N, 3)`` sampled at increasing times ``t`` (NaN rows =
    gaps), on the uniform grid ``t[0] + k / rate``: linear interpolation, zero-phase
    Butterworth low-pass (order 2, ``smooth_hz``, ends padded about the end samples:
    :func:`cobot_calib.stages.filters.zero_phase_lowpass`), central differences, norm. Grid points in
    gaps longer than ``max_gap`` seconds (and ``1/smooth_hz`` around them) are not ``valid``."""
    t = np.asarray(t, float)
    p = np.asarray(p, float)
    ok = np.isfinite(p).all(axis=1) & np.isfinite(t)
    if ok.sum() < 4:
        raise ValueError(f"tool_speed: need at least 4 finite samples, got {int(ok.sum())}")
    tv, pv = t[ok], p[ok]
    grid = tv[0] + np.arange(int(np.floor((tv[-1] - tv[0]) * rate)) + 1) / rate
    x = np.column_stack([np.interp(grid, tv, pv[:, c]) for c in range(3)])
    # a grid point is in a gap when its enclosing valid samples are farther apart than max_gap
    k = np.clip(np.searchsorted(tv, grid, side="right"), 1, len(tv) - 1)
    valid = (tv[k] - tv[k - 1]) <= max_gap
    if smooth_hz and smooth_hz < 0.5 * rate:
        x = zero_phase_lowpass(x, rate, smooth_hz, order=2, ends="sample")
    v = np.gradient(x, 1.0 / rate, axis=0)
    speed = np.linalg.norm(v, axis=1)
    if not valid.all() and smooth_hz:
        grow = int(np.ceil(rate / smooth_hz))               # the filter spreads a gap's edges
        bad = np.convolve((~valid).astype(float), np.ones(2 * grow + 1), mode="same") > 0
        valid = ~bad
    return SpeedSignal(float(grid[0]), float(rate), speed, valid)


# --------------------------------------------------------------------------- correlation
def _masked_ncc(x: np.ndarray, wx: np.ndarray, y: np.ndarray, wy: np.ndarray, min_n: int):
    """Pearson correlation of ``x[n + k]`` and ``y[n]`` over the samples valid in both, for
    every lag ``k`` in ``−(len(y)−1) … len(x)−1``. Returns ``(lags, r, n)``; r is NaN where
    the overlap has fewer than ``min_n`` samples or no variance."""
    x = np.where(wx, x - np.mean(x[wx]), 0.0)
    y = np.where(wy, y - np.mean(y[wy]), 0.0)
    wx, wy = wx.astype(float), wy.astype(float)

    def c(a, b):
        from scipy.signal import correlate   # here: scipy.signal costs 0.3 s to import

        return correlate(a, b, mode="full", method="fft")

    n = np.rint(c(wx, wy))
    sx, sy = c(x, wy), c(wx, y)
    sxy, sxx, syy = c(x, y), c(x * x, wy), c(wx, y * y)
    lags = np.arange(-(len(y) - 1), len(x))
    with np.errstate(invalid="ignore", divide="ignore"):
        num = n * sxy - sx * sy
        den = np.sqrt(np.maximum(n * sxx - sx ** 2, 0) * np.maximum(n * syy - sy ** 2, 0))
        r = np.where((n >= min_n) & (den > 0), num / den, np.nan)
    return lags, r, n


def _parabolic(r: np.ndarray, i: int) -> float:
    """Sub-sample position of the peak at index ``i`` (parabola through i−1, i, i+1)."""
    if 0 < i < len(r) - 1 and np.isfinite(r[i - 1]) and np.isfinite(r[i + 1]):
        den = r[i - 1] - 2 * r[i] + r[i + 1]
        if den < 0:
            return i + 0.5 * (r[i - 1] - r[i + 1]) / den
    return float(i)


def _window_lags(m: SpeedSignal, r: SpeedSignal, offset0: float, params: SyncParams) -> np.ndarray:
    """Local offsets along the take: ``(W, 3)`` rows (mocap time of the window centre, local
    offset, peak correlation) of the windows with enough motion and a clear peak."""
    rate = m.rate
    duration = len(m.speed) / rate
    W = int(min(params.n_windows, duration // params.window_min_s))
    if W < 2:
        return np.zeros((0, 3))
    K = int(np.ceil(params.window_search * rate))
    edges = np.linspace(0, len(m.speed), W + 1).astype(int)
    rows = []
    tm = m.t
    for a, b in zip(edges[:-1], edges[1:]):                  # loop over windows
        seg = slice(a, b)
        # robot grid index of each mocap sample at the coarse offset
        base = (tm[seg] + offset0 - r.t0) * rate
        i0 = np.floor(base).astype(int)
        frac = base - i0
        lags = np.arange(-K, K + 1)
        idx = i0[None, :] + lags[:, None]
        inside = (idx >= 0) & (idx + 1 < len(r.speed))
        idc = np.clip(idx, 0, len(r.speed) - 2)
        ys = r.speed[idc] * (1 - frac) + r.speed[idc + 1] * frac        # (2K+1, M)
        w = inside & m.valid[seg][None, :] & r.valid[idc] & r.valid[idc + 1]
        x = m.speed[seg][None, :]
        nw = w.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            mx = (x * w).sum(1) / nw
            my = (ys * w).sum(1) / nw
            dx, dy = np.where(w, x - mx[:, None], 0), np.where(w, ys - my[:, None], 0)
            cc = (dx * dy).sum(1) / np.sqrt((dx ** 2).sum(1) * (dy ** 2).sum(1))
        cc = np.where(nw >= 0.5 * (b - a), cc, np.nan)
        if not np.isfinite(cc).any() or np.nanstd(ys) < 0.2 * params.min_speed:
            continue
        i = int(np.nanargmax(cc))
        if cc[i] < params.min_quality or i in (0, len(lags) - 1):
            continue
        rows.append((float(np.mean(tm[seg])), offset0 + (_parabolic(cc, i) - K) / rate, float(cc[i])))
    return np.array(rows).reshape(-1, 3)


def _refine(m: SpeedSignal, r: SpeedSignal, offset: float, drift: float, params: SyncParams):
    """Gauss–Newton fit of ``s_m(t) ≈ g · s_r(offset + (1+drift) t) + c``; time centred at the
    take's middle for conditioning. Returns (offset, drift, offset_std, drift_std, correlation,
    residual_rms, n)."""
    tm = m.t
    tc = float(np.mean(tm))
    sr = r.speed
    dsr = np.gradient(sr, 1.0 / r.rate)
    o_c = offset + (1 + drift) * tc - tc          # t_robot − t_mocap at the centre
    d = drift
    keep = m.valid.copy()
    g, c = 1.0, 0.0

    def sample(tau):
        pos = (tau - r.t0) * r.rate
        inside = (pos >= 0) & (pos <= len(sr) - 1)
        i0 = np.clip(np.floor(pos).astype(int), 0, len(sr) - 2)
        f = pos - i0
        ok = inside & r.valid[i0] & r.valid[i0 + 1]
        return sr[i0] * (1 - f) + sr[i0 + 1] * f, dsr[i0] * (1 - f) + dsr[i0 + 1] * f, ok

    cov = np.full((4, 4), np.nan)
    res = np.zeros(0)
    use = keep
    for it in range(params.iterations):
        tau = tm + o_c + d * (tm - tc)
        s, ds, ok = sample(tau)
        use = keep & ok
        if use.sum() < 10:
            break
        res = m.speed[use] - (g * s[use] + c)
        J = np.column_stack([g * ds[use], g * ds[use] * (tm[use] - tc), s[use], np.ones(use.sum())])
        scale = np.sqrt((J ** 2).sum(0))
        scale[scale == 0] = 1.0
        step = lstsq(J / scale, res)
        step /= scale
        o_c, d, g, c = o_c + step[0], d + step[1], g + step[2], c + step[3]
        if it == 2:                                  # robust: drop gross outliers once
            sig = 1.4826 * np.median(np.abs(res - np.median(res)))
            full = np.zeros(len(tm), bool)
            full[use] = np.abs(res) <= 5 * max(sig, 1e-12)
            keep = keep & (full | ~use)
        if abs(step[0]) < 1e-9 and abs(step[1]) < 1e-12 and it > 3:
            break
    tau = tm + o_c + d * (tm - tc)
    s, ds, ok = sample(tau)
    use = keep & ok
    n = int(use.sum())
    if n < 10:
        return np.nan, np.nan, np.nan, np.nan, np.nan, np.nan, n
    res = m.speed[use] - (g * s[use] + c)
    J = np.column_stack([g * ds[use], g * ds[use] * (tm[use] - tc), s[use], np.ones(n)])
    sigma2 = float(res @ res) / max(n - 4, 1)
    try:
        cov = sigma2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        pass
    corr = float(np.corrcoef(m.speed[use], s[use])[0, 1]) if np.std(s[use]) > 0 else np.nan
    # back to the convention at t_mocap = 0: offset = o_c + tc − (1 + d) tc = o_c − d·tc
    offset_out = o_c - d * tc
    var_off = cov[0, 0] + tc * tc * cov[1, 1] - 2 * tc * cov[0, 1]
    # the correlation of the residuals (smoothing) makes the white-noise σ optimistic: inflate
    # by the number of grid samples per independent sample of the smoothed signal
    inflate = np.sqrt(max(m.rate / (2.0 * params.smooth_hz), 1.0))
    return (offset_out, d, inflate * np.sqrt(max(var_off, 0.0)), inflate * np.sqrt(max(cov[1, 1], 0.0)),
            corr, float(np.sqrt(np.mean(res ** 2))), n)


# --------------------------------------------------------------------------- estimation
def estimate_clock_from_speeds(m: SpeedSignal, r: SpeedSignal, params: SyncParams = SyncParams()) -> SyncResult:
    """Clock estimate from the mocap speed ``m`` (mocap clock) and the robot speed ``r``
    (robot clock), both on grids of the same rate (steps 2–4 of the module docstring)."""
    if abs(m.rate - r.rate) > 1e-9 * m.rate:
        raise ValueError(f"speed grids differ: {m.rate} Hz vs {r.rate} Hz")
    warns: list[str] = []
    nan = ClockModel(np.nan, np.nan)
    moving_r = np.percentile(r.speed[r.valid], 95) if r.valid.any() else 0.0
    moving_m = np.percentile(m.speed[m.valid], 95) if m.valid.any() else 0.0
    if moving_r < params.min_speed or moving_m < params.min_speed:
        warns.append(f"no motion to synchronise on: 95th-percentile tool speed robot "
                     f"{moving_r * 1e3:.2g} mm/s, mocap {moving_m * 1e3:.2g} mm/s "
                     f"(need {params.min_speed * 1e3:g} mm/s)")
        return SyncResult(nan, np.nan, np.nan, np.nan, 0.0, 0.0, np.zeros((0, 3)), np.nan, 0, False, tuple(warns))
    min_n = int(params.min_overlap * min(m.valid.sum(), r.valid.sum()))
    lags, rr, _ = _masked_ncc(r.speed, r.valid, m.speed, m.valid, max(min_n, 10))
    offsets = r.t0 + lags / r.rate - m.t0            # t_robot − t_mocap at each lag
    if params.offset_range is not None:
        lo, hi = params.offset_range
        rr = np.where((offsets >= lo) & (offsets <= hi), rr, np.nan)
    if not np.isfinite(rr).any():
        warns.append("the robot log and the take do not overlap enough in any lag")
        return SyncResult(nan, np.nan, np.nan, np.nan, 0.0, 0.0, np.zeros((0, 3)), np.nan, 0, False, tuple(warns))
    i = int(np.nanargmax(rr))
    peak = float(rr[i])
    coarse = r.t0 + (_parabolic(rr, i) + lags[0]) / r.rate - m.t0
    windows = _window_lags(m, r, coarse, params)
    drift0, offset0 = 0.0, coarse
    if len(windows) >= 2 and np.ptp(windows[:, 0]) > 0:
        drift0, offset0 = np.polyfit(windows[:, 0], windows[:, 1], 1)
    offset, drift, s_off, s_drift, corr, rms, n = _refine(m, r, offset0, drift0, params)
    if not np.isfinite(offset):
        warns.append("refinement failed: too few overlapping valid samples")
        offset, drift, corr = coarse, 0.0, peak
    if peak < params.min_quality:
        warns.append(f"weak cross-correlation peak {peak:.3f} (< {params.min_quality})")
    if not np.isfinite(corr) or corr < params.min_quality:
        warns.append(f"low correlation of the aligned speeds {corr:.3f} (< {params.min_quality})")
    if abs(offset - coarse) > params.window_search + abs(drift) * len(m.speed) / m.rate:
        warns.append(f"refined offset {offset:.4f} s strays from the correlation peak {coarse:.4f} s")
    return SyncResult(ClockModel(float(offset), float(drift)), float(s_off), float(s_drift), float(coarse),
                      peak, float(corr), windows, float(rms), n, not warns, tuple(warns))


def estimate_clock(t_mocap: np.ndarray, p_tool_mocap: np.ndarray, t_robot: np.ndarray, q: np.ndarray,
                   model: RobotModel, params: SyncParams = SyncParams(),
                   tool_point: np.ndarray | None = None) -> SyncResult:
    """Offset and drift of the robot clock against the mocap clock (module docstring).

    ``t_mocap`` ``(N,)`` s and ``p_tool_mocap`` ``(N, 3)`` m: the tool rigid-body position
    (any fixed world frame; NaN = untracked). ``t_robot`` ``(M,)`` s and ``q`` ``(M, n)`` rad:
    the joint log. ``model``: the nominal robot; its (first) tool point — or ``tool_point``,
    in the last joint frame — is the point the mocap tracks (the rigid body's origin).
    """
    pts = None if tool_point is None else np.asarray(tool_point, float).reshape(1, 3)
    p_fk = tool_points(model, q, pts)
    if p_fk.ndim == 3:
        p_fk = p_fk[:, 0]
    kw = dict(rate=params.grid_rate, smooth_hz=params.smooth_hz, max_gap=params.max_gap)
    return estimate_clock_from_speeds(tool_speed(t_mocap, p_tool_mocap, **kw),
                                      tool_speed(t_robot, p_fk, **kw), params)


# --------------------------------------------------------------------------- resampling
def resample_joints(t_robot: np.ndarray, q: np.ndarray, t_mocap: np.ndarray, clock: ClockModel,
                    max_gap: float = 0.05) -> np.ndarray:
    """Joint angles at the mocap time stamps: ``t_robot = clock.to_robot(t_mocap)``, linear
    interpolation between the two enclosing log samples; NaN outside the log's coverage and
    where the enclosing samples are more than ``max_gap`` seconds apart (a log dropout).
    ``t_robot`` must increase. Returns ``(len(t_mocap), n)``."""
    t_robot = np.asarray(t_robot, float)
    q = np.asarray(q, float)
    q = q[:, None] if q.ndim == 1 else q
    tr = clock.to_robot(t_mocap)
    k = np.clip(np.searchsorted(t_robot, tr, side="right"), 1, len(t_robot) - 1)
    t0, t1 = t_robot[k - 1], t_robot[k]
    with np.errstate(invalid="ignore", divide="ignore"):
        w = (tr - t0) / (t1 - t0)
    out = q[k - 1] + w[:, None] * (q[k] - q[k - 1])
    bad = (tr < t_robot[0]) | (tr > t_robot[-1]) | ((t1 - t0) > max_gap) | ~np.isfinite(tr)
    out[bad] = np.nan
    return out
