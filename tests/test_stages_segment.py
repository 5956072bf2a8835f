"""Segmentation (cobot_calib.stages.segment): single-joint sweeps of a C log, static windows of
R/G logs."""
import numpy as np
import pytest

from cobot_calib.stages.clean import static_windows
from cobot_calib.stages.segment import (SEGMENT_COLUMNS, SegmentParams, joint_segments, longest_per_joint,
                                     segment_columns, static_segments)

RATE = 1000.0
HOME = np.array([0.0, -0.4, 0.0, -2.0, 0.0, 1.7, 0.785])


class Log:
    """Builds a joint log at 1 kHz from holds and moves; remembers where each joint moved."""

    def __init__(self):
        self.q = [HOME[None].copy()]
        self.moves = []                                    # (joint or None, first, last + 1)

    @property
    def n(self):
        return sum(len(b) for b in self.q)

    def hold(self, T):
        self.q.append(np.repeat(self.q[-1][-1:], int(round(T * RATE)), 0))

    def move(self, dq, T, ramp=0.0):
        """Move by ``dq`` (7,) in ``T`` s; constant speed, or raised-cosine speed ramps of
        ``ramp`` s at both ends. Samples where the speed is nonzero are recorded."""
        n = int(round(T * RATE))
        u = np.arange(1, n + 1) / RATE
        if ramp:
            v = np.minimum(1.0, np.minimum(u, T - u + 1 / RATE) / ramp)
            v = 0.5 * (1 - np.cos(np.pi * np.clip(v, 0, 1)))
        else:
            v = np.ones(n)
        frac = np.cumsum(v) / v.sum()
        cur = self.q[-1][-1]
        joints = np.flatnonzero(np.asarray(dq) != 0)
        self.moves.append((int(joints[0]) if len(joints) == 1 else None, self.n, self.n + n, v))
        self.q.append(cur + np.outer(frac, dq))

    def build(self, noise=0.0, seed=0):
        q = np.vstack(self.q)
        if noise:
            q = q + np.random.default_rng(seed).normal(0, noise, q.shape)
        return np.arange(len(q)) / RATE, q


def sweep(j, amount):
    dq = np.zeros(7)
    dq[j] = amount
    return dq


def c_log(ramp=0.0, noise=5e-6):
    """Seven sweeps (one per joint, ~0.2 rad/s) separated by pauses, with a two-joint transfer,
    a short jog and a tiny creep that must not become segments."""
    log = Log()
    log.hold(1.0)
    for j in range(7):
        log.move(sweep(j, 1.0 if j % 2 == 0 else -0.8), 5.0, ramp)
        log.hold(0.8)
        if j == 2:
            log.move(np.array([0.1, 0.1, 0, 0, 0, 0, 0]), 1.0)     # two joints: not a segment
            log.hold(0.8)
        if j == 4:
            log.move(sweep(6, 0.1), 0.3)                            # jog: shorter than 1 s
            log.hold(0.8)
            log.move(sweep(5, 0.05), 2.0)                           # creep: arc 0.05 < 0.1 rad
            log.hold(0.8)
    t, q = log.build(noise)
    return t, q, [m for m in log.moves if m[2] - m[1] == 5000]      # the 5 s sweeps


@pytest.mark.parametrize("noise", [0.0, 5e-6])
def test_seven_sweeps_seven_segments(noise):
    t, q, sweeps = c_log(noise=noise)
    segs = joint_segments(t, q)
    assert len(segs) == 7
    assert [s.joint for s in segs] == list(range(7))
    for s, (j, first, end, _) in zip(segs, sweeps):
        # the segment spans the sweep: from the last still sample before it to its last sample
        assert abs(s.start_index - (first - 1)) <= 3 and abs(s.end_index - end) <= 3
        assert s.arc == pytest.approx(1.0 if j % 2 == 0 else 0.8, abs=1e-3)
        assert s.q_start == pytest.approx(q[first - 1, j], abs=1e-3)
        assert s.q_end == pytest.approx(q[end - 1, j], abs=1e-3)
    assert [s.segment for s in segs] == list(range(7))


def test_ramped_sweeps_boundaries_near_the_still_threshold():
    """With smooth speed ramps a segment starts within the speed window's half-width after the
    joint's speed exceeds the still threshold, where it has moved less than the still band
    (threshold · window / 2) from rest — the slow start belongs to the arc."""
    t, q, sweeps = c_log(ramp=0.5, noise=0.0)
    params = SegmentParams()
    band = 0.5 * params.still_threshold * params.window
    h = int(round(0.5 * params.window * RATE))
    segs = joint_segments(t, q, params)
    assert len(segs) == 7
    for s, (j, first, end, v) in zip(segs, sweeps):
        speed = v / v.sum() * abs(q[end - 1, j] - q[first - 1, j]) * RATE      # rad/s per sample
        fast = np.flatnonzero(speed > params.still_threshold)
        assert 0 <= s.start_index - (first + fast[0]) <= h
        assert 0 <= (first + fast[-1] + 1) - s.end_index <= h
        assert abs(q[s.start_index, j] - q[first - 1, j]) <= 2 * band
        assert abs(q[s.end_index - 1, j] - q[end - 1, j]) <= 2 * band


def test_short_pause_merged_and_other_joint_not():
    log = Log()
    log.hold(1.0)
    log.move(sweep(2, 0.5), 2.5)
    log.hold(0.1)                                          # < merge_gap = 0.2 s
    log.move(sweep(2, 0.5), 2.5)
    log.hold(1.0)
    log.move(sweep(3, 0.5), 2.5)
    log.hold(0.1)
    log.move(np.array([0, 0, 0, 0.5, 0.2, 0, 0]), 2.5)    # joint 4 goes on with joint 5: cut
    log.hold(1.0)
    t, q = log.build(5e-6)
    segs = joint_segments(t, q)
    assert [(s.joint, round(s.arc, 2)) for s in segs] == [(2, 1.0), (3, 0.5)]
    assert segs[0].duration == pytest.approx(5.1, abs=0.02)
    assert len(joint_segments(t, q, SegmentParams(merge_gap=0.05))) == 3


def test_longest_per_joint_and_table():
    t, q, _ = c_log()
    segs = joint_segments(t, q, SegmentParams(min_duration=0.2, min_arc=0.01))
    assert len(segs) == 9                                  # + the jog and the creep
    best = longest_per_joint(segs)
    assert [s.joint for s in best] == list(range(7))
    assert [round(s.arc, 2) for s in best] == [1.0, 0.8, 1.0, 0.8, 1.0, 0.8, 1.0]
    df = segment_columns(segs, joint_names=[f"panda_joint{i + 1}" for i in range(7)])
    assert list(df) == SEGMENT_COLUMNS + ["joint_name"]
    assert len(df["segment"]) == 9 and df["joint_name"][3] == "panda_joint4"
    assert df["joint_name"][3] == f"panda_joint{df['joint'][3] + 1}"
    assert (df["end_index"] > df["start_index"]).all() and df["start_index"].dtype.kind == "i"
    np.testing.assert_allclose(df["duration"], df["end_time"] - df["start_time"])
    np.testing.assert_array_equal(df["arc"], [s.arc for s in segs])
    empty = segment_columns([])
    assert list(empty) == SEGMENT_COLUMNS and all(len(v) == 0 for v in empty.values())
    assert empty["joint"].dtype.kind == "i" and empty["arc"].dtype.kind == "f"
    with pytest.raises(ValueError, match="expected q"):
        joint_segments(t, q[:-1])


def test_static_segments_are_the_clean_static_windows():
    log = Log()
    for k in range(5):
        log.hold(1.0 + 0.2 * k)
        log.move(np.random.default_rng(k).uniform(-0.3, 0.3, 7), 0.8, ramp=0.3)
    log.hold(1.0)
    t, q = log.build(5e-6)
    segs = static_segments(t, q)
    wins = static_windows(t, q)
    assert len(segs) == 6
    assert [(s.start_index, s.end_index) for s in segs] == [(w.start_index, w.end_index) for w in wins]
    assert all(s.joint == -1 and np.isnan(s.q_start) for s in segs)
    df = segment_columns(segs, joint_names=[str(i) for i in range(7)])
    assert all(name == "" for name in df["joint_name"])
    assert df["duration"][4] == pytest.approx(1.8, abs=0.15)
