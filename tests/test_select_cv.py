"""``select: cv`` (issue 15 item 5): grouped K-fold cross-validation over a ladder of candidate
models on the training data only; the winner refitted on all of it; the report's CV table;
``pipeline check`` suggesting it for small data sets."""
import subprocess
import sys

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from cobot_calib.config import DatasetSpec
from cobot_calib.identify.least_squares import Measurements
from cobot_calib.identify.selection import cross_validate, grouped_folds
from cobot_calib.io.models import load_model
from cobot_calib.kinematics import tool_points
from cobot_calib.tasks.methods import cv_groups, cv_ladder


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 12), min_size=2, max_size=80), st.integers(2, 6), st.integers(0, 5))
def test_grouped_folds_never_split_a_group(labels, k, seed):
    groups = np.array(labels)
    n_groups = len(np.unique(groups))
    if not 2 <= k <= n_groups:
        with pytest.raises(ValueError):
            grouped_folds(groups, k, seed)
        return
    folds = grouped_folds(groups, k, seed)
    assert len(folds) == k
    tests = np.concatenate([te for _, te in folds])
    assert np.array_equal(np.sort(tests), np.arange(len(groups)))          # every sample tested once
    sizes = []
    for train, test in folds:
        assert not set(groups[train]) & set(groups[test])                 # a group on one side only
        assert len(train) + len(test) == len(groups)
        sizes.append(len(np.unique(groups[test])))
    assert max(sizes) - min(sizes) <= 1


def _data(truth, nominal, n, noise, seed):
    q = nominal.random_configurations(n, rng=seed, margin=0.2)
    p = tool_points(truth, q).reshape(n, -1, 3)
    return Measurements(q, points=p + np.random.default_rng(seed + 7).normal(0, noise, p.shape))


def _ladder(nominal):
    dh = [nm for nm in nominal.parameter_names() if nm.rstrip("0123456789") in ("a", "d", "alpha", "theta")]
    return {"registration only": {"fix": dh}, "full geometry": {}}


@pytest.fixture(scope="module")
def panda():
    return load_model("panda").with_tool_points([[0, 0, 0.1], [0.06, 0, 0.08], [0, 0.06, 0.08]])


def test_cv_picks_the_full_model_when_the_geometry_is_wrong(panda):
    truth = panda.with_parameters({"a3": 0.0845, "d5": 0.386, "theta4": 0.004, "alpha2": np.pi / 2 + 0.003})
    meas = _data(truth, panda, 80, 1e-4, 0)
    sel = cross_validate(panda, meas, _ladder(panda), cv_groups(meas), k=5)
    assert sel.best == "full geometry"
    rms = {r["candidate"]: r["cv_rms"] for r in sel.table}
    assert rms["full geometry"] < 0.5 * rms["registration only"]
    assert sel.model.rms < 2e-4 and sel.folds == 5 and sel.groups == 80     # refitted on every posture


def test_cv_keeps_registration_only_when_the_nominal_is_right(panda):
    """Truth = nominal, few noisy postures: freeing the geometry only fits noise, the held-out
    folds say so."""
    meas = _data(panda, panda, 14, 1e-3, 1)
    sel = cross_validate(panda, meas, _ladder(panda), cv_groups(meas), k=7)
    assert sel.best == "registration only"
    assert "← selected" in next(l for l in sel.summary_lines() if l.startswith("registration only"))


def test_ladder_and_groups():
    panda = load_model("panda")
    spec = DatasetSpec(method="closed_chain", sessions=["s"], select="cv", fix=["d1"])
    ladder = cv_ladder(panda, spec)
    assert list(ladder)[:3] == ["registration only", "joint offsets", "full geometry"]
    assert "full geometry + compliance" in ladder and "joint offsets + compliance" in ladder   # panda has inertials
    assert all("d1" in kw["fix"] for kw in ladder.values())                # the dataset's fix holds everywhere
    assert not any(nm.startswith("theta") for nm in ladder["joint offsets"]["fix"])
    assert sum(isinstance(kw.get("prior"), dict) for kw in ladder.values()) == 2
    assert ladder["full geometry, prior from the evidence"]["prior"] == "evidence"
    assert ladder["full geometry + compliance, prior from the evidence"]["prior"] == "evidence"
    aubo = cv_ladder(load_model("aubo_i5"), spec)
    assert "full geometry + compliance" not in aubo and "full geometry + compliance, prior from the evidence" not in aubo
    sockets = Measurements(np.zeros((6, 7)), socket=np.array([0, 0, 1, 1, 2, 2]))
    assert np.array_equal(cv_groups(sockets), [0, 0, 1, 1, 2, 2])          # a socket is never split
    with pytest.raises(ValueError, match="select"):
        DatasetSpec(method="geometric", sessions=["s"], select="cv")


@pytest.mark.slow
def test_select_cv_through_pipeline_run(tmp_path):
    """A ``select: cv`` dataset: the report's CV table (every candidate, the winner and why),
    the selection in model.yaml's source, the winner is the lowest CV RMS; validation sets are
    not read for it (the selection does not change when the validation list does)."""
    from cobot_calib.dag.run import run_pipeline

    raw = tmp_path / "raw"
    for extra in ([], ["--pipeline-config", str(tmp_path / "full.yaml")]):
        out = subprocess.run([sys.executable, "-m", "cobot_calib", "simulate", "--small", "--raw", str(raw), *extra],
                             capture_output=True, text=True)
        assert out.returncode == 0, out.stderr
    cfg = yaml.safe_load((tmp_path / "full.yaml").read_text())
    cfg["datasets"] = {"RSAcv": {**cfg["datasets"]["RSA"], "select": "cv"}}
    sel = {}
    for validation in (["grid"], ["grid", "RSAcv"]):
        cfg["validation"] = validation
        (tmp_path / "pipeline.yaml").write_text(yaml.safe_dump(cfg))
        code = run_pipeline(config=tmp_path / "pipeline.yaml", raw=raw, processed=tmp_path / "processed",
                            reports=tmp_path / "reports", scheduler="sync", verbose=False, allow_untrusted=True)
        assert code == 0
        src = yaml.safe_load((tmp_path / "reports/RSAcv/model.yaml").read_text())["source"]
        sel[len(validation)] = src["selection"]
    assert sel[1] == sel[2]
    s = sel[1]
    best = min((r for r in s["table"] if r["cv_rms"] is not None), key=lambda r: r["cv_rms"])
    assert best["candidate"] == s["best"] and len(s["table"]) == 9
    report = (tmp_path / "reports/RSAcv/report.md").read_text()
    assert "## Model selection (cross-validation)" in report and f"**{s['best']}** (selected)" in report
    assert "Why: lowest" in report


def test_check_suggests_select_cv_for_a_small_dataset(monkeypatch, tmp_path):
    """``pipeline check`` of a dataset with few samples (static postures) suggests ``select: cv``;
    not once the dataset has it, nor for a large one."""
    from types import SimpleNamespace

    from cobot_calib.report import check as C

    panda = load_model("panda")
    n = {"rows": 40}
    monkeypatch.setattr(C, "load_session", lambda catalog, s: SimpleNamespace(robot="panda", kind="static"))
    monkeypatch.setattr(C, "session_model", lambda spec: panda)
    monkeypatch.setattr(C, "read_samples", lambda catalog, s, spec, model: SimpleNamespace(
        q=panda.random_configurations(n["rows"], rng=0), time=None))
    monkeypatch.setattr(C, "coverage_section", lambda *a, **k: [])
    for select, rows, expect in ((None, 40, True), ("cv", 40, False), (None, 5000, False)):
        n["rows"] = rows
        cfg = SimpleNamespace(datasets={"T": DatasetSpec(method="mocap", sessions=["t"], select=select)}, validation=[])
        _, warns = C.check_dataset(None, cfg, "T", tmp_path)
        assert any("select: cv" in w for w in warns) == expect, (select, rows, warns)


def test_check_suggests_a_prior_for_poor_coverage_unless_cv_chooses(monkeypatch, tmp_path):
    """Poor coverage: `pipeline check` suggests a prior, except when the dataset already lets
    cross-validation choose among prior strengths (`select: cv`) or has a prior."""
    from types import SimpleNamespace

    from cobot_calib.report import check as C

    panda = load_model("panda")
    monkeypatch.setattr(C, "load_session", lambda catalog, s: SimpleNamespace(robot="panda", kind="static"))
    monkeypatch.setattr(C, "session_model", lambda spec: panda)
    monkeypatch.setattr(C, "read_samples", lambda catalog, s, spec, model: SimpleNamespace(
        q=panda.random_configurations(5000, rng=0), time=None))
    monkeypatch.setattr(C, "coverage_section", lambda model, q, thr, why, warns, png, title:
                        warns.append("poor joint coverage (< 70 % of the range): joint1") or [])
    for select, prior, expect in ((None, None, True), ("cv", None, False), (None, "evidence", False)):
        cfg = SimpleNamespace(datasets={"T": DatasetSpec(method="mocap", sessions=["t"], select=select, prior=prior)},
                              validation=[])
        _, warns = C.check_dataset(None, cfg, "T", tmp_path)
        assert any("give the dataset a prior" in w for w in warns) == expect, (select, prior, warns)


def test_prior_record_says_which_prior_the_model_had():
    """The record's prior is the evidence's groups, the dataset's prior, or — under select: cv —
    the winner's own (none when the winner has none, whatever the dataset's prior)."""
    from types import SimpleNamespace

    from cobot_calib.identify.least_squares import prior_sigmas
    from cobot_calib.tasks.methods import prior_record

    panda = load_model("panda")
    given = DatasetSpec(method="mocap", sessions=["s"], prior={"length": 1e-3, "angle": 2e-3})
    cv = given.model_copy(update={"select": "cv"})
    ev = SimpleNamespace(prior_groups={"length": 4e-4, "twist": 1e-3, "offset": 5e-3}, prior={"a1": 4e-4})
    assert prior_record(ev, given) == {"from": "evidence", "length": 4e-4, "twist": 1e-3, "offset": 5e-3}
    fixed = SimpleNamespace(prior_groups={}, prior=prior_sigmas(panda, 1e-3, 2e-3))
    assert prior_record(fixed, given) == {"length": 1e-3, "angle": 2e-3, "tool": None}
    none = SimpleNamespace(prior_groups={}, prior={})
    assert prior_record(none, given) is None and prior_record(none, cv) is None
    won = SimpleNamespace(prior_groups={}, prior=prior_sigmas(panda.with_tool_points([[0, 0, 0.1]]), 2e-4, 3e-4, tool=5e-4))
    assert prior_record(won, cv) == {"length": 2e-4, "angle": 3e-4, "tool": 5e-4}


def test_check_suggests_the_evidence_prior_for_one_socket_pair(monkeypatch, tmp_path):
    """A small closed-chain dataset on one socket pair cannot be cross-validated (each fold would
    lose the distance): ``pipeline check`` suggests ``prior: evidence``, not ``select: cv`` — and
    nothing once the dataset has a prior; three sockets get the select: cv advice."""
    from types import SimpleNamespace

    from cobot_calib.report import check as C

    panda = load_model("panda")
    monkeypatch.setattr(C, "load_session", lambda catalog, s: SimpleNamespace(robot="panda", point=s[:2], kind="sphere"))
    monkeypatch.setattr(C, "session_model", lambda spec: panda)
    monkeypatch.setattr(C, "read_samples", lambda catalog, s, spec, model: SimpleNamespace(
        q=panda.random_configurations(30, rng=0), time=np.arange(30) * 0.01))
    monkeypatch.setattr(C, "coverage_section", lambda *a, **k: [])
    for sessions, prior, evidence, cv in ((["h0", "h1"], None, True, False), (["h0", "h1"], "evidence", False, False),
                                          (["h0", "h1", "h2"], None, False, True)):
        cfg = SimpleNamespace(datasets={"T": DatasetSpec(method="closed_chain", sessions=sessions, prior=prior)}, validation=[])
        _, warns = C.check_dataset(None, cfg, "T", tmp_path)
        assert any("`prior: evidence`" in w and "socket" in w for w in warns) == evidence, (sessions, prior, warns)
        assert any("select: cv" in w for w in warns) == cv, (sessions, prior, warns)


def test_check_counts_the_static_windows_of_a_joint_log():
    """For random / grid motions the observations are the static windows of the joint log, not
    its samples: 6000 samples with three 1-s stops are a small data set of 3."""
    from types import SimpleNamespace

    from cobot_calib.report.check import observations

    t = np.arange(6000) * 0.005                                        # 30 s at 200 Hz
    q = np.tile(np.sin(t)[:, None], (1, 7))
    for start in (5.0, 15.0, 25.0):                                     # hold still for 1 s
        m = (t >= start) & (t < start + 1.0)
        q[m] = q[np.flatnonzero(m)[0]]
    log = SimpleNamespace(q=q, time=t)
    assert observations(SimpleNamespace(kind="random"), log) == 3
    assert observations(SimpleNamespace(kind="sphere"), log) == 6000
    assert observations(SimpleNamespace(kind="static"), SimpleNamespace(q=q[:37], time=None)) == 37
