"""The mocap stages of a session as DAG tasks (the shell around :mod:`sync`, :mod:`clean`,
:mod:`base`, :mod:`segment`): ``sync`` → ``clean`` → ``base`` → ``segment``, each writing
``processed/<session>/<stage>.parquet``.

Column contracts (SI; every name a plain SQL identifier, built by :mod:`cobot_calib.tasks.columns`;
the unit of each column is in its Arrow field metadata, ``docs/stages.md`` "Column contracts"):
- ``sync.parquet``: ``time`` (mocap clock, s), ``q_<joint>`` joint angles at the mocap times.
- ``clean.parquet``: ``time``, ``<marker>_x/_y/_z`` cleaned base/tool markers, ``tool_x/_y/_z``
  the tool rigid body's position (world, Z-up) and ``tool_qx/_qy/_qz/_qw`` its orientation.
- ``base.parquet``: ``time``, ``q_<joint>``, ``p<k>_x/_y/_z`` tool points in the robot base
  (each with its own sample's base transform, METHOD.md §2), ``T_<i><j>`` the 16 entries of
  ``T_base_world`` per sample, ``base_ok``; with a tool rigid body ``rot_qx/_qy/_qz/_qw`` its
  orientation in the base (``R_base_world · R_world_tool``, x y z w).
- ``segment.parquet``: circle sessions — one row per single-joint segment (``joint`` 0-based,
  ``start_index``/``end_index`` into base.parquet rows, end inclusive); random/grid sessions —
  one row per static window (``window_index``) with ``q_<joint>`` and ``p<k>_x/_y/_z`` averages
  and ``p<k>_std_x/_y/_z`` spreads; with a tool rigid body ``rot_qx/_qy/_qz/_qw`` the window's
  mean orientation (:func:`cobot_calib.stages.base.average_orientations`) and ``rot_std`` (rad).
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from cobot_calib.errors import InputError
from cobot_calib.io.parquet import read_parquet, write_parquet
from cobot_calib.stages import base as B
from cobot_calib.stages import clean as CL
from cobot_calib.stages import segment as SG
from cobot_calib.stages import sync as SY
from cobot_calib.tasks import columns as C
from cobot_calib.tasks.sessions import load_session, read_joints_table, session_model


def _spec(ctx, task):
    session = task.params["session"]
    return session, load_session(ctx.catalog, session)


def _tool_track(mocap: pd.DataFrame, spec, path) -> np.ndarray:
    """World track of the point the session's tool point describes: the rigid body's origin,
    or the centroid of the named tool markers."""
    m = spec.mocap
    if m.tool_body:
        cols = [f"{m.tool_body}.{c}" for c in "xyz"]
        if cols[0] not in mocap:
            raise InputError(f"rigid body '{m.tool_body}' is not in the take", file=path, key="mocap.tool_body")
        return mocap[cols].to_numpy()
    pts = np.stack([_marker(mocap, n, path, "mocap.tool_markers") for n in m.tool_markers], axis=1)
    return np.nanmean(pts, axis=1)


def _tool_quaternions(mocap: pd.DataFrame, spec) -> np.ndarray | None:
    """``(N, 4)`` quaternions (x, y, z, w, world) of the tool rigid body, or ``None`` when the
    session names tool markers instead (no orientation then)."""
    body = spec.mocap.tool_body
    cols = [f"{body}.q{c}" for c in "xyzw"] if body else []
    return mocap[cols].to_numpy(float) if cols and all(c in mocap for c in cols) else None


def _body_poses(mocap: pd.DataFrame, body: str | None, path) -> np.ndarray | None:
    """``(N, 4, 4)`` ``T_world_A`` of the base rigid body ``mocap.base_body`` (NaN = untracked)."""
    if not body:
        return None
    cols = [f"{body}.q{c}" for c in "xyzw"] + [f"{body}.{c}" for c in "xyz"]
    if not all(c in mocap for c in cols):
        raise InputError(f"rigid body '{body}' (position and quaternion) is not in the take", file=path,
                         key="mocap.base_body", expected="a rigid body exported with quaternions")
    return B.body_poses(mocap[cols[:4]].to_numpy(float), mocap[cols[4:]].to_numpy(float))


def _marker(mocap: pd.DataFrame, name: str, path, key: str) -> np.ndarray:
    for prefix in ("marker", "rbmarker", "unlabeled"):
        cols = [f"{prefix}:{name}.{c}" for c in "xyz"]
        if cols[0] in mocap:
            return mocap[cols].to_numpy()
    raise InputError(f"marker '{name}' is not in the take", file=path, key=key)


def sync(ctx, task, ingest_info):
    """Robot clock → mocap clock from the motion (offset, drift, quality); joints at mocap times."""
    cat = ctx.catalog
    session, spec = _spec(ctx, task)
    model = session_model(spec)
    t_robot, q = read_joints_table(cat, session)
    mpath = cat.stage_file(session, "mocap")
    mocap, _ = read_parquet(mpath)
    t_m = mocap["time"].to_numpy()
    res = SY.estimate_clock(t_m, _tool_track(mocap, spec, mpath), t_robot, q, model,
                            tool_point=model.tool_points.mean(axis=0))
    if not np.isfinite(res.offset):
        raise InputError("clock sync failed: " + "; ".join(res.warnings or ("no usable motion",)),
                         file=cat.session_yaml(session), expected="a session in which the tool moves")
    qm = SY.resample_joints(t_robot, q, t_m, res.clock)
    df = pd.DataFrame(qm, columns=C.joint_columns_for(model.joint_names))
    df.insert(0, "time", t_m)
    info = {"offset": res.offset, "drift": res.drift, "offset_std": res.offset_std, "drift_std": res.drift_std,
            "correlation": res.correlation, "peak_correlation": res.peak_correlation, "ok": bool(res.ok),
            "warnings": list(res.warnings), "convention": "t_robot = offset + (1 + drift) * t_mocap"}
    write_parquet(df, cat.stage_file(session, "sync"), units={"time": "s (mocap clock)", **C.joint_units(model)},
                  session=session, clock=info)
    return {"session": session, **info, "n_samples": int(len(df)),
            "rate": float(ingest_info.get("mocap_rate") or 0.0)}


def clean(ctx, task, sync_info):
    """Gaps, spikes, label swaps of the base and tool markers (counted per reason)."""
    cat = ctx.catalog
    session, spec = _spec(ctx, task)
    mpath = cat.stage_file(session, "mocap")
    mocap, _ = read_parquet(mpath)
    t = mocap["time"].to_numpy()
    rate = sync_info.get("rate") or 1.0 / np.median(np.diff(t))
    m = spec.mocap
    markers, groups = {}, {}
    if m.base_markers:
        for key, name in m.base_markers.items():
            markers[key] = _marker(mocap, name, mpath, f"mocap.base_markers.{key}")
        groups["base"] = list(m.base_markers)
    if m.tool_markers:
        for name in m.tool_markers:
            markers[name] = _marker(mocap, name, mpath, "mocap.tool_markers")
        groups["tool"] = list(m.tool_markers)
    res = CL.clean_markers(markers, rate, groups=groups)
    cols = {"time": t}
    for name, xyz in [*res.markers.items(), ("tool", _tool_track(mocap, spec, mpath))]:
        names = C.xyz_columns(name)
        if names[0] in cols:        # two marker names that differ only in non-identifier characters
            raise InputError(f"marker '{name}' gives the column '{names[0]}' a second time",
                             file=cat.session_yaml(session), key="mocap",
                             expected="marker names that stay distinct as SQL identifiers (and none named 'tool')")
        cols.update(zip(names, xyz.T))
    quat = _tool_quaternions(mocap, spec)
    if quat is not None:            # the tool rigid body's orientation (world, x y z w), for e_R [4.4]
        cols.update(zip(C.TOOL_QUAT_COLUMNS, quat.T))
    df = pd.DataFrame(cols)
    counts = {str(m): {str(r): int(n) for r, n in c.items()} for m, c in res.report.counts.items()}
    units = {"*": "m", "time": "s", **({"tool_q[xyzw]": "1"} if quat is not None else {})}
    write_parquet(df, cat.stage_file(session, "clean"), units=units, session=session,
                  rejections=counts)
    return {"session": session, "rate": rate, "rejections": counts, "n_samples": int(len(df))}


def base(ctx, task, clean_info):
    """Base frame per mocap sample [3.1–3.3] (the auxiliary frame [3.6] of ``mocap.base_body``
    where not all of M1–M6 are seen); tool points, and a tool rigid body's orientation, in the
    base with their own sample's frame."""
    cat = ctx.catalog
    session, spec = _spec(ctx, task)
    cl, _ = read_parquet(cat.stage_file(session, "clean"))
    sy, sy_meta = read_parquet(cat.stage_file(session, "sync"))
    m = spec.mocap
    if not m.base_markers:
        raise InputError("the base stage needs mocap.base_markers (M1…M6)", file=cat.session_yaml(session),
                         key="mocap.base_markers")
    need = [k for k in ("M1", "M2", "M3", "M4", "M5", "M6") if k not in m.base_markers]
    if need:
        raise InputError(f"mocap.base_markers lacks {need}", file=cat.session_yaml(session),
                         key="mocap.base_markers", expected="M1 … M6 (METHOD.md §2)")
    markers = {k: cl[C.xyz_columns(k)].to_numpy() for k in m.base_markers}
    body = None
    if m.base_body:                 # the auxiliary frame [3.6] where not all of M1–M6 are seen
        mpath = cat.stage_file(session, "mocap")
        mocap, _ = read_parquet(mpath)
        body = _body_poses(mocap, m.base_body, mpath)
    frames = B.base_frames(markers, b=m.base_offset, rate=clean_info.get("rate"), body=body)
    T = frames.T_base_world
    if m.tool_markers:
        pw = np.stack([cl[C.xyz_columns(n)].to_numpy() for n in m.tool_markers], axis=1)
    else:
        pw = cl[C.xyz_columns("tool")].to_numpy()[:, None, :]
    pb = B.to_base(T, pw)
    ok = np.isfinite(T).all(axis=(1, 2))
    cols = {c: sy[c].to_numpy() for c in sy.columns}
    for k in range(pb.shape[1]):
        cols.update(zip(C.point_columns_for(k + 1), pb[:, k].T))
    cols.update(zip(C.TRANSFORM_COLUMNS, T.reshape(len(T), 16).T))
    if all(c in cl for c in C.TOOL_QUAT_COLUMNS):    # R_base_tool = R_base_world R_world_tool
        cols.update(zip(C.ORIENTATION_COLUMNS, B.tool_orientations(T, cl[C.TOOL_QUAT_COLUMNS].to_numpy()).T))
    cols["base_ok"] = ok
    df = pd.DataFrame(cols)
    counts = {str(k): int(v) for k, v in dict(frames.counts).items()}
    methods = dict(zip(*np.unique(np.asarray(frames.method, str), return_counts=True)))   # samples per method
    # T_base_world: the rotation entries and the bottom row are dimensionless, the translation in m
    units = {**{k: u for k, u in sy_meta.get("units", {}).items() if k in sy.columns}, "p*_[xyz]": "m", "T_*": "1", "T_03": "m", "T_13": "m", "T_23": "m",
             "rot_q*": "1"}
    write_parquet(df, cat.stage_file(session, "base"), units=units,
                  session=session, methods=methods, counts=counts,
                  plane_rms=float(np.nanmedian(frames.plane_rms)) if np.size(frames.plane_rms) else None)
    return {"session": session, "frames_ok": int(ok.sum()), "frames": int(len(ok)),
            "methods": {str(k): int(v) for k, v in methods.items()}, "counts": counts}


def segment(ctx, task, base_info):
    """C sessions: single-joint segments; R/G sessions: static windows with averages."""
    cat = ctx.catalog
    session, spec = _spec(ctx, task)
    model = session_model(spec)
    df, _ = read_parquet(cat.stage_file(session, "base"))
    qcols = C.joint_columns_for(model.joint_names)
    pcols = C.point_columns(df.columns)
    t = df["time"].to_numpy()
    q = df[qcols].to_numpy()
    rows = np.flatnonzero(np.isfinite(q).all(axis=1))
    if len(rows) < 2:
        raise InputError("no joint samples overlap the mocap take after sync", file=cat.session_yaml(session))
    if spec.kind == "circle":
        segs = SG.longest_per_joint(SG.joint_segments(t[rows], q[rows]))
        table = pd.DataFrame(SG.segment_columns(segs, model.joint_names))
        table["start_index"] = rows[table["start_index"].to_numpy()]
        table["end_index"] = rows[np.maximum(table["end_index"].to_numpy() - 1, 0)]   # inclusive
        found = sorted(int(j) for j in table["joint"])
        missing = [model.joint_names[j] for j in range(model.n_joints) if j not in found]
        if missing:                 # a C session exists to give every joint one segment
            raise InputError(SG.shortfall(t[rows], q[rows], [j for j in range(model.n_joints) if j not in found],
                                          model.joint_names), file=cat.session_yaml(session),
                             expected="a circle session sweeping every joint alone (METHOD.md §3)")
        write_parquet(table, cat.stage_file(session, "segment"),
                      units={"*_time": "s", "duration": "s", "q_start": "rad", "q_end": "rad", "arc": "rad"},
                      session=session, missing=missing)
        return {"session": session, "segments": len(table), "missing_joints": missing}
    wins = CL.static_windows(t[rows], q[rows])
    if not wins:
        raise InputError("no static windows found (the robot never stops)", file=cat.session_yaml(session),
                         expected="random/grid motions with stops")
    qa = CL.average_windows(t[rows], wins, q[rows])
    pa = CL.average_windows(t[rows], wins, df[pcols].to_numpy()[rows])
    cols = {"window_index": np.arange(len(wins)), "start_time": [w.start_time for w in wins],
            "end_time": [w.end_time for w in wins], "n": np.asarray(qa.count).reshape(len(wins), -1)[:, 0]}
    cols.update(zip(qcols, qa.mean.T))
    for j, c in enumerate(pcols):
        cols[c], cols[C.point_std_column(c)] = pa.mean[:, j], pa.std[:, j]
    if all(c in df for c in C.ORIENTATION_COLUMNS):  # the tool body's mean orientation per window
        quat, spread = B.average_orientations(t[rows], wins, df[C.ORIENTATION_COLUMNS].to_numpy()[rows])
        cols.update(zip(C.ORIENTATION_COLUMNS, quat.T))
        cols["rot_std"] = spread
    out = pd.DataFrame(cols)
    write_parquet(out, cat.stage_file(session, "segment"),
                  units={"*_time": "s", **C.joint_units(model), "p*_[xyz]": "m", "rot_q*": "1", "rot_std": "rad"},
                  session=session)
    return {"session": session, "windows": int(len(out))}
