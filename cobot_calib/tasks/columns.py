"""Column names of the session stage tables (``processed/<session>/<stage>.parquet``), built and
parsed in one place. Every name is a plain SQL identifier (:func:`cobot_calib.io.parquet.sql_name`),
so duckdb, polars and pandas ``query`` need no quoting (``docs/stages.md``, "Column contracts"):

- joint angles ``q_<joint>`` (``q_panda_joint1``); ``joints.parquet`` and ``static.parquet``
  use the bare joint names, as the robot config spells them;
- tool points ``p<k>_x/_y/_z`` (k = 1, 2, …, as in ``static.parquet``), their spread over a
  static window ``p<k>_std_x/_y/_z``;
- the base transform ``T_<i><j>`` (``T_00`` … ``T_33``, row-major entries of ``T_base_world``);
- cleaned markers ``<marker>_x/_y/_z`` and the tool track ``tool_x/_y/_z`` (with a tool rigid
  body also its orientation ``tool_qx/_qy/_qz/_qw``, world); in base / segment the tool body's
  orientation in the robot base ``rot_qx/_qy/_qz/_qw`` (x y z w).

``mocap.parquet`` (ingest) keeps the take's own labels (``marker:<Asset>:<Marker>.x``,
``<Body>.qw``): it mirrors the Motive export the session config names, so those columns need
quoting in SQL (``"marker:M1.x"``)."""
from __future__ import annotations

import re

from cobot_calib.io.parquet import sql_name

AXES = "xyz"
_POINT = re.compile(r"p(\d+)_([xyz])")
_POINT_STD = re.compile(r"p(\d+)_std_([xyz])")
_NOT_JOINTS = {"q_start", "q_end"}          # the circle segment table's moving-joint angles


def joint_column(joint: str) -> str:
    return sql_name("q", joint)


def joint_columns_for(joints) -> list[str]:
    return [joint_column(j) for j in joints]


def point_columns_for(k: int) -> list[str]:
    """``p<k>_x, p<k>_y, p<k>_z`` of tool point k (1-based)."""
    return [f"p{k}_{c}" for c in AXES]


def point_std_column(point_column: str) -> str:
    """``p1_x`` → ``p1_std_x``."""
    m = _POINT.fullmatch(point_column)
    if m is None:
        raise ValueError(f"not a tool-point column: {point_column!r}")
    return f"p{m.group(1)}_std_{m.group(2)}"


def xyz_columns(name: str) -> list[str]:
    """``<name>_x/_y/_z`` of a marker or of ``tool`` (``name`` made an identifier)."""
    return [sql_name(name, c) for c in AXES]


TRANSFORM_COLUMNS = [f"T_{i}{j}" for i in range(4) for j in range(4)]
TOOL_QUAT_COLUMNS = [f"tool_q{c}" for c in "xyzw"]      # clean: the tool rigid body in the world
ORIENTATION_COLUMNS = [f"rot_q{c}" for c in "xyzw"]     # base / segment: the tool body in the robot base


def joint_columns(columns) -> list[str]:
    """The joint-angle columns ``q_<joint>`` among ``columns``, in their order."""
    return [c for c in columns if c.startswith("q_") and c not in _NOT_JOINTS]


def point_columns(columns) -> list[str]:
    """The tool-point columns ``p<k>_x/_y/_z`` among ``columns``, in their order (k-major, so
    ``df[point_columns(df)].to_numpy().reshape(n, -1, 3)`` is ``(n, k, 3)``)."""
    return [c for c in columns if _POINT.fullmatch(c)]


def joint_units(model, prefix: bool = True) -> dict[str, str]:
    """Column → unit of a model's joints: ``rad`` (revolute) or ``m`` (prismatic); the columns
    ``q_<joint>`` (``prefix``) or the bare joint names (``joints.parquet``, ``static.parquet``)."""
    return {(joint_column(n) if prefix else n): ("m" if p else "rad")
            for n, p in zip(model.joint_names, model.prismatic)}
