"""The mocap stages of a session as DAG tasks (the shell around :mod:`sync`, :mod:`clean`,
:mod:`base`, :mod:`segment`): ``sync`` → ``clean`` → ``base`` → ``segment``, each writing
``processed/<session>/<stage>.parquet``.

Column contracts (SI):
- ``sync.parquet``: ``time`` (mocap clock, s), ``q.<joint>`` joint angles at the mocap times.
- ``clean.parquet``: ``time``, ``<marker>.x/.y/.z`` cleaned base/tool markers, ``tool.x/.y/.z``
  the tool rigid body's position (world, Z-up).
- ``base.parquet``: ``time``, ``q.<joint>``, ``p.<k>.x/.y/.z`` tool points in the robot base
  (each with its own sample's base transform, METHOD.md §2), ``T.<i><j>`` the 16 entries of
  ``T_base_world`` per sample, ``base_ok``.
- ``segment.parquet``: circle sessions — one row per single-joint segment (``joint`` 0-based,
  ``start_index``/``end_index`` into base.parquet rows, end inclusive); random/grid sessions —
  one row per static window with ``q.<joint>`` and ``p.<k>.x/.y/.z`` averages.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from pipeline.errors import InputError
from pipeline.io.parquet import read_parquet, write_parquet
from pipeline.stages import base as B
from pipeline.stages import clean as CL
from pipeline.stages import segment as SG
from pipeline.stages import sync as SY
from pipeline.tasks.sessions import load_session, read_joints_table, session_model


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
    df = pd.DataFrame(qm, columns=[f"q.{n}" for n in model.joint_names])
    df.insert(0, "time", t_m)
    info = {"offset": res.offset, "drift": res.drift, "offset_std": res.offset_std, "drift_std": res.drift_std,
            "correlation": res.correlation, "peak_correlation": res.peak_correlation, "ok": bool(res.ok),
            "warnings": list(res.warnings), "convention": "t_robot = offset + (1 + drift) * t_mocap"}
    write_parquet(df, cat.stage_file(session, "sync"), units={"time": "s (mocap clock)", "q.*": "rad"},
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
    df = pd.DataFrame({"time": t})
    for name, xyz in res.markers.items():
        for i, c in enumerate("xyz"):
            df[f"{name}.{c}"] = xyz[:, i]
    tool = _tool_track(mocap, spec, mpath)
    for i, c in enumerate("xyz"):
        df[f"tool.{c}"] = tool[:, i]
    counts = {str(k): (v if isinstance(v, (int, float)) else str(v)) for k, v in res.report.counts.items()} \
        if isinstance(res.report.counts, dict) else {"counts": str(res.report.counts)}
    write_parquet(df, cat.stage_file(session, "clean"), units={"*": "m", "time": "s"}, session=session,
                  rejections=counts)
    return {"session": session, "rate": rate, "rejections": counts, "n_samples": int(len(df))}


def base(ctx, task, clean_info):
    """Base frame per mocap sample [3.1–3.3]; tool points in the base with their own sample's frame."""
    cat = ctx.catalog
    session, spec = _spec(ctx, task)
    cl, _ = read_parquet(cat.stage_file(session, "clean"))
    sy, _ = read_parquet(cat.stage_file(session, "sync"))
    m = spec.mocap
    if not m.base_markers:
        raise InputError("the base stage needs mocap.base_markers (M1…M6)", file=cat.session_yaml(session),
                         key="mocap.base_markers")
    need = [k for k in ("M1", "M2", "M3", "M4", "M5", "M6") if k not in m.base_markers]
    if need:
        raise InputError(f"mocap.base_markers lacks {need}", file=cat.session_yaml(session),
                         key="mocap.base_markers", expected="M1 … M6 (METHOD.md §2)")
    markers = {k: cl[[f"{k}.{c}" for c in "xyz"]].to_numpy() for k in m.base_markers}
    frames = B.base_frames(markers, b=m.base_offset, rate=clean_info.get("rate"))
    T = frames.T_base_world
    if m.tool_markers:
        pw = np.stack([cl[[f"{n}.{c}" for c in "xyz"]].to_numpy() for n in m.tool_markers], axis=1)
    else:
        pw = cl[[f"tool.{c}" for c in "xyz"]].to_numpy()[:, None, :]
    pb = B.to_base(T, pw)
    ok = np.isfinite(T).all(axis=(1, 2))
    df = sy.copy()
    for k in range(pb.shape[1]):
        for i, c in enumerate("xyz"):
            df[f"p.{k + 1}.{c}"] = pb[:, k, i]
    for i in range(4):
        for j in range(4):
            df[f"T.{i}{j}"] = T[:, i, j]
    df["base_ok"] = ok
    counts = {k: (int(v) if np.ndim(v) == 0 else str(v)) for k, v in dict(frames.counts).items()}
    write_parquet(df, cat.stage_file(session, "base"), units={"p.*": "m", "T.*": "m | 1", "q.*": "rad"},
                  session=session, method=str(frames.method), counts=counts,
                  plane_rms=float(np.nanmedian(frames.plane_rms)) if np.size(frames.plane_rms) else None)
    return {"session": session, "frames_ok": int(ok.sum()), "frames": int(len(ok)), "method": str(frames.method),
            "counts": counts}


def segment(ctx, task, base_info):
    """C sessions: single-joint segments; R/G sessions: static windows with averages."""
    cat = ctx.catalog
    session, spec = _spec(ctx, task)
    model = session_model(spec)
    df, _ = read_parquet(cat.stage_file(session, "base"))
    qcols = [f"q.{n}" for n in model.joint_names]
    pcols = [c for c in df.columns if c.startswith("p.")]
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
        write_parquet(table, cat.stage_file(session, "segment"), units={"start_time": "s", "arc": "rad"},
                      session=session, missing=missing)
        return {"session": session, "segments": len(table), "missing_joints": missing}
    wins = CL.static_windows(t[rows], q[rows])
    if not wins:
        raise InputError("no static windows found (the robot never stops)", file=cat.session_yaml(session),
                         expected="random/grid motions with stops")
    qa = CL.average_windows(t[rows], wins, q[rows])
    pa = CL.average_windows(t[rows], wins, df[pcols].to_numpy()[rows])
    out = pd.DataFrame({"window": np.arange(len(wins)), "start_time": [w.start_time for w in wins],
                        "end_time": [w.end_time for w in wins], "n": np.asarray(qa.count).reshape(len(wins), -1)[:, 0]})
    for j, c in enumerate(qcols):
        out[c] = qa.mean[:, j]
    for j, c in enumerate(pcols):
        out[c] = pa.mean[:, j]
        out[c.replace("p.", "p_std.", 1)] = pa.std[:, j]
    write_parquet(out, cat.stage_file(session, "segment"), units={"q.*": "rad", "p.*": "m"}, session=session)
    return {"session": session, "windows": int(len(out))}
