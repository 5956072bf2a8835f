"""The thesis's plots (issue 16 deliverable 6): base sway over time (Fig. 3.3) from the base
stage's per-sample frames and the DH parameter deviations over repetitions (Fig. 3.9)."""
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from cobot_calib.catalog import Catalog
from cobot_calib.geometry import invert_transform, make_transform
from cobot_calib.io.parquet import write_parquet
from cobot_calib.report import plots as P
from cobot_calib.report.summary import FIGURES, dataset_report


@pytest.fixture
def catalog(tmp_path):
    return Catalog(raw=tmp_path / "raw", processed=tmp_path / "processed", reports=tmp_path / "reports",
                   config=tmp_path / "pipeline.yaml")


def _write_base(catalog, session, T_base_world, t):
    cols = {"time": t}
    cols.update({f"T_{i}{j}": T_base_world[:, i, j] for i in range(4) for j in range(4)})
    path = catalog.stage_file(session, "base")
    path.parent.mkdir(parents=True, exist_ok=True)
    write_parquet(pd.DataFrame(cols), path, units={"time": "s"})


def _swaying(n, seed):
    """Base poses with a known small sway: rotation exp(φ_i)·R0 and translation p0 + d_i."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 240.0
    phi = 1e-4 * np.column_stack([np.sin(2 * np.pi * 1.1 * t), np.cos(2 * np.pi * 0.6 * t), np.sin(2 * np.pi * 0.3 * t)])
    phi -= phi.mean(axis=0)
    d = 2e-4 * np.column_stack([np.sin(2 * np.pi * 0.9 * t), np.sin(2 * np.pi * 0.4 * t + 1), np.cos(2 * np.pi * 2 * t)])
    R0 = Rotation.random(random_state=rng)
    p0 = rng.uniform(-2, 2, 3)
    T_wb = make_transform((Rotation.from_rotvec(phi) * R0).as_matrix(), p0 + d)
    return t, T_wb, phi, d


def test_base_sway_recovers_the_known_sway(catalog):
    t, T_wb, phi, d = _swaying(2000, 1)
    T_bw = invert_transform(T_wb)
    T_bw[100:110] = np.nan                               # samples without a frame are left out
    _write_base(catalog, "rsa", T_bw, t + 5.0)
    sway = P.base_sway(catalog, ["rsa", "missing"])
    s = sway["sessions"]["rsa"]
    keep = np.ones(len(t), bool)
    keep[100:110] = False
    assert list(sway["sessions"]) == ["rsa"] and len(s["t"]) == keep.sum() and s["t"][0] == 0.0
    np.testing.assert_allclose(s["dpos"], d[keep] - np.median(d[keep], axis=0), atol=1e-12)
    np.testing.assert_allclose(s["tilt"], phi[keep] - phi[keep].mean(axis=0), atol=1e-8)   # 2nd order in φ


def test_base_sway_without_base_frames_is_none(catalog):
    assert P.base_sway(catalog, ["sph_P1_r1"]) is None


def _parameters(reps=5, seed=0):
    rng = np.random.default_rng(seed)
    names = ["a1", "alpha1", "d1", "theta2", "tool1_x", "base_x"]
    rows = []
    for model in ["pooled"] + [f"rep{k}" for k in range(1, reps + 1)]:
        for n in names:
            fixed = n == "d1" or (n == "theta2" and model == "rep2")
            delta = 0.0 if fixed else float(rng.normal(0, 1e-3))
            rows.append({"dataset": "P1", "model": model, "parameter": n, "nominal": 0.1, "identified": 0.1 + delta,
                         "delta": delta, "std": np.nan if fixed else float(rng.uniform(1e-4, 2e-4)),
                         "status": "fixed" if fixed else "identified", "reason": ""})
    return pd.DataFrame(rows)


def test_repetition_deviations_per_identified_parameter():
    params = _parameters()
    dev = P.repetition_deviations(params)
    assert dev["names"] == ["a1", "alpha1", "theta2", "tool1_x"]      # d1 never identified, base_x not DH
    assert dev["reps"] == ["rep1", "rep2", "rep3", "rep4", "rep5"]
    reps = params[params.model.str.startswith("rep")]
    for i, n in enumerate(dev["names"]):
        for k, r in enumerate(dev["reps"]):
            row = reps[(reps.model == r) & (reps.parameter == n)].iloc[0]
            want = row["delta"] if row["status"] == "identified" else np.nan
            np.testing.assert_equal(dev["delta"][i, k], want)
    assert np.isnan(dev["delta"][2, 1])                               # theta2 fixed in rep2
    pooled = params[params.model == "pooled"].set_index("parameter")
    np.testing.assert_allclose(dev["pooled_delta"], pooled.loc[dev["names"], "delta"])


def test_repetition_deviations_need_two_repetitions():
    assert P.repetition_deviations(_parameters(reps=1)) is None
    assert P.repetition_deviations(pd.DataFrame()) is None


def test_figures_are_drawn_and_referenced_by_the_dataset_report(catalog, tmp_path):
    t, T_wb, _, _ = _swaying(5000, 2)
    _write_base(catalog, "rsa", invert_transform(T_wb), t)
    _write_base(catalog, "circles", invert_transform(T_wb[:300]), t[:300])
    out = Path(catalog.report_dir("P1"))
    out.mkdir(parents=True, exist_ok=True)
    P.base_sway_plot(P.base_sway(catalog, ["rsa", "circles"]), "sway", out / FIGURES["sway"])
    P.repetitions_plot(P.repetition_deviations(_parameters()), "reps", out / FIGURES["repetitions"])
    for key in ("sway", "repetitions"):
        png = (out / FIGURES[key]).read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
    stats = pd.DataFrame(columns=["dataset", "model", "validation", "n", "mean", "std", "max", "rms"])
    text = dataset_report(catalog, "P1", [], stats, {"sway": FIGURES["sway"], "repetitions": FIGURES["repetitions"]})
    assert "![base sway over time](base_sway.png)" in text
    assert "![DH parameter deviations over repetitions](repetitions.png)" in text
