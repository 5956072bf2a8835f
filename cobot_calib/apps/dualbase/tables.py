"""The input tables of the dual-robot base calibration (CSV, millimetres and degrees; formats
in docs/dualbase.md): the teach-point measurements and the optional tool poses, converted to
metres and radians at this boundary. Every error names the file, the row and the column."""
from __future__ import annotations

import difflib
from pathlib import Path

import numpy as np
import pandas as pd

from cobot_calib.apps.dualbase.calibration import ALL
from cobot_calib.apps.dualbase.frames import POINTS, pose_zyx
from cobot_calib.apps.dualbase.multilateration import MM
from cobot_calib.errors import InputError

REQUIRED_COLUMNS = ("robot", "point", "teach", "length_mm", "x_mm", "y_mm", "z_mm")
OPTIONAL_COLUMNS = ("group", "note")
TOOL_COLUMNS = ("robot", "pose",
                "tcp_x_mm", "tcp_y_mm", "tcp_z_mm", "tcp_a_deg", "tcp_b_deg", "tcp_c_deg",
                "flange_x_mm", "flange_y_mm", "flange_z_mm",
                "flange_a_deg", "flange_b_deg", "flange_c_deg")


def _read_csv(path: Path, required: tuple, optional: tuple) -> pd.DataFrame:
    """CSV as strings with stripped header; checks the columns. ``line`` = file line number."""
    try:
        raw = pd.read_csv(path, dtype=str, keep_default_na=False, skipinitialspace=True,
                          encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError("table not found", file=path) from None
    except pd.errors.EmptyDataError:
        raise InputError("the table is empty", file=path,
                         expected=f"a header {','.join(required)}") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise InputError(f"malformed CSV: {exc}", file=path) from None
    except OSError as exc:
        raise InputError(f"cannot read the table: {exc}", file=path) from None
    raw.columns = [str(c).strip() for c in raw.columns]
    missing = [c for c in required if c not in raw.columns]
    if missing:
        raise InputError(f"missing column(s) {', '.join(missing)}", file=path, column=missing[0],
                         expected=f"columns {','.join(required)}"
                                  f"{' [,' + ','.join(optional) + ']' if optional else ''}")
    unknown = [c for c in raw.columns if c not in required + optional]
    if unknown:
        close = difflib.get_close_matches(unknown[0], required + optional, 1)
        raise InputError("unknown column" + (f"; did you mean '{close[0]}'?" if close else ""),
                         file=path, column=unknown[0],
                         expected=f"columns {','.join(required + optional)}")
    if raw.empty:
        raise InputError("the table has no data rows", file=path)
    raw = raw.fillna("").apply(lambda c: c.str.strip())
    raw["line"] = np.arange(len(raw)) + 2
    return raw


def _numeric(raw: pd.DataFrame, column: str, path: Path) -> np.ndarray:
    values = pd.to_numeric(raw[column], errors="coerce").to_numpy(float)
    bad = ~np.isfinite(values)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"not a finite number: {raw[column].iloc[i]!r}", file=path,
                         row=int(raw["line"].iloc[i]), column=column, expected="a number")
    return values


def _names(raw: pd.DataFrame, column: str, path: Path, allowed=None) -> pd.Series:
    values = raw[column]
    for i in np.flatnonzero((values == "").to_numpy()):
        raise InputError("empty cell", file=path, row=int(raw["line"].iloc[i]), column=column)
    if allowed is not None:
        for i in np.flatnonzero(~values.isin(allowed).to_numpy()):
            raise InputError(f"unknown {column} {values.iloc[i]!r}", file=path,
                             row=int(raw["line"].iloc[i]), column=column,
                             expected=f"one of {', '.join(allowed)}")
    return values


def _point_label(value: str) -> str:
    v = value.lower()
    return f"p{v}" if v in ("1", "2", "3") else v


def load_measurements(path: str | Path, robots: list[str]) -> pd.DataFrame:
    """Read the measurement table (mm) and return it in metres for :func:`calibrate`.

    Columns ``robot, point, teach, length_mm, x_mm, y_mm, z_mm`` and optional ``group``,
    ``note``; ``point`` is p1, p2, p3 (or 1, 2, 3). Returns columns ``robot, point, teach,
    group, length, x, y, z, line`` (metres; ``line`` is the row's line number in the file).
    """
    path = Path(path)
    raw = _read_csv(path, REQUIRED_COLUMNS, OPTIONAL_COLUMNS)
    raw["point"] = raw["point"].map(_point_label)
    out = pd.DataFrame({"robot": _names(raw, "robot", path, robots),
                        "point": _names(raw, "point", path, POINTS),
                        "teach": _names(raw, "teach", path)})
    out["group"] = raw["group"] if "group" in raw else ""
    if (out["group"] == "").any() and (out["group"] != "").any():
        i = int(np.flatnonzero((out["group"] == "").to_numpy())[0])
        raise InputError("empty group while other rows have one", file=path,
                         row=int(raw["line"].iloc[i]), column="group")
    for i in np.flatnonzero((out["group"].str.lower() == ALL).to_numpy()):
        raise InputError(f"'{ALL}' is reserved for the fit of every teach point", file=path,
                         row=int(raw["line"].iloc[i]), column="group",
                         expected="another group name")
    for col, name in (("length_mm", "length"), ("x_mm", "x"), ("y_mm", "y"), ("z_mm", "z")):
        out[name] = _numeric(raw, col, path) * MM
    for i in np.flatnonzero((out["length"] <= 0).to_numpy()):
        raise InputError("rope length must be positive", file=path,
                         row=int(raw["line"].iloc[i]), column="length_mm")
    dup = out.duplicated(["robot", "point", "teach"]).to_numpy()
    for i in np.flatnonzero(dup):
        raise InputError(f"teach point {out['teach'].iloc[i]!r} appears twice for robot "
                         f"'{out['robot'].iloc[i]}', point {out['point'].iloc[i]}", file=path,
                         row=int(raw["line"].iloc[i]), column="teach")
    out["line"] = raw["line"].to_numpy()
    return out


def load_tool_poses(path: str | Path, robots: list[str]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Read the tool-frame table: per robot ``(T_B_T, T_B_E)`` (N, 4, 4) in metres.

    Columns ``robot, pose``, the pendant's tool pose ``tcp_{x,y,z}_mm, tcp_{a,b,c}_deg`` and the
    forward-kinematics flange pose ``flange_{x,y,z}_mm, flange_{a,b,c}_deg`` (ZYX Euler:
    R = Rz(a) Ry(b) Rx(c)), both in the robot base.
    """
    path = Path(path)
    raw = _read_csv(path, TOOL_COLUMNS, ("note",))
    robot = _names(raw, "robot", path, robots)
    v = {c: _numeric(raw, c, path) for c in TOOL_COLUMNS[2:]}

    def poses(prefix):
        xyz = np.column_stack([v[f"{prefix}_{a}_mm"] for a in "xyz"]) * MM
        abc = np.deg2rad(np.column_stack([v[f"{prefix}_{a}_deg"] for a in "abc"]))
        return pose_zyx(xyz, abc)

    T_B_T, T_B_E = poses("tcp"), poses("flange")
    return {r: (T_B_T[(robot == r).to_numpy()], T_B_E[(robot == r).to_numpy()])
            for r in robots if (robot == r).any()}
