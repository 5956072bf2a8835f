"""What a dataset's identification reads from the processed sessions: the sphere samples with
their socket index, static pose tables, averaged static windows of mocap sessions, the joint
segments of a C session, and the nominal model the identification starts from."""
from __future__ import annotations

import numpy as np

from cobot_calib.errors import InputError
from cobot_calib.io.parquet import read_parquet
from cobot_calib.kinematics.model import RobotModel
from cobot_calib.tasks import columns as C
from cobot_calib.tasks.sessions import load_session, read_joints_table, read_static_table, session_model


def sphere_data(catalog, sessions: list[str]):
    """Joint samples of sphere sessions with their socket index; sockets named by ``point``."""
    qs, points, reps = [], [], []
    for s in sessions:
        spec = load_session(catalog, s)
        if spec.kind != "sphere":
            raise InputError(f"session '{s}' is kind '{spec.kind}'", file=catalog.session_yaml(s), key="kind",
                             expected="'sphere' for a closed-chain dataset")
        _, q = read_joints_table(catalog, s)
        qs.append(q)
        points += [spec.point] * len(q)
        reps += [spec.repetition] * len(q)
    names = tuple(dict.fromkeys(points))
    socket = np.array([names.index(p) for p in points])
    return np.vstack(qs), socket, names, np.array(reps, dtype=object)


def known_distances(catalog, name: str, distances, names: tuple[str, ...]) -> tuple[tuple[int, int, float], ...]:
    """The dataset's ``distances:`` as ``(socket a, socket b, metres)`` over the socket order
    ``names`` of :func:`sphere_data`."""
    index = {nm: i for i, nm in enumerate(names)}
    out = []
    for dd in distances:
        pa, pb = dd["points"]
        if pa not in index or pb not in index:
            raise InputError(f"distance between {[pa, pb]} names a point without sessions",
                             file=catalog.config, key=f"datasets.{name}.distances",
                             expected=f"points among {list(names)}")
        out.append((index[pa], index[pb], float(dd["value"])))
    return tuple(out)


def static_data(catalog, sessions: list[str]):
    """Static pose tables: q, points (N, k, 3) and their frame."""
    qs, ps, frames = [], [], set()
    for s in sessions:
        q, p, frame = read_static_table(catalog, s)
        qs.append(q)
        ps.append(p)
        frames.add(frame)
    if len(frames) > 1:
        raise InputError(f"sessions {sessions} mix frames {sorted(frames)}", key="table.frame",
                         expected="one frame (base or world) per dataset")
    return np.vstack(qs), np.concatenate(ps), frames.pop()


def mocap_static_windows(catalog, sessions: list[str]):
    """Averaged static windows of R/G sessions: q and tool points in the robot base."""
    qs, ps = [], []
    for s in sessions:
        path = catalog.stage_file(s, "segment")
        if not path.exists():
            raise InputError(f"session '{s}' has no static windows (its mocap stages did not run)",
                             file=path, expected="a random/grid session with mocap")
        df, _ = read_parquet(path)
        qcols, pcols = C.joint_columns(df.columns), C.point_columns(df.columns)
        qs.append(df[qcols].to_numpy())
        ps.append(df[pcols].to_numpy().reshape(len(df), -1, 3))
    return np.vstack(qs), np.concatenate(ps)


def start_model(catalog, sessions: list[str]) -> RobotModel:
    """The nominal model an identification starts from: the first session's robot and tool
    (the session's robot wins over the config's: it is what was recorded)."""
    return session_model(load_session(catalog, sessions[0]))


def geometric_segments(catalog, session: str):
    """Joint segments of a C session: tool points in the base frame (per-sample base) and the
    joint angles resampled at the mocap times, cut by the segmentation stage."""
    from cobot_calib.identify.geometric import JointSegment

    base, _ = read_parquet(catalog.stage_file(session, "base"))
    seg, _ = read_parquet(catalog.stage_file(session, "segment"))
    qcols, pcols = C.joint_columns(base.columns), C.point_columns(base.columns)
    q = base[qcols].to_numpy()
    p = base[pcols].to_numpy().reshape(len(base), -1, 3)
    out = []
    for _, r in seg.iterrows():
        sl = slice(int(r["start_index"]), int(r["end_index"]) + 1)
        out.append(JointSegment(int(r["joint"]), p[sl], q[sl]))
    return out
