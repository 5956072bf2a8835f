"""Joint log readers: every format gives a :class:`JointLog` ``(time, q, names)`` — time (N,) in
seconds on the robot clock (``None`` for static configurations), q (N, n) in rad (m for a
prismatic joint), columns in the robot's joint order.

Formats (``joints.format`` in ``session.yaml``, DESIGN.md §4; details in ``docs/readers.md``):

- ``csv``: header ``time,<joint names>``; time in s. Columns are picked by name, extra columns
  are ignored.
- ``configs``: headerless rows of static configurations (rad), one per row — comma, semicolon,
  tab or space separated (``numpy.savetxt`` output).
- ``rosbag``: ``sensor_msgs/JointState`` from a ROS 1 ``.bag``, a ROS 2 ``.mcap`` / ``.db3`` or a
  ROS 2 bag folder (rosbags ``AnyReader``); joints matched by name in every message; time from
  the message header stamps (the bag's receive time when the stamps are all zero).
- ``libfranka_csv``: ``franka::logToCSV`` output — header ``time,success_rate,state.q[0],…``
  (older libfranka separates the header names with ``", "``); time in ms.

Checks on every format: the joint count equals the robot's, every value is a number (a blank or
NaN cell is named by row and column), timestamps are strictly increasing and unique (the first
bad row is named), and no value exceeds 4π (a log in degrees). Given the robot's limits (a
session's ingest passes its model), every value lies within them up to a margin of 2° (5 mm for a
prismatic joint; :data:`cobot_calib.io.tables.LIMIT_MARGIN_RAD`): a log scaled by mistake, or
recorded on another robot, is named by row, joint, value and limits.
"""
from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from cobot_calib.errors import InputError
from cobot_calib.io.tables import (TextFile, check_finite, check_increasing, check_joint_limits,
                                check_joint_range, header_index, read_numeric, split_fields)

FORMATS = ("csv", "configs", "rosbag", "libfranka_csv")
JOINT_STATE = "sensor_msgs/msg/JointState"


class JointLog(NamedTuple):
    time: np.ndarray | None     # (N,) s, robot clock; None for static configurations
    q: np.ndarray               # (N, n) rad (m for prismatic joints), robot joint order
    names: tuple[str, ...]      # robot joint names (or the log's, when none were given)


def read_joint_log(path: str | Path, format: str = "csv", *,
                   joints: Sequence[str] | None = None, log_names: Sequence[str] | None = None,
                   topic: str | None = None, limits: tuple | None = None) -> JointLog:
    """Read a joint log. ``joints``: the robot's joint names (their count is enforced and the
    result is in their order); ``log_names``: the same joints as the log names them, when the
    log differs from the robot (``joints.names`` in session.yaml); ``topic``: rosbag only;
    ``limits``: ``(q_min, q_max, prismatic)`` of the robot's joints, to check the values
    against (:func:`cobot_calib.io.tables.check_joint_limits`)."""
    if format not in FORMATS:
        raise InputError(f"unknown joint log format '{format}'", file=path, key="joints.format",
                         expected=", ".join(FORMATS))
    if log_names is not None and joints is not None and len(log_names) != len(joints):
        raise InputError(f"joints.names lists {len(log_names)} names", file=path,
                         key="joints.names", expected=f"{len(joints)}, one per robot joint")
    wanted = list(log_names) if log_names is not None else list(joints) if joints else None
    if format == "rosbag":
        time, q, names, locate = _rosbag(Path(path), wanted, topic)
    else:
        reader = {"csv": _csv, "configs": _configs, "libfranka_csv": _libfranka}[format]
        block, time, q, names = reader(TextFile.read(path), wanted, joints)
        locate = block.locate
    path = Path(path)
    if joints is not None and q.shape[1] != len(joints):
        raise InputError(f"log has {q.shape[1]} joint columns", file=path, key="robot",
                         expected=f"{len(joints)} joints, as the robot has")
    if q.shape[0] == 0:
        raise InputError("joint log has no samples", file=path, expected="at least one row")
    check_finite(path, q, names, locate, expected="a joint value in every cell")
    if time is not None:
        check_increasing(path, time, "time", locate)
    check_joint_range(path, q, names, locate)
    if limits is not None:
        check_joint_limits(path, q, names, locate, limits)
    out_names = tuple(joints) if joints is not None else tuple(names)
    return JointLog(time, q, out_names)


def read_joints(source, session_dir: str | Path, joints: Sequence[str], *, model=None) -> JointLog:
    """Read a session's ``joints:`` entry (:class:`cobot_calib.config.JointsSource`) for a robot
    with the given joint names; with the session's ``model`` (a
    :class:`~cobot_calib.kinematics.RobotModel`) the values are checked against its joint limits."""
    limits = None if model is None else (model.q_min, model.q_max, model.prismatic)
    return read_joint_log(Path(session_dir) / source.file, source.format, joints=joints,
                          log_names=source.names, topic=source.topic, limits=limits)


# --------------------------------------------------------------------------- text formats
def _csv(file: TextFile, wanted, joints):
    header, line, offset = file.header()
    if not header or header[0].lower() != "time":
        first = header[0] if header else ""
        hint = " (a headerless file of configurations is format 'configs')" \
            if _is_number(first) else ""
        raise InputError(f"the first column of the header is not 'time'{hint}", file=file.path,
                         row=line, expected="a header 'time,<joint names>'")
    if wanted is None:
        cols = list(range(1, len(header)))
    else:
        hint = _names_hint(header[1:], joints)
        cols = header_index(file.path, header, wanted, line=line, key="joints.names", hint=hint)
    names = [header[c] for c in cols]
    block = read_numeric(file, offset, line + 1, len(header), [0] + cols, ["time"] + names)
    return block, block.values[:, 0].copy(), block.values[:, 1:].copy(), names


def _configs(file: TextFile, wanted, joints):
    first = next(text for _, text, _ in file.lines() if text.strip())
    delimiter = next((d for d in ",;\t" if d in first), None)
    if delimiter is None:                           # numpy.savetxt default: single spaces
        data = re.sub(rb"(?m)^[ \t]+|[ \t]+(?=\r?$)", b"", file.data)
        file, delimiter = TextFile(file.path, re.sub(rb"[ \t]+", b",", data)), ","
        first = next(text for _, text, _ in file.lines() if text.strip())
    n = len(split_fields(first, delimiter))
    names = list(joints) if joints is not None and len(joints) == n else \
        [f"column {k + 1}" for k in range(n)]
    block = read_numeric(file, 0, 1, n, list(range(n)), names, delimiter=delimiter,
                         what="a joint value (configs files have no header; a file with a "
                              "'time,<joint names>' header is format 'csv')")
    return block, None, block.values, names


def _libfranka(file: TextFile, wanted, joints):
    header, line, offset = file.header()
    n = sum(1 for h in header if re.fullmatch(r"state\.q\[\d+\]", h)) or 7
    q_cols = [f"state.q[{i}]" for i in range(n)]
    cols = header_index(file.path, header, ["time"] + q_cols, line=line,
                        hint=" — is this franka::logToCSV output?")
    block = read_numeric(file, offset, line + 1, len(header), cols, ["time"] + q_cols)
    return block, block.values[:, 0] / 1000.0, block.values[:, 1:].copy(), q_cols


def _is_number(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False


def _names_hint(have: Sequence[str], joints) -> str:
    if joints is None:
        return ""
    if len(have) != len(joints):
        return f"; the log has {len(have)} joint columns, the robot {len(joints)} joints"
    return (f"; if these are the robot's joints under other names, list them in session.yaml "
            f"as joints.names: [{', '.join(have)}]")


# --------------------------------------------------------------------------- rosbag
def _rosbag(path: Path, wanted, topic):
    """JointState messages → arrays; one Python step per message (rosbags deserialisation)."""
    try:
        from rosbags.highlevel import AnyReader, AnyReaderError
        from rosbags.typesys import Stores, get_typestore
    except ImportError:  # pragma: no cover - rosbags is a declared dependency
        raise InputError("reading bags needs the 'rosbags' package", file=path) from None
    if not path.exists():
        raise InputError("bag not found", file=path)
    try:
        with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
            conns = _topic(path, reader.connections, topic)
            stamps, bag_times, rows, names_seen = [], [], [], None
            index_cache: dict[tuple, list[int] | None] = {}
            skipped = 0
            for conn, bag_ns, raw in reader.messages(connections=conns):
                msg = reader.deserialize(raw, conn.msgtype)
                key = tuple(msg.name)
                if wanted is None:
                    wanted = list(key)
                if key not in index_cache:
                    index_cache[key] = _name_index(key, wanted)
                    names_seen = names_seen or key
                idx = index_cache[key]
                position = np.asarray(msg.position, dtype=float)
                if idx is None or position.size < len(key):
                    skipped += 1
                    continue
                rows.append(position[idx])
                stamps.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
                bag_times.append(bag_ns * 1e-9)
    except (AnyReaderError, OSError) as exc:
        raise InputError(f"cannot read the bag: {exc}", file=path,
                         expected="a ROS 1 .bag, a ROS 2 .mcap/.db3 file or a ROS 2 bag folder") \
            from None
    topic_name = conns[0].topic
    if not rows:
        seen = ", ".join(names_seen or ()) or "no messages"
        raise InputError(f"no JointState message on '{topic_name}' has all the joints "
                         f"({skipped} messages; names seen: {seen})", file=path,
                         key="joints.names", expected=f"joints {', '.join(wanted or [])}")
    stamps_a = np.asarray(stamps)
    time = stamps_a if np.any(stamps_a != 0) else np.asarray(bag_times)
    names = list(wanted)

    def locate(i: int) -> dict:
        return {"key": f"{topic_name} message {i + 1}"}
    return time, np.vstack(rows), names, locate


def _topic(path: Path, connections, topic):
    states = [c for c in connections if c.msgtype == JOINT_STATE]
    listing = ", ".join(sorted({f"{c.topic} ({c.msgtype})" for c in connections})) or "none"
    if topic is not None:
        chosen = [c for c in connections if c.topic == topic]
        if not chosen:
            raise InputError(f"no topic '{topic}' in the bag (topics: {listing})", file=path,
                             key="joints.topic", expected="a sensor_msgs/JointState topic")
        if chosen[0].msgtype != JOINT_STATE:
            raise InputError(f"topic '{topic}' carries {chosen[0].msgtype}", file=path,
                             key="joints.topic", expected="sensor_msgs/JointState")
        return chosen
    if len({c.topic for c in states}) != 1:
        what = "no sensor_msgs/JointState topic" if not states else \
            "several JointState topics"
        raise InputError(f"{what} in the bag (topics: {listing})", file=path, key="joints.topic",
                         expected="exactly one JointState topic, or joints.topic naming one")
    return states


def _name_index(names: tuple[str, ...], wanted) -> list[int] | None:
    if wanted is None:
        return list(range(len(names)))
    where = {n: i for i, n in enumerate(names)}
    if any(w not in where for w in wanted):
        return None
    return [where[w] for w in wanted]
