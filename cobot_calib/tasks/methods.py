"""The one registry of identification methods (``datasets.<name>.method`` in pipeline.yaml).

Every method is an adapter with the same interface: ``fit(catalog, name, spec, root)`` returns a
list of :class:`Fitted` (one per model: ``pooled`` and, with ``repeat_by``, ``rep<k>``), each
carrying the model, its parameter table and its :class:`~cobot_calib.tasks.records.ModelRecord`.
The identify task (:mod:`cobot_calib.tasks.identify`) exports them all the same way. A method that
produces no robot model (``dualbase``) writes its own reports and returns no :class:`Fitted`.
Adding a method = one adapter function and one :data:`METHODS` entry.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from cobot_calib.config import Prior
from cobot_calib.errors import InputError
from cobot_calib.identify.degeneracy import degeneracy_warnings
from cobot_calib.identify.least_squares import Measurements, fit_nominal_mean, identify, prior_sigmas
from cobot_calib.identify.pso import identify_pso
from cobot_calib.identify.sampling import spread_samples
from cobot_calib.identify.selection import cross_validate
from cobot_calib.identify.validation import training_range
from cobot_calib.kinematics.gravity import inertials_of
from cobot_calib.kinematics.model import RobotModel
from cobot_calib.tasks import data as D
from cobot_calib.tasks.records import ModelRecord
from cobot_calib.tasks.sessions import load_session

PARAMETER_UNITS = {"nominal": "m | rad", "identified": "m | rad", "delta": "m | rad", "std": "m | rad"}


@dataclass(frozen=True)
class Fitted:
    """One identified model, ready to export: ``record`` has every field but the file paths."""

    label: str
    model: RobotModel
    parameters: pd.DataFrame
    record: ModelRecord
    std: dict | None = None
    source: dict = field(default_factory=dict)
    tables: dict = field(default_factory=dict)     # extra results: name -> (DataFrame, units)


@dataclass(frozen=True)
class Method:
    name: str
    fit: Callable                     # fit(catalog, name, spec, root) -> list[Fitted]
    task: str = "identify"            # the task name: dataset/<name>/<task>
    validated: bool = True            # gets a validate task and a recording
    closed_chain: bool = False

    def inputs(self, catalog, spec) -> list[Path]:
        """Files the method reads besides the sessions (hashed into the fingerprint)."""
        if self.name != "dualbase":
            return []
        root = catalog.config.parent
        return [root / p for p in (spec.dualbase_config, spec.table) if p]

    def outputs(self, catalog, name: str, spec) -> list[Path]:
        if not self.validated:
            return [catalog.report_dir(name) / "report.md"]
        out = [catalog.report_dir(name) / "model.yaml", catalog.report_dir(name) / "model.urdf",
               catalog.results_file(f"{name}_parameters")]
        if self.name == "geometric":
            out.append(catalog.results_file(f"{name}_axes"))
        return out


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


# --------------------------------------------------------------------------- least squares family
DEFAULT_MAX_SAMPLES = {"closed_chain": 1500, "closed_chain_nominal_mean": 1500, "pso": 400, "mocap": 5000}
_ESTIMATORS = {"closed_chain": "ls", "mocap": "ls", "closed_chain_nominal_mean": "nominal_mean", "pso": "pso"}


def _fix(spec):
    return spec.fix if isinstance(spec.fix, dict) else tuple(spec.fix)


def _compliance(start: RobotModel, spec) -> dict:
    """``identify`` keywords of the dataset's ``compliance:`` (true: every joint; or joint
    names): the robot's own inertials (:func:`inertials_of`) and the joints."""
    if not spec.compliance:
        return {}
    try:
        inert = inertials_of(start)
    except ValueError as exc:
        raise InputError(str(exc), key="compliance",
                         expected="a robot with inertials (URDF <inertial>s, the joints' inertial: or "
                                  "the robot config's inertials:)") from None
    if spec.compliance is True:
        return {"compliance": inert}
    unknown = [j for j in spec.compliance if j not in start.joint_names]
    if unknown:
        raise InputError(f"compliance: unknown joints {unknown}", key="compliance",
                         expected=f"joint names among {list(start.joint_names)}")
    return {"compliance": inert, "compliance_joints": [start.joint_names.index(j) for j in spec.compliance]}


def _fix_list(fix) -> list[str]:
    return list(fix) if not isinstance(fix, dict) else list(fix)


def cv_ladder(start: RobotModel, spec) -> dict[str, dict]:
    """The candidates of ``select: cv`` (METHOD.md §5 "Model selection"), as :func:`identify`
    keywords: registration only (every DH parameter fixed), joint offsets (θ_i only), full
    geometry, full with a prior (the dataset's, else 1 mm / 0.1° and 0.2 mm / 0.02°), full with
    the evidence's prior (:mod:`cobot_calib.identify.evidence`), and — when the robot has
    inertials — the offsets, the full geometry and the full geometry with the evidence's prior,
    each with joint compliance (the dataset's ``compliance:`` joints, default all). The
    dataset's ``fix:`` holds in all."""
    names = start.parameter_names()
    base_fix = _fix_list(_fix(spec))
    dh = [n for n in names if n.rstrip("0123456789") in ("a", "d", "alpha", "theta")]
    not_theta = [n for n in dh if not n.startswith("theta")]

    def fixed(extra):
        return {"fix": list(dict.fromkeys(base_fix + extra))}

    ladder = {"registration only": fixed(dh), "joint offsets": fixed(not_theta), "full geometry": fixed([])}
    priors = ([spec.prior.model_dump()] if isinstance(spec.prior, Prior) else
              [{"length": 1e-3, "angle": np.radians(0.1)}, {"length": 2e-4, "angle": np.radians(0.02)}])
    for p in priors:
        label = f"full, prior {p['length'] * 1e3:g} mm / {np.degrees(p['angle']):.3g}°"
        ladder[label] = {**fixed([]), "prior": prior_sigmas(start, **p)}
    ladder["full geometry, prior from the evidence"] = {**fixed([]), "prior": "evidence"}
    try:
        comp = _compliance(start, spec.model_copy(update={"compliance": spec.compliance or True}))
    except InputError:
        comp = {}
    if comp:
        ladder["joint offsets + compliance"] = {**fixed(not_theta), **comp}
        ladder["full geometry + compliance"] = {**fixed([]), **comp}
        ladder["full geometry + compliance, prior from the evidence"] = {**fixed([]), "prior": "evidence", **comp}
    return ladder


def prior_record(res, spec) -> dict | None:
    """What the model's prior was, for its record and report: the dataset's ``prior:``, the
    evidence's 1σ per group (``from: evidence``), or the prior of the ``select: cv`` winner."""
    if res.prior_groups:
        return {"from": "evidence", **{g: float(v) for g, v in res.prior_groups.items()}}
    if not res.prior:
        return None
    if isinstance(spec.prior, Prior) and spec.select is None:
        return spec.prior.model_dump()
    kinds = {nm.rstrip("0123456789"): v for nm, v in res.prior.items()}      # a select: cv candidate's
    return {"length": float(kinds.get("a", kinds.get("d", np.nan))),
            "angle": float(kinds.get("alpha", kinds.get("theta", np.nan))),
            "tool": next((float(v) for nm, v in res.prior.items() if nm.startswith("tool")), None)}


def _estimate(kind: str, start: RobotModel, meas: Measurements, spec, identify_base: bool, options=None):
    kw = {"fix": _fix(spec), "identify_base": identify_base, "rtol": spec.rtol}
    if meas.rotations is not None and kind not in ("pso", "nominal_mean"):
        kw["rotation_sigma"] = spec.orientation_sigma
    if kind == "pso":
        return identify_pso(start, meas, **kw)
    if kind == "nominal_mean":
        return fit_nominal_mean(start, meas, loss=spec.loss, **kw)
    if options is not None:                       # a select: cv candidate (fix and prior its own)
        return identify(start, meas, loss=spec.loss, **{**kw, **options})
    prior = (spec.prior if spec.prior == "evidence" else
             prior_sigmas(start, **spec.prior.model_dump()) if spec.prior else None)
    return identify(start, meas, loss=spec.loss, prior=prior, **kw, **_compliance(start, spec))


def cv_groups(meas: Measurements) -> np.ndarray:
    """Fold groups of ``select: cv``: a closed chain's sockets (a socket never split), a mocap
    set's rows (each row is one static window / posture, never split)."""
    return np.asarray(meas.socket) if meas.kind == "closed_chain" else np.arange(len(meas.q))


def _select(start: RobotModel, meas: Measurements, spec, identify_base: bool):
    """``select: cv``: grouped K-fold CV of :func:`cv_ladder` on the training data; the winner
    refitted on all of it. Returns (result, options of the winner, the selection record)."""
    groups = cv_groups(meas)
    k = min(spec.cv_folds, len(np.unique(groups)))
    if k < 2:
        raise InputError(f"select: cv needs at least 2 groups (sockets / postures), the data have {k}",
                         key="select", expected="more sockets or postures, or no select")
    ladder = cv_ladder(start, spec)
    sel = cross_validate(start, meas, ladder, groups, k=k,
                         common={"identify_base": identify_base, "rtol": spec.rtol, "loss": spec.loss,
                                 **({"rotation_sigma": spec.orientation_sigma} if meas.rotations is not None else {})})
    def finite(v):
        return float(v) if np.isfinite(v) else None

    table = [{"candidate": r["candidate"], "cv_rms": finite(r["cv_rms"]), "failed_folds": int(r["failed_folds"]),
              "fold_rms": [finite(v) for v in r["fold_rms"]]} for r in sel.table]
    ranked = sorted(table, key=lambda r: np.inf if r["cv_rms"] is None else r["cv_rms"])
    runner = ranked[1] if len(ranked) > 1 else None
    why = (f"lowest {k}-fold CV RMS over {sel.groups} groups: {ranked[0]['cv_rms'] * 1e3:.3f} mm"
           + (f" vs {runner['cv_rms'] * 1e3:.3f} mm for '{runner['candidate']}'"
              if runner and runner["cv_rms"] is not None else ""))
    record = {"best": sel.best, "folds": k, "groups": int(sel.groups), "reason": why,
              "grouped_by": "socket" if meas.kind == "closed_chain" else "posture", "table": table}
    return sel.model, ladder[sel.best], record


def _measurements(catalog, name: str, spec, closed: bool):
    """(start model, measurements, frame, groups) of an optimisation dataset."""
    sessions = list(spec.sessions)
    start = D.start_model(catalog, sessions)
    groups: list[tuple[str, np.ndarray | None]] = [("pooled", None)]
    if closed:
        q, socket, names, reps = D.sphere_data(catalog, sessions)
        dist = D.known_distances(catalog, name, [d.model_dump() for d in spec.distances], names)
        meas = Measurements(q, socket=socket, socket_names=names, distances=dist)
        if spec.repeat_by == "repetition":
            groups += [(f"rep{r}", reps == r) for r in sorted({r for r in reps if r is not None})]
        return start, meas, "socket", groups
    kinds = {load_session(catalog, s).kind for s in sessions}
    frame = "base"
    if kinds == {"static"}:
        q, pts, frame = D.static_data(catalog, sessions)
    else:
        q, pts = D.mocap_static_windows(catalog, sessions)
    if start.n_tool_points != pts.shape[1]:
        start = start.with_tool_points(np.resize(start.tool_points, (pts.shape[1], 3)))
    rotations = _window_rotations(catalog, sessions) if getattr(spec, "orientation", False) else None
    return start, Measurements(q, points=pts, rotations=rotations), frame, groups


def _window_rotations(catalog, sessions: list[str]) -> np.ndarray:
    """The tool rigid body's rotation per static window of every session (``orientation:
    true``, e_R [4.4]), in the order of :func:`cobot_calib.tasks.data.mocap_static_windows`."""
    from cobot_calib.tasks.validate import window_rotations

    out = []
    for s in sessions:
        R = window_rotations(catalog, s) if load_session(catalog, s).kind != "static" else None
        if R is None:
            raise InputError(f"session '{s}' has no tool orientation (a tool rigid body, mocap.tool_body)",
                             file=catalog.session_yaml(s), key="orientation",
                             expected="mocap sessions with a tool rigid body, or orientation: false")
        out.append(R)
    return np.concatenate(out)


def fit_least_squares(catalog, name: str, spec, root=None) -> list[Fitted]:
    """closed_chain, closed_chain_nominal_mean, pso, mocap (METHOD.md §5)."""
    method = spec.method
    closed = METHODS[method].closed_chain
    start, meas, frame, groups = _measurements(catalog, name, spec, closed)
    budget = spec.max_samples or DEFAULT_MAX_SAMPLES.get(method, 3000)
    out = []
    chosen, selection = None, None
    for label, mask in groups:
        sub = meas if mask is None else meas.subset(np.flatnonzero(mask))
        n_all = len(sub.q)
        idx = spread_samples(sub.q, budget, groups=sub.socket) if n_all > budget else np.arange(n_all)
        # mocap: the marker base frame is not exactly the DH base (b, the joint-1 axis), so the
        # six base parameters are candidates; the rank analysis drops the redundant ones
        used = sub.subset(idx)
        if spec.select == "cv" and _ESTIMATORS[method] == "ls" and chosen is None:
            # the pooled model chooses (training data only); repetitions reuse its choice
            res, chosen, selection = _select(start, used, spec, identify_base=not closed)
        else:
            res = _estimate(_ESTIMATORS[method], start, used, spec, identify_base=not closed, options=chosen)
        res.warnings += degeneracy_warnings(res, used, fix=_fix(spec), identify_base=not closed, rtol=spec.rtol)
        ident = res.identifiability
        prior = prior_record(res, spec)
        record = ModelRecord(
            label=label, frame=frame, method=res.method, samples=int(len(idx)), samples_available=int(n_all),
            rms=float(res.rms), rms_start=float(res.rms_start), trusted=bool(res.trusted),
            warnings=tuple(res.warnings), rank=int(ident.rank), condition_number=float(ident.condition_number),
            fixed=dict(ident.fixed), free=tuple(res.free), correlation=tuple(map(tuple, np.asarray(res.correlation).tolist())),
            seconds=float(res.seconds),
            sockets=None if res.sockets is None else tuple(map(tuple, np.asarray(res.sockets).tolist())),
            socket_names=tuple(res.socket_names), tool_nominal=tuple(map(tuple, start.tool_points.tolist())),
            align=spec.validation_align, prior=prior, workspace_sigma=float(res.workspace_sigma),
            workspace_correction=float(res.workspace_correction), start_from=str(res.start_from),
            compliance=None if res.compliance is None else [float(v) for v in res.compliance],
            compliance_std=None if res.compliance_std is None else
            [None if not np.isfinite(v) else float(v) for v in res.compliance_std],
            selection=selection if label == "pooled" else None, joint_range=_joint_range(used.q),
            free_std=tuple(float(v) for v in res.free_std()))
        std = dict(res.std)
        if res.compliance_std is not None:
            std.update({f"c{i + 1}": (float(v) if np.isfinite(v) else None) for i, v in enumerate(res.compliance_std)})
        source = {"dataset": name, "method": res.method, "model": label, "sessions": list(spec.sessions),
                  "samples": int(len(idx)), "samples_available": int(n_all), "frame": frame,
                  "rank": ident.rank, "condition_number": float(ident.condition_number),
                  "rms_mm": res.rms * 1e3, "trusted": res.trusted, "warnings": res.warnings,
                  "workspace_sigma_mm": res.workspace_sigma * 1e3,
                  "workspace_correction_mm": res.workspace_correction * 1e3,
                  "tool_nominal": start.tool_points.tolist(), "start_from": str(res.start_from),
                  **({"prior": prior} if prior else {}),
                  **({"compliance": {"joints": [start.joint_names[j] for j in range(start.n_joints)
                                                if np.isfinite(res.compliance_std[j])],
                                     "units": "rad/N·m (m/N prismatic); q_eff = q + c·τ(q)"}}
                     if res.compliance is not None else {}),
                  **({"selection": {k: v for k, v in selection.items()}} if selection and label == "pooled" else {}),
                  "joint_range": _joint_range_yaml(record.joint_range),
                  "covariance": _covariance_yaml(record)}
        table = parameters_frame(name, label, res.start, res.model, res.std, res.free, ident.fixed)
        out.append(Fitted(label, res.model, table, record, std, source))
    return out


def _joint_range(q: np.ndarray) -> tuple:
    """The training configurations' range per joint, as the model record carries it."""
    return tuple(map(tuple, training_range(q).tolist()))


def _joint_range_yaml(joint_range: tuple) -> dict:
    """``model.yaml``'s ``source.joint_range``: the domain the calibration saw (validation
    counts the postures beyond it, METHOD.md §6)."""
    lo, hi = np.asarray(joint_range, float).T
    return {"min": lo.tolist(), "max": hi.tolist(), "units": "rad (m prismatic)"}


def _covariance_yaml(record: ModelRecord) -> dict:
    """``model.yaml``'s ``source.covariance``: the posterior covariance of the free parameters as
    their names, 1σ (SI; null where unknown) and correlation matrix — what a consumer needs to
    propagate the model's uncertainty to any posture (``pipeline evaluate``,
    :func:`cobot_calib.api.prediction_sigmas`)."""
    return {"parameters": list(record.free),
            "std": [None if not np.isfinite(v) else float(v) for v in record.free_std],
            "correlation": [[float(v) for v in row] for row in record.correlation]}


# --------------------------------------------------------------------------- geometric
AXES_UNITS = {"residual_rms": "m", "tangential_rms": "m", "arc": "rad", "joint_range": "rad",
              "direction_std": "rad", "position_std": "m", "held_motion": "rad"}


def fit_geometric(catalog, name: str, spec, root=None) -> list[Fitted]:
    """Circle trajectories → axes → DH (METHOD.md §4)."""
    from cobot_calib.identify.geometric import identify_geometric
    from cobot_calib.tasks.sessions import session_model

    if len(spec.sessions) != 1:
        raise InputError(f"a geometric dataset takes exactly one C session, got {len(spec.sessions)}",
                         file=catalog.config, key=f"datasets.{name}.sessions")
    session = spec.sessions[0]
    sspec = load_session(catalog, session)
    if sspec.kind != "circle":
        raise InputError(f"session '{session}' is kind '{sspec.kind}'", file=catalog.session_yaml(session),
                         key="kind", expected="'circle' for the geometric method")
    start = session_model(sspec)
    segments = D.geometric_segments(catalog, session)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model, diag = identify_geometric(segments, start)
    msgs = sorted({str(w.message) for w in caught})
    rows = pd.DataFrame(diag.rows())
    rows["flags"] = rows["flags"].map(lambda f: ", ".join(f))
    trusted = bool(diag.ok)
    warn = [("untrusted: " if not trusted and i == 0 else "") + f"{k}: {v}" for i, (k, v) in enumerate(diag.flags.items())]
    n = int(sum(len(s.q) for s in segments))
    tool = tuple(map(tuple, start.tool_points.tolist()))
    record = ModelRecord(label="pooled", frame="base", method="geometric", samples=n, samples_available=n,
                         rms=float(np.nanmean(diag.tool_point_rms)), trusted=trusted,
                         warnings=tuple(warn + msgs[:5]), tool_nominal=tool, align=spec.validation_align,
                         axes=tuple(diag.rows()), joint_range=_joint_range(np.vstack([s.q for s in segments])))
    source = {"dataset": name, "method": "geometric", "session": session, "trusted": trusted,
              "warnings": warn, "degenerate_rows": list(diag.degenerate), "frame": "base",
              "tool_nominal": start.tool_points.tolist(), "joint_range": _joint_range_yaml(record.joint_range)}
    return [Fitted("pooled", model, parameters_frame(name, "pooled", start, model), record, None, source,
                   {f"{name}_axes": (rows, AXES_UNITS)})]


# --------------------------------------------------------------------------- dualbase
def fit_dualbase(catalog, name: str, spec, root=None) -> list[Fitted]:
    """Dual-robot base calibration (METHOD.md §7): the app writes its own outputs."""
    from cobot_calib.apps.dualbase import run as dualbase

    root = Path(root) if root is not None else catalog.config.parent
    if not spec.dualbase_config:
        raise InputError("a dualbase dataset needs 'dualbase_config'", file=catalog.config,
                         key=f"datasets.{name}.dualbase_config")
    table = (root / spec.table) if spec.table else None
    dualbase.run(root / spec.dualbase_config, table, catalog.processed / name, catalog.report_dir(name))
    return []


METHODS: dict[str, Method] = {
    "closed_chain": Method("closed_chain", fit_least_squares, closed_chain=True),
    "closed_chain_nominal_mean": Method("closed_chain_nominal_mean", fit_least_squares, closed_chain=True),
    "pso": Method("pso", fit_least_squares, closed_chain=True),
    "mocap": Method("mocap", fit_least_squares),
    "geometric": Method("geometric", fit_geometric),
    "dualbase": Method("dualbase", fit_dualbase, task="dualbase", validated=False),
}


def get(name: str) -> Method:
    if name not in METHODS:
        raise InputError(f"unknown method '{name}'", key="method", expected=f"one of {sorted(METHODS)}")
    return METHODS[name]
