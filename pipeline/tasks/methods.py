"""The one registry of identification methods (``datasets.<name>.method`` in pipeline.yaml).

Every method is an adapter with the same interface: ``fit(catalog, name, spec, root)`` returns a
list of :class:`Fitted` (one per model: ``pooled`` and, with ``repeat_by``, ``rep<k>``), each
carrying the model, its parameter table and its :class:`~pipeline.tasks.records.ModelRecord`.
The identify task (:mod:`pipeline.tasks.identify`) exports them all the same way. A method that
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

from pipeline.errors import InputError
from pipeline.identify.degeneracy import degeneracy_warnings
from pipeline.identify.least_squares import Measurements, fit_nominal_mean, identify, prior_sigmas
from pipeline.identify.pso import identify_pso
from pipeline.identify.sampling import spread_samples
from pipeline.kinematics.model import RobotModel
from pipeline.tasks import data as D
from pipeline.tasks.records import ModelRecord
from pipeline.tasks.sessions import load_session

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


def _estimate(kind: str, start: RobotModel, meas: Measurements, spec, identify_base: bool):
    kw = {"fix": _fix(spec), "identify_base": identify_base, "rtol": spec.rtol}
    if kind == "pso":
        return identify_pso(start, meas, **kw)
    if kind == "nominal_mean":
        return fit_nominal_mean(start, meas, loss=spec.loss, **kw)
    prior = prior_sigmas(start, **spec.prior.model_dump()) if spec.prior else None
    return identify(start, meas, loss=spec.loss, prior=prior, **kw)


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
    return start, Measurements(q, points=pts), frame, groups


def fit_least_squares(catalog, name: str, spec, root=None) -> list[Fitted]:
    """closed_chain, closed_chain_nominal_mean, pso, mocap (METHOD.md §5)."""
    method = spec.method
    closed = METHODS[method].closed_chain
    start, meas, frame, groups = _measurements(catalog, name, spec, closed)
    budget = spec.max_samples or DEFAULT_MAX_SAMPLES.get(method, 3000)
    out = []
    for label, mask in groups:
        sub = meas if mask is None else meas.subset(np.flatnonzero(mask))
        n_all = len(sub.q)
        idx = spread_samples(sub.q, budget, groups=sub.socket) if n_all > budget else np.arange(n_all)
        # mocap: the marker base frame is not exactly the DH base (b, the joint-1 axis), so the
        # six base parameters are candidates; the rank analysis drops the redundant ones
        used = sub.subset(idx)
        res = _estimate(_ESTIMATORS[method], start, used, spec, identify_base=not closed)
        res.warnings += degeneracy_warnings(res, used, fix=_fix(spec), identify_base=not closed, rtol=spec.rtol)
        ident = res.identifiability
        prior = spec.prior.model_dump() if spec.prior else None
        record = ModelRecord(
            label=label, frame=frame, method=res.method, samples=int(len(idx)), samples_available=int(n_all),
            rms=float(res.rms), rms_start=float(res.rms_start), trusted=bool(res.trusted),
            warnings=tuple(res.warnings), rank=int(ident.rank), condition_number=float(ident.condition_number),
            fixed=dict(ident.fixed), free=tuple(res.free), correlation=tuple(map(tuple, np.asarray(res.correlation).tolist())),
            seconds=float(res.seconds),
            sockets=None if res.sockets is None else tuple(map(tuple, np.asarray(res.sockets).tolist())),
            socket_names=tuple(res.socket_names), tool_nominal=tuple(map(tuple, start.tool_points.tolist())),
            align=spec.validation_align, prior=prior, workspace_sigma=float(res.workspace_sigma),
            workspace_correction=float(res.workspace_correction))
        source = {"dataset": name, "method": res.method, "model": label, "sessions": list(spec.sessions),
                  "samples": int(len(idx)), "samples_available": int(n_all), "frame": frame,
                  "rank": ident.rank, "condition_number": float(ident.condition_number),
                  "rms_mm": res.rms * 1e3, "trusted": res.trusted, "warnings": res.warnings,
                  "workspace_sigma_mm": res.workspace_sigma * 1e3,
                  "workspace_correction_mm": res.workspace_correction * 1e3,
                  "tool_nominal": start.tool_points.tolist(), **({"prior": prior} if prior else {})}
        table = parameters_frame(name, label, res.start, res.model, res.std, res.free, ident.fixed)
        out.append(Fitted(label, res.model, table, record, dict(res.std), source))
    return out


# --------------------------------------------------------------------------- geometric
AXES_UNITS = {"residual_rms": "m", "tangential_rms": "m", "arc": "rad", "joint_range": "rad",
              "direction_std": "rad", "position_std": "m", "held_motion": "rad"}


def fit_geometric(catalog, name: str, spec, root=None) -> list[Fitted]:
    """Circle trajectories → axes → DH (METHOD.md §4)."""
    from pipeline.identify.geometric import identify_geometric
    from pipeline.tasks.sessions import session_model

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
                         axes=tuple(diag.rows()))
    source = {"dataset": name, "method": "geometric", "session": session, "trusted": trusted,
              "warnings": warn, "degenerate_rows": list(diag.degenerate), "frame": "base",
              "tool_nominal": start.tool_points.tolist()}
    return [Fitted("pooled", model, parameters_frame(name, "pooled", start, model), record, None, source,
                   {f"{name}_axes": (rows, AXES_UNITS)})]


# --------------------------------------------------------------------------- dualbase
def fit_dualbase(catalog, name: str, spec, root=None) -> list[Fitted]:
    """Dual-robot base calibration (METHOD.md §7): the app writes its own outputs."""
    from pipeline.apps.dualbase import run as dualbase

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
