"""The whole dual-robot base calibration [3.12–3.15, 4.6–4.12] on a table of teach points
(METHOD.md §7): every calibration point of every robot multilaterated, {G} in each base, the
robot-to-robot transforms, and the repeatability between groups of teach points. SI units;
the table is a DataFrame in metres (:func:`pipeline.apps.dualbase.tables.load_measurements`).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from pipeline.apps.dualbase.frames import (POINTS, ToolFrame, frame_G_in_base, point_distances,
                                           relative_transform, repeatability)
from pipeline.apps.dualbase.multilateration import (DegenerateGeometry, FitSettings,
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
              settings: FitSettings = FitSettings(), compare: list[str] | None = None
              ) -> DualbaseResult:
    """Calibrate every robot's {G} and the robot-to-robot transforms [3.12–3.15, 4.6–4.12].

    ``table``: one row per teach point with columns ``robot, point (p1|p2|p3), group, x, y, z,
    length`` in metres (``group`` may be empty strings). ``robots``: names, the first is the
    reference base B1. ``nominal``: (3, 3) points in {G} [3.15]. ``compare``: groups compared
    for repeatability (default: every group in the table), pairwise in order.

    Fits are made for group ``"all"`` (every teach point) and for each group separately. Frames:
    ``T_<robot>_G`` per robot and, for every other robot ``Bi``, ``T_<Bi>_<B1>`` (the thesis's
    H_{B2}^{B1}) and its inverse ``T_<B1>_<Bi>``.
    """
    groups = [ALL] + sorted(g for g in table["group"].unique() if g != "")
    compare = [g for g in groups[1:]] if compare is None else list(compare)
    xyz = table[["x", "y", "z"]].to_numpy(float)
    length = table["length"].to_numpy(float)
    fits, frames, dist_rows = [], [], []
    nominal_d = point_distances(nominal)
    for group in groups:
        in_group = np.ones(len(table), bool) if group == ALL else (table["group"] == group).to_numpy()
        T_G = {}
        for robot in robots:
            P = []
            for point in POINTS:
                rows = np.flatnonzero(in_group & (table["robot"] == robot).to_numpy()
                                      & (table["point"] == point).to_numpy())
                try:
                    fit = multilaterate(xyz[rows], length[rows], settings)
                except DegenerateGeometry as exc:
                    raise DegenerateGeometry(
                        f"robot '{robot}', point {point}, group '{group}': {exc}") from None
                fits.append(PointFit(robot, point, group, rows, fit))
                P.append(fit.point)
            try:
                T_G[robot] = frame_G_in_base(np.array(P), nominal)
            except DegenerateGeometry as exc:
                raise DegenerateGeometry(f"robot '{robot}', group '{group}': {exc}") from None
            frames.append(Frame(robot, "G", group, T_G[robot]))
            measured_d = point_distances(np.array(P))
            for name, m, n in zip(("p1-p2", "p2-p3", "p1-p3"), measured_d, nominal_d):
                dist_rows.append(dict(robot=robot, group=group, pair=name, measured=m,
                                      nominal=n, error=m - n))
        ref = robots[0]
        for robot in robots[1:]:
            frames.append(Frame(robot, ref, group, relative_transform(T_G[robot], T_G[ref])))
            frames.append(Frame(ref, robot, group, relative_transform(T_G[ref], T_G[robot])))

    result = DualbaseResult(list(robots), groups, np.asarray(nominal, float), fits, frames,
                            pd.DataFrame(), pd.DataFrame(dist_rows))
    result.repeatability = _repeatability_table(result, compare)
    return result


def _repeatability_table(result: DualbaseResult, compare: list[str]) -> pd.DataFrame:
    """Δ_p, Δ_a [4.7–4.12] of every frame and Δ_p of every point between each pair of groups."""
    rows = []
    for g1, g2 in itertools.combinations(compare, 2):
        for f in (f for f in result.frames if f.group == g1):
            dp, da = repeatability(f.T, result.frame(f.parent, f.child, g2))
            rows.append(dict(item=f.name, group_1=g1, group_2=g2, delta_p=dp, delta_a=da))
        for f in (f for f in result.fits if f.group == g1):
            other = result.point(f.robot, f.point, g2).fit.point
            rows.append(dict(item=f"{f.robot}/{f.point}", group_1=g1, group_2=g2,
                             delta_p=float(np.linalg.norm(f.fit.point - other)), delta_a=np.nan))
    return pd.DataFrame(rows, columns=["item", "group_1", "group_2", "delta_p", "delta_a"])
