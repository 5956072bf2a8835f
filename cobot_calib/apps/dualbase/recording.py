"""The Rerun recording of a dual-robot base calibration (``dualbase.rrd``, metres)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from cobot_calib.apps.dualbase.calibration import DualbaseResult
from cobot_calib.apps.dualbase.frames import POINTS
from cobot_calib.report.rerun_writer import recording

APPLICATION_ID = "pipeline_dualbase"
AXIS_COLORS = [[220, 40, 40], [40, 180, 40], [40, 80, 220]]
TEACH_COLOR, GROSS_COLOR, POINT_COLOR = [80, 160, 255], [255, 0, 0], [255, 200, 0]


def write_rrd(result: DualbaseResult, table: pd.DataFrame, path: Path, name: str) -> Path:
    """Teach points, length spheres, ropes, calibration points and frames, every robot under
    ``world/<robot>`` placed by ``T_<ref>_<robot>``; ``name`` identifies the recording (its
    id is derived from it, :func:`cobot_calib.report.rerun_writer.recording`). A robot without
    that transform (it lacks {G}, or the reference does) goes under ``unplaced/<robot>`` in
    its own base coordinates, with the calibration points it measured and no {G}."""
    import rerun as rr

    axes = dict(vectors=np.eye(3) * 0.15, colors=AXIS_COLORS, labels=["X", "Y", "Z"])
    xyz, length, teach = (table[["x", "y", "z"]].to_numpy(), table["length"].to_numpy(),
                          table["teach"].to_numpy())
    ref = result.robots[0]
    with recording(path, APPLICATION_ID, name) as rec:
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        if any(r != ref and not result.has_frame(ref, r) for r in result.robots):
            rec.log("unplaced", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for robot in result.robots:
            placed = robot == ref or result.has_frame(ref, robot)
            base = f"{'world' if placed else 'unplaced'}/{robot}"
            poses = [(base, np.eye(4) if robot == ref or not placed else result.frame(ref, robot))]
            if result.has_frame(robot, "G"):
                poses.append((f"{base}/G", result.frame(robot, "G")))
            for entity, T in poses:
                rec.log(entity, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]), static=True)
                rec.log(f"{entity}/axes", rr.Arrows3D(origins=np.zeros((3, 3)), **axes), static=True)
            fits = [result.point(robot, p) for p in POINTS if result.has_point(robot, p)]
            labels = [f.point for f in fits]
            rec.log(f"{base}/calibration_points",
                    rr.Points3D([f.fit.point for f in fits], labels=labels, radii=0.006,
                                colors=POINT_COLOR), static=True)
            for f in fits:
                t, L = xyz[f.rows], length[f.rows]
                colors = np.where(f.fit.gross[:, None], [GROSS_COLOR], [TEACH_COLOR])
                rec.log(f"{base}/teach/{f.point}",
                        rr.Points3D(t, colors=colors, labels=[str(v) for v in teach[f.rows]],
                                    radii=0.004), static=True)
                rec.log(f"{base}/ropes/{f.point}",
                        rr.LineStrips3D([[ti, f.fit.point] for ti in t], colors=colors,
                                        radii=0.0005), static=True)
                rec.log(f"{base}/spheres/{f.point}",
                        rr.Ellipsoids3D(centers=t, half_sizes=np.repeat(L[:, None], 3, axis=1),
                                        colors=colors,
                                        fill_mode=rr.components.FillMode.MajorWireframe),
                        static=True)
    return Path(path)
