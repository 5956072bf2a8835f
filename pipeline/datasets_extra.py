"""Dataset tasks of the methods that are not least squares: ``geometric`` (circle trajectories,
METHOD.md §4) and ``dualbase`` (three-point wire-sensor base calibration, METHOD.md §7)."""
from __future__ import annotations

import warnings

import numpy as np
import pandas as pd

from pipeline import datasets as D
from pipeline.dag import Task
from pipeline.errors import InputError
from pipeline.io.parquet import read_parquet, write_parquet
from pipeline.io.models import export_model
from pipeline.stages.session import load_session, session_model


def geometric_segments(catalog, session: str):
    """Joint segments of a C session: tool points in the base frame (per-sample base) and the
    joint angles resampled at the mocap times, cut by the segmentation stage."""
    from pipeline.identify.geometric import JointSegment

    base, _ = read_parquet(catalog.stage_file(session, "base"))
    seg, _ = read_parquet(catalog.stage_file(session, "segment"))
    qcols = [c for c in base.columns if c.startswith("q.")]
    pcols = [c for c in base.columns if c.startswith("p.")]
    q = base[qcols].to_numpy()
    p = base[pcols].to_numpy().reshape(len(base), -1, 3)
    out = []
    for _, r in seg.iterrows():
        sl = slice(int(r["start_index"]), int(r["end_index"]) + 1)
        out.append(JointSegment(int(r["joint"]), p[sl], q[sl]))
    return out


def identify_geometric_dataset(ctx, task, *upstream):
    from pipeline.identify.geometric import identify_geometric

    cat = ctx.catalog
    name = task.params["dataset"]
    spec = ctx.config.datasets[name]
    if len(spec.sessions) != 1:
        raise InputError(f"a geometric dataset takes exactly one C session, got {len(spec.sessions)}",
                         file=cat.config, key=f"datasets.{name}.sessions")
    session = spec.sessions[0]
    sspec = load_session(cat, session)
    if sspec.kind != "circle":
        raise InputError(f"session '{session}' is kind '{sspec.kind}'", file=cat.session_yaml(session),
                         key="kind", expected="'circle' for the geometric method")
    start = session_model(sspec)
    segments = geometric_segments(cat, session)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model, diag = identify_geometric(segments, start)
    msgs = sorted({str(w.message) for w in caught})
    rows = pd.DataFrame(diag.rows())
    rows["flags"] = rows["flags"].map(lambda f: ", ".join(f))
    write_parquet(rows, cat.results_file(f"{name}_axes"),
                  units={"residual_rms": "m", "tangential_rms": "m", "arc": "rad", "joint_range": "rad",
                         "direction_std": "rad", "position_std": "m", "held_motion": "rad"}, dataset=name)
    write_parquet(D.parameters_frame(name, "pooled", start, model), cat.results_file(f"{name}_parameters"),
                  units=D.PARAMETER_UNITS, dataset=name, method="geometric")
    trusted = diag.ok
    warn = [("untrusted: " if not trusted and i == 0 else "") + f"{k}: {v}" for i, (k, v) in enumerate(diag.flags.items())]
    source = {"dataset": name, "method": "geometric", "session": session, "trusted": trusted,
              "warnings": warn, "degenerate_rows": list(diag.degenerate), "frame": "base",
              "tool_nominal": start.tool_points.tolist()}
    y, u = export_model(model, cat.report_dir(name), source=source)
    return {"dataset": name, "method": "geometric", "models": [{
        "label": "pooled", "model_yaml": str(y), "model_urdf": str(u), "frame": "base",
        "samples": int(sum(len(s.q) for s in segments)), "samples_available": int(sum(len(s.q) for s in segments)),
        "rms": float(np.nanmean(diag.tool_point_rms)), "rms_start": float("nan"), "trusted": trusted,
        "warnings": warn + msgs[:5], "rank": None, "condition_number": float("nan"), "fixed": {},
        "seconds": 0.0, "method": "geometric", "sockets": None, "socket_names": [],
        "correlation": [], "free": [], "tool_nominal": start.tool_points.tolist(),
        "axes": diag.rows()}]}


def run_dualbase(ctx, task, *upstream):
    from pipeline import dualbase

    cat = ctx.catalog
    name = task.params["dataset"]
    spec = ctx.config.datasets[name]
    root = cat.config.parent
    cfg = (root / spec.dualbase_config) if spec.dualbase_config else None
    if cfg is None:
        raise InputError("a dualbase dataset needs 'dualbase_config'", file=cat.config,
                         key=f"datasets.{name}.dualbase_config")
    table = (root / spec.table) if spec.table else None
    out = dualbase.run(cfg, table, cat.processed / name, cat.report_dir(name))
    return {"dataset": name, "method": "dualbase", "summary": dualbase.summary_text(out)}


def tasks(ctx, name: str, spec, last: dict[str, str], val_deps: list[str]) -> dict[str, Task]:
    cat = ctx.catalog
    if spec.method == "dualbase":
        root = cat.config.parent
        inputs = [root / p for p in (spec.dualbase_config, spec.table) if p]
        k = f"dataset/{name}/dualbase"
        return {k: Task(k, run_dualbase, [], inputs, {"dataset": name, "spec": spec.model_dump()},
                        [cat.report_dir(name) / "report.md"], "dataset")}
    ik = f"dataset/{name}/identify"
    vk = f"dataset/{name}/validate"
    return {
        ik: Task(ik, identify_geometric_dataset, [last[s] for s in spec.sessions], [cat.config],
                 {"dataset": name, "spec": spec.model_dump()}, D.dataset_report_outputs(cat, name, spec), "dataset"),
        vk: Task(vk, D.validate, [ik] + val_deps, [], {"dataset": name, **D.validate_params(ctx.config)},
                 [cat.results_file(f"{name}_validation")], "validation"),
    }
