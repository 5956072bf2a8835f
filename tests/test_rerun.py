"""Rerun recordings (``reports/rerun/<dataset>.rrd``): written by the DAG's report task on a
small simulated set, read back with rerun's own reader (``rerun.chunk.RrdReader``): entity
paths, row counts, values against ``processed/``; the mocap and GEO parts on synthetic stage
files where the mocap stages have not produced them."""
from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from cobot_calib import catalog as C
from cobot_calib.dag import graph, runner
from cobot_calib.tasks.scope import Scope
from cobot_calib.config import PipelineFile, load_yaml
from cobot_calib.io.parquet import read_parquet, write_parquet
from cobot_calib.kinematics import joint_axes, tool_points
from cobot_calib.io.models import load_model, write_model_yaml
from cobot_calib.report import rerun_rec as R
from cobot_calib.simulate.config import load_simulation_config
from cobot_calib.simulate.sessions import simulate_all
from synthetic import perturbed

ROOT = Path(__file__).resolve().parent.parent
SIM_CONFIG = C.packaged("simulation.yaml")
CONFIG = {"robot": "panda",
          "datasets": {"P1": {"method": "closed_chain", "sessions": ["sph_P1_r1"]},
                       "Pall": {"method": "closed_chain", "sessions": ["sph_P1_r1", "sph_P2_r1", "sph_P3_r1"]},
                       "RSA": {"method": "mocap", "sessions": ["rsa"]}},     # needs the mocap stages
          "validation": ["sph_P2_r1", "grid"]}


def read_rrd(path):
    """``{entity path: {"rows": time-indexed rows, "batches": [record batches], "static": {...}}}``."""
    from rerun.chunk import RrdReader

    out: dict[str, dict] = {}
    for c in RrdReader(path).stream():
        e = out.setdefault(c.entity_path, {"rows": 0, "batches": [], "static": {}})
        rb = c.to_record_batch().to_pydict()
        if c.is_static:
            e["static"].update({k: v[-1] for k, v in rb.items()})
        else:
            e["rows"] += c.num_rows
            e["batches"].append(rb)
    return out


def column(entity: dict, name: str) -> list:
    return [v for b in entity["batches"] for v in b[name]]


@dataclass(frozen=True)
class Ctx:
    """The runner's context for running tasks, and the report functions' view (catalog + scope)."""

    catalog: C.Catalog
    config: PipelineFile
    scope: Scope
    run: runner.Context


def context(root: Path, config: dict) -> Ctx:
    (root / "pipeline.yaml").write_text(yaml.safe_dump(config))
    cat = C.Catalog.default(root / "raw", root / "processed", root / "reports", root / "pipeline.yaml")
    cfg = load_yaml(PipelineFile, cat.config)
    return Ctx(cat, cfg, Scope.from_config(cfg), runner.Context(cat, verbose=False))


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    """The small simulated set, every task of CONFIG run (the rerun task among them)."""
    root = tmp_path_factory.mktemp("rerun")
    simulate_all(load_simulation_config(SIM_CONFIG, ["small"]), root / "raw")
    ctx = context(root, CONFIG)
    tasks = graph.build(ctx.run, ctx.config)
    results = runner.run_graph(ctx.run, tasks, scheduler="sync")
    assert results["report/rerun"]["status"] == "ran", results["report/rerun"]
    return ctx, results


def test_task_writes_one_recording_per_dataset(project):
    ctx, results = project
    rec = results["report/rerun"]["payload"]["recordings"]
    assert set(rec) == {"P1", "Pall", "RSA"}
    for ds in rec:
        path = ctx.catalog.rerun_file(ds)
        assert path.exists() and rec[ds]["bytes"] == path.stat().st_size
        assert path.stat().st_size < 5e6 and rec[ds]["seconds"] < 2.0
    assert not list(ctx.catalog.rerun_file("x").parent.glob(".*.tmp"))
    from rerun.chunk import RrdReader
    reader = RrdReader(ctx.catalog.rerun_file("Pall"))
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1
    assert reader.recordings()[0].application_id == R.APP_ID
    # rerun's own loader accepts every file
    files = [str(ctx.catalog.rerun_file(d)) for d in rec]
    out = subprocess.run([sys.executable, "-m", "rerun", "rrd", "verify", *files],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "verified without error" in out.stdout + out.stderr, out.stdout + out.stderr


def test_recording_holds_the_expected_entities_and_rows(project):
    ctx, _ = project
    cat = ctx.catalog
    rrd = read_rrd(cat.rerun_file("Pall"))
    sessions = R.dataset_sessions(ctx, "Pall")
    assert sessions == ["sph_P1_r1", "sph_P2_r1", "sph_P3_r1", "grid"]   # its own, then the validation sets'
    rows = R.rows_per_session(len(sessions))
    for s in sessions[:3]:
        df, _ = read_parquet(cat.stage_file(s, "joints"))
        joints = rrd[f"/joints/{s}"]
        n = len(R.decimate(len(df), rows))
        assert joints["rows"] == n == min(len(df), rows)             # as many rows as sent
        values = column(joints, "Scalars:scalars")
        assert all(len(v) == 7 for v in values)                      # 7 joints per row
        np.testing.assert_allclose(values[0], df.iloc[0, 1:].to_numpy(float))
        assert joints["static"]["SeriesLines:names"] == [f"joint{i + 1}" for i in range(7)]
        t = [x.total_seconds() for x in column(joints, R.TIME)]   # durations, s from the first sample
        assert t[0] == 0 and t[-1] == pytest.approx(df.time.iloc[-1] - df.time.iloc[0], abs=1e-6)
        for label in ("nominal", "calibrated"):
            sk = rrd[f"/robot/sessions/{s}/skeleton/{label}"]
            assert sk["rows"] == R.MAX_POSES
            assert all(len(strip[0]) == 7 + 2 for strip in column(sk, "LineStrips3D:strips"))
    sockets = rrd["/robot/sockets"]["static"]
    assert sockets["Points3D:labels"] == ["P1", "P2", "P3"] and len(sockets["Points3D:positions"]) == 3
    for label in ("nominal", "calibrated"):
        assert rrd[f"/robot/validation/sph_P2_r1/skeleton/{label}"]["rows"] == R.MAX_POSES
        assert len(rrd[f"/robot/validation/sph_P2_r1/errors_x100/{label}"]["static"]["Arrows3D:vectors"]) == R.MAX_POSES
    report = (cat.report_dir("Pall") / "report.md").read_text()
    assert rrd["/report"]["static"]["TextDocument:text"] == [report]
    assert rrd["/report"]["static"]["TextDocument:media_type"] == ["text/markdown"]
    assert "Recording of dataset Pall" in rrd["/about"]["static"]["TextDocument:text"][0]
    assert {"/robot", "/world", "/world/grid/base", "/world/grid/base/tool_points", "/world/grid/markers/Tool",
            "/joints/grid"} <= set(rrd)


def test_error_series_and_arrows_are_the_validation_errors(project):
    ctx, _ = project
    cat = ctx.catalog
    rrd = read_rrd(cat.rerun_file("P1"))
    errors, _ = read_parquet(cat.results_file("P1_errors"))
    nominal, _ = read_parquet(cat.results_file("nominal_errors"))
    for df, label in ((errors, "pooled"), (nominal, "nominal")):
        e = df[(df.validation == "sph_P2_r1") & (df.model == label)]["error"].to_numpy()
        series = rrd[f"/errors/sph_P2_r1/{label}"]
        keep = R.decimate(len(e), R.MAX_ERRORS)
        assert series["rows"] == len(keep) == min(len(e), R.MAX_ERRORS)
        assert column(series, R.SAMPLE) == keep.tolist()
        np.testing.assert_allclose(np.concatenate(column(series, "Scalars:scalars")), e[keep])
        own = f"/errors/sph_P2_r1/{label}/own_1sigma"          # the model's own 1σ; none for the nominal
        if label == "nominal":
            assert own not in rrd
        else:
            sig = df[(df.validation == "sph_P2_r1") & (df.model == label)]["sigma"].to_numpy()
            assert column(rrd[own], R.SAMPLE) == keep.tolist()
            np.testing.assert_allclose(np.concatenate(column(rrd[own], "Scalars:scalars")), sig[keep])
    # the arrows are what validation measured: ‖predicted − target‖ = error, ×ARROW_SCALE, ending on the target
    pooled = next(m for m in load_yaml_payload(ctx, "P1")["models"] if m["label"] == "pooled")
    from cobot_calib.tasks.validate import validation_points    # recomputed here, independently of the recording
    g = validation_points(cat, load_model(pooled["model_yaml"]), "sph_P2_r1", pooled["frame"],
                          pooled["tool_nominal"], pooled.get("align") or "auto")
    e = errors[(errors.validation == "sph_P2_r1") & (errors.model == "pooled")]["error"].to_numpy()
    np.testing.assert_allclose(np.linalg.norm(g["predicted"] - g["target"], axis=-1).ravel(), e, rtol=1e-9, atol=1e-12)
    arrows = rrd["/robot/validation/sph_P2_r1/errors_x100/calibrated"]["static"]
    v, o = np.array(arrows["Arrows3D:vectors"]), np.array(arrows["Arrows3D:origins"])
    chosen = R.decimate(len(e), R.MAX_POSES)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1) / R.ARROW_SCALE, e[chosen], rtol=1e-4, atol=1e-8)
    np.testing.assert_allclose(o + v, g["target"][chosen, 0], atol=1e-5)


@pytest.mark.parametrize("ds", ["P1", "RSA"])
def test_arrows_on_a_mocap_validation_set_are_the_validation_errors(project, ds):
    """grid: the closed-chain model is re-registered and gets the marker tool fitted, the mocap
    model is scored as identified; the nominal is re-registered."""
    ctx, _ = project
    cat = ctx.catalog
    rrd = read_rrd(cat.rerun_file(ds))
    assert "differ from the validation errors" not in rrd["/about"]["static"]["TextDocument:text"][0]
    for name, label, entity in ((ds, "pooled", "calibrated"), ("nominal", "nominal", "nominal")):
        df, _ = read_parquet(cat.results_file(f"{name}_errors"))
        e = df[(df.validation == "grid") & (df.model == label)]["error"].to_numpy()
        assert 0 < len(e) <= R.MAX_POSES
        assert rrd[f"/errors/grid/{label}"]["rows"] == len(e)
        arrows = rrd[f"/robot/validation/grid/errors_x100/{entity}"]["static"]
        v = np.array(arrows["Arrows3D:vectors"])
        np.testing.assert_allclose(np.linalg.norm(v, axis=1) / R.ARROW_SCALE, e[np.isfinite(e)], rtol=1e-4, atol=1e-8)
        assert rrd[f"/robot/validation/grid/skeleton/{entity}"]["rows"] == len(e)


def load_yaml_payload(ctx, ds):
    import json
    return json.loads((ctx.catalog.manifest_dir() / f"dataset__{ds}__validate.json").read_text())["payload"]


def synthetic_base(cat, session, T_world_base, model):
    """A ``base.parquet`` as the base stage writes it (for when the mocap stages have not run)."""
    mocap, _ = read_parquet(cat.stage_file(session, "mocap"))
    joints, _ = read_parquet(cat.stage_file(session, "joints"))
    t = mocap["time"].to_numpy()
    qn = [c for c in joints.columns if c != "time"]
    src = np.linspace(0, 1, len(joints))
    q = np.column_stack([np.interp(np.linspace(0, 1, len(t)), src, joints[c]) for c in qn])
    df = pd.DataFrame({"time": t, **{f"q_{c}": q[:, i] for i, c in enumerate(qn)}})
    p = tool_points(model, q)
    for i, c in enumerate("xyz"):
        df[f"p1_{c}"] = p[:, i]
    T_bw = np.linalg.inv(T_world_base)
    for i in range(4):
        for j in range(4):
            df[f"T_{i}{j}"] = T_bw[i, j]
    df["base_ok"] = np.arange(len(t)) % 10 != 3
    write_parquet(df, cat.stage_file(session, "base"))


def scratch(cat, tmp: Path, session: str, stages) -> C.Catalog:
    """A catalog on the same raw/ whose processed/ holds only ``stages`` of ``session``."""
    import shutil

    out = C.Catalog(cat.raw, tmp / "processed", tmp / "reports", cat.config)
    for st in stages:
        out.stage_file(session, st).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(cat.stage_file(session, st), out.stage_file(session, st))
    return out


def record(path, fn, *args):
    import rerun as rr

    rec = rr.RecordingStream("test", recording_id=path.stem, send_properties=False)
    rec.save(path)
    out = fn(rec, *args)
    rec.flush()
    rec.disconnect()
    return out, read_rrd(path)


def test_mocap_session_markers_base_frame_and_tool_points(project, tmp_path):
    from cobot_calib.geometry import make_transform, rodrigues

    ctx, _ = project
    cat = scratch(ctx.catalog, tmp_path, "rsa", ["mocap", "joints"])
    T_wb = make_transform(rodrigues(np.array([0, 0, 1.0]), 0.5), np.array([1.0, 2.0, 0.42]))
    synthetic_base(cat, "rsa", T_wb, load_model("panda").with_tool_points([[0.0, 0.0, 0.1]]))
    notes: list[str] = []
    counts, rrd = record(tmp_path / "mocap.rrd", R.session_streams, cat, "rsa", load_yaml_payload(ctx, "P1"), notes)
    mocap, _ = read_parquet(cat.stage_file("rsa", "mocap"))
    base, _ = read_parquet(cat.stage_file("rsa", "base"))
    n = len(R.decimate(len(mocap), R.MAX_ROWS))
    for group in ("Base", "Tool"):
        assert rrd[f"/world/rsa/markers/{group}"]["rows"] == n
        assert rrd[f"/world/rsa/bodies/{group}"]["rows"] > 0
    assert rrd["/world/rsa/markers/Base"]["static"]["Points3D:colors"]
    keep = R.decimate(len(base), R.MAX_ROWS)
    ok = base["base_ok"].to_numpy(bool)[keep]
    frame = rrd["/world/rsa/base"]
    assert 0 < frame["rows"] == counts["/world/rsa/base"] == ok.sum() < len(keep)   # base_ok = False rows left out
    assert frame["static"]["TransformAxes3D:axis_length"] == [pytest.approx(0.2)]
    t = np.array(column(frame, "Transform3D:translation"))[:, 0]
    np.testing.assert_allclose(t, np.broadcast_to(T_wb[:3, 3], t.shape), atol=1e-6)     # T_world_base, not its inverse
    mat = np.array(column(frame, "Transform3D:mat3x3"))[:, 0].reshape(-1, 3, 3).transpose(0, 2, 1)  # column-major
    np.testing.assert_allclose(mat, np.broadcast_to(T_wb[:3, :3], mat.shape), atol=1e-6)
    assert rrd["/world/rsa/base/tool_points"]["rows"] == len(keep)
    assert rrd["/world/rsa/base/skeleton/nominal"]["rows"] == min(len(base), R.MAX_POSES)
    assert rrd["/joints/rsa"]["rows"] == R.MAX_ROWS
    assert any("no clock sync" in x for x in notes)


def test_mocap_session_without_base_is_recorded_without_it(project, tmp_path):
    ctx, _ = project
    cat = scratch(ctx.catalog, tmp_path, "grid", ["mocap", "joints"])
    notes: list[str] = []
    _, rrd = record(tmp_path / "nobase.rrd", R.session_streams, cat, "grid", load_yaml_payload(ctx, "P1"), notes)
    assert {"/world/grid/markers/Tool", "/world/grid/bodies/Base", "/joints/grid"} <= set(rrd)
    assert not any(e.startswith("/world/grid/base") for e in rrd)
    assert any("grid" in x and "base.parquet" in x for x in notes)


def test_mocap_session_from_the_mocap_stages(project, tmp_path):
    """With the pipeline's own sync/base stages: the joint log on the mocap clock."""
    ctx, results = project
    cat = ctx.catalog
    assert R.sync_clock(cat, "rsa") is not None
    notes: list[str] = []
    counts, rrd = record(tmp_path / "stages.rrd", R.session_streams, cat, "rsa", load_yaml_payload(ctx, "P1"), notes)
    offset, drift = R.sync_clock(cat, "rsa")
    joints, _ = read_parquet(cat.stage_file("rsa", "joints"))
    t = [x.total_seconds() for x in column(rrd["/joints/rsa"], R.TIME)]
    assert t[0] == pytest.approx((joints.time.iloc[0] - offset) / (1 + drift), abs=1e-6)
    base, _ = read_parquet(cat.stage_file("rsa", "base"))
    ok = base["base_ok"].to_numpy(bool)[R.decimate(len(base), R.MAX_ROWS)]
    assert rrd["/world/rsa/base"]["rows"] == ok.sum() > 0
    assert rrd["/world/rsa/base/tool_points"]["rows"] > 0
    assert "/world/rsa/base/skeleton/calibrated" in read_rrd(cat.rerun_file("RSA"))


def synthetic_circles(cat, session, model, per_joint=120):
    """``base.parquet`` + ``segment.parquet`` of a C session: each joint sweeps alone."""
    home = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8])
    q = np.repeat(home[None], 7 * per_joint, axis=0)
    for j in range(7):
        lo, hi = model.q_min[j] * 0.8, model.q_max[j] * 0.8
        q[j * per_joint:(j + 1) * per_joint, j] = np.linspace(lo, hi, per_joint)
    p = tool_points(model, q)
    df = pd.DataFrame({"time": np.arange(len(q)) / 240.0, **{f"q_joint{i + 1}": q[:, i] for i in range(7)},
                       "p1_x": p[:, 0], "p1_y": p[:, 1], "p1_z": p[:, 2]})
    write_parquet(df, cat.stage_file(session, "base"))
    seg = pd.DataFrame({"joint": np.arange(7), "start_index": np.arange(7) * per_joint,
                        "end_index": np.arange(1, 8) * per_joint - 1})
    write_parquet(seg, cat.stage_file(session, "segment"))


def test_geo_circles_and_axes(project, tmp_path):
    ctx0, _ = project
    cat = scratch(ctx0.catalog, tmp_path, "circles", [])
    cfg = {**CONFIG, "datasets": {**CONFIG["datasets"], "GEO": {"method": "geometric", "sessions": ["circles"]}}}
    c = context(tmp_path, cfg)
    ctx = Ctx(cat, c.config, c.scope, runner.Context(cat, verbose=False))
    true = perturbed(load_model("panda").with_tool_points([[0.0, 0.0, 0.0725]]), seed=5)
    synthetic_circles(cat, "circles", true)
    y = write_model_yaml(true, tmp_path / "model.yaml")
    axes = [{"joint": "joint2", "residual_rms": 1e-4, "flags": ["short_arc"]}]       # the payload's per-joint rows
    payload = {"dataset": "GEO", "models": [{"label": "pooled", "model_yaml": str(y), "frame": "base", "axes": axes}]}
    counts, rrd = record(tmp_path / "geo.rrd", R.geo_streams, ctx, "GEO", payload, [])
    for j in range(1, 8):
        assert rrd[f"/robot/geo/joint{j}/points"]["static"]["Points3D:positions"]
        assert len(rrd[f"/robot/geo/joint{j}/circles"]["static"]["LineStrips3D:strips"]) == 1
    cal = rrd["/robot/geo/axes/calibrated"]["static"]
    assert len(cal["Arrows3D:vectors"]) == 7 == counts["/robot/geo/axes/calibrated"]
    assert cal["Arrows3D:labels"][1] == "joint2: circle rms 0.10 mm [short_arc]"
    assert len(rrd["/robot/geo/axes/nominal"]["static"]["Arrows3D:vectors"]) == 7
    # exact circles: each fitted circle lies about its drawn (calibrated) axis
    for j in range(7):
        strip = np.array(rrd[f"/robot/geo/joint{j + 1}/circles"]["static"]["LineStrips3D:strips"][0])[:-1]  # closed
        d = np.array(cal["Arrows3D:vectors"][j]) / R.AXIS_LENGTH
        o = np.array(cal["Arrows3D:origins"][j])
        assert np.abs((strip - strip.mean(0)) @ d).max() < 1e-5        # circle plane ⊥ axis
        r = strip.mean(0) - o
        assert np.linalg.norm(r - (r @ d) * d) < 1e-5                  # centre on the axis


def test_axes_of_the_model_match_joint_axes():
    m = load_model("panda")
    q = np.zeros((1, 7))
    p, d = joint_axes(m, q)
    sk = R.skeleton(m, q)[0]
    np.testing.assert_allclose(sk[:-2], p[0], atol=1e-12)          # joint i's axis passes through o_{i-1}
    assert R.part("Base:Marker 1") == "Base_Marker_1"
    assert R.decimate(5, 10).tolist() == [0, 1, 2, 3, 4] and R.decimate(100, 3).tolist() == [0, 50, 99]
    assert R.rows_per_session(3) == R.MAX_ROWS and R.rows_per_session(18) * 18 <= R.TOTAL_ROWS
    assert R.rows_per_session(1000) == R.MIN_ROWS


def rrd_content(path) -> list:
    """The recording's content in file order, without rerun's own row ids (time-based TUIDs
    the SDK draws for every row; they are the only part of a file that differs between runs)."""
    from rerun.chunk import RrdReader

    out = []
    for c in RrdReader(path).stream():
        rb = c.to_record_batch().to_pydict()
        rb.pop("rerun.controls.RowId", None)
        out.append((c.entity_path, c.is_static, rb))
    return out


def test_recordings_are_reproducible(project, tmp_path):
    """Same inputs, same recording: the recording id, entities, timelines and values are
    identical between two writes (issue 14 item 15); only the SDK's row ids differ."""
    from rerun.chunk import RrdReader

    ctx, _ = project
    payload = load_yaml_payload(ctx, "P1")
    a = R.write_recording(ctx, payload, tmp_path / "a.rrd")
    b = R.write_recording(ctx, payload, tmp_path / "b.rrd")
    assert a["entities"] == b["entities"]
    assert rrd_content(tmp_path / "a.rrd") == rrd_content(tmp_path / "b.rrd")
    ids = {RrdReader(p).recordings()[0].recording_id for p in (tmp_path / "a.rrd", tmp_path / "b.rrd")}
    assert len(ids) == 1
