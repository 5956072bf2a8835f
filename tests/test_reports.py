"""The Markdown reports and their figures (cobot_calib/report/summary.py, plots.py) on the real
pipeline run over the simulator's small preset: the tables parse back to the numbers in
processed/results/, the PNGs exist and are not empty, a failing dataset is reported."""
import json

import numpy as np
import pandas as pd
import pytest
import yaml

from cobot_calib.dag.run import run_pipeline
from conftest import simulate_small

MM = 1e3
DEG = np.degrees(1.0)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = simulate_small(tmp_path_factory.mktemp("reports"))
    cfg = yaml.safe_load((root / "pipeline.yaml").read_text())
    cfg["datasets"]["Broken"] = {"method": "closed_chain", "sessions": ["rsa"]}   # rsa is no sphere session
    cfg["validation"] = ["RSA", "grid", "sph_P2_r1"]                               # two mocap sets, one closed chain
    (root / "pipeline.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    code = run_pipeline(config=root / "pipeline.yaml", raw=root / "raw", processed=root / "processed",
                        reports=root / "reports", verbose=False, allow_untrusted=True)
    return root, code, cfg


def md_tables(text: str) -> list[dict]:
    """Every Markdown table: the heading above it, its header and its rows (cells as strings)."""
    out, heading, lines = [], None, text.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("#"):
            heading = line.lstrip("#").strip()
        if line.startswith("|") and i + 1 < len(lines) and lines[i + 1].startswith("|---"):
            header = [c.strip() for c in line.strip("|").split("|")]
            rows, i = [], i + 2
            while i < len(lines) and lines[i].startswith("|"):
                rows.append([c.strip() for c in lines[i].strip().strip("|").split("|")])
                i += 1
            out.append({"heading": heading, "header": header, "rows": rows})
            continue
        i += 1
    return out


def num(cell: str) -> float:
    return float("nan") if cell in ("—", "") else float(cell.replace("×", ""))


def close(cell: str, value: float, digits: int) -> bool:
    """The cell is ``value`` printed with ``digits`` decimals (or — for a missing value)."""
    if value is None or not np.isfinite(value):
        return cell == "—"
    return abs(num(cell) - value) <= 0.5 * 10 ** -digits + 1e-9


def results(root, name):
    return pd.read_parquet(root / "processed/results" / f"{name}.parquet")


def test_the_run_completes_except_the_broken_dataset(run):
    root, code, _ = run
    assert code == 1                                    # one dataset failed, the others completed
    for ds in ("P1", "Pall", "RSA", "GEO"):
        assert (root / "reports" / ds / "report.md").exists(), ds
    assert not (root / "reports/Broken/report.md").exists()


def test_summary_tables_are_the_results(run):
    root, _, cfg = run
    text = (root / "reports/summary.md").read_text()
    stats = results(root, "summary")
    tables = md_tables(text)
    seen = 0
    for t in (t for t in tables if t["heading"].startswith("Validation on")):
        entry = t["heading"].split("`")[1]
        rot = t["header"][6:] == ["e_R mean", "e_R max"]     # a set with a tool rigid body: e_R [4.4], deg
        assert t["header"] == ["dataset", "model", "samples", "mean", "std", "max"] + (["e_R mean", "e_R max"] if rot else [])
        for ds, model, n, *vals in t["rows"]:
            r = stats[(stats.dataset == ds) & (stats.model == model) & (stats.validation == entry)]
            assert len(r) == 1, (ds, model, entry)
            r = r.iloc[0]
            assert int(n) == r["n"]
            for cell, col in zip(vals, ("mean", "std", "max")):
                assert close(cell, r[col] * MM, 3), (ds, model, entry, col, cell, r[col])
            for cell, col in zip(vals[3:], ("rot_mean", "rot_max")):
                assert cell == "—" if not np.isfinite(r[col]) else close(cell, np.degrees(r[col]), 3), (ds, model, col)
            seen += 1
    assert seen == len(stats)                           # every result row is in the matrix, once
    # thesis Table 4.4 layout: statistics over the repetition models, recomputed from the results
    rep = next(t for t in tables if t["heading"].startswith("Over repetitions"))
    for ds, entry, n, *vals in rep["rows"]:
        g = stats[(stats.dataset == ds) & (stats.validation == entry) & stats.model.str.startswith("rep")]
        assert int(n) == len(g)
        sd = (lambda v: v.std(ddof=1) if len(v) > 1 else 0.0)
        want = [g["mean"].mean(), sd(g["mean"]), g["mean"].max(), g["max"].mean(), sd(g["max"]), g["max"].max()]
        for cell, w in zip(vals, want):
            assert close(cell, w * MM, 3), (ds, entry, cell, w)
    # the models table: the identification's numbers, as exported with each model
    models = next(t for t in tables if t["heading"] == "Models")
    assert [r[0] for r in models["rows"]] == [d for d in cfg["datasets"] if d != "Broken"]
    for ds, method, _, samples, rank, cond, sig, expected, trusted, link in models["rows"]:
        src = yaml.safe_load((root / "reports" / ds / "model.yaml").read_text())["source"]
        if "workspace_sigma_mm" in src:                 # the model's own workspace 1σ, as exported
            assert close(sig, src["workspace_sigma_mm"], 3)
            assert expected.startswith("×")
        else:
            assert sig == "—" and expected == "—"
        assert method == cfg["datasets"][ds]["method"] and link == f"[report]({ds}/report.md)"
        if "samples" in src:
            assert samples == f"{src['samples']} / {src['samples_available']}"
        if src.get("rank") is not None:
            assert int(rank.split("/")[0]) == src["rank"]
            assert float(cond) == pytest.approx(src["condition_number"], rel=5e-3)
        assert (trusted == "yes") == bool(src.get("trusted", True))


def test_verdicts_and_failures_are_readable(run):
    root, _, cfg = run
    text = (root / "reports/summary.md").read_text()
    verdicts = [l for l in text.split("## Verdicts")[1].split("\n## ")[0].splitlines() if l.startswith("- **")]
    assert len(verdicts) == len(cfg["datasets"])        # one line per dataset, the failed one included
    stats = results(root, "summary")
    nominal = stats[stats.dataset == "nominal"].set_index("validation")["mean"]
    for line in verdicts:
        ds = line.split("**")[1]
        if ds in ("Broken", "RSA"):
            continue
        assert f"[report]({ds}/report.md)" in line
        mine = stats[(stats.dataset == ds) & (stats.model == "pooled")].set_index("validation")["mean"]
        k = nominal / mine
        assert f"best `{k.idxmax()}`" in line and f"×{k.max():.2f}" in line
        assert f"worst `{k.idxmin()}`" in line and f"×{k.min():.2f}" in line
    assert "(own data)" in next(l for l in verdicts if l.startswith("- **P2**"))   # validated on its own session
    rsa = next(l for l in verdicts if l.startswith("- **RSA**"))
    assert "not trusted" in rsa and "too few measurements" in rsa
    # the failed dataset: said at the top, in the verdicts and in the table of failures
    assert "**FAILED: Broken**" in text.split("## Verdicts")[0]
    assert "- **Broken**: **FAILED**" in text and "dataset/Broken/identify" in text
    failed = next(t for t in md_tables(text) if t["heading"] == "Failed")
    assert failed["rows"][0][:3] == ["Broken", "`dataset/Broken/validate`", "skipped"]


def test_dataset_report_tables_are_the_results(run):
    root, _, _ = run
    for ds in ("Pall", "RSA", "GEO"):
        text = (root / "reports" / ds / "report.md").read_text()
        tables = md_tables(text)
        params = results(root, f"{ds}_parameters")
        table = next(t for t in tables if t["heading"] == "Model `pooled`")
        assert table["header"] == ["parameter", "unit", "nominal", "identified", "Δ", "1σ", "status"]
        p = params[params.model == "pooled"].set_index("parameter")
        assert [r[0] for r in table["rows"]] == list(p.index)
        for name, unit, *vals, status in table["rows"]:
            f = DEG if unit == "°" else MM
            r = p.loc[name]
            assert status == r["status"] and unit == ("°" if name.startswith(("alpha", "theta", "base_r")) else "mm")
            sd = r["std"] if r["std"] is not None and np.isfinite(r["std"]) else None
            for cell, v in zip(vals, (r["nominal"], r["identified"], r["delta"], sd)):
                assert close(cell, None if v is None else v * f, 4), (ds, name, cell, v)
        val = pd.concat([results(root, f"{ds}_validation"), results(root, "nominal_validation")])
        for t in (t for t in tables if t["heading"].startswith("Validation on")):
            entry = t["heading"].split("`")[1]
            nom = val[(val.dataset == "nominal") & (val.validation == entry)]["mean"].iloc[0]
            cols = t["header"]
            for row in t["rows"]:
                d, model, n, mean, sd, mx, factor = row[:7]
                cell_of = dict(zip(cols, row))
                r = val[(val.dataset == d) & (val.model == model) & (val.validation == entry)].iloc[0]
                assert int(n) == r["n"]
                for cell, col in ((mean, "mean"), (sd, "std"), (mx, "max")):
                    assert close(cell, r[col] * MM, 3), (ds, entry, model, col)
                assert close(factor, nom / r["mean"], 2)
                for head, col in (("e_R mean", "rot_mean"), ("e_R max", "rot_max")):   # e_R [4.4], deg, where measured
                    if head in cell_of:
                        cell = cell_of[head]
                        assert cell == "—" if not np.isfinite(r[col]) else close(cell, np.degrees(r[col]), 3)
                # every identified model records its training range; the nominal has none
                assert "beyond training range" in cols
                share = cell_of["beyond training range"]
                if d == "nominal":
                    assert share == "—" and not np.isfinite(r["outside_share"])
                else:
                    assert share == f"{r['outside_share'] * 100:.0f} %"
                    inside, outside = cell_of["RMS inside / outside"].split(" / ")
                    assert close(inside, r["rms_inside"] * MM, 3) and close(outside, r["rms_outside"] * MM, 3)
                if "own 1σ (RMS)" in cell_of:                            # the model's own prediction 1σ
                    assert close(cell_of["own 1σ (RMS)"], r["sigma_rms"] * MM, 3)


def test_repetition_deltas_and_identifiability(run):
    root, _, _ = run
    text = (root / "reports/Pall/report.md").read_text()
    tables = md_tables(text)
    params = results(root, "Pall_parameters")
    delta = next(t for t in tables if t["heading"].startswith("Δ per model"))
    assert delta["header"][:4] == ["parameter", "unit", "pooled", "rep1"]
    for name, unit, *cells in delta["rows"]:
        f = DEG if unit == "°" else MM
        for label, cell in zip(delta["header"][2:-1], cells):
            r = params[(params.model == label) & (params.parameter == name)].iloc[0]
            assert close(cell, r["delta"] * f if r["status"] == "identified" else None, 4), (label, name)
    payload = json.loads((root / "processed/_manifest/dataset__Pall__validate.json").read_text())["payload"]
    pooled = next(m for m in payload["models"] if m["label"] == "pooled")
    ident = next(t for t in tables if t["heading"] == "Identifiability")
    row = next(r for r in ident["rows"] if r[0] == "pooled")
    assert row[3] == f"{pooled['rank']} / {len(params[params.model == 'pooled'])}"
    assert float(row[4]) == pytest.approx(pooled["condition_number"], rel=5e-3)
    fixed = next(t for t in tables if t["header"] == ["parameter", "reason"])
    assert {r[0].strip("`"): r[1] for r in fixed["rows"]} == pooled["fixed"]
    # strongly correlated pairs: exactly those of the payload's correlation matrix
    names, corr = pooled["free"], np.array(pooled["correlation"], float)
    i, j = np.triu_indices(len(names), 1)
    strong = {(names[a], names[b]) for a, b in zip(i, j) if abs(corr[a, b]) > 0.9}
    pairs = next((t for t in tables if t["header"] == ["parameter", "parameter", "ρ"]), {"rows": []})
    assert {(a.strip("`"), b.strip("`")) for a, b, _ in pairs["rows"]} == strong
    assert "![parameter correlation](correlation.png)" in text


def test_joint_coverage_table_is_joint_coverage(run):
    from cobot_calib.identify.validation import joint_coverage
    from cobot_calib.io.models import load_model

    root, _, cfg = run
    model = load_model("panda")
    q = np.vstack([pd.read_parquet(root / "processed" / s / "joints.parquet").drop(columns="time").to_numpy()
                   for s in cfg["datasets"]["Pall"]["sessions"]])
    frac, _ = joint_coverage(q, model.q_min, model.q_max)
    text = (root / "reports/Pall/report.md").read_text()
    table = next(t for t in md_tables(text) if t["header"][:2] == ["joint", "unit"])
    assert [r[0] for r in table["rows"]] == list(model.joint_names)
    for (name, unit, limits, visited, covered), f, j in zip(table["rows"], frac, range(7)):
        assert covered == f"{100 * f:.0f} %"
        lo, hi = (float(x) for x in visited.split(" … "))
        assert lo == pytest.approx(np.degrees(q[:, j].min()), abs=0.06)
        assert hi == pytest.approx(np.degrees(q[:, j].max()), abs=0.06)
    assert f"All {len(q)} joint samples" in text


def test_figures_exist_and_are_not_trivial(run):
    from PIL import Image

    root, _, _ = run
    expect = {"P1": ["errors", "residuals", "correlation", "coverage", "tool_path"],
              "Pall": ["errors", "residuals", "correlation", "coverage", "tool_path"],
              "RSA": ["errors", "residuals", "correlation", "coverage", "tool_path"],
              "GEO": ["errors", "residuals", "coverage", "tool_path"]}      # no covariance: no correlation
    for ds, names in expect.items():
        text = (root / "reports" / ds / "report.md").read_text()
        assert "not drawn" not in text and "differ from the validation errors" not in text, ds
        for name in names:
            png = root / "reports" / ds / f"{name}.png"
            assert f"]({name}.png)" in text, (ds, name)
            assert png.stat().st_size > 20_000, (ds, name, png.stat().st_size)
            with Image.open(png) as im:
                assert im.format == "PNG" and im.width >= 400 and im.height >= 250
                # not a blank canvas: a good share of the pixels are not the background
                a = np.asarray(im.convert("L").resize((200, 100)))
                assert (a < 250).mean() > 0.05, (ds, name)
    # the tool-path figure uses a held-out mocap set: RSA's own session is not its test
    assert "tool positions on `grid`" in (root / "reports/RSA/report.md").read_text()
    assert "tool positions on `RSA`" in (root / "reports/P1/report.md").read_text()


def test_renderer_draws_here_and_in_workers_and_reports_errors(tmp_path):
    from cobot_calib.report import plots as P

    sets = {"A": {"nominal": np.linspace(1e-4, 2e-3, 50), "X pooled": np.linspace(1e-5, 2e-4, 50)}}
    for workers in (0, 2):
        with P.Renderer(workers) as r:
            r.submit("ok", P.error_distributions, sets, "title", tmp_path / f"ok{workers}.png")
            r.submit("bad", P.error_distributions, "not a dict", "title", tmp_path / f"bad{workers}.png")
            out = r.results()
        assert out["ok"][0] is None and (tmp_path / f"ok{workers}.png").stat().st_size > 10_000
        assert out["bad"][0] and "Error" in out["bad"][0] and not (tmp_path / f"bad{workers}.png").exists()
        assert not list(tmp_path.glob(".*.tmp"))       # atomic writes leave no temporaries
    # a worker that dies drawing a job: that job is reported, the others are drawn
    import os

    with P.Renderer(2) as r:
        if not r.parallel:
            pytest.skip("no worker processes here")
        r.submit("crash", os._exit, 3)
        for i in range(4):
            r.submit(i, P.error_distributions, sets, "title", tmp_path / f"after{i}.png")
        out = r.results()
    assert "died" in out["crash"][0]
    assert all(out[i][0] is None and (tmp_path / f"after{i}.png").exists() for i in range(4))
