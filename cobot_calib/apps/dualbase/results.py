"""The output tables of the dual-robot base calibration, in millimetres and degrees
(contract: ``points``, ``teach_residuals``, ``frames``; extra: ``points_std``,
``repeatability``; columns in docs/dualbase.md)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from cobot_calib.apps.dualbase.calibration import ALL, DualbaseResult
from cobot_calib.apps.dualbase.multilateration import MM
from cobot_calib.io.parquet import write_parquet

MATRIX_COLUMNS = tuple(f"m{i}{j}" for i in range(4) for j in range(4))


def mm_matrix(T: np.ndarray) -> np.ndarray:
    """16 row-major values of a transform with the translation in millimetres."""
    T = np.array(T, dtype=float)
    T[:3, 3] /= MM
    return T.reshape(16)


def result_tables(result: DualbaseResult, table: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """The output tables in millimetres / degrees (contract: points, teach_residuals, frames;
    extra: points_std, repeatability)."""
    points, std, resid = [], [], []
    for f in result.fits:
        x, y, z = f.fit.point / MM
        points.append(dict(robot=f.robot, point=f.point, group=f.group, x_mm=x, y_mm=y, z_mm=z,
                           rms_mm=f.fit.rms / MM, n_used=f.fit.n_used))
        sx, sy, sz = f.fit.std / MM
        std.append(dict(robot=f.robot, point=f.point, group=f.group, std_x_mm=sx, std_y_mm=sy,
                        std_z_mm=sz, threshold_mm=f.fit.threshold / MM,
                        n_gross=int(f.fit.gross.sum())))
        teach = table["teach"].to_numpy()[f.rows]
        for tid, r, g in zip(teach, f.fit.residuals / MM, f.fit.gross):
            resid.append(dict(robot=f.robot, point=f.point, group=f.group, teach=tid,
                              residual_mm=r, gross_error=bool(g)))
    frames = [dict(name=f.name, parent=f.parent, child=f.child, group=f.group,
                   **dict(zip(MATRIX_COLUMNS, mm_matrix(f.T)))) for f in result.frames]
    frames += [dict(name="T_E_T", parent=f"{robot}/E", child=f"{robot}/T", group=ALL,
                    **dict(zip(MATRIX_COLUMNS, mm_matrix(tf.T_E_T))))
               for robot, tf in result.tool_frames.items()]
    rep = result.repeatability.copy()
    rep["delta_p_mm"] = rep.pop("delta_p") / MM
    rep["delta_a_deg"] = np.rad2deg(rep.pop("delta_a"))
    resid = pd.DataFrame(resid, columns=["robot", "point", "group", "teach", "residual_mm",
                                         "gross_error"])
    teach = pd.to_numeric(resid["teach"], errors="coerce")
    if teach.notna().all() and (teach == teach.round()).all():
        resid["teach"] = teach.astype("int64")
    return {"points": pd.DataFrame(points), "teach_residuals": resid,
            "frames": pd.DataFrame(frames, columns=["name", "parent", "child", "group",
                                                    *MATRIX_COLUMNS]),
            "points_std": pd.DataFrame(std), "repeatability": rep}


def write_result_tables(tables: dict[str, pd.DataFrame], out_dir: Path,
                        inputs: dict[str, str]) -> dict[str, Path]:
    """Each table to ``out_dir/<name>.parquet`` (atomically) with the units, the inputs' sha256
    and the frame convention in the schema metadata; returns name → path."""
    frames_doc = "T_a_b = pose of frame b in frame a (maps b-coordinates to a)"
    return {name: write_parquet(df, Path(out_dir) / f"{name}.parquet", units=table_units(df),
                                sources=inputs, frames=frames_doc)
            for name, df in tables.items()}


def table_units(df: pd.DataFrame) -> dict[str, str]:
    """Column → unit of an output table: ``*_mm`` mm, ``*_deg`` deg, and the translation
    ``m03, m13, m23`` of a frames table in mm (its rotation part has no unit)."""
    units = {c: "mm" for c in df.columns if str(c).endswith("_mm")}
    units.update({c: "deg" for c in df.columns if str(c).endswith("_deg")})
    units.update({c: "mm" for c in ("m03", "m13", "m23") if c in df.columns})
    return units
