"""Is the declared length unit the one the numbers are in? (issue 14, item 9)

A Motive export declares its ``Length Units`` and a static table its ``table.units``; nothing
in the numbers themselves says whether that declaration is right. Read with a wrong unit, the
recording is uniformly too small or too large by a factor 10, 100 or 1000, and the stages fail
much later for an unrelated-sounding reason ("no motion" at sync), or worse, succeed with a
model that is quietly wrong. The size of the *setup* gives the scale away: a cobot's base plate
markers are some decimetres apart, its tool stays within its reach of them, and a static table's
points spread over the same distances as the robot's own forward kinematics says they do.

The check works on a few robust sizes (:class:`Size`), each with the range a robot of reach *R*
makes plausible (all in metres, read with the declared unit):

- base markers M1–M6 (``mocap.base_markers``): the median distance between their median
  positions lies in ``[R/20, 2R]``;
- the tool (``mocap.tool_body`` or the centroid of ``mocap.tool_markers``) from the base
  reference (the base markers' centroid, else ``mocap.base_body``): its 95th-percentile distance
  lies in ``[R/10, 2R]`` — a robot of reach *R* cannot hold its tool 2R from its own base, and
  one that never leaves R/10 of it has not done a calibration motion;
- without a base reference, the tool's travel (the largest per-axis 2–98 % extent) is at most
  ``2R``;
- static tables: the median distance between the poses' points is the forward kinematics' one
  (the same for any rigid transform, so ``frame: world`` too) within a factor 3, when the poses
  spread by at least 5 cm; ``frame: base``: the 95th-percentile distance of the points from the
  base origin lies in ``[R/10, 2R]``.

*R* (:func:`reach`) is an upper bound of the distance of any tool point from the base origin:
``Σ_i √(a_i² + d_i²)`` (a prismatic joint adds its largest extension) plus the farthest tool
point. The unit factors are 10 apart at least, the ranges narrower than that where it matters,
so when the declared unit is implausible :func:`check_units` also names the unit in which every
size is plausible ("values look like centimetres") — or says that none is.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cobot_calib.errors import InputError

MOTIVE_UNITS = {"Meters": 1.0, "Centimeters": 0.01, "Millimeters": 0.001}   # metres per unit
TABLE_UNITS = {"m": 1.0, "mm": 0.001}
UNIT_WORDS = {"Meters": "metres", "Centimeters": "centimetres", "Millimeters": "millimetres",
              "m": "metres", "mm": "millimetres"}
SPACING_RANGE = (1 / 20, 2.0)       # × reach: base-marker spacing
TOOL_FROM_BASE_RANGE = (1 / 10, 2.0)  # × reach: tool's 95th-percentile distance from the base
TRAVEL_MAX = 2.0                    # × reach: tool travel (per-axis extent)
FK_SPREAD_FACTOR = 3.0              # static tables: measured spread / FK spread within ×3
FK_SPREAD_MIN = 0.05                # m: below this the poses do not spread enough to tell
MAX_SAMPLES = 2000                  # rows used per statistic (even subsample; enough for medians)


@dataclass(frozen=True)
class Size:
    """One size of the recording, read with the declared unit, and its plausible range (m)."""

    what: str           # "the base markers' median spacing"
    value: float        # m
    low: float          # m
    high: float         # m

    def fits(self, factor: float = 1.0) -> bool:
        v = self.value * factor
        return bool(self.low <= v <= self.high)


def reach(model) -> float:
    """Upper bound (m) of any tool point's distance from the base origin (module docstring)."""
    links = np.hypot(model.a, model.d)
    ext = np.where(model.prismatic, np.maximum(np.abs(model.q_min), np.abs(model.q_max)), 0.0)
    tool = float(np.max(np.linalg.norm(model.tool_points, axis=1))) if model.n_tool_points else 0.0
    return float(np.sum(links + ext) + tool)


def _rows(n: int, most: int = MAX_SAMPLES) -> np.ndarray:
    """At most ``most`` row indices spread evenly over ``n`` rows."""
    return np.unique(np.linspace(0, n - 1, min(n, most)).round().astype(int)) if n else \
        np.zeros(0, int)


def _median_spacing(points: np.ndarray) -> float:
    """Median pairwise distance of (k, 3) points, NaN rows ignored (NaN below two points)."""
    p = points[np.isfinite(points).all(axis=1)]
    if len(p) < 2:
        return float("nan")
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    return float(np.median(d[np.triu_indices(len(p), 1)]))


def mocap_sizes(tool: np.ndarray | None, base_markers: Sequence[np.ndarray] = (),
                base_body: np.ndarray | None = None, *, robot_reach: float) -> list[Size]:
    """The sizes of a take (module docstring). ``tool`` (N, 3): the tool track; ``base_markers``:
    (N, 3) tracks of M1…M6; ``base_body``: (N, 3) track of the base rigid body; all in metres
    read with the declared unit, NaN where not seen. Sizes that cannot be measured are left out."""
    R = robot_reach
    sizes: list[Size] = []
    base_ref = None
    if len(base_markers):
        seen = [m[_rows(len(m))] for m in base_markers]
        seen = [m[np.isfinite(m).all(axis=1)] for m in seen]
        medians = np.array([np.median(m, axis=0) if len(m) else np.full(3, np.nan) for m in seen])
        spacing = _median_spacing(medians)
        if np.isfinite(spacing):
            sizes.append(Size("the base markers' median spacing", spacing,
                              SPACING_RANGE[0] * R, SPACING_RANGE[1] * R))
        if np.isfinite(medians).all(axis=1).any():
            base_ref = np.nanmean(medians, axis=0)
    if base_ref is None and base_body is not None:
        b = base_body[_rows(len(base_body))]
        b = b[np.isfinite(b).all(axis=1)]
        base_ref = np.median(b, axis=0) if len(b) else None
    if tool is None:
        return sizes
    t = tool[_rows(len(tool))]
    t = t[np.isfinite(t).all(axis=1)]
    if not len(t):
        return sizes
    if base_ref is not None:
        far = float(np.percentile(np.linalg.norm(t - base_ref, axis=1), 95))
        sizes.append(Size("the tool's 95th-percentile distance from the base", far,
                          TOOL_FROM_BASE_RANGE[0] * R, TOOL_FROM_BASE_RANGE[1] * R))
    else:
        travel = float(np.max(np.percentile(t, 98, axis=0) - np.percentile(t, 2, axis=0)))
        sizes.append(Size("the tool's travel", travel, 0.0, TRAVEL_MAX * R))
    return sizes


def static_sizes(points: np.ndarray, fk_points: np.ndarray, frame: str, *,
                 robot_reach: float) -> list[Size]:
    """The sizes of a static table: ``points`` (N, k, 3) measured (m, declared unit, NaN where
    not measured), ``fk_points`` (N, 3) a tool point of the nominal robot at the same poses."""
    R = robot_reach
    rows = _rows(len(points), 200)                        # pairwise distances: O(200²)
    sizes: list[Size] = []
    fk_spread = _median_spacing(fk_points[rows])
    for k in range(points.shape[1]):
        spread = _median_spacing(points[rows, k])
        if np.isfinite(spread) and np.isfinite(fk_spread) and fk_spread >= FK_SPREAD_MIN:
            sizes.append(Size(f"point {k + 1}'s median distance between poses (the nominal robot: "
                              f"{fk_spread:.3g} m)", spread, fk_spread / FK_SPREAD_FACTOR,
                              fk_spread * FK_SPREAD_FACTOR))
    if frame == "base":
        p = points.reshape(-1, 3)
        p = p[np.isfinite(p).all(axis=1)]
        if len(p):
            far = float(np.percentile(np.linalg.norm(p, axis=1), 95))
            sizes.append(Size("the points' 95th-percentile distance from the base origin", far,
                              TOOL_FROM_BASE_RANGE[0] * R, TOOL_FROM_BASE_RANGE[1] * R))
    return sizes


def plausible_units(sizes: Sequence[Size], declared: str, units: Mapping[str, float]) -> list[str]:
    """The units in which every size is in its range, best first: the declared unit when it is
    plausible, then by how close the sizes with a two-sided range come to its middle (in log
    scale)."""
    scores = {}
    for unit, scale in units.items():
        factor = scale / units[declared]
        if all(s.fits(factor) for s in sizes):
            scores[unit] = sum(abs(np.log(s.value * factor) - 0.5 * np.log(s.low * s.high))
                               for s in sizes if s.value > 0 and s.low > 0)
    return sorted(scores, key=lambda u: (u != declared, scores[u]))


def check_units(sizes: Sequence[Size], declared: str, units: Mapping[str, float], *,
                file: str | Path, key: str, robot: str, robot_reach: float) -> None:
    """:class:`InputError` naming ``file``, ``key``, the declared unit and the unit the values
    look like, when a size is implausible in the declared unit (module docstring)."""
    if not sizes or all(s.fits() for s in sizes):
        return
    found = "; ".join(f"{s.what} is {s.value:.4g} m (plausible: {s.low:.3g}–{s.high:.3g} m)"
                      for s in sizes)
    ok = plausible_units(sizes, declared, units)
    context = f"read as {declared}, {found}, for a robot ('{robot}') that reaches {robot_reach:.3g} m"
    if ok:
        also = f" (or {' or '.join(UNIT_WORDS.get(u, u) for u in ok[1:])})" if len(ok) > 1 else ""
        raise InputError(f"values look like {UNIT_WORDS.get(ok[0], ok[0])}{also}, not "
                         f"{UNIT_WORDS.get(declared, declared)}: {context}", file=file, key=key,
                         expected=f"{key} {ok[0]} (correct the declared unit, or re-export the data)")
    raise InputError(f"no length unit makes the sizes plausible: {context}", file=file, key=key,
                     expected=f"one of {', '.join(units)} — or check that the markers named in "
                              f"session.yaml are the robot's and the robot is the right one")


# --------------------------------------------------------------------------- session hooks
def check_take_units(take, source, model) -> None:
    """Ingest hook: the sizes of a Motive take (a :class:`cobot_calib.io.motive.MotiveTake`) read
    for a session's ``mocap:`` entry (:class:`cobot_calib.config.MocapSource`) against the
    session's nominal robot ``model``."""
    declared = take.metadata.get("length_units") or "Meters"
    declared = next((u for u in MOTIVE_UNITS if u.lower() == declared.lower()), declared)
    if declared not in MOTIVE_UNITS:
        return                                    # the reader has rejected it already
    from cobot_calib.io.motive import tool_track

    R = reach(model)
    tool = tool_track(take, source)
    base = [take.marker(n) for n in (source.base_markers or {}).values()]
    body = take.rigid_bodies[source.base_body].position if source.base_body else None
    check_units(mocap_sizes(tool, base, body, robot_reach=R), declared, MOTIVE_UNITS,
                file=take.path, key="Length Units", robot=model.name, robot_reach=R)


def check_table_units(poses, table, model, path: str | Path) -> None:
    """Ingest hook: the sizes of a static table (:class:`cobot_calib.io.static_table.StaticPoses`,
    points already in metres by ``table.units``) for the session's ``table:`` entry."""
    from cobot_calib.kinematics.fk import tool_points

    R = reach(model)
    fk = tool_points(model, poses.q, model.tool_points.mean(axis=0, keepdims=True))
    check_units(static_sizes(poses.points, fk, table.frame, robot_reach=R), table.units,
                TABLE_UNITS, file=path, key="table.units", robot=model.name, robot_reach=R)



def take_unit_doubts(take, source, model) -> list[str]:
    """:func:`check_take_units` as warnings (``pipeline check``): ``[]`` or the one message."""
    try:
        check_take_units(take, source, model)
    except InputError as exc:
        return [str(exc)]
    return []
