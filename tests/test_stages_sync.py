"""Clock sync (cobot_calib.stages.sync): offset and drift from the motion, quality flags,
resampling.

The synthetic sessions are built with the clock written out here, independently of the code
under test (``ClockModel``, which the simulator shares): the robot log is sampled at whole
ticks of ``t_robot = offset + (1 + drift) · t_mocap`` and the motion evaluated at
``t_mocap = (t_robot − offset) / (1 + drift)``. A sign or convention error in the estimator can
then not cancel against the same error in the data."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import CubicSpline

from cobot_calib.kinematics import tool_points
from cobot_calib.io.models import load_model
from cobot_calib.simulate.clocks import robot_sample_times
from cobot_calib.stages.sync import (ClockModel, SpeedSignal, SyncParams, _masked_ncc, estimate_clock,
                                  estimate_clock_from_speeds, resample_joints, tool_speed)

HOME = np.array([0.0, -0.4, 0.0, -2.0, 0.0, 1.7, 0.785])
MODEL = load_model("panda").with_tool_points([[0.00125, -0.0025, 0.0725]])


def session(offset, drift, duration=90.0, seed=0, noise=1e-4, still=False, gaps=False, drops=False):
    """A smooth random joint trajectory (spline through random configurations every 1.5 s);
    mocap at 240 Hz on the mocap clock (tool point + noise, in a rotated world frame), the
    joint log at 1 kHz of the robot clock ``t_robot = offset + (1 + drift) t_mocap``."""
    rng = np.random.default_rng(seed)
    knots = np.arange(-5.0, duration + 10.0, 1.5)
    qk = HOME + (0.0 if still else 0.6) * rng.uniform(-1, 1, (len(knots), 7))
    motion = CubicSpline(knots, qk)
    t_m = np.arange(int(duration * 240)) / 240.0
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])      # world ≠ base
    p_m = tool_points(MODEL, motion(t_m)) @ R.T + [1.0, 2.0, 0.3] + rng.normal(0, noise, (len(t_m), 3))
    if gaps:
        p_m[1000:1100] = np.nan
        p_m[5000:5003] = np.nan
    # the robot clock, by hand: 1 kHz ticks covering mocap times −0.7 … end + 0.9 s
    first, last = offset + (1 + drift) * -0.7, offset + (1 + drift) * (t_m[-1] + 0.9)
    t_r = np.arange(np.ceil(first * 1000), np.floor(last * 1000) + 1) / 1000.0
    q_r = motion((t_r - offset) / (1 + drift)) + rng.normal(0, 5e-6, (len(t_r), 7))
    if drops:
        keep = np.ones(len(t_r), bool)
        keep[rng.integers(10, len(t_r) - 10, 30)] = False
        t_r, q_r = t_r[keep], q_r[keep]
    return t_m, p_m, t_r, q_r


def test_clock_model_known_numbers():
    """t_robot = offset + (1 + drift) · t_mocap, checked on numbers worked out by hand."""
    t = np.array([0.0, 1.0, 100.0])
    np.testing.assert_allclose(ClockModel(3.2, 4e-5).to_robot(t), [3.2, 4.20004, 103.204], rtol=0, atol=1e-13)
    np.testing.assert_allclose(ClockModel(-1.0, -2.5e-5).to_robot(t), [-1.0, -0.000025, 98.9975], rtol=0, atol=1e-13)
    np.testing.assert_allclose(ClockModel(3.2, 4e-5).to_mocap([3.2, 103.204]), [0.0, 100.0], rtol=0, atol=1e-12)


def test_simulator_samples_the_robot_log_on_this_convention():
    """The simulator's log ticks follow the same convention (it shares ClockModel): robot
    samples at whole milliseconds of offset + (1 + drift) · [t0, t1]."""
    t = robot_sample_times(ClockModel(2.0, 1e-4), 0.0, 10.0, 1000.0)
    assert t[0] == 2.0 and t[-1] == pytest.approx(12.001, abs=1e-12) and len(t) == 10002


@pytest.mark.parametrize("offset, drift, kw", [
    (3.4567, 37e-6, {}),
    (6.1, -48e-6, {"gaps": True, "drops": True, "seed": 1}),
    (2.05, 12e-6, {"seed": 2, "duration": 60.0}),
])
def test_offset_and_drift_recovered(offset, drift, kw):
    res = estimate_clock(*session(offset, drift, **kw), MODEL)
    assert abs(res.offset - offset) < 1e-3                  # target: 1 ms
    assert abs(res.drift - drift) < 5e-6                    # target: 5 ppm
    assert abs(res.offset - offset) < 0.2e-3 and abs(res.drift - drift) < 2e-6   # what it does
    assert res.ok and not res.warnings
    assert res.peak_correlation > 0.98 and res.correlation > 0.99
    assert len(res.window_offsets) >= 5
    assert 0 < res.offset_std < 1e-3 and 0 < res.drift_std < 5e-6
    # the 1σ is honest: the error is within 5σ
    assert abs(res.offset - offset) < 5 * res.offset_std + 2e-5


def test_no_motion_is_flagged_not_a_number():
    res = estimate_clock(*session(3.0, 20e-6, still=True), MODEL)
    assert not res.ok
    assert np.isnan(res.offset) and np.isnan(res.drift)
    assert any("no motion" in w for w in res.warnings)


def test_unrelated_motion_is_flagged_low_quality():
    t_m, p_m, _, _ = session(3.0, 20e-6, seed=3)
    _, _, t_r, q_r = session(3.0, 20e-6, seed=4)           # the log of another session
    res = estimate_clock(t_m, p_m, t_r, q_r, MODEL)
    assert not res.ok
    assert res.peak_correlation < 0.5 and res.correlation < 0.5
    assert any("weak cross-correlation" in w for w in res.warnings)
    assert any("low correlation" in w for w in res.warnings)


def test_offset_range_restricts_the_search():
    data = session(3.4, 10e-6, duration=40.0)
    res = estimate_clock(*data, MODEL, params=SyncParams(offset_range=(5.0, 9.0)))
    assert 5.0 <= res.coarse_offset <= 9.0                 # the true 3.4 s is outside the range …
    assert not res.ok and res.peak_correlation < 0.5        # … so what is left is flagged
    res = estimate_clock(*data, MODEL, params=SyncParams(offset_range=(3.0, 4.0)))
    assert res.ok and abs(res.offset - 3.4) < 1e-3


def test_masked_ncc_matches_direct_pearson():
    rng = np.random.default_rng(5)
    x, y = rng.normal(size=300), rng.normal(size=120)
    wx, wy = rng.random(300) > 0.1, rng.random(120) > 0.1
    lags, r, n = _masked_ncc(x, wx, y, wy, min_n=20)
    for k in (-50, 0, 37, 150, 250):
        i = k - lags[0]
        idx = np.arange(120)
        ok = (idx + k >= 0) & (idx + k < 300)
        ok[ok] &= wx[(idx + k)[ok]] & wy[ok]
        a, b = x[idx[ok] + k], y[idx[ok]]
        assert n[i] == ok.sum()
        assert r[i] == pytest.approx(np.corrcoef(a, b)[0, 1], abs=1e-9)


def test_speed_signals_shifted_and_stretched_copy():
    """A speed signal and its copy on a robot clock 0.8765 s ahead and 41 ppm fast, built by
    hand (s_robot(offset + (1 + drift) t) = s_mocap(t)): the estimate is those numbers."""
    rate = 200.0
    t = np.arange(0, 120, 1 / rate)
    rng = np.random.default_rng(7)
    s = np.abs(CubicSpline(np.arange(-5, 130, 0.7), rng.normal(size=193))(t))
    offset, drift = 0.8765, 41e-6
    tr = np.arange(-3, 125, 1 / rate)
    sr = np.interp((tr - offset) / (1 + drift), t, s)
    res = estimate_clock_from_speeds(SpeedSignal(0.0, rate, s, np.ones(len(s), bool)),
                                     SpeedSignal(-3.0, rate, sr, np.ones(len(sr), bool)))
    assert res.offset == pytest.approx(offset, abs=2e-4)
    assert res.drift == pytest.approx(drift, abs=2e-6)        # the sign of the drift matters
    assert res.ok


def test_speed_signals_shifted_copy():
    """A speed signal and its copy shifted by 1.2345 s on the other clock: the estimate is
    the shift, without FK."""
    rate = 200.0
    t = np.arange(0, 60, 1 / rate)
    rng = np.random.default_rng(6)
    s = np.abs(CubicSpline(np.arange(-5, 70, 0.7), rng.normal(size=108))(t))
    shift = 1.2345
    tr = np.arange(-3, 65, 1 / rate)
    sr = np.interp(tr - shift, t, s)                        # s_robot(t + shift) = s_mocap(t)
    res = estimate_clock_from_speeds(SpeedSignal(0.0, rate, s, np.ones(len(s), bool)),
                                     SpeedSignal(-3.0, rate, sr, np.ones(len(sr), bool)))
    assert res.offset == pytest.approx(shift, abs=2e-4) and abs(res.drift) < 2e-6


def test_tool_speed_of_uniform_circle():
    t = np.arange(0, 10, 1 / 240)
    r, w = 0.4, 0.5
    p = np.column_stack([r * np.cos(w * t), r * np.sin(w * t), np.zeros_like(t)])
    p[500:510] = np.nan                                    # short gap: interpolated, still valid
    p[1500:1600] = np.nan                                  # long gap: masked
    sig = tool_speed(t, p, rate=200.0, smooth_hz=4.0, max_gap=0.1)
    inner = sig.valid.copy()
    inner[:200] = inner[-200:] = False
    assert np.max(np.abs(sig.speed[inner] - r * w)) < 2e-3
    tt = sig.t
    assert not sig.valid[(tt > 6.4) & (tt < 6.6)].any() and sig.valid[(tt > 2.0) & (tt < 2.2)].all()


# --------------------------------------------------------------------------- resampling
@settings(max_examples=30, deadline=None)
@given(st.floats(-10, 10), st.floats(-1e-4, 1e-4), st.floats(-2, 2), st.floats(-3, 3))
def test_resample_exact_for_linear_trajectories(offset, drift, a, b):
    clock = ClockModel(offset, drift)
    t_robot = offset + np.sort(np.concatenate([np.arange(0, 20, 0.001)[::3], [5.0005]])) - 1.0
    q = np.column_stack([a + b * t_robot, a - 0.5 * b * t_robot])
    t_mocap = np.arange(0, 18, 1 / 240)
    out = resample_joints(t_robot, q, t_mocap, clock)
    tr = offset + (1 + drift) * t_mocap                   # the convention, written out
    inside = (tr >= t_robot[0]) & (tr <= t_robot[-1])
    np.testing.assert_allclose(out[inside, 0], a + b * tr[inside], atol=1e-9)
    np.testing.assert_allclose(out[inside, 1], a - 0.5 * b * tr[inside], atol=1e-9)
    assert np.isnan(out[~inside]).all()


def test_resample_nan_outside_coverage_and_across_dropouts():
    t_robot = np.concatenate([np.arange(0, 1, 0.001), np.arange(1.2, 2, 0.001)])   # 0.2 s dropout
    q = t_robot[:, None] * [1.0, 2.0]
    out = resample_joints(t_robot, q, np.array([-0.5, 0.5, 1.1, 1.5, 2.5]), ClockModel(0.0, 0.0))
    assert np.isnan(out[[0, 2, 4]]).all()
    np.testing.assert_allclose(out[[1, 3]], [[0.5, 1.0], [1.5, 3.0]], atol=1e-12)
