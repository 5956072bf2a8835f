"""Marker cleaning and static windows (cobot_calib.stages.clean): gaps, spikes, label swaps,
low-pass, static windows — each against a known injected artefact."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from cobot_calib.stages.clean import (CleanParams, average_windows, clean_markers, fill_gaps, lowpass,
                                   runs, static_windows, velocity_spikes)

RATE = 240.0
LAYOUT = np.array([[0.06, 0.0, 0.05], [-0.03, 0.055, 0.07], [-0.04, -0.045, 0.06], [0.015, -0.02, 0.11]])
NAMES = [f"Tool:Marker{i + 1}" for i in range(4)]


def moving_body(n=2400, noise=1e-4, seed=0):
    """Four tool markers on a body that moves and turns smoothly (~0.3 m/s), with noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / RATE
    R = Rotation.from_rotvec(np.column_stack([0.4 * np.sin(0.7 * t), 0.3 * np.cos(0.5 * t), 0.8 * t])).as_matrix()
    c = np.column_stack([0.5 + 0.3 * np.sin(t), 0.2 * np.cos(1.3 * t), 0.8 + 0.05 * t])
    true = np.einsum("nij,kj->nki", R, LAYOUT) + c[:, None]
    meas = true + rng.normal(0.0, noise, true.shape)
    return t, true, {m: meas[:, i].copy() for i, m in enumerate(NAMES)}


# --------------------------------------------------------------------------- gaps
def test_runs():
    s, e = runs(np.array([1, 1, 0, 0, 1, 0, 1], bool))
    assert s.tolist() == [0, 4, 6] and e.tolist() == [2, 5, 7]


def test_gaps_interpolated_only_up_to_the_bound():
    t = np.arange(600) / RATE
    x = np.column_stack([t, 2 * t, -t + 1])                # linear: interpolation is exact
    y = x.copy()
    gaps = {1: (50, 51), 5: (100, 105), 12: (200, 212), 13: (300, 313), 40: (400, 440)}
    for a, b in gaps.values():
        y[a:b] = np.nan
    y[:3] = np.nan                                         # edge gaps are never extrapolated
    y[-2:] = np.nan
    filled, mask = fill_gaps(y, max_gap=12)
    for n, (a, b) in gaps.items():
        if n <= 12:
            np.testing.assert_allclose(filled[a:b], x[a:b], atol=1e-14)
            assert mask[a:b].all()
        else:
            assert np.isnan(filled[a:b]).all() and not mask[a:b].any()
    assert np.isnan(filled[:3]).all() and np.isnan(filled[-2:]).all()
    assert mask.sum() == 1 + 5 + 12

    res = clean_markers({"m": y}, RATE, params=CleanParams(max_gap=12))
    c = res.report.counts["m"]
    assert c["missing"] == 1 + 5 + 12 + 13 + 40 + 3 + 2
    assert c["interpolated"] == 18 and c["unfilled"] == 13 + 40 + 5
    assert res.report.n_events("gap", "m") == 4            # 13, 40 and the two edges


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.integers(5, 480), st.integers(1, 30)), min_size=1, max_size=6),
       st.integers(1, 20))
def test_fill_gaps_property(gaps, max_gap):
    """Filled rows are exactly the interior NaN runs of length ≤ max_gap, and a linear track
    is reproduced on them."""
    x = np.linspace(0.0, 1.0, 500)[:, None] * np.array([1.0, -2.0, 3.0])
    y = x.copy()
    for a, n in gaps:
        y[a:a + n] = np.nan
    filled, mask = fill_gaps(y, max_gap)
    s, e = runs(np.isnan(y[:, 0]))
    expect = np.zeros(len(y), bool)
    for a, b in zip(s, e):
        if a > 0 and b < len(y) and b - a <= max_gap:
            expect[a:b] = True
    assert (mask == expect).all()
    np.testing.assert_allclose(filled[mask], x[mask], atol=1e-12)
    assert np.isnan(filled[np.isnan(y[:, 0]) & ~mask]).all()


# --------------------------------------------------------------------------- spikes
def test_spikes_rejected_and_counted():
    rng = np.random.default_rng(3)
    t, true, m = moving_body()
    spikes = [(NAMES[0], 300, 0.002), (NAMES[1], 700, 0.02), (NAMES[2], 1100, 0.005),
              (NAMES[3], 1500, 0.003), (NAMES[0], 1900, 0.01)]
    for name, f, mag in spikes:
        d = rng.normal(size=3)
        m[name][f] += mag * d / np.linalg.norm(d)
    res = clean_markers(m, RATE, groups={"Tool": NAMES})
    rep = res.report
    assert rep.total("distance") + rep.total("velocity") == len(spikes)
    for name, f, _ in spikes:       # rejected, then interpolated back to within the noise
        err = np.linalg.norm(res.markers[name][f] - true[f, NAMES.index(name)])
        assert err < 5e-4
    assert rep.total("interpolated") == len(spikes)
    assert rep.total("label_swap") == 0


def test_velocity_spikes_single_marker():
    """No rigid group: the velocity test alone finds 1- and 3-sample excursions of a moving
    marker, also ones perpendicular to the motion, and nothing else."""
    t, true, m = moving_body(seed=4)
    x = m[NAMES[0]]
    x[500] += [0.0, 0.0, 0.0015]
    x[900:903] += [0.004, -0.003, 0.0]
    x[1600] += [-0.01, 0.0, 0.005]
    mask, spans = velocity_spikes(x)
    assert spans == [(500, 501), (900, 903), (1600, 1601)]
    assert mask.sum() == 5
    res = clean_markers({"a": x}, RATE)
    assert res.report.counts["a"]["velocity"] == 5
    assert res.report.n_events("velocity") == 3
    assert np.linalg.norm(res.markers["a"][901] - true[901, 0]) < 5e-4


def test_a_step_is_not_a_spike():
    """A jump that does not come back (a real discontinuity) is left to the other checks."""
    t, _, m = moving_body(seed=5)
    x = m[NAMES[1]]
    x[1000:] += 0.01
    mask, spans = velocity_spikes(x)
    assert not mask.any() and spans == []


# --------------------------------------------------------------------------- label swaps
def test_label_swap_detected_and_swapped_back():
    t, true, m = moving_body(seed=6)
    orig = {k: v.copy() for k, v in m.items()}
    a, c = NAMES[1], NAMES[2]
    m[a][300:350], m[c][300:350] = orig[c][300:350].copy(), orig[a][300:350].copy()
    m[NAMES[0]][1000:1010] = np.nan                         # a gap elsewhere does not matter
    res = clean_markers(m, RATE, groups={"Tool": NAMES})
    rep = res.report
    assert rep.n_events("label_swap") == 1
    ev = [e for e in rep.events if e.reason == "label_swap"][0]
    assert (ev.marker, ev.other, ev.start, ev.end) == (a, c, 300, 350)
    assert rep.counts[a]["label_swap"] == 50 and rep.counts[c]["label_swap"] == 50
    np.testing.assert_array_equal(res.markers[a][300:350], orig[a][300:350])
    np.testing.assert_array_equal(res.markers[c][300:350], orig[c][300:350])
    assert rep.total("distance") == 0


def test_label_swap_rejected_when_asked():
    t, _, m = moving_body(seed=7)
    a, c = NAMES[0], NAMES[3]
    m[a][100:130], m[c][100:130] = m[c][100:130].copy(), m[a][100:130].copy()
    res = clean_markers(m, RATE, groups={"Tool": NAMES}, params=CleanParams(swap_back=False))
    assert res.report.counts[a]["label_swap"] == 30
    assert np.isnan(res.markers[a][100:130]).all() and np.isnan(res.markers[c][100:130]).all()
    assert res.report.counts[a]["unfilled"] == 30           # 30 > max_gap = 12


def test_group_with_known_layout_and_unknown_marker():
    t, _, m = moving_body(seed=8)
    m[NAMES[2]][400] += [0.0, 0.003, 0.0]
    res = clean_markers(m, RATE, groups={"Tool": NAMES}, layouts={"Tool": LAYOUT})
    assert res.report.total("distance") + res.report.total("velocity") == 1
    with pytest.raises(ValueError, match="unknown markers"):
        clean_markers(m, RATE, groups={"Tool": NAMES + ["nope"]})


# --------------------------------------------------------------------------- low-pass
def test_lowpass_zero_phase_below_cutoff():
    t = np.arange(2400) / RATE
    x = 0.01 * np.sin(2 * np.pi * 1.0 * t + 0.3)
    y = lowpass(x, RATE, cutoff_hz=10.0)
    inner = slice(240, -240)
    # |H|² of a 2nd-order Butterworth at f/fc = 0.1 is 1 − 1e-4; no phase shift at all
    assert np.max(np.abs(y[inner] - x[inner])) < 2e-6
    lag = np.argmax(np.correlate(y[inner], x[inner], "full")) - (len(x[inner]) - 1)
    assert lag == 0
    hi = 0.01 * np.sin(2 * np.pi * 50.0 * t)
    assert np.std(lowpass(hi, RATE, 10.0)[inner]) < 0.01 * np.std(hi)


def test_lowpass_respects_gaps_and_is_off_by_default():
    t = np.arange(1200) / RATE
    x = np.column_stack([np.sin(t), np.cos(t), t])
    x[500:520] = np.nan
    y = lowpass(x, RATE, 5.0)
    assert np.isnan(y[500:520]).all() and np.isfinite(y[:500]).all()
    res = clean_markers({"m": x}, RATE, params=CleanParams(max_gap=0))
    np.testing.assert_array_equal(res.markers["m"][:500], x[:500])
    with pytest.raises(ValueError, match="cutoff"):
        lowpass(x, RATE, 200.0)


def test_one_lowpass_for_clean_and_sync():
    """cobot_calib.stages.filters: the ``"sample"`` ends are scipy's own ``filtfilt(b, a, x)``
    (what the sync's speed signal always did), the ``"line"`` ends the cleaning's padding;
    both zero-phase Butterworth, differing only near the ends."""
    from scipy.signal import butter, filtfilt

    from cobot_calib.stages.filters import zero_phase_lowpass
    rng = np.random.default_rng(3)
    t = np.arange(3000) / 200.0
    x = np.column_stack([np.sin(t), 0.3 * t, np.cos(2 * t)]) + rng.normal(0, 1e-3, (3000, 3))
    b, a = butter(2, 4.0 / 100.0)
    np.testing.assert_array_equal(zero_phase_lowpass(x, 200.0, 4.0, ends="sample"), filtfilt(b, a, x, axis=0))
    line = zero_phase_lowpass(x, 200.0, 4.0)
    np.testing.assert_array_equal(line, lowpass(x, 200.0, 4.0))           # clean.lowpass: per run, same
    inner = slice(200, -200)                                               # away from the ends: same filter
    assert np.abs(line[inner] - filtfilt(b, a, x, axis=0)[inner]).max() < 1e-6
    short = x[:9]                                                          # not longer than the padding
    np.testing.assert_array_equal(zero_phase_lowpass(short, 200.0, 4.0, ends="sample"), short)
    with pytest.raises(ValueError, match="ends"):
        zero_phase_lowpass(x, 200.0, 4.0, ends="even")


# --------------------------------------------------------------------------- static windows
def stop_and_go(rate=1000.0, noise=0.0, seed=0):
    """Joint log: holds and constant-speed moves of several joints. Returns t, q and the
    true hold spans [start, end) in samples."""
    rng = np.random.default_rng(seed)
    plan = [(1.0, None), (0.6, [0.3, -0.2, 0, 0, 0, 0, 0.1]), (1.5, None), (0.4, [0, 0, 0.2, 0, 0, 0, 0]),
            (0.8, None), (1.0, [-0.1, 0.1, 0.1, 0.2, 0, -0.3, 0]), (2.0, None)]
    q, holds = [np.zeros((1, 7))], []
    for T, dq in plan:
        n = int(round(T * rate))
        cur = q[-1][-1]
        start = sum(len(b) for b in q)
        if dq is None:
            q.append(np.repeat(cur[None], n, 0))
            holds.append((start - 1, start + n))      # the last sample of a move is still too
        else:
            q.append(cur + np.outer(np.arange(1, n + 1) / n, dq))
    q = np.vstack(q)
    holds[0] = (0, holds[0][1])
    q = q + rng.normal(0.0, noise, q.shape) if noise else q
    return np.arange(len(q)) / rate, q, holds


def test_static_windows_exact_boundaries():
    t, q, holds = stop_and_go()
    wins = static_windows(t, q, threshold=0.005, min_duration=0.5)
    assert [(w.start_index, w.end_index) for w in wins] == holds
    assert wins[1].start_time == pytest.approx(t[holds[1][0]]) and wins[1].duration == pytest.approx(1.5, abs=2e-3)


def test_static_windows_with_encoder_noise_and_min_duration():
    t, q, holds = stop_and_go(noise=5e-6, seed=1)
    wins = static_windows(t, q, threshold=0.005, min_duration=0.5)
    assert len(wins) == len(holds)
    for w, (a, b) in zip(wins, holds):
        assert abs(w.start_index - a) <= 3 and abs(w.end_index - b) <= 3
    long = static_windows(t, q, threshold=0.005, min_duration=1.2)     # holds: 1.0, 1.5, 0.8, 2.0 s
    assert [round(w.duration, 1) for w in long] == [1.5, 2.0]
    also = np.ones(len(t), bool)
    also[holds[2][0]:holds[2][1]] = False                 # e.g. markers still moving there
    assert len(static_windows(t, q, also=also)) == len(holds) - 1


def test_average_windows():
    t, q, holds = stop_and_go(noise=1e-4, seed=2)
    _, q0, _ = stop_and_go()
    wins = static_windows(t, q, threshold=0.05, min_duration=0.5)
    avg = average_windows(t, wins, q, trim=0.1)
    assert avg.mean.shape == (len(holds), 7)
    for k, (a, b) in enumerate(holds):
        np.testing.assert_allclose(avg.mean[k], q0[a + 1], atol=1.5e-5)   # 1e-4 / sqrt(~1000)
        assert np.all(np.abs(avg.count[k] - (b - a - 200)) <= 6)           # 0.1 s trimmed per end
    np.testing.assert_allclose(avg.std, 1e-4, rtol=0.2)
    short = average_windows(t, wins, q, trim=5.0)              # longer trim than any window
    assert (short.count == 1).all()


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([3, 5, 9]), st.floats(0.0, 0.9))
def test_sliding_nanmedian_equals_numpy(seed, w, p_nan):
    import warnings

    from numpy.lib.stride_tricks import sliding_window_view

    from cobot_calib.stages.clean import _sliding_nanmedian
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(200, 3))
    v[rng.random(v.shape) < p_nan] = np.nan
    h = w // 2
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ref = np.nanmedian(sliding_window_view(np.pad(v, ((h, h), (0, 0)), constant_values=np.nan), w, axis=0), axis=-1)
    np.testing.assert_allclose(_sliding_nanmedian(v, w), ref, equal_nan=True, atol=1e-15)
