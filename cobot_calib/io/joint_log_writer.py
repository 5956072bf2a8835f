"""Writers of robot joint logs (DESIGN.md §4 joint formats).

- ``csv``: header ``time,joint1,…,joint7``; time in seconds of the robot clock, angles in rad.
- ``rosbag``: a ROS 2 bag folder (MCAP storage, written with ``rosbags``) with one
  ``sensor_msgs/msg/JointState`` per sample on ``topic``; header stamp = bag time = robot time.
"""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from cobot_calib.io.files import atomic_path
from cobot_calib.io.motive_writer import format_rows


def write_joint_csv(path: str | Path, t: np.ndarray, q: np.ndarray, names, decimals: int = 9,
                    time_decimals: int = 6) -> Path:
    """``time,<names>`` CSV (LF line ends), written atomically and vectorised."""
    t = np.asarray(t, float)
    q = np.asarray(q, float)
    if q.shape != (len(t), len(names)):
        raise ValueError(f"joint log: expected q of shape ({len(t)}, {len(names)}), got {q.shape}")
    table = np.column_stack([t, q])
    fmts = [f"%.{time_decimals}f"] + [f"%.{decimals}f"] * len(names)
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as fh:
        fh.write(",".join(["time", *names]) + "\n")
        for chunk in format_rows(table, fmts, "\n"):
            fh.write(chunk)
    return Path(path)


def write_joint_rosbag(path: str | Path, t: np.ndarray, q: np.ndarray, names,
                       topic: str = "/joint_states") -> Path:
    """ROS 2 bag folder ``path`` (``<name>.mcap`` + ``metadata.yaml``) of JointState messages.

    Built in a temporary sibling folder and renamed into place (a killed run leaves no
    half-written bag). Stamps are the robot-clock times (must be ≥ 0).
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    store = get_typestore(Stores.ROS2_HUMBLE)
    JointState = store.types["sensor_msgs/msg/JointState"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    ns = np.round(np.asarray(t, float) * 1e9).astype(np.int64)
    if len(ns) and ns.min() < 0:
        raise ValueError("rosbag joint log: robot-clock times must be non-negative")
    empty = np.zeros(0, dtype=np.float64)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp_parent = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        with Writer(tmp_parent / path.name, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            conn = writer.add_connection(topic, JointState.__msgtype__, typestore=store)
            for stamp, row in zip(ns.tolist(), np.asarray(q, float)):
                msg = JointState(header=Header(stamp=Time(sec=stamp // 10**9, nanosec=stamp % 10**9),
                                               frame_id=""),
                                 name=list(names), position=row, velocity=empty, effort=empty)
                writer.write(conn, stamp, store.serialize_cdr(msg, JointState.__msgtype__))
        if path.exists():
            shutil.rmtree(path)
        os.replace(tmp_parent / path.name, path)
    finally:
        shutil.rmtree(tmp_parent, ignore_errors=True)
    return path
