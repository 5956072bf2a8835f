"""The whole dual-robot base calibration [3.12–3.15, 4.6–4.12] on a table of teach points
(METHOD.md §7): every calibration point of every robot multilaterated, {G} in each base, the
robot-to-robot transforms, and the repeatability between groups of teach points. SI units;
the table is a DataFrame in metres (:func:`cobot_calib.apps.dualbase.tables.load_measurements`).

A robot may measure only some of the calibration points: it then gets its points, their
repeatability and the tool-geometry check of the pairs it has, but no {G} and no robot-to-robot
transform, and a note says so (:attr:`DualbaseResult.notes`).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from cobot_calib.apps.dualbase.frames import (POINTS, ToolFrame, frame_G_in_base, point_distances,
                                           relative_transform, repeatability)
from cobot_calib.apps.dualbase.multilateration import (MM, DegenerateGeometry, FitSettings,
                                                    Multilateration, multilaterate)

ALL = "all"                   # the group that holds every teach point


@dataclass(frozen=True)
class PointFit:
    """The fit of one calibration point for one robot and group; ``rows`` index the table."""

    robot: str
    point: str
    group: str
    rows: np.ndarray
    fit: Multilateration


@dataclass(frozen=True)
class Frame:
    """A named transform ``T_parent_child`` (SI) estimated from the teach points of ``group``."""

    parent: str
    child: str
    group: str
    T: np.ndarray

    @property
    def name(self) -> str:
        return f"T_{self.parent}_{self.child}"


@dataclass
class DualbaseResult:
    """Everything :func:`calibrate` computes (SI units)."""

    robots: list[str]
    groups: list[str]
    nominal: np.ndarray
    fits: list[PointFit]
    frames: list[Frame]
    repeatability: pd.DataFrame
    distances: pd.DataFrame
    tool_frames: dict[str, ToolFrame] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def has_frame(self, parent: str, child: str, group: str = ALL) -> bool:
        return any((f.parent, f.child, f.group) == (parent, child, group) for f in self.frames)

    def has_point(self, robot: str, point: str, group: str = ALL) -> bool:
        return any((f.robot, f.point, f.group) == (robot, point, group) for f in self.fits)

    def frame(self, parent: str, child: str, group: str = ALL) -> np.ndarray:
        for f in self.frames:
            if (f.parent, f.child, f.group) == (parent, child, group):
                return f.T
        raise KeyError(f"T_{parent}_{child} ({group})")

    def point(self, robot: str, point: str, group: str = ALL) -> PointFit:
        for f in self.fits:
            if (f.robot, f.point, f.group) == (robot, point, group):
                return f
        raise KeyError(f"{robot} {point} ({group})")


def calibrate(table: pd.DataFrame, robots: list[str], nominal: np.ndarray,
              settings: FitSettings = FitSettings(), compare: list[str] | None = None,
              near: dict[str, dict[str, np.ndarray]] | None = None) -> DualbaseResult:
    """Calibrate every robot's {G} and the robot-to-robot transforms [3.12–3.15, 4.6–4.12].

    ``table``: one row per teach point with columns ``robot, point (p1|p2|p3), group, x, y, z,
    length`` in metres (``group`` may be empty strings). ``robots``: names, the first is the
    reference base B1; each needs teach points for at least one calibration point. ``nominal``:
    (3, 3) points in {G} [3.15]. ``compare``: groups compared for repeatability (default: every
    group in the table), pairwise in order. ``near``: robot → point → a rough position of that
    calibration point in the robot's base (m), which picks the side of coplanar or
    mirror-ambiguous teach points (:func:`multilaterate`).

    Fits are made for group ``"all"`` (every teach point) and for each group separately. Frames:
    ``T_<robot>_G`` per robot that measured p1, p2 and p3 and, for every other such robot
    ``Bi``, ``T_<Bi>_<B1>`` (the thesis's H_{B2}^{B1}) and its inverse ``T_<B1>_<Bi>``. A robot
    that measured only some points, a point missing from a group, and a side picked by ``near``
    are reported in ``notes`` (in that order of robots and points), not raised.
    """
    groups = [ALL] + sorted(g for g in table["group"].unique() if g != "")
    compare = [g for g in groups[1:]] if compare is None else list(compare)
    near = near or {}
    xyz = table[["x", "y", "z"]].to_numpy(float)
    length = table["length"].to_numpy(float)
    is_robot = {r: (table["robot"] == r).to_numpy() for r in robots}
    is_point = {p: (table["point"] == p).to_numpy() for p in POINTS}
    measured = {r: [p for p in POINTS if (is_robot[r] & is_point[p]).any()] for r in robots}
    notes = []
    for robot in robots:
        if not measured[robot]:
            raise DegenerateGeometry(f"robot '{robot}' has no teach points in the table")
        if len(measured[robot]) < len(POINTS):
            missing = [p for p in POINTS if p not in measured[robot]]
            notes.append(f"robot '{robot}' measured only {', '.join(measured[robot])} (no "
                         f"{', '.join(missing)}): its points and their repeatability are "
                         "reported; {G} needs p1, p2 and p3, so there is no T_" + robot
                         + "_G and no robot-to-robot transform for it")
    fits, frames, dist_rows = [], [], []
    nominal_d = point_distances(nominal)
    pairs = (("p1", "p2"), ("p2", "p3"), ("p1", "p3"))      # the order of point_distances
    for group in groups:
        in_group = np.ones(len(table), bool) if group == ALL else (table["group"] == group).to_numpy()
        T_G = {}
        for robot in robots:
            P = {}
            for point in measured[robot]:
                rows = np.flatnonzero(in_group & is_robot[robot] & is_point[point])
                if len(rows) == 0:
                    notes.append(f"robot '{robot}', point {point}: no teach points in group "
                                 f"'{group}', so nothing of that group for it")
                    continue
                try:
                    fit = multilaterate(xyz[rows], length[rows], settings,
                                        near.get(robot, {}).get(point))
                except DegenerateGeometry as exc:
                    raise DegenerateGeometry(
                        f"robot '{robot}', point {point}, group '{group}': {exc}") from None
                fits.append(PointFit(robot, point, group, rows, fit))
                P[point] = fit.point
            if len(P) == len(POINTS):
                try:
                    T_G[robot] = frame_G_in_base(np.array([P[p] for p in POINTS]), nominal)
                except DegenerateGeometry as exc:
                    raise DegenerateGeometry(f"robot '{robot}', group '{group}': {exc}") from None
                frames.append(Frame(robot, "G", group, T_G[robot]))
            for (a, b), n in zip(pairs, nominal_d):
                if a in P and b in P:
                    m = float(np.linalg.norm(P[a] - P[b]))
                    dist_rows.append(dict(robot=robot, group=group, pair=f"{a}-{b}", measured=m,
                                          nominal=n, error=m - n))
        ref = robots[0]
        for robot in robots[1:]:
            if ref in T_G and robot in T_G:
                frames.append(Frame(robot, ref, group, relative_transform(T_G[robot], T_G[ref])))
                frames.append(Frame(ref, robot, group, relative_transform(T_G[ref], T_G[robot])))
    if len(robots) > 1 and len(measured[robots[0]]) < len(POINTS):
        notes.append(f"the reference robot '{robots[0]}' has no {{G}}: no robot-to-robot "
                     "transforms (list a robot that measured p1, p2 and p3 first)")
    notes += _near_notes(fits, near)

    result = DualbaseResult(list(robots), groups, np.asarray(nominal, float), fits, frames,
                            pd.DataFrame(), pd.DataFrame(dist_rows,
                                                         columns=["robot", "group", "pair",
                                                                  "measured", "nominal",
                                                                  "error"]),
                            notes=notes)
    result.repeatability = _repeatability_table(result, compare)
    return result


def _near_notes(fits: list[PointFit], near: dict[str, dict[str, np.ndarray]]) -> list[str]:
    """One note per robot and point with a rough position (group ``all``): which side it
    picked and how far the mirror solution is, or that the teach points fixed the side."""
    notes = []
    for f in (f for f in fits if f.group == ALL and f.point in near.get(f.robot, {})):
        m = f.fit
        where = f"robot '{f.robot}', point {f.point}"
        if m.mirror is not None:
            kind = "coplanar" if m.coplanar else "nearly coplanar (mirror-ambiguous)"
            notes.append(f"{where}: the teach points are {kind}; near_mm picked the solution "
                         f"{m.near_distance / MM:.1f} mm from it. The mirror solution through "
                         f"the teach-point plane is {m.mirror_distance / MM:.1f} mm away and "
                         f"fits the lengths with rms {m.mirror_rms / MM:.3f} mm (this one: "
                         f"{m.rms / MM:.3f} mm)")
        else:
            notes.append(f"{where}: the teach points fix the side themselves; near_mm is "
                         f"{m.near_distance / MM:.1f} mm from the fitted point")
    return notes


def _repeatability_table(result: DualbaseResult, compare: list[str]) -> pd.DataFrame:
    """Δ_p, Δ_a [4.7–4.12] of every frame and Δ_p of every point between each pair of groups."""
    rows = []
    for g1, g2 in itertools.combinations(compare, 2):
        for f in (f for f in result.frames if f.group == g1):
            if not result.has_frame(f.parent, f.child, g2):
                continue
            dp, da = repeatability(f.T, result.frame(f.parent, f.child, g2))
            rows.append(dict(item=f.name, group_1=g1, group_2=g2, delta_p=dp, delta_a=da))
        for f in (f for f in result.fits if f.group == g1):
            if not result.has_point(f.robot, f.point, g2):
                continue
            other = result.point(f.robot, f.point, g2).fit.point
            rows.append(dict(item=f"{f.robot}/{f.point}", group_1=g1, group_2=g2,
                             delta_p=float(np.linalg.norm(f.fit.point - other)), delta_a=np.nan))
    return pd.DataFrame(rows, columns=["item", "group_1", "group_2", "delta_p", "delta_a"])
