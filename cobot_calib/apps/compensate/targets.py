"""The compensation tables: reading ``targets.csv`` and writing ``corrected.csv`` /
``corrected.parquet`` (docs/compensate.md).

Targets CSV, one row per target, SI units:
- ``x,y,z`` (m): where tool point *k* must go (``--point k``), in the model's base frame or its
  world frame (``--frame``);
- optional orientation of the tool frame: ``qx,qy,qz,qw`` (unit quaternion, scalar last) *or*
  ``roll,pitch,yaw`` (rad, fixed axes: ``R = Rz(yaw) Ry(pitch) Rx(roll)``, as in a URDF);
- optional seed columns named by the robot's joint names (all of them): the start of the
  solution and, for a redundant robot, the configuration it stays nearest to.
A *joint program* is a table with the joint columns only (no ``x,y,z``): configurations
taught or planned with the nominal model, to be corrected.
Other columns (ids, comments) are ignored and may hold anything.
"""
from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from cobot_calib.errors import InputError
from cobot_calib.io.files import atomic_path
from cobot_calib.io.parquet import write_parquet
from cobot_calib.io.tables import TextFile, check_finite, check_joint_limits, read_numeric

POSITION = ("x", "y", "z")
QUATERNION = ("qx", "qy", "qz", "qw")
RPY = ("roll", "pitch", "yaw")
RESIDUALS = ("pos_residual_m", "rot_residual_rad", "solved")


class Targets(NamedTuple):
    """A targets table: ``position`` ``(N, 3)`` (``None`` for a joint program), ``rotation``
    ``(N, 3, 3)`` or ``None``, ``joints`` ``(N, n)`` seeds / the program, or ``None``;
    ``lines``: the 1-based line of each row in the file (for messages)."""

    position: np.ndarray | None
    rotation: np.ndarray | None
    joints: np.ndarray | None
    lines: np.ndarray
    path: Path | None = None

    @property
    def is_program(self) -> bool:
        return self.position is None

    def __len__(self) -> int:
        return len(self.lines)


def _present(header: list[str], names) -> list[str]:
    return [c for c in names if c in header]


def read_targets(path: str | Path, joint_names, limits: tuple | None = None) -> Targets:
    """Read a targets table (module docstring) for a robot with ``joint_names``; ``limits``
    ``(q_min, q_max, prismatic)`` checks seed / program values against the joint limits."""
    file = TextFile.read(path)
    header, line, offset = file.header()
    seen: dict[str, int] = {}
    for h in header:
        if h in seen and h:
            raise InputError(f"column '{h}' appears twice", file=file.path, row=line,
                             expected="unique column names")
        seen[h] = 1
    joint_names = list(joint_names)
    groups = {"position": POSITION, "quaternion": QUATERNION, "rpy": RPY, "joints": joint_names}
    have = {}
    for what, names in groups.items():
        got = _present(header, names)
        if got and len(got) != len(names):
            missing = [c for c in names if c not in got]
            raise InputError(f"{what} columns incomplete: {', '.join(missing)} missing",
                             file=file.path, row=line, expected=f"all of {', '.join(names)} or none")
        have[what] = bool(got)
    if have["quaternion"] and have["rpy"]:
        raise InputError("both quaternion and roll/pitch/yaw columns", file=file.path, row=line,
                         expected="one orientation: qx,qy,qz,qw or roll,pitch,yaw")
    if not have["position"]:
        if have["quaternion"] or have["rpy"]:
            raise InputError("orientation columns without x,y,z", file=file.path, row=line,
                             expected="columns x,y,z (m)")
        if not have["joints"]:
            raise InputError("neither target columns x,y,z nor the joint columns "
                             f"{', '.join(joint_names)}", file=file.path, row=line,
                             expected="x,y,z[,qx,qy,qz,qw | roll,pitch,yaw][,joint columns], or a "
                                      "joint program (the joint columns only)")
    cols: list[str] = []
    for what in ("position", "quaternion", "rpy", "joints"):
        if have[what]:
            cols += list(groups[what])
    block = read_numeric(file, offset, line + 1, len(header), [header.index(c) for c in cols], cols)
    if len(block) == 0:
        raise InputError("table has no rows", file=file.path, row=line + 1,
                         expected="one target per row")
    check_finite(file.path, block.values, cols, block.locate)
    v = dict(zip(cols, block.values.T))
    lines = np.array([block.line(i) for i in range(len(block))])
    position = np.column_stack([v[c] for c in POSITION]) if have["position"] else None
    rotation = None
    if have["quaternion"]:
        quat = np.column_stack([v[c] for c in QUATERNION])
        norm = np.linalg.norm(quat, axis=1)
        bad = np.flatnonzero(np.abs(norm - 1.0) > 1e-3)
        if bad.size:
            i = int(bad[0])
            raise InputError(f"quaternion norm {norm[i]:.6g}", file=file.path, row=int(lines[i]),
                             column="qx", expected="a unit quaternion qx,qy,qz,qw (scalar last)")
        rotation = Rotation.from_quat(quat / norm[:, None]).as_matrix()
    elif have["rpy"]:
        rotation = Rotation.from_euler("xyz", np.column_stack([v[c] for c in RPY])).as_matrix()
    joints = None
    if have["joints"]:
        joints = np.column_stack([v[c] for c in joint_names])
        if limits is not None:
            check_joint_limits(file.path, joints, joint_names, block.locate, limits)
    return Targets(position, rotation, joints, lines, file.path)


def corrected_frame(joint_names, q: np.ndarray, pos_residual, rot_residual, solved) -> pd.DataFrame:
    """The output table: the joint columns, ``pos_residual_m``, ``rot_residual_rad``, ``solved``."""
    df = pd.DataFrame(np.asarray(q, float), columns=list(joint_names))
    df["pos_residual_m"] = np.asarray(pos_residual, float)
    df["rot_residual_rad"] = np.asarray(rot_residual, float)
    df["solved"] = np.asarray(solved, bool)
    return df


def output_paths(out: str | Path) -> tuple[Path, Path]:
    """``corrected.csv`` → (``corrected.csv``, ``corrected.parquet``) (any suffix is replaced)."""
    out = Path(out)
    stem = out.with_suffix("") if out.suffix.lower() in (".csv", ".parquet") else out
    return stem.with_suffix(".csv"), stem.with_suffix(".parquet")


def write_corrected(df: pd.DataFrame, out: str | Path, *, joint_units: dict[str, str],
                    **metadata) -> tuple[Path, Path]:
    """Write the table as CSV (round-trip precision) and Parquet (units and ``metadata`` in the
    schema), both atomically."""
    csv_path, pq_path = output_paths(out)
    with atomic_path(csv_path) as tmp:
        df.to_csv(tmp, index=False, float_format="%.17g")
    units = {**joint_units, "pos_residual_m": "m", "rot_residual_rad": "rad"}
    write_parquet(df, pq_path, units=units, **metadata)
    return csv_path, pq_path
