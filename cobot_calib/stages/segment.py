"""Segmentation of a session's joint log (issue 4, deliverable 5; METHOD.md §3).

- C sessions (circles): :func:`joint_segments` — the stretches where exactly one joint moves
  while all the others are still, from the joint log alone. Joint speeds are central
  differences over ``window`` (:func:`cobot_calib.stages.clean.central_speed`); joint *j* is
  *active* where ``|q̇_j| > still_threshold`` and every other joint ``|q̇_i| <
  still_threshold``; an active run is a segment when it reaches ``|q̇_j| > move_threshold``
  somewhere (so the slow start and end of a sweep belong to it). Runs of the same joint
  separated by at most ``merge_gap`` seconds are merged; segments shorter than
  ``min_duration`` seconds or covering less than ``min_arc`` rad are dropped. A C-trajectory
  yields every single-joint motion — per joint typically the transfer to the start of the
  sweep, the sweep and the return, all arcs about the same axis; :func:`longest_per_joint`
  keeps the widest one per joint.
- R/G sessions: :func:`static_segments` — the static windows, found by
  :func:`cobot_calib.stages.clean.static_windows` (one implementation for both stages).

Both give tidy tables (:func:`segment_columns`): one row per segment with ``segment, joint,
start_time, end_time, start_index, end_index, q_start, q_end, arc, duration``; indices are
into the given samples, ``end_index`` exclusive, times those of the first and last sample.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from cobot_calib.stages.clean import Window, adjust_edges, central_speed, half_width, runs, static_windows

__all__ = ["Segment", "SegmentParams", "joint_segments", "longest_per_joint", "static_segments",
           "segment_columns", "SEGMENT_COLUMNS", "nearest_candidates", "shortfall"]

SEGMENT_COLUMNS = ["segment", "joint", "start_time", "end_time", "start_index", "end_index",
                   "q_start", "q_end", "arc", "duration"]
_INTEGER_COLUMNS = ("segment", "joint", "start_index", "end_index")


@dataclass(frozen=True)
class Segment:
    """One segment: ``joint`` (0-based; −1 for a static window) moves over samples
    ``[start_index, end_index)``; ``q_start``/``q_end`` its angle at the first/last sample
    (rad; NaN for static windows), ``arc`` the range it covers (rad)."""

    segment: int
    joint: int
    start_time: float
    end_time: float
    start_index: int
    end_index: int
    q_start: float
    q_end: float
    arc: float

    @property
    def duration(self) -> float:
        return self.end_time - self.start_time


@dataclass(frozen=True)
class SegmentParams:
    """Knobs of :func:`joint_segments` (rad/s, s, rad)."""

    move_threshold: float = 0.02       # rad/s, the joint really moves (10 % sweeps: ~0.2 rad/s)
    still_threshold: float = 0.005     # rad/s, a joint counts as still below this
    window: float = 0.05               # s, central-difference span of the speeds
    merge_gap: float = 0.2             # s, same-joint runs closer than this are merged
    min_duration: float = 1.0          # s
    min_arc: float = 0.1               # rad


def joint_segments(t: np.ndarray, q: np.ndarray, params: SegmentParams = SegmentParams()) -> list[Segment]:
    """Single-joint motion segments of a C session's joint log (module docstring).

    ``t`` ``(N,)`` s increasing, ``q`` ``(N, n)`` rad. Returns the segments in time order.
    """
    t = np.asarray(t, float)
    q = np.asarray(q, float)
    if q.ndim != 2 or len(q) != len(t):
        raise ValueError(f"joint_segments: expected q of shape ({len(t)}, n), got {q.shape}")
    speed = np.abs(central_speed(t, q, params.window))
    h = half_width(t, params.window)
    with np.errstate(invalid="ignore"):
        still = speed < params.still_threshold
    n_still = still.sum(axis=1)
    found: list[tuple[int, int, int]] = []
    for j in range(q.shape[1]):                                   # loop over joints
        others_still = (n_still - still[:, j]) == q.shape[1] - 1
        active = ~still[:, j] & others_still & np.isfinite(speed[:, j])
        s, e = _merge(t, *runs(active), params.merge_gap, others_still)
        s, e = adjust_edges(s, e, q[:, j], 0.5 * params.still_threshold * params.window, h, grow=False)
        for a, b in zip(s, e):                                    # loop over runs
            if not (speed[a:b, j] > params.move_threshold).any():
                continue
            arc = float(np.ptp(q[a:b, j]))
            if t[b - 1] - t[a] >= params.min_duration and arc >= params.min_arc:
                found.append((int(a), int(b), j))
    found.sort()
    return [Segment(k, j, float(t[a]), float(t[b - 1]), a, b, float(q[a, j]), float(q[b - 1, j]),
                    float(np.ptp(q[a:b, j])))
            for k, (a, b, j) in enumerate(found)]


def _merge(t: np.ndarray, s: np.ndarray, e: np.ndarray, gap: float, quiet: np.ndarray):
    """Merge runs ``[s, e)`` whose gap (last sample → next first sample) is ≤ ``gap`` s and
    ``quiet`` (the other joints still) throughout."""
    if len(s) < 2:
        return s, e
    join = (t[s[1:]] - t[e[:-1] - 1]) <= gap
    join &= np.array([quiet[a:b].all() for a, b in zip(e[:-1], s[1:])])   # loop over gaps
    keep_s = np.concatenate([[True], ~join])
    keep_e = np.concatenate([~join, [True]])
    return s[keep_s], e[keep_e]


def longest_per_joint(segments: Sequence[Segment]) -> list[Segment]:
    """The segment with the widest arc per joint, in joint order."""
    best: dict[int, Segment] = {}
    for s in segments:
        if s.joint not in best or s.arc > best[s.joint].arc:
            best[s.joint] = s
    return [best[j] for j in sorted(best)]


def nearest_candidates(t: np.ndarray, q: np.ndarray, params: SegmentParams = SegmentParams()) -> dict[int, Segment]:
    """Per joint, the single-joint motion closest to a segment — the largest
    ``min(arc / min_arc, duration / min_duration)`` among what :func:`joint_segments` finds
    with ``min_arc`` and ``min_duration`` off: what a C session that yields no segment for a
    joint recorded instead (a sweep too small, a transfer too short)."""
    relaxed = replace(params, min_arc=0.0, min_duration=0.0)
    score = lambda s: min(s.arc / max(params.min_arc, 1e-12), s.duration / max(params.min_duration, 1e-12))
    best: dict[int, Segment] = {}
    for s in joint_segments(t, q, relaxed):
        if s.joint not in best or score(s) > score(best[s.joint]):
            best[s.joint] = s
    return best


def shortfall(t: np.ndarray, q: np.ndarray, joints: Sequence[int], names: Sequence[str],
              params: SegmentParams = SegmentParams()) -> str:
    """Why ``joints`` (0-based) have no segment, for an error message: the thresholds and, per
    joint, the motion closest to a segment (:func:`nearest_candidates`) and what it lacks."""
    found = nearest_candidates(t, q, params)

    def seen(j):
        if j not in found:
            return f"{names[j]} never moves alone"
        s = found[j]
        short = [w for w, bad in (("arc too small", s.arc < params.min_arc),
                                  ("too short", s.duration < params.min_duration)) if bad]
        return f"{names[j]} {np.degrees(s.arc):.1f}° in {s.duration:.1f} s ({', '.join(short)})"
    return (f"no single-joint segment for {', '.join(names[j] for j in joints)}: a segment is one "
            f"joint moving alone through at least {np.degrees(params.min_arc):.1f}° "
            f"({params.min_arc:g} rad) for at least {params.min_duration:g} s; the closest found: "
            + "; ".join(seen(j) for j in joints))


def static_segments(t: np.ndarray, q: np.ndarray, threshold: float = 0.005, min_duration: float = 0.5,
                    window: float = 0.05, also: np.ndarray | None = None) -> list[Segment]:
    """R/G sessions: the static windows of the joint log as segments (``joint = −1``, NaN
    angles, arc 0), from :func:`cobot_calib.stages.clean.static_windows` with the same
    parameters."""
    wins: list[Window] = static_windows(t, q, threshold, min_duration, window, also)
    return [Segment(k, -1, w.start_time, w.end_time, w.start_index, w.end_index, np.nan, np.nan, 0.0)
            for k, w in enumerate(wins)]


def segment_columns(segments: Sequence[Segment], joint_names: Sequence[str] | None = None) -> dict:
    """The segments as a tidy table in columns: :data:`SEGMENT_COLUMNS` → ``(S,)`` arrays
    (``segment``, ``joint``, ``start_index``, ``end_index`` integers, the others floats; also for
    no segment), plus ``joint_name`` (a list of str, ``""`` for static windows) when names are
    given. ``pandas.DataFrame(segment_columns(...))`` is the table; the core itself imports no
    pandas (the task layer writes it to Parquet)."""
    cols = {c: np.array([getattr(s, c) for s in segments], dtype=int if c in _INTEGER_COLUMNS else float)
            for c in SEGMENT_COLUMNS}
    if joint_names is not None:
        cols["joint_name"] = [joint_names[j] if j >= 0 else "" for j in cols["joint"]]
    return cols
