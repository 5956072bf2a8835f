"""The session tasks' common part: read a session's ``session.yaml`` and its nominal robot, and
the ingest task that turns the raw files (joint log, Motive export, static table) into Parquet
under ``processed/<session>/`` with units and source hashes in the metadata. The mocap stages
that follow are in :mod:`cobot_calib.tasks.mocap`."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from cobot_calib.config import SessionFile, load_yaml, missing_session_error
from cobot_calib.io.parquet import file_hash, read_parquet, write_parquet
from cobot_calib.io.models import load_model, robot_files
from cobot_calib.kinematics.model import RobotModel
from cobot_calib.tasks.columns import joint_units


def load_session(catalog, session: str) -> SessionFile:
    path = catalog.session_yaml(session)
    if not path.exists():           # named by the pipeline.yaml key that asks for it
        raise missing_session_error(session, path, catalog.sessions(), catalog.config)
    return load_yaml(SessionFile, path)


def raw_files(catalog, session: str, spec: SessionFile) -> list[Path]:
    """The session's own files: session.yaml and the raw files it names."""
    d = catalog.session_dir(session)
    files = [catalog.session_yaml(session)]
    for src in (spec.joints, spec.mocap, spec.table):
        if src is not None:
            files.append(d / src.file)
    return files


def session_inputs(catalog, session: str, spec: SessionFile) -> list[Path]:
    """Every file a session's tasks read (hashed into the ingest task's fingerprint): its own
    files, and its robot config with the URDF that names."""
    return raw_files(catalog, session, spec) + robot_files(spec.robot)


def session_model(spec: SessionFile, robot_dir: Path | None = None) -> RobotModel:
    """The session's nominal robot, with the session's tool point(s) when given."""
    model = load_model(spec.robot)
    if spec.tool is not None:
        model = model.with_tool_points(np.atleast_2d(np.asarray(spec.tool, float)))
    return model


def _mocap_frame(take) -> tuple[pd.DataFrame, dict]:
    cols = {"time": take.time, "frame": take.frame}
    units = {"time": "s"}
    for name, body in take.rigid_bodies.items():
        for i, c in enumerate("xyzw"):
            cols[f"{name}.q{c}"] = body.quat[:, i]
            units[f"{name}.q{c}"] = "1"
        for i, c in enumerate("xyz"):
            cols[f"{name}.{c}"] = body.position[:, i]
            units[f"{name}.{c}"] = "m"
        cols[f"{name}.err"] = body.error
        units[f"{name}.err"] = "m (mean marker error)"
    for pool, prefix in ((take.markers, "marker"), (take.rigid_body_markers, "rbmarker"), (take.unlabeled, "unlabeled")):
        for name, xyz in pool.items():
            for i, c in enumerate("xyz"):
                cols[f"{prefix}:{name}.{c}"] = xyz[:, i]
                units[f"{prefix}:{name}.{c}"] = "m"
    return pd.DataFrame(cols), units


def ingest(ctx, task, *_):
    """Read the raw session (joint log, Motive export, static table) into Parquet."""
    from cobot_calib.io.joint_logs import read_joints
    from cobot_calib.io.motive import read_mocap
    from cobot_calib.io.static_table import read_static

    cat = ctx.catalog
    session = task.params["session"]
    spec = load_session(cat, session)
    model = session_model(spec)
    d = cat.session_dir(session)
    sources = {os.path.relpath(p, cat.raw): file_hash(p) for p in raw_files(cat, session, spec)}
    info = {"session": session, "kind": spec.kind, "robot": spec.robot, "point": spec.point,
            "repetition": spec.repetition, "has_mocap": spec.mocap is not None,
            "tool": model.tool_points.tolist()}
    if spec.kind == "static":
        poses = read_static(spec.table, d, model.joint_names, model=model)   # + limits, units
        k = poses.points.shape[1]
        df = pd.DataFrame(poses.q, columns=list(model.joint_names))
        for j in range(k):
            for i, c in enumerate("xyz"):
                df[f"p{j + 1}_{c}"] = poses.points[:, j, i]
        write_parquet(df, cat.stage_file(session, "static"), units={**joint_units(model, prefix=False), "p*_[xyz]": "m"},
                      sources=sources, frame=spec.table.frame, session=session)
        info.update(n_samples=len(df), n_points=k, frame=spec.table.frame)
        return info
    log = read_joints(spec.joints, d, model.joint_names, model=model)      # + joint limits
    df = pd.DataFrame(log.q, columns=list(model.joint_names))
    if log.time is not None:
        df.insert(0, "time", log.time)
    write_parquet(df, cat.stage_file(session, "joints"), units={**({"time": "s (robot clock)"} if log.time is not None else {}),
                                                                **joint_units(model, prefix=False)},
                  sources=sources, session=session)
    info.update(n_samples=len(df))
    if log.time is not None and len(log.time) > 1:
        info.update(duration=float(log.time[-1] - log.time[0]),
                    rate=float((len(log.time) - 1) / (log.time[-1] - log.time[0])))
    if spec.mocap is not None:
        take = read_mocap(spec.mocap, d, model=model)      # + Length Units vs the robot's size
        mdf, units = _mocap_frame(take)
        write_parquet(mdf, cat.stage_file(session, "mocap"), units=units, sources=sources,
                      session=session, metadata=take.metadata, warnings=list(take.warnings))
        info.update(mocap_frames=take.n_frames, mocap_rate=float(take.metadata.get("export_frame_rate") or 0.0))
    return info


def read_joints_table(catalog, session: str) -> tuple[np.ndarray | None, np.ndarray]:
    """(time or None, q) written by :func:`ingest`."""
    df, _ = read_parquet(catalog.stage_file(session, "joints"))
    t = df["time"].to_numpy() if "time" in df else None
    q = df.drop(columns=["time"], errors="ignore").to_numpy()
    return t, q


def read_static_table(catalog, session: str) -> tuple[np.ndarray, np.ndarray, str]:
    df, meta = read_parquet(catalog.stage_file(session, "static"))
    pcols = [c for c in df.columns if c.startswith("p") and c[-2:] in ("_x", "_y", "_z")]
    q = df.drop(columns=pcols).to_numpy()
    pts = df[pcols].to_numpy().reshape(len(df), -1, 3)
    return q, pts, meta.get("frame", "base")
