"""The trajectory table of a planning run (``trajectories.parquet``; columns in
docs/plan.md)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from cobot_calib.apps.aubo.planners import PlanSetup, Trajectory
from cobot_calib.io.files import atomic_path
from cobot_calib.io.parquet import with_field_units


def write_trajectories(path: Path, setup: PlanSetup, runs: list[Trajectory], source: str) -> None:
    """Joint trajectories of every run (densified, time-stamped) as one Parquet table with
    units and the plan file's hash in the schema metadata."""
    parts = []
    names = list(setup.model.joint_names)
    for tr in runs:
        for s, (a, b) in enumerate(setup.segments()):
            df = pd.DataFrame(tr.q[s], columns=names)
            df.insert(0, "time", tr.t[s])
            df.insert(0, "index", np.arange(len(df)))
            df.insert(0, "to_screw", b)
            df.insert(0, "from_screw", a)
            df.insert(0, "segment", s)
            df.insert(0, "seed", tr.seed)
            df.insert(0, "planner", tr.planner)
            df["waypoint"] = tr.waypoint[s]
            df[["x", "y", "z"]] = tr.p[s]
            parts.append(df)
    table = pa.Table.from_pandas(pd.concat(parts, ignore_index=True), preserve_index=False)
    units = {"time": "s", **{n: "rad" for n in names}, "x": "m", "y": "m", "z": "m"}
    meta = dict(table.schema.metadata or {})
    meta.update({b"units": json.dumps(units).encode(), b"source_sha256": source.encode(),
                 b"robot": setup.model.name.encode()})
    with atomic_path(path) as tmp:       # units also per column, as Arrow field metadata
        pq.write_table(with_field_units(table, units, path, meta), tmp)
