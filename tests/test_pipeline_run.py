"""End-to-end runs of the DAG on a small hand-made raw set (sphere sessions written here):
outputs, caching, incremental reruns, failure isolation, exit codes."""
import subprocess
import sys

import numpy as np
import pytest
import yaml

from cobot_calib.io.models import load_model
from cobot_calib.dag.run import run_pipeline
from synthetic import perturbed, socket_configurations

BALL = [0.0, 0.0, 0.15]
SOCKETS = {"P1": [0.5, 0.0, 0.3], "P2": [0.5, 0.3, 0.3]}


def write_session(raw, name, q, point, rep):
    d = raw / name
    d.mkdir(parents=True)
    t = np.arange(len(q)) * 1e-3 + 12.5
    header = "time," + ",".join(f"joint{i + 1}" for i in range(7))
    np.savetxt(d / "joints.csv", np.column_stack([t, q]), delimiter=",", header=header, comments="", fmt="%.12f")
    (d / "session.yaml").write_text(yaml.safe_dump({
        "robot": "panda", "kind": "sphere", "point": point, "repetition": rep, "tool": BALL,
        "joints": {"file": "joints.csv", "format": "csv"}}))


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    root = tmp_path_factory.mktemp("proj")
    raw = root / "raw"
    true = perturbed(load_model("panda").with_tool_points([BALL]), seed=3)
    (root / "true_d5.txt").write_text(repr(float(true.d[4])))
    for p, c in SOCKETS.items():
        for rep in (1, 2):
            q = socket_configurations(true, np.array(c), 150, seed=hash((p, rep)) % 2**31)
            write_session(raw, f"sph_{p}_r{rep}", q, p, rep)
    D = float(np.linalg.norm(np.subtract(SOCKETS["P1"], SOCKETS["P2"])))
    cfg = {"robot": "panda",
           "datasets": {"P1": {"method": "closed_chain", "sessions": ["sph_P1_r1", "sph_P1_r2"], "repeat_by": "repetition"},
                        "Pall": {"method": "closed_chain", "sessions": sorted(x.name for x in raw.iterdir()),
                                 "distances": [{"points": ["P1", "P2"], "value": D}],
                                 "prior": {"length": 5e-4, "angle": 8.7e-4}},
                        "P2ev": {"method": "closed_chain", "sessions": ["sph_P2_r1"], "prior": "evidence"}},
           "validation": ["P1", "sph_P2_r2", "Pall"]}
    (root / "pipeline.yaml").write_text(yaml.safe_dump(cfg))
    return root


def run(root, **kw):
    return run_pipeline(config=root / "pipeline.yaml", raw=root / "raw", processed=root / "processed",
                        reports=root / "reports", **kw, allow_untrusted=True)


def test_run_writes_models_results_and_reports(project, capsys):
    assert run(project, scheduler="sync") == 0
    rep = project / "reports"
    for p in ("P1/model.yaml", "P1/model.urdf", "P1/rep1/model.yaml", "P1/rep2/model.yaml", "Pall/model.yaml",
              "P1/report.md", "Pall/report.md", "summary.md", "P1/errors.png"):
        assert (rep / p).exists(), p
    summary = (rep / "summary.md").read_text()
    assert "improved" in summary and "Validation on `P1`" in summary and "Table 4.4" in summary
    import pandas as pd
    stats = pd.read_parquet(project / "processed/results/summary.parquet")
    pall = stats[(stats.dataset == "Pall") & (stats.validation == "sph_P2_r2")].iloc[0]
    nom = stats[(stats.dataset == "nominal") & (stats.validation == "sph_P2_r2")].iloc[0]
    assert pall["mean"] < 0.2 * nom["mean"] and pall["mean"] < 1e-5  # noise-free data: near exact
    # the report's numbers are the results' numbers
    assert f"{pall['mean'] * 1e3:.3f}" in summary


def test_known_distances_are_validated(project):
    """A closed-chain validation set with ``distances:`` scores each model's distance between
    the socket centres: Pall (fitted with the distance, noise-free) reproduces it; P1 (one
    socket, its scale pinned by the nominal d5) is off by exactly the scale d5_nominal / d5_true;
    the report shows the table."""
    import pandas as pd
    assert run(project, scheduler="sync") == 0      # cached when the first test ran
    d = pd.read_parquet(project / "processed/results/Pall_distances.parquet")
    D = float(np.linalg.norm(np.subtract(SOCKETS["P1"], SOCKETS["P2"])))
    row = d[(d.validation == "Pall") & (d.model == "pooled")].iloc[0]
    assert (row.point_a, row.point_b) == ("P1", "P2") and row.known == pytest.approx(D)
    assert abs(row.error) < 1e-7
    p1 = pd.read_parquet(project / "processed/results/P1_distances.parquet")
    scale = load_model("panda").d[4] / float((project / "true_d5.txt").read_text())
    for _, r in p1[p1.validation == "Pall"].iterrows():     # pooled and both repetitions
        assert r.predicted == pytest.approx(D * scale, abs=1e-6)
    assert abs(scale - 1) * D > 1e-5                       # the check can see the scale error
    assert (project / "processed/results/nominal_distances.parquet").exists()
    report = (project / "reports/P1/report.md").read_text()
    assert "Known distances on `Pall`" in report and f"{p1.iloc[0].predicted * 1e3:.3f}" in report


def test_prior_is_used_and_reported(project):
    """Pall has a prior: noise-free data stay exact (checked above), the report says so, and
    the exported model records it."""
    assert run(project, scheduler="sync") == 0
    report = (project / "reports/Pall/report.md").read_text()
    assert "- prior (MAP around nominal, 1σ): 0.5 mm on the DH lengths, 0.0498473° on the DH angles" in report
    assert "prior" not in (project / "reports/P1/report.md").read_text().split("## Identifiability")[0]
    meta = yaml.safe_load((project / "reports/Pall/model.yaml").read_text())
    assert meta["source"]["prior"] == {"length": 5e-4, "angle": 8.7e-4, "tool": None}


def test_prior_on_a_method_without_it_is_a_config_error(tmp_path):
    from cobot_calib.config import PipelineFile, load_yaml
    from cobot_calib.errors import InputError
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump({"datasets": {"G": {"method": "geometric", "sessions": ["c1"],
                                                       "prior": {"length": 1e-3, "angle": 1e-3}}}}))
    with pytest.raises(InputError) as info:
        load_yaml(PipelineFile, path)
    assert str(path) in str(info.value) and "prior" in str(info.value) and "geometric" in str(info.value)
    path.write_text(yaml.safe_dump({"datasets": {"C": {"method": "closed_chain", "sessions": ["s"],
                                                       "prior": {"length": -1, "angle": 1e-3}}}}))
    with pytest.raises(InputError, match="length"):
        load_yaml(PipelineFile, path)


def test_second_run_is_all_cached(project, capsys):
    assert run(project, scheduler="sync") == 0       # up to date, whichever test ran before
    capsys.readouterr()
    assert run(project, scheduler="threads") == 0
    out = capsys.readouterr().out
    assert "[    ran]" not in out and "[ cached]" in out


def test_changed_session_reruns_only_downstream(project, capsys):
    f = project / "raw/sph_P2_r1/joints.csv"
    assert run(project) == 0                         # up to date, whichever test ran before
    f.write_text(f.read_text() + "")  # same bytes: still cached
    capsys.readouterr()
    run(project)
    assert "[    ran]" not in capsys.readouterr().out
    lines = f.read_text().splitlines()
    f.write_text("\n".join(lines[:-1]) + "\n")  # drop one sample
    run(project)
    ran = [l.split()[-1] for l in capsys.readouterr().out.splitlines() if "[    ran]" in l]
    assert "session/sph_P2_r1/ingest" in ran and "dataset/Pall/identify" in ran
    assert "dataset/P1/identify" not in ran and "session/sph_P1_r1/ingest" not in ran


def test_broken_session_fails_its_datasets_only(project, tmp_path, capsys):
    import shutil
    root = tmp_path / "copy"
    shutil.copytree(project, root, ignore=shutil.ignore_patterns("processed", "reports"))
    (root / "raw/sph_P2_r1/joints.csv").write_text("time,joint1\n0,1\n")
    code = run(root)
    out = capsys.readouterr().out
    assert code == 1
    assert "failed" in out and "sph_P2_r1" in out
    assert (root / "reports/P1/model.yaml").exists()          # the other dataset completed
    assert not (root / "reports/Pall/model.yaml").exists()
    summary = (root / "reports/summary.md").read_text()
    # the skipped validation names the root cause, not the chain of skips in between
    assert "dataset/Pall/validate" in summary and "skipped" in summary and "session/sph_P2_r1/ingest" in summary


def test_cli_run_exit_codes(project, tmp_path):
    out = subprocess.run([sys.executable, "-m", "cobot_calib", "run", "--config", str(project / "pipeline.yaml"),
                          "--raw", str(project / "raw"), "--processed", str(project / "processed"),
                          "--reports", str(project / "reports"), "--quiet"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot: panda\ndatasets: {P1: {method: closed_chain, sesions: [a]}}\n")
    out = subprocess.run([sys.executable, "-m", "cobot_calib", "run", "--config", str(bad), "--raw", str(project / "raw")],
                         capture_output=True, text=True)
    assert out.returncode == 2 and "datasets.P1.sesions" in out.stderr


def test_evaluate_and_check_commands(project):
    args = ["--config", str(project / "pipeline.yaml"), "--raw", str(project / "raw"),
            "--processed", str(project / "processed")]
    out = subprocess.run([sys.executable, "-m", "cobot_calib", "evaluate", "--model",
                          str(project / "reports/Pall/model.yaml"), "--on", "P1", *args], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "sph_P1_r1" in out.stdout and "sph_P1_r2" in out.stdout
    nominal = subprocess.run([sys.executable, "-m", "cobot_calib", "evaluate", "--model", "panda", "--on", "sph_P1_r1",
                              *args], capture_output=True, text=True)
    mean = lambda text: float(next(l for l in text.splitlines() if l.startswith("sph_P1_r1")).split()[2])
    assert mean(out.stdout) < 0.2 * mean(nominal.stdout)
    chk = subprocess.run([sys.executable, "-m", "cobot_calib", "check", "sph_P1_r1", "--raw", str(project / "raw"),
                          "--reports", str(project / "reports/check")], capture_output=True, text=True)
    assert chk.returncode in (0, 1), chk.stderr
    assert "Joint-range coverage" in chk.stdout and (project / "reports/check/sph_P1_r1_coverage.png").exists()


def test_config_typo_suggests_the_key(tmp_path):
    """Unknown keys anywhere in pipeline.yaml (inside a dataset too) name the key path and the
    closest allowed key — the same messages as every other YAML file."""
    from cobot_calib.config import PipelineFile, load_yaml
    from cobot_calib.errors import InputError
    path = tmp_path / "p.yaml"
    path.write_text("datasets:\n  P1: {method: closed_chain, sessions: [a], distnces: []}\nvalidaton: [x]\n")
    with pytest.raises(InputError) as info:
        load_yaml(PipelineFile, path)
    msg = str(info.value)
    assert str(path) in msg and "key 'datasets.P1.distnces'" in msg and "did you mean 'distances'?" in msg
    assert "key 'validaton'" in msg and "did you mean 'validation'?" in msg


def test_check_dataset_with_poor_coverage_suggests_a_prior(tmp_path):
    """`pipeline check <dataset>`: pooled coverage below the threshold is a warning (exit 1),
    with the advice to record more motion or give a prior — unless the dataset has one."""
    raw = tmp_path / "raw"
    rng = np.random.default_rng(0)
    q = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8]) + rng.normal(0, 0.05, (300, 7))
    write_session(raw, "narrow", q, "P1", 1)
    cfg = {"robot": "panda", "datasets": {
        "bare": {"method": "closed_chain", "sessions": ["narrow"]},
        "with_prior": {"method": "closed_chain", "sessions": ["narrow"], "prior": {"length": 5e-4, "angle": 8.7e-4}}}}
    (tmp_path / "pipeline.yaml").write_text(yaml.safe_dump(cfg))
    outs = {}
    for ds in cfg["datasets"]:
        out = subprocess.run([sys.executable, "-m", "cobot_calib", "check", ds, "--raw", str(raw), "--config",
                              str(tmp_path / "pipeline.yaml"), "--reports", str(tmp_path / "check")],
                             capture_output=True, text=True)
        assert out.returncode == 1, out.stderr
        assert "poor joint coverage" in out.stdout
        outs[ds] = out.stdout
    assert "give the dataset a prior" in outs["bare"] and "give the dataset a prior" not in outs["with_prior"]
    assert "`prior: evidence`" in outs["bare"]


def test_evidence_prior_is_used_and_reported(project):
    """``prior: evidence``: the model records the 1σ per group the evidence chose, the report
    states them, and the data (simulated, well spread) are hardly shrunk: the fit is as good
    as without a prior (the evidence's 1σ lies far above the posterior ones)."""
    assert run(project, scheduler="sync") == 0
    meta = yaml.safe_load((project / "reports/P2ev/model.yaml").read_text())
    prior = meta["source"]["prior"]
    assert prior["from"] == "evidence" and set(prior) == {"from", "length", "twist", "offset"}
    assert all(1e-7 <= prior[g] <= 1.0 for g in ("length", "twist", "offset"))
    report = (project / "reports/P2ev/report.md").read_text().split("## Identifiability")[0]
    assert "1σ chosen by the evidence of the training data" in report
    assert f"{prior['length'] * 1e3:.3g} mm on the DH lengths" in report
    assert meta["source"]["trusted"] and meta["source"]["rms_mm"] < 1e-3       # noise-free data stay exact


def test_validation_counts_postures_beyond_the_training_range(project):
    """Each model records its training configurations' joint range (model.yaml
    ``source.joint_range``), and validation counts the samples beyond it: none on the model's own
    sessions; on another socket the share an independent count from the raw joint logs gives;
    nothing for the nominal (it has no training range)."""
    import pandas as pd
    assert run(project, scheduler="sync") == 0
    src = yaml.safe_load((project / "reports/P2ev/model.yaml").read_text())["source"]
    q_train = np.loadtxt(project / "raw/sph_P2_r1/joints.csv", delimiter=",", skiprows=1)[:, 1:]
    assert np.allclose(src["joint_range"]["min"], q_train.min(axis=0), atol=1e-9)
    assert np.allclose(src["joint_range"]["max"], q_train.max(axis=0), atol=1e-9)
    stats = pd.read_parquet(project / "processed/results/summary.parquet").set_index(["dataset", "model", "validation"])
    own = stats.loc[("Pall", "pooled", "Pall")]
    assert own.outside_share == 0 and own.rms_inside == pytest.approx(own.rms) and np.isnan(own.rms_outside)
    q_val = np.loadtxt(project / "raw/sph_P2_r2/joints.csv", delimiter=",", skiprows=1)[:, 1:]
    beyond = ((q_val < q_train.min(axis=0) - 0.05) | (q_val > q_train.max(axis=0) + 0.05)).any(axis=1)
    row = stats.loc[("P2ev", "pooled", "sph_P2_r2")]
    assert row.outside_share == pytest.approx(beyond.mean())
    p1 = stats.loc[("P2ev", "pooled", "P1")]
    assert p1.outside_share > row.outside_share          # another socket: further from the training postures
    assert np.isnan(stats.loc[("nominal", "nominal", "P1")].outside_share)
    errors = pd.read_parquet(project / "processed/results/nominal_errors.parquet")
    assert errors.outside_joints.isna().all()
    assert "beyond training range" in (project / "reports/P2ev/report.md").read_text()
    # the model's own prediction 1σ per sample and its RMS per set; none for the nominal
    per = pd.read_parquet(project / "processed/results/P2ev_errors.parquet")
    mine = per[(per.model == "pooled") & (per.validation == "sph_P2_r2")]
    assert np.isfinite(mine.sigma).all() and row.sigma_rms == pytest.approx(np.sqrt(np.mean(mine.sigma ** 2)))
    assert errors.sigma.isna().all() and np.isnan(stats.loc[("nominal", "nominal", "P1")].sigma_rms)
    assert "own 1σ (RMS)" in (project / "reports/P2ev/report.md").read_text()
    # pipeline evaluate says the same of a model.yaml
    out = subprocess.run([sys.executable, "-m", "cobot_calib", "evaluate", "--model", str(project / "reports/P2ev/model.yaml"),
                          "--on", "sph_P2_r2", "--config", str(project / "pipeline.yaml"), "--raw", str(project / "raw"),
                          "--processed", str(project / "processed")], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    line = next(ln for ln in out.stdout.splitlines() if ln.startswith("sph_P2_r2"))
    assert "beyond training range" in out.stdout and f"{beyond.mean() * 100:5.0f} %" in line
    # and the model's own 1σ there, from the covariance model.yaml carries (source.covariance)
    cov = yaml.safe_load((project / "reports/P2ev/model.yaml").read_text())["source"]["covariance"]
    assert len(cov["parameters"]) == len(cov["std"]) == len(cov["correlation"]) > 20
    assert f"{row.sigma_rms * 1e3:8.3f}" in line
    # and `pipeline check` says it before any identification, from the raw joint logs
    from cobot_calib.report.check import check
    (name, lines, _), = check(["P2ev"], raw=project / "raw", config=project / "pipeline.yaml",
                              reports=project / "reports/check")[0]
    row = next(ln for ln in lines if ln.startswith("| sph_P2_r2 |"))
    assert f"| {beyond.mean() * 100:.0f} % |" in row
