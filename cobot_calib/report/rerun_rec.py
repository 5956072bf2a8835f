"""Rerun recordings (DESIGN.md §6): ``reports/rerun/<dataset>.rrd``, written without a viewer.

One recording per identified dataset: the markers, rigid bodies, base frame per sample and
tool points of its mocap sessions and of its validation sessions, the joint angles of every
session, the nominal and calibrated skeletons, the identified socket centres, the GEO circles
and axes, error arrows and per-sample errors of every validation set, the dataset's report as a
markdown document, and a default blueprint (3-D views + time series). The layout is described
in ``docs/rerun.md``.

Everything is in SI units (m, rad, s). Long streams are decimated (evenly spaced rows, see the
``MAX_*`` budgets) so a recording stays a few MB; the originals are in ``processed/``.
The writer functions at the top take a :class:`rerun.RecordingStream` and plain arrays; the
catalog-reading functions below them gather those arrays; :func:`write_recordings` is the DAG
task.
"""
from __future__ import annotations

import re
import time
from pathlib import Path

import numpy as np
import pandas as pd

from cobot_calib.io.parquet import read_parquet

APP_ID = "cobot-calib"
MAX_ROWS = 2000         # rows per session stream (joint log, mocap frames, base frames) …
TOTAL_ROWS = 20000      # … but at most this many over all sessions of a recording (≥ MIN_ROWS each)
MIN_ROWS = 500
MAX_POSES = 200         # skeleton poses per session and per validation set
MAX_ERRORS = 5000       # per-sample errors per (validation set, model) series
MAX_GEO_POINTS = 400    # measured tool points drawn per GEO joint segment
ARROW_SCALE = 100.0     # error arrows are drawn this many times their length
AXIS_LENGTH = 0.25      # m, drawn length of a joint axis

NOMINAL = (235, 130, 40)
CALIBRATED = (40, 110, 220)
MEASURED = (60, 180, 75)
SOCKET = (220, 40, 40)
BODY_COLORS = [(200, 200, 60), (60, 200, 200), (200, 60, 200), (150, 150, 150)]
UNLABELED = (255, 255, 255)

TIME = "time"               # s: a session's mocap clock (joint log mapped by the clock sync), else
#                             its joint-log clock from the first sample
SAMPLE = "sample"           # index of a sample within its validation set


# --------------------------------------------------------------------------- helpers
def part(name: str) -> str:
    """One entity-path part from a free name (sessions, markers, validation entries)."""
    return re.sub(r"[^A-Za-z0-9_.\-]", "_", str(name)) or "_"


def decimate(n: int, budget: int) -> np.ndarray:
    """At most ``budget`` evenly spaced indices of ``range(n)``, first and last included."""
    if n <= budget:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, budget).round().astype(int))


def skeleton(model, q: np.ndarray) -> np.ndarray:
    """``(N, n + 2, 3)`` polylines: the DH frame origins o_0…o_n, then the first tool point
    (at the effective joints of a compliant model)."""
    from cobot_calib.kinematics import frames, tool_points
    from cobot_calib.kinematics.gravity import effective_joints

    q = effective_joints(model, q)
    o = np.swapaxes(frames(model, q).o, 0, 1)
    tip = np.asarray(tool_points(model, q)).reshape(len(q), -1, 3)[:, :1]
    return np.concatenate([o, tip], axis=1)


def circle_polyline(centre, normal, radius, n: int = 97) -> np.ndarray:
    from cobot_calib.geometry import orthonormal_basis

    u, w = orthonormal_basis(np.asarray(normal, float))
    t = np.linspace(0.0, 2 * np.pi, n)[:, None]
    return np.asarray(centre, float) + radius * (np.cos(t) * u + np.sin(t) * w)


def _cached(kind: str, paths, make):
    from cobot_calib.io.file_cache import cached

    return cached(kind, paths, make)


def model_file(path):
    from cobot_calib.io.models import load_model

    return _cached("model", [path], lambda: load_model(path))


def session_spec(catalog, session: str):
    from cobot_calib.tasks.sessions import load_session

    return _cached("session", [catalog.session_yaml(session)], lambda: load_session(catalog, session))


def nominal_model(catalog, session: str):
    """The session's nominal robot with its tool (:func:`cobot_calib.stages.session.session_model`)."""
    from cobot_calib.io.models import robot_files
    from cobot_calib.tasks.sessions import session_model

    spec = session_spec(catalog, session)
    return _cached("nominal", [catalog.session_yaml(session), *robot_files(spec.robot)],
                   lambda: session_model(spec))


def with_session_tool(catalog, model, session: str, tool_nominal):
    """:func:`cobot_calib.tasks.validate._with_session_tool` with the cached nominal tool."""
    from cobot_calib.tasks.validate import _with_session_tool

    return _with_session_tool(model, nominal_model(catalog, session).tool_points, tool_nominal)


# --------------------------------------------------------------------------- writers
def log_scalars(rec, path: str, timeline: str, times, values: np.ndarray, names=None, sequence=False) -> int:
    """Scalar series in bulk: ``values`` ``(N,)`` or ``(N, m)`` (m series of one entity)."""
    import rerun as rr

    values = np.asarray(values, float)
    n = len(values)
    if n == 0:
        return 0
    idx = rr.TimeColumn(timeline, sequence=np.asarray(times, np.int64)) if sequence else \
        rr.TimeColumn(timeline, duration=np.asarray(times, float))
    cols = rr.Scalars.columns(scalars=values.ravel())
    if values.ndim == 2:
        cols = cols.partition(np.full(n, values.shape[1]))
    rec.send_columns(path, indexes=[idx], columns=cols)
    if names is not None:
        rec.log(path, rr.SeriesLines(names=list(names)), static=True)
    return n


def log_points_over_time(rec, path: str, timeline: str, times, points: np.ndarray, color, radius=0.004) -> int:
    """``points`` ``(N, m, 3)``, NaN where missing: one row of the finite points per time."""
    import rerun as rr

    points = np.asarray(points, float)
    if not len(points):
        return 0
    ok = np.isfinite(points).all(-1)
    rec.send_columns(path, indexes=[rr.TimeColumn(timeline, duration=np.asarray(times, float))],
                     columns=rr.Points3D.columns(positions=points[ok]).partition(ok.sum(1)))
    rec.log(path, rr.Points3D.from_fields(colors=[color], radii=[radius]), static=True)
    return len(points)


def log_transforms_over_time(rec, path: str, timeline: str, times, T: np.ndarray, axis_length=0.1) -> int:
    """Child-to-parent poses ``T`` ``(N, 4, 4)`` of the entity ``path`` (and its children)."""
    import rerun as rr

    T = np.asarray(T, float)
    ok = np.isfinite(T).all((1, 2))
    if not ok.any():
        return 0
    rec.send_columns(path, indexes=[rr.TimeColumn(timeline, duration=np.asarray(times, float)[ok])],
                     columns=rr.Transform3D.columns(translation=T[ok, :3, 3], mat3x3=T[ok, :3, :3]))
    rec.log(path, rr.TransformAxes3D(axis_length), static=True)
    return int(ok.sum())


def log_strips_over_time(rec, path: str, timeline: str, times, strips: np.ndarray, color,
                         radius=0.006, sequence=False) -> int:
    """One polyline per time: ``strips`` ``(N, m, 3)`` (a robot skeleton per pose)."""
    import rerun as rr

    strips = np.asarray(strips, float)
    if not len(strips):
        return 0
    idx = rr.TimeColumn(timeline, sequence=np.asarray(times, np.int64)) if sequence else \
        rr.TimeColumn(timeline, duration=np.asarray(times, float))
    rec.send_columns(path, indexes=[idx], columns=rr.LineStrips3D.columns(strips=list(strips)))
    rec.log(path, rr.LineStrips3D.from_fields(colors=[color], radii=[radius]), static=True)
    return len(strips)


def log_error_arrows(rec, path: str, predicted: np.ndarray, target: np.ndarray, color,
                     scale: float = ARROW_SCALE) -> int:
    """Static arrows predicted → target, exaggerated ``scale`` times about the target (they end
    on the target; their length is ``scale`` × the error)."""
    import rerun as rr

    d = np.asarray(predicted, float) - np.asarray(target, float)
    ok = np.isfinite(d).all(-1)
    if not ok.any():
        return 0
    rec.log(path, rr.Arrows3D(origins=np.asarray(target)[ok] + scale * d[ok], vectors=-scale * d[ok],
                              colors=[color], radii=0.0015), static=True)
    return int(ok.sum())


def blueprint():
    """The default layout: 3-D views (robot base frame, mocap world) left; joint angles, errors
    and the report right."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Tabs(rrb.Spatial3DView(name="robot base frame", origin="/robot"),
                     rrb.Spatial3DView(name="mocap world", origin="/world")),
            rrb.Vertical(rrb.TimeSeriesView(name="joint angles (rad)", origin="/joints"),
                         rrb.TimeSeriesView(name="position errors (m)", origin="/errors"),
                         rrb.Tabs(rrb.TextDocumentView(name="report", origin="/report"),
                                  rrb.TextDocumentView(name="about", origin="/about"))),
            column_shares=[3, 2]),
        collapse_panels=False)


# --------------------------------------------------------------------------- catalog readers
def _models(catalog, payload: dict, session: str):
    """(nominal, calibrated) models for one session: the session's nominal robot and the pooled
    model with the session's tool (as validation uses it); calibrated is None without one."""
    nominal = nominal_model(catalog, session)
    pooled = _pooled(payload)
    if pooled is None or not pooled.get("model_yaml"):
        return nominal, None
    return nominal, with_session_tool(catalog, model_file(pooled["model_yaml"]), session, pooled.get("tool_nominal"))[0]


def _pooled(payload: dict):
    models = payload.get("models") or []
    return next((m for m in models if m.get("label") == "pooled"), models[0] if models else None)


def sync_clock(catalog, session: str):
    """``(offset, drift)`` of the session's clock sync (``t_robot = offset + (1 + drift) ·
    t_mocap``, from ``sync.parquet``'s metadata), or None before / without a good sync."""
    import json

    import pyarrow.parquet as pq

    path = catalog.stage_file(session, "sync")
    if not path.exists():
        return None
    raw = (pq.read_schema(path).metadata or {}).get(b"pipeline")
    clock = (json.loads(raw) if raw else {}).get("clock") or {}
    if not clock.get("ok", True) or clock.get("offset") is None:
        return None
    return float(clock["offset"]), float(clock.get("drift") or 0.0)


def rows_per_session(n_sessions: int) -> int:
    return max(MIN_ROWS, min(MAX_ROWS, TOTAL_ROWS // max(n_sessions, 1)))


def session_streams(rec, catalog, session: str, payload: dict, notes: list[str],
                    rows: int = MAX_ROWS) -> dict[str, int]:
    """Joint angles and skeletons from the joint log, and — for mocap sessions — markers, rigid
    bodies, the per-sample base frame, tool points and skeletons in the world, all on the
    ``time`` timeline: the mocap clock when the session has mocap and a clock sync (the joint
    log is mapped onto it), else the joint log's clock from its first sample. Each stream is
    decimated to ``rows`` rows."""
    from cobot_calib.io.parquet import read_parquet

    nominal, cal = _models(catalog, payload, session)
    s = part(session)
    counts: dict[str, int] = {}
    clock = sync_clock(catalog, session)
    jpath = catalog.stage_file(session, "joints")
    if jpath.exists():
        df, _ = read_parquet(jpath)
        names = [c for c in df.columns if c != "time"]
        t = df["time"].to_numpy() if "time" in df else np.arange(len(df)) * 1e-3
        t = (t - clock[0]) / (1.0 + clock[1]) if clock else t - t[0]
        keep = decimate(len(df), rows)
        q = df[names].to_numpy()
        counts[f"/joints/{s}"] = log_scalars(rec, f"/joints/{s}", TIME, t[keep], q[keep], names)
        if len(keep) < len(df):
            notes.append(f"`{session}` joint log: {len(keep)} of {len(df)} samples")
        pose = decimate(len(df), MAX_POSES)
        pose = pose[np.isfinite(q[pose]).all(1)]
        for label, m, color in (("nominal", nominal, NOMINAL), ("calibrated", cal, CALIBRATED)):
            if m is not None and len(pose):
                p = f"/robot/sessions/{s}/skeleton/{label}"
                counts[p] = log_strips_over_time(rec, p, TIME, t[pose], skeleton(m, q[pose]), color)
    mpath = catalog.stage_file(session, "mocap")
    if not mpath.exists():
        return counts
    if clock is None:
        notes.append(f"`{session}`: no clock sync (sync.parquet): joint log and mocap not aligned in time")
    df, _ = read_parquet(mpath)
    t = df["time"].to_numpy()
    keep = decimate(len(df), rows)
    if len(keep) < len(df):
        notes.append(f"`{session}` mocap: {len(keep)} of {len(df)} frames")
    groups: dict[str, list[str]] = {}
    for c in df.columns:
        if c.endswith(".x") and c.startswith(("marker:", "unlabeled:")):
            name = c[:-2]
            kind, _, label = name.partition(":")
            group = "unlabeled" if kind == "unlabeled" else (label.split(":")[0] if ":" in label else "markers")
            groups.setdefault(group, []).append(name)
    for i, (group, cols) in enumerate(groups.items()):
        xyz = np.stack([df[[f"{c}.x", f"{c}.y", f"{c}.z"]].to_numpy() for c in cols], axis=1)[keep]
        color = UNLABELED if group == "unlabeled" else BODY_COLORS[i % len(BODY_COLORS)]
        p = f"/world/{s}/markers/{part(group)}"
        counts[p] = log_points_over_time(rec, p, TIME, t[keep], xyz, color)
    from cobot_calib.geometry import make_transform, quat_to_matrix
    for body in [c[:-3] for c in df.columns if c.endswith(".qw")]:
        quat = df[[f"{body}.q{c}" for c in "xyzw"]].to_numpy()[keep]
        pos = df[[f"{body}.{c}" for c in "xyz"]].to_numpy()[keep]
        ok = np.isfinite(quat).all(1) & np.isfinite(pos).all(1) & (np.linalg.norm(np.nan_to_num(quat), axis=1) > 0)
        T = np.full((len(keep), 4, 4), np.nan)
        if ok.any():
            T[ok] = make_transform(quat_to_matrix(quat[ok]), pos[ok])
        p = f"/world/{s}/bodies/{part(body)}"
        counts[p] = log_transforms_over_time(rec, p, TIME, t[keep], T, axis_length=0.05)
    bpath = catalog.stage_file(session, "base")
    if not bpath.exists():
        notes.append(f"`{session}`: no base.parquet (mocap stages not run): no base frame / tool points")
        return counts
    counts.update(base_streams(rec, s, read_parquet(bpath)[0], nominal, cal, rows))
    return counts


def base_streams(rec, s: str, base, nominal, cal, rows: int = MAX_ROWS) -> dict[str, int]:
    """From ``base.parquet`` (mocap clock): ``/world/<s>/base`` (T_world_base per sample), the
    tool points in the base below it, and skeletons at the synchronised joint angles."""
    from cobot_calib.geometry import invert_transform
    from cobot_calib.tasks import columns as C

    counts: dict[str, int] = {}
    t = base["time"].to_numpy()
    keep = decimate(len(base), rows)
    tcols = C.TRANSFORM_COLUMNS
    path = f"/world/{s}/base"
    if all(c in base for c in tcols):
        T_bw = base[tcols].to_numpy().reshape(-1, 4, 4)[keep]
        ok = np.isfinite(T_bw).all((1, 2))
        if "base_ok" in base:
            ok &= base["base_ok"].to_numpy(bool)[keep]
        T = np.full_like(T_bw, np.nan)
        if ok.any():
            T[ok] = invert_transform(T_bw[ok])
        counts[path] = log_transforms_over_time(rec, path, TIME, t[keep], T, axis_length=0.2)
    pcols = C.point_columns(base.columns)
    if pcols:
        pts = base[pcols].to_numpy().reshape(len(base), -1, 3)[keep]
        counts[f"{path}/tool_points"] = log_points_over_time(rec, f"{path}/tool_points", TIME, t[keep], pts,
                                                             MEASURED, radius=0.006)
    qcols = C.joint_columns(base.columns)
    if qcols:
        q = base[qcols].to_numpy()
        pose = decimate(len(base), MAX_POSES)
        pose = pose[np.isfinite(q[pose]).all(1)]
        for label, m, color in (("nominal", nominal, NOMINAL), ("calibrated", cal, CALIBRATED)):
            if m is not None and len(pose) and m.n_joints == len(qcols):
                p = f"{path}/skeleton/{label}"
                counts[p] = log_strips_over_time(rec, p, TIME, t[pose], skeleton(m, q[pose]), color)
    return counts


NOMINAL_ENTRY = {"label": "nominal", "model_yaml": None, "frame": "nominal"}


def scored_model(catalog, rec: dict, scored: pd.DataFrame | None, entry: str, session: str):
    """The model the validation scored on one session (its registered base and fitted tool, from
    ``<dataset>_scored_models.parquet``), or ``None`` when that was not recorded."""
    if scored is None or scored.empty:
        return None
    row = scored[(scored.validation == entry) & (scored.model == rec["label"]) & (scored.session == session)]
    if row.empty:
        return None
    base = model_file(rec["model_yaml"]) if rec.get("model_yaml") else nominal_model(catalog, session)
    T = np.asarray(row.iloc[0]["T_world_base"], float).reshape(4, 4)
    tool = np.asarray(row.iloc[0]["tool_points"], float).reshape(-1, 3)
    return base.replace(T_world_base=T).with_tool_points(tool)


def validation_streams(rec, ctx, entry: str, payload: dict, nominal_errors, errors, notes: list[str],
                       nominal_entry: dict | None = None, scored: dict | None = None) -> dict[str, int]:
    """One validation set: per-sample errors of every model (``/errors/<entry>/<model>``), and
    for the nominal and the calibrated (pooled) model the skeletons at the validation samples
    and the error arrows (``/robot/validation/<entry>/…``). Everything comes from the validate
    task's outputs (``errors``: per-sample errors with predicted and target points; ``scored``:
    ``{"nominal" | "calibrated": the scored models}``); nothing is re-validated here."""
    import rerun as rr

    from cobot_calib.tasks.validate import validation_samples

    cat = ctx.catalog
    e = part(entry)
    counts: dict[str, int] = {}
    for df in (nominal_errors, errors):
        if df is None or df.empty:
            continue
        sub = df[df.validation == entry]
        for label, g in sub.groupby("model", sort=False, observed=True):
            keep = decimate(len(g), MAX_ERRORS)
            p = f"/errors/{e}/{part(label)}"
            counts[p] = log_scalars(rec, p, SAMPLE, keep, g["error"].to_numpy()[keep], sequence=True)
            sigma = g["sigma"].to_numpy(float)[keep] if "sigma" in g else np.zeros(0)
            if np.isfinite(sigma).any():           # the model's own prediction 1σ on the same samples
                counts[f"{p}/own_1sigma"] = log_scalars(rec, f"{p}/own_1sigma", SAMPLE, keep, sigma, sequence=True)
            if len(keep) < len(g):
                notes.append(f"errors on `{entry}` ({label}): {len(keep)} of {len(g)} samples")
    pooled = _pooled(payload)
    nom = nominal_entry or NOMINAL_ENTRY
    sessions = ctx.scope.validation_sessions(entry)
    recorded = {"nominal": nominal_errors, "calibrated": errors}
    scored = scored or {}
    for label, color in (("nominal", NOMINAL), ("calibrated", CALIBRATED)):
        m = nom if label == "nominal" else pooled
        df = recorded[label]
        if m is None or df is None or (label == "calibrated" and not m.get("model_yaml")):
            continue
        rows = df[(df.validation == entry) & (df.model == m["label"])]
        if rows.empty:
            continue
        models = [scored_model(cat, m, scored.get(label), entry, s) for s in sessions]
        if any(x is None for x in models):
            notes.append(f"no scored {label} model on `{entry}`: skeletons and arrows skipped")
            continue
        qs = [validation_samples(cat, s) for s in sessions]
        k = np.array([mm.n_tool_points for mm in models])          # points per configuration
        first_pose = np.concatenate([[0], np.cumsum([len(q) for q in qs])])
        first_sample = np.concatenate([[0], np.cumsum(np.diff(first_pose) * k)])
        if first_sample[-1] != len(rows):
            notes.append(f"the {label} validation errors on `{entry}` do not match its samples: arrows skipped")
            continue
        pred_all = rows[["px", "py", "pz"]].to_numpy()
        target_all = rows[["tx", "ty", "tz"]].to_numpy()
        chosen = decimate(int(first_pose[-1]), MAX_POSES)
        if not len(chosen):
            continue
        which = np.searchsorted(first_pose[1:], chosen, side="right")      # session of each pose
        strips, times, pred, target = [], [], [], []
        for si in np.unique(which):
            i = chosen[which == si] - first_pose[si]
            strips.append(skeleton(models[si], qs[si][i]))
            times.append(first_sample[si] + i * k[si])
            idx = (first_sample[si] + i[:, None] * k[si] + np.arange(k[si])[None]).ravel()
            pred.append(pred_all[idx])
            target.append(target_all[idx])
        base = f"/robot/validation/{e}"
        counts[f"{base}/skeleton/{label}"] = log_strips_over_time(
            rec, f"{base}/skeleton/{label}", SAMPLE, np.concatenate(times), np.concatenate(strips), color,
            sequence=True)
        counts[f"{base}/errors_x{ARROW_SCALE:g}/{label}"] = log_error_arrows(
            rec, f"{base}/errors_x{ARROW_SCALE:g}/{label}", np.concatenate(pred), np.concatenate(target), color)
        if label == "calibrated" or pooled is None:
            tg = np.concatenate(target)
            tg = np.unique(tg[np.isfinite(tg).all(1)], axis=0)
            rec.log(f"{base}/targets", rr.Points3D(tg, colors=[MEASURED], radii=0.004), static=True)
            counts[f"{base}/targets"] = len(tg)
    return counts


def socket_points(rec, payload: dict) -> dict[str, int]:
    """The identified socket centres of a closed-chain model (``/robot/sockets``)."""
    import rerun as rr

    pooled = _pooled(payload)
    if not pooled or not pooled.get("sockets"):
        return {}
    c = np.asarray(pooled["sockets"], float).reshape(-1, 3)
    names = list(pooled.get("socket_names") or [f"socket{i + 1}" for i in range(len(c))])
    rec.log("/robot/sockets", rr.Points3D(c, colors=[SOCKET], radii=0.01, labels=names, show_labels=True),
            static=True)
    return {"/robot/sockets": len(c)}


def geo_streams(rec, ctx, dataset: str, payload: dict, notes: list[str]) -> dict[str, int]:
    """GEO: per joint segment the measured tool points (base frame) and the circles fitted to
    them, and the joint axes of the nominal and the identified model at the segment's held
    configuration (arrows labelled with the payload's per-joint diagnostics)."""
    import rerun as rr

    from cobot_calib.tasks.data import geometric_segments
    from cobot_calib.geometry import fit_circle
    from cobot_calib.kinematics import joint_axes

    cat = ctx.catalog
    session = ctx.scope.datasets[dataset].sessions[0]
    pooled = _pooled(payload)
    try:
        segments = geometric_segments(cat, session)
    except FileNotFoundError as exc:
        notes.append(f"GEO: {exc}")
        return {}
    nominal = nominal_model(cat, session)
    models = [("nominal", nominal, NOMINAL)]
    if pooled and pooled.get("model_yaml"):
        models.append(("calibrated", model_file(pooled["model_yaml"]), CALIBRATED))
    rows = {r.get("joint"): r for r in (pooled or {}).get("axes") or []}
    counts: dict[str, int] = {}
    arrows = {label: ([], [], []) for label, _, _ in models}
    for seg in segments:
        jn = nominal.joint_names[seg.joint]
        base = f"/robot/geo/{part(jn)}"
        P = seg.points3()
        flat = P.reshape(-1, 3)
        flat = flat[np.isfinite(flat).all(1)]
        sel = flat[decimate(len(flat), MAX_GEO_POINTS)]
        rec.log(f"{base}/points", rr.Points3D(sel, colors=[MEASURED], radii=0.002), static=True)
        counts[f"{base}/points"] = len(sel)
        circles = []
        for k in range(P.shape[1]):
            pk = P[:, k]
            if np.isfinite(pk).all(1).sum() >= 4:
                try:
                    c = fit_circle(pk)
                except (ValueError, np.linalg.LinAlgError):
                    continue
                circles.append(c)
        if circles:
            rec.log(f"{base}/circles", rr.LineStrips3D([circle_polyline(c.centre, c.normal, c.radius) for c in circles],
                                                       colors=[MEASURED], radii=0.0015), static=True)
            counts[f"{base}/circles"] = len(circles)
        ref = circles[0].centre if circles else (sel.mean(0) if len(sel) else np.zeros(3))
        qh = np.nanmedian(seg.q, axis=0)[None]
        if not np.isfinite(qh).all():
            continue
        row = rows.get(jn, {})
        text = jn if not row else (f"{jn}: circle rms {row.get('residual_rms', float('nan')) * 1e3:.2f} mm"
                                   + (f" [{', '.join(row['flags'])}]" if row.get("flags") else ""))
        for label, m, _ in models:
            p, d = joint_axes(m, qh)
            p, d = p[0, seg.joint], d[0, seg.joint]
            foot = p + d * float(np.dot(ref - p, d))       # the axis point nearest the circle centre
            arrows[label][0].append(foot - 0.4 * AXIS_LENGTH * d)
            arrows[label][1].append(AXIS_LENGTH * d)
            arrows[label][2].append(text if label == "calibrated" else jn)
    for label, m, color in models:
        o, v, lab = arrows[label]
        if o:
            rec.log(f"/robot/geo/axes/{label}", rr.Arrows3D(origins=o, vectors=v, labels=lab, colors=[color],
                                                            radii=0.003), static=True)
            counts[f"/robot/geo/axes/{label}"] = len(o)
    return counts


# --------------------------------------------------------------------------- one recording
def dataset_sessions(ctx, dataset: str) -> list[str]:
    """The dataset's sessions, then those of its validation sets, each once."""
    out = list(ctx.scope.datasets[dataset].sessions)
    for entry in ctx.scope.validation:
        out += ctx.scope.validation_sessions(entry)
    return list(dict.fromkeys(out))


def write_recording(ctx, payload: dict, path: str | Path | None = None, nominal_entry: dict | None = None) -> dict:
    """Write ``reports/rerun/<dataset>.rrd`` from a dataset's validate payload (and the nominal's
    models entry, see :func:`validation_streams`); returns what was written: ``path``,
    ``bytes``, ``seconds``, ``entities`` (entity path → rows/instances sent) and ``notes``
    (decimations, skipped parts)."""
    import rerun as rr

    t0 = time.perf_counter()
    cat = ctx.catalog
    ds = payload["dataset"]
    path = Path(path) if path is not None else cat.rerun_file(ds)
    notes: list[str] = []
    counts: dict[str, int] = {}

    def errors_of(name):
        import pyarrow.parquet as pq

        f = cat.results_file(f"{name}_errors")
        if not f.exists():
            return None
        cols = ["validation", "model", "session", "error", "px", "py", "pz", "tx", "ty", "tz"]
        cols += [c for c in ("sigma",) if c in pq.read_schema(f).names]
        return pq.read_table(f, columns=cols, read_dictionary=["validation", "model", "session"]).to_pandas()

    def scored_of(name):
        f = cat.results_file(f"{name}_scored_models")
        return read_parquet(f)[0] if f.exists() else None

    from cobot_calib.report.rerun_writer import recording

    with recording(path, APP_ID, f"{APP_ID}/{ds}", blueprint=blueprint()) as rec:
        rec.log("/robot", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        sessions = dataset_sessions(ctx, ds)
        for s in sessions:
            counts.update(session_streams(rec, cat, s, payload, notes, rows_per_session(len(sessions))))
        counts.update(socket_points(rec, payload))
        if ctx.scope.datasets[ds].method == "geometric":
            counts.update(geo_streams(rec, ctx, ds, payload, notes))
        nominal_errors, errors = errors_of("nominal"), errors_of(ds)
        scored = {"nominal": scored_of("nominal"), "calibrated": scored_of(ds)}
        unavailable = payload.get("unavailable") or {}
        for entry in ctx.scope.validation:
            if entry in unavailable:
                notes.append(f"validation set `{entry}` unavailable: {unavailable[entry].splitlines()[0]}")
                continue
            counts.update(validation_streams(rec, ctx, entry, payload, nominal_errors, errors, notes, nominal_entry,
                                             scored))
        report = cat.report_dir(ds) / "report.md"
        if report.exists():
            rec.log("/report", rr.TextDocument(report.read_text(encoding="utf-8"), media_type=rr.MediaType.MARKDOWN),
                    static=True)
            counts["/report"] = 1
        else:
            notes.append(f"no {report}")
        rec.log("/about", rr.TextDocument(about_text(ds, payload, notes), media_type=rr.MediaType.MARKDOWN),
                static=True)
    return {"path": str(path), "bytes": path.stat().st_size, "seconds": time.perf_counter() - t0,
            "entities": counts, "notes": notes}


def about_text(ds: str, payload: dict, notes: list[str]) -> str:
    models = ", ".join(f"`{m.get('label')}`" for m in payload.get("models") or []) or "none"
    lines = [f"# Recording of dataset {ds}", "",
             f"Models: {models}; nominal in orange, calibrated (pooled) in blue, measured in green, "
             "sockets in red. Units: m, rad, s.", "",
             f"Timelines: `{TIME}` (s; a mocap session's mocap clock, the joint log mapped onto it by the "
             f"clock sync; else the joint log's clock from its first sample) and `{SAMPLE}` (index of a "
             f"sample in its validation set). Error arrows are drawn ×{ARROW_SCALE:g}.", "",
             "Decimated or skipped (full data in `processed/`):", ""]
    lines += [f"- {n}" for n in notes] or ["- nothing"]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- the DAG task
def write_recordings(run, task, *records):
    """The report task: one ``.rrd`` per dataset whose validation succeeded. Records without a
    dataset's validation payload (the nominal validation, the summary task) are ignored; a
    dataset whose recording fails does not stop the others, but fails the task afterwards.
    A dataset without a validation this run loses its old recording (it would be stale)."""
    from cobot_calib.tasks.scope import ReportEnv, Scope

    ctx = ReportEnv(run.catalog, Scope.from_params(task.params))
    done, failed = {}, {}
    ok = [r for r in records if r.get("status") in ("ran", "cached")]
    nominal = next(((r["payload"].get("models") or [None])[0] for r in ok
                    if (r.get("payload") or {}).get("dataset") == "nominal"), None)
    for r in records:
        p = r.get("payload") or {}
        if r.get("status") not in ("ran", "cached") or "stats" not in p or p.get("dataset") in (None, "nominal"):
            continue
        if p["dataset"] not in ctx.scope.datasets:
            continue
        try:
            out = write_recording(ctx, p, nominal_entry=nominal)
        except Exception as exc:  # noqa: BLE001 - one broken recording must not stop the others
            failed[p["dataset"]] = f"{type(exc).__name__}: {exc}"
            continue
        done[p["dataset"]] = {"path": out["path"], "bytes": out["bytes"], "seconds": round(out["seconds"], 3)}
    for ds in task.params["order"]:
        if ds not in done:
            ctx.catalog.rerun_file(ds).unlink(missing_ok=True)
    if failed:
        raise RuntimeError("rerun recordings failed: " + "; ".join(f"{k}: {v}" for k, v in failed.items()))
    return {"recordings": done}
