"""The whole pipeline on the simulator's small preset: every method produces a model that beats
the nominal one against the simulator's ground truth, a rerun is fully cached, and changing one
recording reruns only what depends on it."""
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from cobot_calib.geometry import fit_rigid_transform, transform_points
from cobot_calib.kinematics import tool_points
from cobot_calib.io.models import load_model
from cobot_calib.dag.run import run_pipeline
from conftest import simulate_small


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    root = simulate_small(tmp_path_factory.mktemp("e2e"))
    # the small preset's RSA has too few windows to be trusted: exit 1 unless allowed
    code = run_pipeline(config=root / "pipeline.yaml", raw=root / "raw", processed=root / "processed",
                        reports=root / "reports", scheduler="threads", allow_untrusted=True)
    return root, code


def truth_error(model, truth, true_point):
    """Workspace error of a model's (calibrated) tool point against the simulator's true robot
    carrying the same tool point, after a rigid registration (the model's base is the marker
    frame, or unobservable in a closed chain)."""
    t = truth.with_tool_points([true_point])
    q = t.random_configurations(2000, rng=5, margin=0.2)
    a, b = tool_points(model.with_tool_points(model.tool_points[:1]), q), tool_points(t, q)
    T, _ = fit_rigid_transform(a, b)
    return np.linalg.norm(transform_points(T, a) - b, axis=1)


def test_every_dataset_succeeds_and_beats_nominal(small):
    root, code = small
    assert code == 0
    stats = pd.read_parquet(root / "processed/results/summary.parquet")
    nominal = stats[stats.dataset == "nominal"].set_index("validation")["mean"]
    pooled = stats[stats.model == "pooled"]
    assert set(pooled.dataset) >= {"RSA", "GEO", "P1", "Pall"}
    for _, r in pooled[pooled.dataset.isin(["GEO", "Pall"])].iterrows():
        assert r["mean"] < nominal[r["validation"]], (r["dataset"], r["validation"])
    summary = (root / "reports/summary.md").read_text()
    assert "## Verdicts" in summary
    # the small preset's random session has 4 stops: 12 residuals cannot calibrate a Panda,
    # and the report must say so instead of presenting the (over-fitted) model as a result
    rsa = next(l for l in summary.splitlines() if l.startswith("- **RSA**"))
    assert "not trusted" in rsa and "too few measurements" in rsa


def test_models_are_close_to_the_truth(small):
    root, _ = small
    truth = load_model(root / "raw/_truth/model.yaml")   # tool points: Tool origin, ball, markers
    for ds, k in (("GEO", 0), ("Pall", 1)):
        model = load_model(root / f"reports/{ds}/model.yaml")
        nominal = load_model("panda").with_tool_points(model.tool_points[:1])  # same tool, nominal robot
        e = truth_error(model, truth, truth.tool_points[k])
        e_nom = truth_error(nominal, truth, truth.tool_points[k])
        assert e.mean() < 0.3e-3 and e.mean() < 0.5 * e_nom.mean(), (ds, e.mean(), e_nom.mean())


def test_stage_outputs_follow_the_contract(small):
    root, _ = small
    base = pd.read_parquet(root / "processed/rsa/base.parquet")
    assert {"time", "base_ok", "T_00", "T_33", "p1_x"} <= set(base.columns)
    assert base["base_ok"].mean() > 0.95
    import pyarrow.parquet as pq
    meta = pq.read_schema(root / "processed/rsa/sync.parquet").metadata[b"pipeline"]
    assert b"offset" in meta and b"units" in meta and b"sources" in meta
    from test_outputs import assert_outputs_read_well     # units, SQL names, JSON, sources (issue 17)
    assert_outputs_read_well(root / "processed")


def test_rerun_is_cached_and_a_change_reruns_downstream_only(small, capsys):
    root, _ = small
    kw = dict(config=root / "pipeline.yaml", raw=root / "raw", processed=root / "processed", reports=root / "reports")
    capsys.readouterr()
    assert run_pipeline(**kw, allow_untrusted=True) == 0
    assert "[    ran]" not in capsys.readouterr().out
    joints = root / "raw/grid/joints.csv"
    lines = joints.read_text().splitlines()
    joints.write_text("\n".join(lines[:-5]) + "\n")
    assert run_pipeline(**kw, allow_untrusted=True) == 0
    ran = {l.split()[-1] for l in capsys.readouterr().out.splitlines() if "[    ran]" in l}
    assert {"session/grid/ingest", "session/grid/sync"} <= ran
    assert not any(k.startswith(("session/rsa", "session/circles", "dataset/RSA/identify", "dataset/GEO/identify",
                                 "dataset/P1/identify")) for k in ran)
    assert "dataset/RSA/validate" in ran  # validated on grid


def test_check_reports_a_mocap_recording(small):
    root, _ = small
    out = subprocess.run([sys.executable, "-m", "cobot_calib", "check", "rsa", "circles", "--raw", str(root / "raw"),
                          "--reports", str(root / "reports/check")], capture_output=True, text=True)
    assert out.returncode in (0, 1), out.stderr
    assert "clock sync (t_robot = offset + (1 + drift)·t_mocap)" in out.stdout
    assert "| marker Base:Marker1 |" in out.stdout and "Joint-range coverage" in out.stdout
    assert (root / "reports/check/rsa.md").exists() and (root / "reports/check/circles_coverage.png").exists()
    # the clock offset reported equals the truth within a millisecond
    import yaml
    truth = yaml.safe_load((root / "raw/_truth/sessions/rsa.yaml").read_text())
    line = next(l for l in out.stdout.splitlines() if l.startswith("- clock sync"))
    offset = float(line.split("): offset ")[1].split(" s")[0])
    true_offset = truth["clock"]["offset"]
    assert abs(offset - true_offset) < 1e-3


def test_dualbase_runs_as_a_dag_stage(tmp_path):
    from pathlib import Path
    import yaml
    ex = Path(__file__).resolve().parent.parent / "configs/examples/dualbase"
    cfg = {"datasets": {"cell": {"method": "dualbase", "dualbase_config": str(ex / "dualbase.yaml")}}}
    (tmp_path / "pipeline.yaml").write_text(yaml.safe_dump(cfg))
    code = run_pipeline(config=tmp_path / "pipeline.yaml", raw=tmp_path / "raw", processed=tmp_path / "processed",
                        reports=tmp_path / "reports", verbose=False, allow_untrusted=True)
    assert code == 0
    assert (tmp_path / "reports/cell/report.md").exists() and (tmp_path / "processed/cell/points.parquet").exists()


def test_exact_recordings_reproduce_the_truth(tmp_path):
    """The simulator's ``exact`` preset (every noise source off) through every stage — Motive
    CSV and joint-log readers, clock sync, cleaning, base frames, segmentation — and the
    identification: the geometric model matches the true robot to a few µm (what is left is
    the interpolation of 240 Hz mocap onto the joint clock), the closed chain with known
    distances to 1e-8 m."""
    import yaml
    raw = tmp_path / "raw"
    for extra in ([], ["--pipeline-config", str(tmp_path / "full.yaml")]):
        out = subprocess.run([sys.executable, "-m", "cobot_calib", "simulate", "--small", "--preset", "exact",
                              "--raw", str(raw), *extra], capture_output=True, text=True)
        assert out.returncode == 0, out.stderr
    cfg = yaml.safe_load((tmp_path / "full.yaml").read_text())
    cfg["datasets"] = {k: cfg["datasets"][k] for k in ("GEO", "Pall")}
    cfg["validation"] = ["grid"]
    (tmp_path / "pipeline.yaml").write_text(yaml.safe_dump(cfg))
    code = run_pipeline(config=tmp_path / "pipeline.yaml", raw=raw, processed=tmp_path / "processed",
                        reports=tmp_path / "reports", scheduler="threads", verbose=False, allow_untrusted=True)
    assert code == 0
    truth = load_model(raw / "_truth/model.yaml")      # tool points: Tool origin, ball, markers
    for ds, k, tol in (("GEO", 0, 5e-6), ("Pall", 1, 1e-8)):
        model = load_model(tmp_path / f"reports/{ds}/model.yaml")
        e = truth_error(model, truth, truth.tool_points[k])
        assert e.max() < tol, (ds, e.max())
    stats = pd.read_parquet(tmp_path / "processed/results/summary.parquet").set_index("dataset")
    assert stats.loc["GEO", "max"] < 5e-6 and stats.loc["nominal", "mean"] > 1e-5   # measured grid points
