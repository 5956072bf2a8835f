"""The Rerun recording of a planning run (``plan.rrd``, metres; timeline ``time`` in s)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from cobot_calib.apps.aubo.collision import chain_points
from cobot_calib.apps.aubo.planners import LINE, RRT, PlanSetup, Trajectory
from cobot_calib.report.rerun_writer import recording

APPLICATION_ID = "cobot-calib-plan"
COLORS = {LINE: [40, 110, 220], RRT: [240, 140, 30]}


def write_rrd(path: Path, setup: PlanSetup, line: Trajectory, rrt: list[Trajectory], source: str) -> None:
    """Scene boxes, screw points, tool paths (all RRT seeds) and the robot skeleton moving along
    the straight-line path and the first RRT path; ``source`` (the plan file's sha256) names
    the recording (:func:`cobot_calib.report.rerun_writer.recording`)."""
    import rerun as rr

    with recording(path, APPLICATION_ID, source) as rec:
        sc = setup.scene
        rec.log("world/scene", rr.Boxes3D(mins=sc.lo, sizes=sc.hi - sc.lo, labels=list(sc.names),
                                          fill_mode="majorwireframe"), static=True)
        keys = list(setup.plan.screws)
        rec.log("world/screws", rr.Points3D([setup.plan.screws[k] for k in keys], radii=0.008,
                                            labels=[f"screw {k}" for k in keys]), static=True)
        rec.log("world/line/tool_path", rr.LineStrips3D(line.p, colors=COLORS[LINE], radii=0.004),
                static=True)
        for tr in rrt:
            rec.log(f"world/rrt/tool_path/seed_{tr.seed}",
                    rr.LineStrips3D(tr.p, colors=COLORS[RRT], radii=0.002), static=True)
        for tr in [line] + rrt[:1]:
            name, color = tr.planner, COLORS[tr.planner]
            t, q, _ = tr.concatenated()
            tg = np.append(np.arange(0.0, t[-1], setup.plan.speed.render_dt), t[-1])
            keep = np.unique(np.searchsorted(t, tg).clip(0, len(t) - 1))
            skel = chain_points(setup.model, q[keep])
            base = np.broadcast_to(setup.model.T_world_base[:3, 3], (len(skel), 1, 3))
            skel = np.concatenate([base, skel], axis=1)      # the base origin o_0 first
            n = len(keep)
            times = [rr.TimeColumn("time", duration=t[keep])]
            rec.send_columns(f"world/{name}/robot", indexes=times, columns=rr.LineStrips3D.columns(
                strips=list(skel), colors=np.tile(color, (n, 1)), radii=np.full(n, 0.02)))
            rec.send_columns(f"world/{name}/tool", indexes=times, columns=rr.Points3D.columns(
                positions=skel[:, -1], colors=np.tile(color, (n, 1)), radii=np.full(n, 0.01)))
            for j, jn in enumerate(setup.model.joint_names):
                rec.send_columns(f"joints/{name}/{jn}", indexes=times,
                                 columns=rr.Scalars.columns(scalars=np.degrees(q[keep, j])))
