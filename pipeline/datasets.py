"""Dataset tasks (the shell around :mod:`pipeline.identify`): gather the sessions of a dataset,
identify one model per repetition plus the pooled one, export them, and validate every model on
every validation set (METHOD.md §5–§6, DESIGN.md §5–§6)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.errors import InputError
from pipeline.identify import validation as V
from pipeline.identify.least_squares import Measurements, fit_nominal_mean, identify, prior_sigmas
from pipeline.identify.pso import identify_pso
from pipeline.identify.sampling import spread_samples
from pipeline.io.parquet import read_parquet, write_parquet
from pipeline.io.models import export_model, load_model
from pipeline.kinematics.model import RobotModel
from pipeline.stages.session import load_session, read_joints_table, read_static_table, session_model

CLOSED_CHAIN = ("closed_chain", "closed_chain_nominal_mean", "pso")
DEFAULT_MAX_SAMPLES = {"closed_chain": 1500, "closed_chain_nominal_mean": 1500, "pso": 400, "mocap": 5000}


# --------------------------------------------------------------------------- data assembly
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


def known_distances(catalog, name: str, spec, names: tuple[str, ...]) -> tuple[tuple[int, int, float], ...]:
    """The dataset's ``distances:`` as ``(socket a, socket b, metres)`` over the socket order
    ``names`` of :func:`sphere_data`."""
    index = {nm: i for i, nm in enumerate(names)}
    out = []
    for dd in spec.distances:
        if dd.points[0] not in index or dd.points[1] not in index:
            raise InputError(f"distance between {list(dd.points)} names a point without sessions",
                             file=catalog.config, key=f"datasets.{name}.distances",
                             expected=f"points among {list(names)}")
        out.append((index[dd.points[0]], index[dd.points[1]], dd.value))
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
        qcols = [c for c in df.columns if c.startswith("q.")]
        pcols = [c for c in df.columns if c.startswith("p.")]
        qs.append(df[qcols].to_numpy())
        ps.append(df[pcols].to_numpy().reshape(len(df), -1, 3))
    return np.vstack(qs), np.concatenate(ps)


def start_model(catalog, sessions: list[str]) -> RobotModel:
    """The nominal model an identification starts from: the first session's robot and tool
    (the session's robot wins over the config's: it is what was recorded)."""
    return session_model(load_session(catalog, sessions[0]))


# --------------------------------------------------------------------------- identification
def _run_method(method: str, start: RobotModel, meas: Measurements, spec, identify_base: bool):
    kw = {"fix": spec.fix if isinstance(spec.fix, dict) else tuple(spec.fix), "identify_base": identify_base,
          "rtol": spec.rtol}
    prior = prior_sigmas(start, **spec.prior.model_dump()) if spec.prior else None
    if method == "closed_chain":
        return identify(start, meas, loss=spec.loss, prior=prior, **kw)
    if method == "closed_chain_nominal_mean":
        return fit_nominal_mean(start, meas, loss=spec.loss, **kw)
    if method == "pso":
        return identify_pso(start, meas, **kw)
    if method == "mocap":
        return identify(start, meas, loss=spec.loss, prior=prior, **kw)
    raise InputError(f"method '{method}' is not an optimisation method")


PARAMETER_UNITS = {"nominal": "m | rad", "identified": "m | rad", "delta": "m | rad", "std": "m | rad"}


def parameters_frame(dataset: str, label: str, start: RobotModel, model: RobotModel, std: dict | None = None,
                     free: list[str] | None = None, fixed: dict[str, str] | None = None) -> pd.DataFrame:
    """One row per model parameter: nominal, identified, Δ, 1σ, identified/fixed and why
    (``free`` None: every parameter was identified)."""
    names = start.parameter_names()
    x0, x1 = start.parameter_vector(), model.parameter_vector()
    std, fixed = std or {}, fixed or {}
    return pd.DataFrame({"dataset": dataset, "model": label, "parameter": names, "nominal": x0,
                         "identified": x1, "delta": x1 - x0, "std": [std.get(nm) for nm in names],
                         "status": ["identified" if free is None or nm in free else "fixed" for nm in names],
                         "reason": [fixed.get(nm, "") for nm in names]})


def identify_dataset(ctx, task, *upstream):
    """Identify the dataset's model(s); write model.yaml/model.urdf and the parameter table."""
    cat = ctx.catalog
    name = task.params["dataset"]
    spec = ctx.config.datasets[name]
    method = spec.method
    sessions = list(spec.sessions)
    start = start_model(cat, sessions)
    kinds = {load_session(cat, s).kind for s in sessions}
    groups: list[tuple[str, np.ndarray | None]] = [("pooled", None)]
    frame = "base"
    if method in CLOSED_CHAIN:
        q, socket, names, reps = sphere_data(cat, sessions)
        meas = Measurements(q, socket=socket, socket_names=names, distances=known_distances(cat, name, spec, names))
        frame = "socket"
        if spec.repeat_by == "repetition":
            for r in sorted({r for r in reps if r is not None}):
                groups.append((f"rep{r}", reps == r))
    elif method == "mocap":
        if kinds == {"static"}:
            q, pts, frame = static_data(cat, sessions)
        else:
            q, pts = mocap_static_windows(cat, sessions)
        if start.n_tool_points != pts.shape[1]:
            start = start.with_tool_points(np.resize(start.tool_points, (pts.shape[1], 3)))
        meas = Measurements(q, points=pts)
    else:
        raise InputError(f"method '{method}' is not handled here", key=f"datasets.{name}.method")
    budget = spec.max_samples or DEFAULT_MAX_SAMPLES.get(method, 3000)
    models, tables = [], []
    for label, mask in groups:
        sub = meas if mask is None else meas.subset(np.flatnonzero(mask))
        n_all = len(sub.q)
        idx = spread_samples(sub.q, budget, groups=sub.socket) if n_all > budget else np.arange(n_all)
        # mocap: the marker base frame is not exactly the DH base (b, the joint-1 axis), so the
        # six base parameters are candidates; the rank analysis drops the redundant ones
        res = _run_method(method, start, sub.subset(idx), spec, identify_base=(method in ("mocap",)))
        out_dir = cat.report_dir(name) if label == "pooled" else cat.report_dir(name) / label
        std = {k: v for k, v in res.std.items()}
        source = {"dataset": name, "method": res.method, "model": label, "sessions": sessions,
                  "samples": int(len(idx)), "samples_available": int(n_all), "frame": frame,
                  "rank": res.identifiability.rank,
                  "condition_number": float(res.identifiability.condition_number),
                  "rms_mm": res.rms * 1e3, "trusted": res.trusted, "warnings": res.warnings,
                  "workspace_sigma_mm": res.workspace_sigma * 1e3, "workspace_correction_mm": res.workspace_correction * 1e3,
                  "tool_nominal": start.tool_points.tolist(),
                  **({"prior": spec.prior.model_dump()} if spec.prior else {})}
        y, u = export_model(res.model, out_dir, std=std, source=source)
        tables.append(parameters_frame(name, label, res.start, res.model, res.std, res.free, res.identifiability.fixed))
        models.append({"label": label, "model_yaml": str(y), "model_urdf": str(u), "frame": frame,
                       "samples": int(len(idx)), "samples_available": int(n_all), "rms": res.rms,
                       "rms_start": res.rms_start, "trusted": res.trusted, "warnings": res.warnings,
                       "rank": res.identifiability.rank, "condition_number": res.identifiability.condition_number,
                       "fixed": res.identifiability.fixed, "seconds": res.seconds, "method": res.method,
                       "sockets": None if res.sockets is None else np.asarray(res.sockets).tolist(),
                       "socket_names": list(res.socket_names),
                       "correlation": np.asarray(res.correlation).tolist(), "free": res.free,
                       "tool_nominal": start.tool_points.tolist(), "align": spec.validation_align,
                       "prior": spec.prior.model_dump() if spec.prior else None,
                       "workspace_sigma": res.workspace_sigma, "workspace_correction": res.workspace_correction})
    write_parquet(pd.concat(tables, ignore_index=True), cat.results_file(f"{name}_parameters"),
                  units=PARAMETER_UNITS, dataset=name, method=method)
    return {"dataset": name, "method": method, "models": models, "start_yaml": None}


# --------------------------------------------------------------------------- validation
def validation_sessions(ctx, entry: str) -> list[str]:
    if entry in ctx.config.datasets:
        return list(ctx.config.datasets[entry].sessions)
    return [entry]


def _with_session_tool(model: RobotModel, session_tool: np.ndarray, tool_nominal) -> tuple[RobotModel, bool]:
    """The model's identified tool points when they calibrate the tool this session used (same
    nominal tool); else the session's nominal tool points and ``True`` (another tool: marker
    body vs ball — its offset is unknown to the model and is fitted on mocap data)."""
    if tool_nominal is not None and np.shape(tool_nominal) == session_tool.shape \
            and np.allclose(tool_nominal, session_tool, atol=1e-9):
        return model, False
    return model.with_tool_points(session_tool), True


def validation_points(catalog, model: RobotModel, session: str, model_frame: str, tool_nominal=None,
                      align: str = "auto", session_tool: np.ndarray | None = None) -> dict:
    """What a validation compares on one session: ``q`` ``(N, n)``, ``predicted`` and
    ``target`` ``(N, k, 3)`` and the ``model`` that predicted them.

    Sphere sessions: the target is the socket centre, the mean of the predictions. Mocap and
    static sessions: the measured points, predicted by the model validation scores —
    ``align``: ``auto`` re-registers the model's base to the data (6 dof rigid fit) when the
    data's frame is not the model's (a closed-chain model on mocap data, or a ``frame: world``
    table); ``never`` uses the model's own ``T_world_base`` (held-out data in the training
    world frame); ``always`` re-registers. A model calibrated with another tool also gets this
    session's tool offset fitted (3 per point): the score is the robot's. ``session_tool``: the
    session's nominal tool points, when the caller has them already."""
    spec = load_session(catalog, session)
    tool = session_model(spec).tool_points if session_tool is None else session_tool
    m, other_tool = _with_session_tool(model, tool, tool_nominal)
    if spec.kind == "sphere":
        _, q = read_joints_table(catalog, session)
        m = m.with_tool_points(m.tool_points[:1])
        pred = V.predicted_points(m, q)
        return {"q": q, "predicted": pred, "target": np.broadcast_to(pred.mean(axis=0), pred.shape), "model": m}
    if spec.kind == "static":
        q, pts, frame = read_static_table(catalog, session)
        if m.n_tool_points != pts.shape[1]:
            raise InputError(f"session has {pts.shape[1]} measured points but {m.n_tool_points} tool points",
                             file=catalog.session_yaml(session), key="tool",
                             expected="one tool point per measured point")
        auto = frame == "world" or model_frame != frame
    else:
        q, pts = mocap_static_windows(catalog, [session])
        auto = model_frame != "base"
    meas = np.asarray(pts, float).reshape(len(q), -1, 3)
    m = V.scored_model(m, q, meas, align=_align(align, auto), fit_tool=other_tool)
    return {"q": q, "predicted": V.predicted_points(m, q), "target": meas, "model": m}


def evaluate_on_session(catalog, model: RobotModel, session: str, model_frame: str,
                        tool_nominal=None, align: str = "auto") -> np.ndarray:
    """Per-sample position errors (m) of ``model`` on one recorded session
    (‖predicted − target‖ of :func:`validation_points`)."""
    g = validation_points(catalog, model, session, model_frame, tool_nominal, align)
    return np.linalg.norm(g["predicted"] - g["target"], axis=-1).ravel()


def _align(mode: str, auto: bool) -> bool:
    return {"never": False, "always": True}.get(mode, auto)


def validate_params(config) -> dict:
    """What a validate task's result depends on in the config: the validation sets and the
    known distances of those that are datasets (they are scored too)."""
    known = {e: [d.model_dump() for d in config.datasets[e].distances] for e in config.validation
             if e in config.datasets}
    return {"validation": list(config.validation), "distances": known}


def validate(ctx, task, *upstream):
    """Every model of this dataset (or the nominal) on every validation set."""
    cat = ctx.catalog
    name = task.params["dataset"]
    if name == "nominal":
        # the nominal DH base is not known in the marker base frame (offset b, joint-1 axis):
        # it is scored after the best rigid registration of its base on each mocap set
        models = [{"label": "nominal", "model_yaml": None, "frame": "nominal"}]
    else:
        models = upstream[0]["models"]
    rows, samples, dist_rows = [], [], []
    for entry in ctx.config.validation:
        known = _entry_distances(ctx, entry)
        for m in models:
            errs, balls, points = [], [], []
            for s in validation_sessions(ctx, entry):
                spec = load_session(cat, s)
                model = load_model(m["model_yaml"]) if m["model_yaml"] else session_model(spec)
                g = validation_points(cat, model, s, m["frame"], m.get("tool_nominal"), m.get("align", "auto"))
                e = np.linalg.norm(g["predicted"] - g["target"], axis=-1).ravel()
                errs.append(e)
                samples.append(pd.DataFrame({"dataset": name, "model": m["label"], "validation": entry,
                                             "session": s, "sample": np.arange(len(e)), "error": e}))
                if known:
                    balls.append(g["predicted"][:, 0])
                    points += [spec.point] * len(e)
            st = V.error_stats(np.concatenate(errs))
            rows.append({"dataset": name, "model": m["label"], "validation": entry, **st})
            if known:
                names, pairs = known
                socket = np.array([names.index(p) for p in points])
                for d in V.distance_errors(V.socket_centres(np.vstack(balls), socket), pairs):
                    dist_rows.append({"dataset": name, "model": m["label"], "validation": entry,
                                      "point_a": names[d["a"]], "point_b": names[d["b"]],
                                      **{k: d[k] for k in ("known", "predicted", "error")}})
    if dist_rows:
        write_parquet(pd.DataFrame(dist_rows), cat.results_file(f"{name}_distances"),
                      units={"known": "m", "predicted": "m", "error": "m"}, dataset=name)
    stats = pd.DataFrame(rows)
    write_parquet(pd.concat(samples, ignore_index=True) if samples else pd.DataFrame(),
                  cat.results_file(f"{name}_errors"), units={"error": "m"}, dataset=name)
    write_parquet(stats, cat.results_file(f"{name}_validation"),
                  units={"mean": "m", "std": "m", "max": "m", "rms": "m"}, dataset=name)
    return {"dataset": name, "stats": rows, "models": models, "distances": dist_rows}


def _entry_distances(ctx, entry: str):
    """``(socket names, distance triples)`` of a validation entry that is a closed-chain dataset
    with known distances; ``None`` otherwise."""
    spec = ctx.config.datasets.get(entry)
    if spec is None or spec.method not in CLOSED_CHAIN or not spec.distances:
        return None
    names = tuple(dict.fromkeys(load_session(ctx.catalog, s).point for s in spec.sessions))   # sphere_data's order
    return list(names), known_distances(ctx.catalog, entry, spec, names)


def dataset_report_outputs(catalog, name: str, spec) -> list[Path]:
    return [catalog.report_dir(name) / "model.yaml", catalog.results_file(f"{name}_parameters")]
