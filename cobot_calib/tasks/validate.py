"""The validate task: every model of a dataset (or the nominal) on every validation set
(METHOD.md §6). Per set and model: the error statistics (position [4.3]; orientation [4.4]
``rot_*`` in rad where the set has a tool rigid body, else NaN), the per-sample errors with the
predicted and target points (what the reports and the Rerun recording draw — they never
recompute them), and, on closed-chain sets with known distances, each model's distance between
its socket centres. A validation set whose sessions failed upstream is reported as unavailable;
the other sets and the models are not affected (DESIGN.md §9)."""
from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from cobot_calib.errors import InputError
from cobot_calib.identify import uncertainty as U
from cobot_calib.identify import validation as V
from cobot_calib.io.models import load_model
from cobot_calib.io.parquet import read_parquet, write_parquet
from cobot_calib.kinematics.model import RobotModel
from cobot_calib.tasks import columns as C
from cobot_calib.tasks import data as D
from cobot_calib.tasks.records import NOMINAL, ModelRecord, records
from cobot_calib.tasks.scope import Scope
from cobot_calib.tasks.sessions import load_session, read_joints_table, read_static_table, session_model

ERROR_UNITS = {"error": "m", "px": "m", "py": "m", "pz": "m", "tx": "m", "ty": "m", "tz": "m",
               "rot_error": "rad", "outside_joints": "joints", "sigma": "m"}
STATS_UNITS = {"mean": "m", "std": "m", "max": "m", "rms": "m", "rot_mean": "rad", "rot_max": "rad",
               "rot_rms": "rad", "outside_share": "1", "rms_inside": "m", "rms_outside": "m", "sigma_rms": "m"}
# one row per (dataset, model, validation set): error statistics [4.3, 4.4]; for a model that
# records its training range, the share of samples beyond it and the RMS error inside / outside;
# for a model with a covariance, the RMS of its own prediction 1σ on these samples
STATS_COLUMNS = ["dataset", "model", "validation", "n", "mean", "std", "max", "rms", "rot_mean", "rot_max", "rot_rms",
                 "outside_share", "rms_inside", "rms_outside", "sigma_rms"]


def outputs(catalog, name: str) -> list:
    """Per set and model: the statistics; per sample: errors with predicted and target points;
    per set, model and session: the model that was scored (its registered base and tool)."""
    return [catalog.results_file(f"{name}_validation"), catalog.results_file(f"{name}_errors"),
            catalog.results_file(f"{name}_scored_models")]


def _with_session_tool(model: RobotModel, session_tool: np.ndarray, tool_nominal) -> tuple[RobotModel, bool]:
    """The model's identified tool points when they calibrate the tool this session used (same
    nominal tool); else the session's nominal tool points and ``True`` (another tool: marker
    body vs ball — its offset is unknown to the model and is fitted on mocap data)."""
    if tool_nominal is not None:
        nominal = np.asarray(tool_nominal, float)
        # one session tool point stands for every measured point (as the identification reads it)
        same = np.resize(session_tool, nominal.shape) if len(session_tool) == 1 and nominal.ndim == 2 else session_tool
        if nominal.shape == same.shape and np.allclose(nominal, same, atol=1e-9):
            return model, False
    return model.with_tool_points(session_tool), True


def _align(mode: str, auto: bool) -> bool:
    return {"never": False, "always": True}.get(mode, auto)


# A sphere session is a 1 kHz joint log of a slow self-motion: consecutive samples are nearly
# the same configuration. Validation scores at most this many per session, evenly spaced in time
# (the same samples for every model). On the default recordings (60 s sessions, 60 000 samples)
# the mean / std / rms of every model on Pall change by less than 0.2 µm against all samples and
# the max by up to 0.07 mm (the largest of a subsample), while the per-sample outputs shrink
# twelvefold: the default run's peak memory goes from 2.5 GiB to 0.9 GiB.
MAX_SPHERE_VALIDATION_SAMPLES = 5000


def validation_samples(catalog, session: str) -> np.ndarray:
    """The joint configurations a validation scores on one session, in the order of the
    validation errors: a sphere session's joint log (at most
    :data:`MAX_SPHERE_VALIDATION_SAMPLES`, evenly spaced), a static table's rows, or the
    averaged static windows of a mocap session."""
    kind = load_session(catalog, session).kind
    if kind == "sphere":
        q = read_joints_table(catalog, session)[1]
        step = -(-len(q) // MAX_SPHERE_VALIDATION_SAMPLES)         # ceil
        return q[::step]
    if kind == "static":
        return read_static_table(catalog, session)[0]
    return D.mocap_static_windows(catalog, [session])[0]


def validation_points(catalog, model: RobotModel, session: str, model_frame: str, tool_nominal=None,
                      align: str = "auto") -> dict:
    """What a validation compares on one session: ``q`` ``(N, n)``, ``predicted`` and
    ``target`` ``(N, k, 3)`` and the ``model`` that predicted them.

    Sphere sessions: the target is the socket centre, the mean of the predictions; a model
    calibrated with another tool gets the ball offset fitted on the session first (the
    nominal model keeps the session's drawing ball)
    (:func:`cobot_calib.identify.validation.scored_sphere_model`, as on mocap sets). Mocap and
    static sessions: the measured points, predicted by the model validation scores —
    ``align``: ``auto`` re-registers the model's base to the data (6 dof rigid fit) when the
    data's frame is not the model's (a closed-chain model on mocap data, or a ``frame: world``
    table); ``never`` uses the model's own ``T_world_base`` (held-out data in the training
    world frame); ``always`` re-registers. A model calibrated with another tool also gets this
    session's tool offset fitted (3 per point): the score is the robot's."""
    spec = load_session(catalog, session)
    tool = session_model(spec).tool_points
    m, other_tool = _with_session_tool(model, tool, tool_nominal)
    if spec.kind == "sphere":
        q = validation_samples(catalog, session)
        # another tool's model (mocap / GEO: a marker body) gets the ball fitted; the nominal
        # keeps the session's drawing ball (``tool_nominal`` None)
        m = V.scored_sphere_model(m, q, fit_tool=other_tool and tool_nominal is not None)
        pred = V.predicted_points(m, q)
        return {"q": q, "predicted": pred, "target": np.broadcast_to(pred.mean(axis=0), pred.shape), "model": m,
                "kind": "sphere", "aligned": False, "other_tool": other_tool}
    if spec.kind == "static":
        q, pts, frame = read_static_table(catalog, session)
        if m.n_tool_points == 1 < pts.shape[1]:             # one tool point for every measured point
            m = m.with_tool_points(np.resize(m.tool_points, (pts.shape[1], 3)))
        if m.n_tool_points != pts.shape[1]:
            raise InputError(f"session has {pts.shape[1]} measured points but {m.n_tool_points} tool points",
                             file=catalog.session_yaml(session), key="tool",
                             expected="one tool point per measured point")
        auto = frame == "world" or model_frame != frame
    else:
        q, pts = D.mocap_static_windows(catalog, [session])
        auto = model_frame != "base"
    meas = np.asarray(pts, float).reshape(len(q), -1, 3)
    aligned = _align(align, auto)
    m = V.scored_model(m, q, meas, align=aligned, fit_tool=other_tool)
    out = {"q": q, "predicted": V.predicted_points(m, q), "target": meas, "model": m, "kind": spec.kind,
           "aligned": aligned, "other_tool": other_tool}
    R = window_rotations(catalog, session) if spec.kind != "static" else None
    if R is not None and len(R) == len(q):
        # [4.4]: the scored model predicts in the data's frame (registered to it when aligned)
        out["rot_error"] = V.orientation_errors(m, q, R)[0]
    return out


def predicted_sigmas(rec: ModelRecord, g: dict) -> np.ndarray | None:
    """``(N·k,)`` per sample of :func:`validation_points` ``g``, the 1σ of the model's own
    prediction there: its posterior parameter covariance (the record's ``free``, ``free_std``,
    ``correlation``) propagated to the points (:func:`cobot_calib.identify.uncertainty.point_sigmas`),
    with what this validation cannot see removed — the session's socket centre (a sphere set:
    the spread is about the mean prediction), the rigid motions of a re-registered model, and
    the tool of a model calibrated with another one (fitted here). ``None`` for a model without
    a covariance (the nominal, geometric models)."""
    if not rec.free or len(rec.free_std) != len(rec.free):
        return None
    groups = np.zeros(len(g["q"])) if g["kind"] == "sphere" else None
    return U.posterior_point_sigmas(g["model"], rec.free, rec.free_std, rec.correlation, g["q"],
                                    rigid_free=g["aligned"], groups=groups,
                                    drop=lambda nm: g["other_tool"] and nm.startswith("tool")).ravel()


def sample_scores(rec: ModelRecord, model: RobotModel, g: dict) -> dict:
    """Per sample ``(N·k,)`` of :func:`validation_points` ``g``: the position ``error`` (m), the
    joints ``outside`` the model's training range (``None``: the model records none) and its own
    1σ ``sigma`` (:func:`predicted_sigmas`; ``None``: no covariance)."""
    k = g["predicted"].shape[1]                       # tool points per configuration
    return {"error": np.linalg.norm(g["predicted"] - g["target"], axis=-1).ravel(),
            "outside": np.repeat(V.joints_outside(g["q"], rec.joint_range, model.prismatic), k)
            if rec.joint_range else None,
            "sigma": predicted_sigmas(rec, g)}


def score_stats(error: np.ndarray, outside: np.ndarray | None = None, sigma: np.ndarray | None = None) -> dict:
    """The error statistics of :func:`sample_scores`' samples, with — where known — the share
    beyond the training range and the RMS inside / outside, and ``sigma_rms``."""
    out = V.error_stats(error)
    if outside is not None:
        out.update(V.inside_outside_stats(error, outside))
    if sigma is not None and np.isfinite(sigma).any():
        out["sigma_rms"] = float(np.sqrt(np.mean(sigma ** 2)))
    return out


def window_rotations(catalog, session: str) -> np.ndarray | None:
    """``(W, 3, 3)`` the tool rigid body's mean orientation in the robot base per static window
    of a mocap session (``rot_q*`` of ``segment.parquet``; NaN rows where untracked), or
    ``None`` when the session has no tool rigid body (tool markers: no orientation)."""
    path = catalog.stage_file(session, "segment")
    if not path.exists():
        return None
    df, _ = read_parquet(path)
    if not all(c in df for c in C.ORIENTATION_COLUMNS):
        return None
    quat = df[C.ORIENTATION_COLUMNS].to_numpy(float)
    R = np.full((len(quat), 3, 3), np.nan)
    ok = np.isfinite(quat).all(axis=1)
    if ok.any():
        R[ok] = Rotation.from_quat(quat[ok]).as_matrix()
    return R


def evaluate_on_session(catalog, model: RobotModel, session: str, record: ModelRecord) -> dict:
    """The position-error statistics (m) of ``model`` on one recorded session
    (‖predicted − target‖ of :func:`validation_points`); when the model records its training
    range, the share of samples beyond it and the RMS error inside / outside; when it records
    its covariance, ``sigma_rms``, its own prediction 1σ there (:func:`predicted_sigmas`)."""
    g = validation_points(catalog, model, session, record.frame, record.tool_nominal, record.align)
    return score_stats(**sample_scores(record, model, g))


def _entry_distances(catalog, scope: Scope, entry: str):
    """``(socket names, distance triples)`` of a validation entry that is a closed-chain dataset
    with known distances; ``None`` otherwise."""
    from cobot_calib.tasks.methods import METHODS

    view = scope.datasets.get(entry)
    if view is None or not METHODS[view.method].closed_chain or not view.distances:
        return None
    names = tuple(dict.fromkeys(load_session(catalog, s).point for s in view.sessions))   # sphere_data's order
    return list(names), D.known_distances(catalog, entry, view.distances, names)


def _score(catalog, name: str, rec: ModelRecord, entry: str, sessions: list[str], known, samples, dist_rows,
           scored):
    errs, outs, sigs, rot_errs, balls, points = [], [], [], [], [], []
    for s in sessions:
        spec = load_session(catalog, s)
        model = load_model(rec.model_yaml) if rec.model_yaml else session_model(spec)
        g = validation_points(catalog, model, s, rec.frame, rec.tool_nominal, rec.align or "auto")
        pred, target = g["predicted"].reshape(-1, 3), np.asarray(g["target"]).reshape(-1, 3)
        sc = sample_scores(rec, model, g)
        e = sc["error"]
        errs.append(e)
        k = g["predicted"].shape[1]                   # tool points per configuration
        # joints beyond the model's training range per sample (null: a model without one, the nominal)
        outside = pd.array(sc["outside"] if sc["outside"] is not None else [pd.NA] * len(e), dtype="Int8")
        outs.append(sc["outside"])
        sig = np.full(len(e), np.nan) if sc["sigma"] is None else sc["sigma"]
        sigs.append(sig)
        sm = g["model"]
        scored.append({"dataset": name, "model": rec.label, "validation": entry, "session": s,
                       "T_world_base": sm.T_world_base.ravel().tolist(), "tool_points": sm.tool_points.ravel().tolist()})
        rot = g.get("rot_error")                      # [4.4] per configuration, NaN without orientation
        rot = np.full(len(g["predicted"]), np.nan) if rot is None else rot
        rot_errs.append(rot)
        samples.append(pd.DataFrame({"dataset": name, "model": rec.label, "validation": entry, "session": s,
                                     "sample": np.arange(len(e)), "point": np.tile(np.arange(k), len(e) // k),
                                     "error": e,
                                     "px": pred[:, 0], "py": pred[:, 1], "pz": pred[:, 2],
                                     "tx": target[:, 0], "ty": target[:, 1], "tz": target[:, 2],
                                     "rot_error": np.repeat(rot, k), "outside_joints": outside, "sigma": sig}))
        if known:
            balls.append(g["predicted"][:, 0])
            points += [spec.point] * len(g["predicted"])
    if known:
        names, pairs = known
        socket = np.array([names.index(p) for p in points])
        for d in V.distance_errors(V.socket_centres(np.vstack(balls), socket), pairs):
            dist_rows.append({"dataset": name, "model": rec.label, "validation": entry,
                              "point_a": names[d["a"]], "point_b": names[d["b"]],
                              **{k: d[k] for k in ("known", "predicted", "error")}})
    rs = V.error_stats(np.concatenate(rot_errs))
    stats = score_stats(np.concatenate(errs), np.concatenate(outs) if rec.joint_range else None, np.concatenate(sigs))
    optional = ("outside_share", "rms_inside", "rms_outside", "sigma_rms")     # NaN where not known
    return {"dataset": name, "model": rec.label, "validation": entry,
            **{k: v for k, v in stats.items() if k not in optional},
            "rot_mean": rs["mean"], "rot_max": rs["max"], "rot_rms": rs["rms"],
            **{k: stats.get(k, float("nan")) for k in optional}}


def validate(ctx, task, *upstream):
    """Every model of this dataset (or the nominal) on every available validation set.
    ``upstream``: the records of the identify task (absent for the nominal) and of the
    validation sessions' last stages."""
    cat = ctx.catalog
    name = task.params["dataset"]
    scope = Scope.from_params(task.params)
    if name == "nominal":
        # the nominal DH base is not known in the marker base frame (offset b, joint-1 axis):
        # it is scored after the best rigid registration of its base on each mocap set
        models = [NOMINAL]
    else:
        ident = next(u for u in upstream if u["key"].startswith(f"dataset/{name}/"))
        models = records(ident["payload"]["models"])
    failed_sessions = {u["key"].split("/")[1]: u.get("error", "") for u in upstream
                       if u["key"].startswith("session/") and u["status"] in ("failed", "skipped")}
    unavailable = {}
    rows, samples, dist_rows, scored = [], [], [], []
    for entry in scope.validation:
        sessions = scope.validation_sessions(entry)
        broken = [s for s in sessions if s in failed_sessions]
        if broken:
            unavailable[entry] = f"session '{broken[0]}' failed: {failed_sessions[broken[0]]}"
            continue
        known = _entry_distances(cat, scope, entry)
        for rec in models:
            rows.append(_score(cat, name, rec, entry, sessions, known, samples, dist_rows, scored))
    dist_file = cat.results_file(f"{name}_distances")
    if dist_rows:
        write_parquet(pd.DataFrame(dist_rows), dist_file, units={"known": "m", "predicted": "m", "error": "m"},
                      dataset=name)
    else:
        dist_file.unlink(missing_ok=True)
    columns = ["dataset", "model", "validation", "session", "sample", "point", "error",
               "px", "py", "pz", "tx", "ty", "tz", "rot_error", "outside_joints", "sigma"]
    write_parquet(pd.concat(samples, ignore_index=True) if samples else pd.DataFrame(columns=columns),
                  cat.results_file(f"{name}_errors"), units=ERROR_UNITS, dataset=name)
    write_parquet(pd.DataFrame(scored, columns=["dataset", "model", "validation", "session", "T_world_base",
                                                "tool_points"]),
                  cat.results_file(f"{name}_scored_models"), units={"T_world_base": "m | 1 (row-major 4×4)",
                                                                    "tool_points": "m (k×3, row-major)"},
                  dataset=name)
    write_parquet(pd.DataFrame(rows) if rows else pd.DataFrame(columns=STATS_COLUMNS),
                  cat.results_file(f"{name}_validation"), units=STATS_UNITS, dataset=name)
    return {"dataset": name, "stats": rows, "models": [m.to_dict() for m in models], "distances": dist_rows,
            "unavailable": unavailable}
