"""The DAG runner: a dask LocalCluster over TCP runs the same graph with the same results, and a
run killed with SIGKILL at any moment leaves nothing the next run trusts wrongly."""
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest
import yaml

from cobot_calib.dag.runner import Context, Task, run_graph, summarise
from cobot_calib.catalog import Catalog
from cobot_calib.io.models import load_model
from cobot_calib.dag.run import run_pipeline
from synthetic import perturbed, socket_configurations

BALL = [0.0, 0.0, 0.15]


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    root = tmp_path_factory.mktemp("dagproj")
    true = perturbed(load_model("panda").with_tool_points([BALL]), seed=4)
    sessions = []
    for p, c in {"P1": [0.5, 0.0, 0.3], "P2": [0.45, 0.3, 0.35]}.items():
        for rep in (1, 2, 3):
            name = f"sph_{p}_r{rep}"
            d = root / "raw" / name
            d.mkdir(parents=True)
            q = socket_configurations(true, np.array(c), 400, seed=10 * rep + len(p))
            np.savetxt(d / "q.csv", q, delimiter=",", fmt="%.12f")
            (d / "session.yaml").write_text(yaml.safe_dump({"kind": "sphere", "point": p, "repetition": rep,
                                                            "tool": BALL, "joints": {"file": "q.csv", "format": "configs"}}))
            sessions.append(name)
    cfg = {"datasets": {"P1": {"method": "closed_chain", "sessions": [s for s in sessions if "P1" in s], "repeat_by": "repetition"},
                        "P2": {"method": "closed_chain", "sessions": [s for s in sessions if "P2" in s], "repeat_by": "repetition"},
                        "Pall": {"method": "closed_chain", "sessions": sessions, "repeat_by": "repetition",
                                 "distances": [{"points": ["P1", "P2"], "value": float(np.linalg.norm([0.05, -0.3, -0.05]))}]}},
           "validation": ["P1", "P2"]}
    (root / "pipeline.yaml").write_text(yaml.safe_dump(cfg))
    return root


def kw(root, tag):
    return dict(config=root / "pipeline.yaml", raw=root / "raw", processed=root / tag / "processed",
                reports=root / tag / "reports")


def summary(root, tag):
    return pd.read_parquet(root / tag / "processed/results/summary.parquet").sort_values(["dataset", "model", "validation"])


def test_local_cluster_over_tcp_gives_the_same_results(project):
    assert run_pipeline(**kw(project, "threads"), scheduler="threads", verbose=False, allow_untrusted=True) == 0
    assert run_pipeline(**kw(project, "cluster"), scheduler="local-cluster", workers=2, verbose=False, allow_untrusted=True) == 0
    a, b = summary(project, "threads"), summary(project, "cluster")
    pd.testing.assert_frame_equal(a.reset_index(drop=True), b.reset_index(drop=True))


def test_sigkill_midway_then_rerun_is_consistent(project):
    ref = summary(project, "threads") if (project / "threads").exists() else None
    if ref is None:
        assert run_pipeline(**kw(project, "threads"), verbose=False, allow_untrusted=True) == 0
        ref = summary(project, "threads")
    k = kw(project, "killed")
    args = [sys.executable, "-m", "cobot_calib", "run", "--config", str(k["config"]), "--raw", str(k["raw"]),
            "--processed", str(k["processed"]), "--reports", str(k["reports"]), "--scheduler", "sync"]
    manifest = k["processed"] / "_manifest"
    for wait_for in (3, 9):   # kill after a few tasks, then later in a second attempt
        proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        t0 = time.time()
        while time.time() - t0 < 60 and proc.poll() is None:
            if manifest.exists() and len(list(manifest.glob("*.json"))) >= wait_for:
                break
            time.sleep(0.005)
        finished_first = proc.poll() is not None
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        assert not finished_first and proc.returncode == -signal.SIGKILL  # really killed midway
    # every recorded task's outputs exist (a record is written only after its outputs)
    import json
    for rec in manifest.glob("*.json"):
        for out in json.loads(rec.read_text())["outputs"]:
            assert os.path.exists(out["path"]) and os.path.getsize(out["path"]) == out["size"], (rec.name, out)
    assert run_pipeline(**k, verbose=False, allow_untrusted=True) == 0
    got = summary(project, "killed")
    pd.testing.assert_frame_equal(ref.reset_index(drop=True), got.reset_index(drop=True))
    assert not list((project / "killed").rglob(".*.tmp"))


def _boom(ctx, task, *up):
    raise RuntimeError("broken on purpose")


def _ok(ctx, task, *up):
    return {"n": len(up)}


def test_failures_are_isolated_and_reported(tmp_path):
    ctx = Context(Catalog(tmp_path / "raw", tmp_path / "processed", tmp_path / "reports", tmp_path / "c.yaml"),
                  verbose=False)
    tasks = {"a": Task("a", _boom), "b": Task("b", _ok, ["a"]), "c": Task("c", _ok),
             "r": Task("r", _ok, ["b", "c"], kind="report", needs=[])}
    res = run_graph(ctx, tasks, scheduler="sync")
    assert res["a"]["status"] == "failed" and "broken on purpose" in res["a"]["error"]
    assert res["b"]["status"] == "skipped" and res["c"]["status"] == "ran" and res["r"]["status"] == "ran"
    lines, code = summarise(res)
    assert code == 1 and any("broken on purpose" in l for l in lines)
