"""Static pose tables (``kind: static``, DESIGN.md §4): one already-reduced static pose per row —
the robot's joint columns and measured points ``x1,y1,z1[,x2,y2,z2,…]``. Other columns (window
times, quality figures, row ids) are ignored, and may hold anything. Points come out in metres
(``units: mm`` converts), joints as written (rad; m for a prismatic joint such as TIAGo's
``torso_lift_joint``).

A blank point cell means that point was not measured in that pose (NaN in the result); a point
never measured, a row without any point, and a blank joint cell are errors. Read for a session
(:func:`read_static` with the session's ``model``), the joints must lie within the robot's
limits (± 2°, ± 5 mm for a prismatic joint) and the points' sizes must fit ``table.units``
(:mod:`cobot_calib.io.units`: a table in metres declared ``mm`` is named as such).
"""
from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from cobot_calib.errors import InputError
from cobot_calib.io.tables import (TextFile, check_finite, check_joint_limits, check_joint_range,
                                check_position_range, header_index, read_numeric)

UNITS = {"m": 1.0, "mm": 0.001}
_POINT = re.compile(r"^([xyz])(\d+)$", re.IGNORECASE)


class StaticPoses(NamedTuple):
    q: np.ndarray                   # (N, n) joint values, in ``joint_names`` order
    points: np.ndarray              # (N, k, 3) m; NaN where a point was not measured
    joint_names: tuple[str, ...]


def read_static_table(path: str | Path, joint_columns: Sequence[str], *,
                      units: str = "m", limits: tuple | None = None) -> StaticPoses:
    """Read a static pose table; ``joint_columns`` are the joint column names in robot order;
    ``limits``: ``(q_min, q_max, prismatic)`` to check the joints against
    (:func:`cobot_calib.io.tables.check_joint_limits`)."""
    if units not in UNITS:
        raise InputError(f"units '{units}'", file=path, key="table.units", expected="m or mm")
    file = TextFile.read(path)
    header, line, offset = file.header()
    q_idx = header_index(file.path, header, list(joint_columns), line=line,
                         key="table.joint_columns",
                         hint="; name them in session.yaml as table.joint_columns")
    point_cols = _point_columns(file.path, header, line)
    p_idx = [j for triple in point_cols for j in triple]
    names = list(joint_columns) + [header[j] for j in p_idx]
    block = read_numeric(file, offset, line + 1, len(header), q_idx + p_idx, names)
    if len(block) == 0:
        raise InputError("table has no rows", file=file.path, row=line + 1,
                         expected="one static pose per row")
    n = len(q_idx)
    q = block.values[:, :n].copy()
    points = block.values[:, n:].reshape(len(block), len(point_cols), 3) * UNITS[units]
    check_finite(file.path, q, list(joint_columns), block.locate)
    check_joint_range(file.path, q, list(joint_columns), block.locate)
    if limits is not None:
        check_joint_limits(file.path, q, list(joint_columns), block.locate, limits)
    seen = np.isfinite(points).all(axis=2)
    for k in np.flatnonzero(~seen.any(axis=0)):
        raise InputError(f"point {k + 1} is blank in every row", file=file.path,
                         column=f"x{k + 1}", expected="each point measured in at least one pose")
    for i in np.flatnonzero(~seen.any(axis=1)):
        raise InputError("row has no measured point", file=file.path, row=block.line(int(i)),
                         column="x1", expected="at least one point x,y,z per pose")
    for k in range(len(point_cols)):
        check_position_range(file.path, points[:, k], f"x{k + 1},y{k + 1},z{k + 1}",
                             block.locate, units=units, key="table.units")
    return StaticPoses(q, points, tuple(joint_columns))


def read_static(source, session_dir: str | Path, joints: Sequence[str], *, model=None) -> StaticPoses:
    """Read a session's ``table:`` entry (:class:`cobot_calib.config.StaticTable`) for a robot with
    the given joint names (``table.joint_columns`` overrides them). With the session's ``model``
    (a :class:`~cobot_calib.kinematics.RobotModel`) the joints are checked against its limits and
    the points' sizes against ``table.units`` (:func:`cobot_calib.io.units.check_table_units`)."""
    path = Path(session_dir) / source.file
    limits = None if model is None else (model.q_min, model.q_max, model.prismatic)
    poses = read_static_table(path, source.joint_columns or joints, units=source.units,
                              limits=limits)
    if model is not None:
        from cobot_calib.io.units import check_table_units
        check_table_units(poses, source, model, path)
    return poses


def _point_columns(path: Path, header: list[str], line: int) -> list[tuple[int, int, int]]:
    found: dict[int, dict[str, int]] = {}
    for j, name in enumerate(header):
        m = _POINT.match(name)
        if m:
            found.setdefault(int(m.group(2)), {})[m.group(1).lower()] = j
    if not found:
        raise InputError("no point columns", file=path, row=line,
                         expected="measured points as columns x1,y1,z1[,x2,y2,z2,…]")
    out = []
    for k in range(1, max(found) + 1):
        axes = found.get(k, {})
        missing = [f"{a}{k}" for a in "xyz" if a not in axes]
        if missing:
            raise InputError(f"point {k} lacks column(s) {', '.join(missing)}", file=path,
                             row=line, column=missing[0],
                             expected=f"x{k},y{k},z{k} for every point 1…{max(found)}")
        out.append((axes["x"], axes["y"], axes["z"]))
    return out
