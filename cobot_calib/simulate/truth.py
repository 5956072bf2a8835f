"""Ground truth of a simulation in ``raw/_truth/`` — written by the simulator, read only by
tests and benchmarks (never by the pipeline).

Files:
- ``model.yaml`` — the true robot (model.yaml contract); ``tool_points`` are, in order, the
  true tool rigid-body origin (pivot), the ball centre and the tool markers 1..k (flange frame).
- ``world.yaml`` — seed, socket centres and their distances, base-plate markers M1–M6 and the
  offset ``b``, nominal and true tool markers / pivot / ball, the Motive rigid-body layouts.
- ``sessions/<name>.yaml`` — per session: kind, clock (``t_robot = offset + (1 + drift) ·
  t_mocap``), sample counts, static base pose, artefact counts.
- ``sessions/<name>_base_pose.parquet`` — mocap sessions, one row per mocap frame: ``frame``,
  ``t_mocap`` (s), true ``T_world_base`` as ``qx, qy, qz, qw, x, y, z`` (m) and the true
  joint angles ``joint1…`` (rad) at that instant.
- ``sessions/<name>_events.parquet`` — injected artefacts: ``kind`` (gap, unlabeled, spike,
  swap, stray), ``marker``, ``frame_start``, ``frame_end`` (exclusive), ``other``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import yaml

from cobot_calib.config import read_yaml
from cobot_calib.geometry import make_transform, matrix_to_quat, quat_to_matrix
from cobot_calib.io.files import atomic_path, atomic_write_text
from cobot_calib.kinematics import RobotModel
from cobot_calib.io.models import load_model

TRUTH_DIR = "_truth"


def _plain(obj):
    """numpy → built-in types for YAML."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def write_yaml(path: Path, data: dict, header: str = "") -> Path:
    text = yaml.safe_dump(_plain(data), sort_keys=False, default_flow_style=None, width=120)
    return atomic_write_text(path, header + text)


def write_parquet(path: Path, df: pd.DataFrame, units: dict[str, str]) -> Path:
    from cobot_calib.io.parquet import resolve_units, with_field_units

    table = pa.Table.from_pandas(df, preserve_index=False)
    units = resolve_units(table.column_names, units, path)      # per column, also as field metadata
    table = with_field_units(table, units, path, {**(table.schema.metadata or {}),
                                                  b"units": yaml.safe_dump(units).encode()})
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")
    return path


def base_pose_frame(frames: np.ndarray, t: np.ndarray, T_world_base: np.ndarray, q: np.ndarray,
                    joint_names) -> pd.DataFrame:
    quat = matrix_to_quat(T_world_base[:, :3, :3])
    cols = {"frame": frames, "t_mocap": t, "qx": quat[:, 0], "qy": quat[:, 1], "qz": quat[:, 2],
            "qw": quat[:, 3], "x": T_world_base[:, 0, 3], "y": T_world_base[:, 1, 3],
            "z": T_world_base[:, 2, 3]}
    cols.update({name: q[:, i] for i, name in enumerate(joint_names)})
    return pd.DataFrame(cols)


@dataclass
class Truth:
    """Loaded ground truth; see the module docstring for the files."""

    root: Path
    model: RobotModel
    world: dict
    sessions: dict[str, dict] = field(default_factory=dict)

    @property
    def sockets(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v, float) for k, v in self.world["sockets"].items()}

    def base_pose(self, session: str) -> pd.DataFrame:
        return pd.read_parquet(self.root / "sessions" / f"{session}_base_pose.parquet")

    def T_world_base(self, session: str) -> np.ndarray:
        """``(F, 4, 4)`` true base pose per mocap frame."""
        df = self.base_pose(session)
        return make_transform(quat_to_matrix(df[["qx", "qy", "qz", "qw"]].to_numpy()),
                              df[["x", "y", "z"]].to_numpy())

    def events(self, session: str) -> pd.DataFrame:
        return pd.read_parquet(self.root / "sessions" / f"{session}_events.parquet")


def load_truth(raw: str | Path) -> Truth:
    """Ground truth of the simulation written to ``raw`` (its ``_truth`` folder)."""
    root = Path(raw) / TRUTH_DIR
    sessions = {p.stem: read_yaml(p) for p in sorted((root / "sessions").glob("*.yaml"))}
    return Truth(root, load_model(root / "model.yaml"), read_yaml(root / "world.yaml"), sessions)
