"""The fault campaign on the simulator's small preset (issue 14, docs/reliability.md): every
fault is made, `pipeline run` must recover, and the outputs must come back byte-identical.

One project is shared by the module and the tests run in order: each test damages something,
checks what the run says and writes, repairs it and checks that the next run restores exactly
the reference outputs (``.rrd`` files are compared by content, see test_rerun_recordings_are_reproducible)."""
from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
import yaml

from conftest import ROOT, simulate_small
from cobot_calib.catalog import Catalog, packaged
from cobot_calib.dag.run import run_lock, run_pipeline
from cobot_calib.errors import InputError

pytestmark = pytest.mark.slow


def files_digest(root: Path) -> dict[str, str]:
    """sha256 of every output except the manifest (it holds run times) and the recordings."""
    out = {}
    for top in ("processed", "reports"):
        for p in sorted((root / top).rglob("*")):
            if p.is_file() and "_manifest" not in p.parts and p.suffix != ".rrd" and p.name != ".pipeline.lock":
                out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    """A project folder of its own (configs/ copied, so robot configs can be edited), the small
    preset recorded in it, and one complete run as the reference."""
    root = tmp_path_factory.mktemp("faults")
    shutil.copytree(ROOT / "configs", root / "configs")
    shutil.copytree(packaged("robots"), root / "configs" / "robots")    # shadow the packaged robots
    old = os.getcwd()
    os.chdir(root)
    try:
        simulate_small(root)
        assert run(root) == 0
        yield root, files_digest(root)
    finally:
        os.chdir(old)


def run(root: Path, capsys=None, **kw) -> int:
    kw.setdefault("allow_untrusted", True)       # the small preset's RSA is legitimately untrusted
    return run_pipeline(config=root / "pipeline.yaml", raw=root / "raw", processed=root / "processed",
                        reports=root / "reports", **kw)


def ran_tasks(out: str) -> set[str]:
    return {line.split()[-1] for line in out.splitlines() if "[    ran]" in line}


def assert_restored(root: Path, reference: dict[str, str]) -> None:
    assert run(root) == 0
    now = files_digest(root)
    assert now == reference, sorted(k for k in set(now) | set(reference) if now.get(k) != reference.get(k))


# ------------------------------------------------------------------ the cache is never wrong
def test_robot_config_is_an_input(project, capsys):
    root, reference = project
    robot = root / "configs/robots/panda.yaml"
    text = robot.read_text()
    robot.write_text(text.replace("d: 0.333", "d: 0.343", 1))
    capsys.readouterr()
    assert run(root) == 0
    ran = ran_tasks(capsys.readouterr().out)
    assert {"session/rsa/ingest", "dataset/RSA/identify", "dataset/P1/identify"} <= ran
    model = yaml.safe_load((root / "reports/RSA/model.yaml").read_text())
    params = pd.read_parquet(root / "processed/results/RSA_parameters.parquet")
    assert params.set_index("parameter").loc["d1", "nominal"] == pytest.approx(0.343)
    assert model["robot"] == "panda"
    robot.write_text(text)
    assert_restored(root, reference)


def test_pipeline_yaml_comment_and_other_entries_rerun_nothing_else(project, capsys):
    root, reference = project
    cfg_path = root / "pipeline.yaml"
    text = cfg_path.read_text()
    cfg_path.write_text(text + "\n# a comment\n")
    capsys.readouterr()
    assert run(root) == 0
    assert ran_tasks(capsys.readouterr().out) == set()
    cfg = yaml.safe_load(text)
    cfg["datasets"]["P2"]["max_samples"] = 700
    cfg_path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    assert run(root) == 0
    ran = ran_tasks(capsys.readouterr().out)
    assert {"dataset/P2/identify", "dataset/P2/validate"} <= ran
    assert not {k for k in ran if k.startswith(("session/", "dataset/P1/", "dataset/P3/", "dataset/Pall/",
                                                "dataset/RSA/", "dataset/GEO/", "dataset/nominal/"))}
    cfg_path.write_text(text)
    assert_restored(root, reference)


def test_corrupt_and_deleted_outputs_are_redone(project, capsys):
    root, reference = project
    sync = root / "processed/rsa/sync.parquet"
    params = root / "processed/results/P1_parameters.parquet"
    os.truncate(sync, 1000)
    os.truncate(params, 500)
    (root / "reports/P1/report.md").unlink()
    (root / "reports/GEO/errors.png").unlink()
    capsys.readouterr()
    assert run(root) == 0
    ran = ran_tasks(capsys.readouterr().out)
    assert {"session/rsa/sync", "dataset/P1/identify", "report/summary"} <= ran
    assert "session/rsa/ingest" not in ran                  # intact upstream outputs stay cached
    assert files_digest(root) == reference


def test_a_second_concurrent_run_is_refused(project):
    root, _ = project
    cat = Catalog.default(root / "raw", root / "processed", root / "reports", root / "pipeline.yaml")
    with run_lock(cat):
        with pytest.raises(InputError) as info:
            run(root)
    assert ".pipeline.lock" in str(info.value) and "--wait" in str(info.value)


def test_sigkill_during_each_stage_kind_then_recovery(project):
    """kill -9 while a session stage, an identification, a validation and the reports run."""
    root, reference = project
    args = [sys.executable, "-m", "cobot_calib", "run", "--config", str(root / "pipeline.yaml"), "--raw",
            str(root / "raw"), "--processed", str(root / "processed"), "--reports", str(root / "reports"),
            "--scheduler", "sync", "--force", "--allow-untrusted"]
    for marker in ("session/", "dataset/P2/identify", "dataset/P1/validate", "report/summary"):
        proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                                start_new_session=True)
        t0, seen = time.time(), ""
        while time.time() - t0 < 120 and proc.poll() is None:
            line = proc.stdout.readline()
            seen += line
            if marker in line:
                break
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        assert proc.returncode == -signal.SIGKILL, f"run finished before the kill at {marker}"
    assert_restored(root, reference)
    assert not list(root.rglob(".*.tmp"))


# ------------------------------------------------------------------ failures stay contained
def test_a_broken_validation_session_drops_only_its_column(project):
    root, reference = project
    mocap = root / "raw/grid/mocap.csv"
    data = mocap.read_bytes()
    mocap.write_bytes(data[: len(data) // 3])
    try:
        assert run(root) == 1                               # the grid session failed: reported
        for ds in ("P1", "Pall", "RSA", "GEO"):
            assert (root / f"reports/{ds}/model.yaml").exists()
        summary = (root / "reports/summary.md").read_text()
        assert "Unavailable validation sets" in summary and "| grid |" in summary
        stats = pd.read_parquet(root / "processed/results/P1_validation.parquet")
        validation = yaml.safe_load((root / "pipeline.yaml").read_text())["validation"]
        assert "grid" in validation and set(stats.validation) == set(validation) - {"grid"}
    finally:
        mocap.write_bytes(data)
    assert_restored(root, reference)


def test_a_typo_in_one_session_skips_only_what_depends_on_it(project, capsys):
    root, reference = project
    sy = root / "raw/sph_P3_r1/session.yaml"
    text = sy.read_text()
    sy.write_text(text.replace("repetition: 1", "repitition: 1"))
    try:
        capsys.readouterr()
        assert run(root) == 1                               # not 2: the run went on
        out = capsys.readouterr().out
        assert "repitition" in out and str(sy) in out
        assert not (root / "reports/P3/model.yaml").exists()      # no stale model next to FAILED
        assert not (root / "reports/P3/report.md").exists()
        assert not (root / "reports/rerun/P3.rrd").exists()
        assert (root / "reports/P1/model.yaml").exists()
        assert "**P3**: **FAILED**" in (root / "reports/summary.md").read_text()
    finally:
        sy.write_text(text)
    assert_restored(root, reference)


def test_no_validation_sets_still_writes_the_reports(project, tmp_path):
    root, _ = project
    cfg = yaml.safe_load((root / "pipeline.yaml").read_text())
    cfg["validation"] = []
    cfg["datasets"] = {k: cfg["datasets"][k] for k in ("P1", "RSA")}
    (tmp_path / "pipeline.yaml").write_text(yaml.safe_dump(cfg))
    code = run_pipeline(config=tmp_path / "pipeline.yaml", raw=root / "raw", processed=tmp_path / "processed",
                        reports=tmp_path / "reports", allow_untrusted=True, verbose=False)
    assert code == 0
    for ds in ("P1", "RSA"):
        assert (tmp_path / f"reports/{ds}/report.md").exists()
        assert (tmp_path / f"reports/rerun/{ds}.rrd").stat().st_size > 0
    assert "No validation sets are configured" in (tmp_path / "reports/summary.md").read_text()


# ------------------------------------------------------------------ degenerate data never trusted
def test_a_sphere_session_that_never_moves_is_untrusted(project, tmp_path):
    root, _ = project
    raw = tmp_path / "raw"
    shutil.copytree(root / "raw/sph_P1_r1", raw / "still")
    log = raw / "still/joints.csv"
    lines = log.read_text().splitlines()
    first = lines[1].split(",")
    log.write_text("\n".join([lines[0]] + [",".join([r.split(",")[0]] + first[1:]) for r in lines[1:2001]]) + "\n")
    (tmp_path / "pipeline.yaml").write_text(yaml.safe_dump(
        {"robot": "panda", "datasets": {"Still": {"method": "closed_chain", "sessions": ["still"]}}, "validation": []}))
    kw = dict(config=tmp_path / "pipeline.yaml", raw=raw, processed=tmp_path / "processed",
              reports=tmp_path / "reports", verbose=False)
    assert run_pipeline(**kw) == 1
    model = yaml.safe_load((tmp_path / "reports/Still/model.yaml").read_text())
    assert model["source"]["trusted"] is False
    assert any("degenerate data" in w or "ill-conditioned" in w for w in model["source"]["warnings"])
    assert run_pipeline(**kw, allow_untrusted=True) == 0
