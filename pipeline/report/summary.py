"""Markdown reports (DESIGN.md §6): ``reports/summary.md`` (every model × every validation set,
thesis-table layout, a verdict per dataset) and ``reports/<dataset>/report.md`` (parameters with
Δ and 1σ, identifiability, validation, plots)."""
from __future__ import annotations

import numpy as np
import pandas as pd

from pipeline.identify.validation import repetition_stats
from pipeline.io.files import atomic_write_text
from pipeline.io.parquet import read_parquet, write_parquet

MM = 1e3


def _fmt(v, digits=3) -> str:
    return "—" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.{digits}f}"


def md_table(header: list[str], rows: list[list]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return out


def validation_rows(stats: pd.DataFrame) -> list[str]:
    lines = []
    for entry, g in stats.groupby("validation", sort=False):
        lines += ["", f"### Validation on `{entry}` (position error, mm)", ""]
        rows = [[r["dataset"], r["model"], r["n"], _fmt(r["mean"] * MM), _fmt(r["std"] * MM), _fmt(r["max"] * MM)]
                for _, r in g.iterrows()]
        lines += md_table(["dataset", "model", "samples", "mean", "std", "max"], rows)
    return lines


def repetition_table(stats: pd.DataFrame) -> list[str]:
    reps = stats[stats.model.str.startswith("rep")]
    if reps.empty:
        return []
    lines = ["", "## Over repetitions (thesis Table 4.4 / 4.5 layout, mm)", "",
             "Statistics over the per-repetition models: of their mean error and of their max error.", ""]
    rows = []
    for (ds, entry), g in reps.groupby(["dataset", "validation"], sort=False):
        r = repetition_stats(g.to_dict("records"))
        rows.append([ds, entry, r["n_models"], _fmt(r["mean_of_mean"] * MM), _fmt(r["std_of_mean"] * MM),
                     _fmt(r["max_of_mean"] * MM), _fmt(r["mean_of_max"] * MM), _fmt(r["std_of_max"] * MM),
                     _fmt(r["max_of_max"] * MM)])
    lines += md_table(["dataset", "validation", "models", "mean ē: mean", "std", "max",
                       "max e: mean", "std", "max"], rows)
    return lines


def verdict(ds: str, models: list[dict], stats: pd.DataFrame) -> str:
    pooled = next((m for m in models if m["label"] == "pooled"), models[0] if models else None)
    if pooled is None:
        return f"- **{ds}**: no model"
    untrusted = [w for w in pooled.get("warnings", []) if w.startswith("untrusted")]
    if untrusted:
        return f"- **{ds}**: not trusted — {untrusted[0]}"
    parts = []
    nom = stats[stats.dataset == "nominal"].set_index("validation")
    mine = stats[(stats.dataset == ds) & (stats.model == pooled["label"])].set_index("validation")
    for entry in mine.index:
        if entry in nom.index and mine.loc[entry, "mean"] > 0:
            k = nom.loc[entry, "mean"] / mine.loc[entry, "mean"]
            word = "improved" if k > 1.05 else ("unchanged" if k > 0.95 else "WORSE")
            parts.append(f"{word} ×{k:.2f} on {entry} ({nom.loc[entry, 'mean'] * MM:.3f} → "
                         f"{mine.loc[entry, 'mean'] * MM:.3f} mm mean)")
    doubt = [w for w in pooled.get("warnings", []) if not w.startswith("untrusted")]
    tail = f"; note: {doubt[0]}" if doubt else ""
    return f"- **{ds}** ({pooled.get('method', '')}): " + ("; ".join(parts) or "no common validation set") + tail


def dataset_report(catalog, ds: str, models: list[dict], stats: pd.DataFrame) -> str:
    lines = [f"# Dataset {ds}", ""]
    try:
        params, _ = read_parquet(catalog.results_file(f"{ds}_parameters"))
    except FileNotFoundError:
        params = pd.DataFrame()
    for m in models:
        lines += [f"## Model `{m['label']}`", "",
                  f"- method: {m.get('method')}, samples used: {m.get('samples')} of {m.get('samples_available')}",
                  f"- residual RMS: {_fmt(m.get('rms_start', np.nan) * MM)} mm (start) → {_fmt(m.get('rms', np.nan) * MM)} mm",
                  f"- identifiability: rank {m.get('rank')}, condition number {m.get('condition_number', float('nan')):.3g}",
                  f"- exported: `{m.get('model_yaml')}`, `{m.get('model_urdf')}`"]
        for w in m.get("warnings", []):
            lines.append(f"- **warning**: {w}")
        if m.get("sockets"):
            for nm, c in zip(m.get("socket_names", []), m["sockets"]):
                lines.append(f"- socket {nm}: ({c[0] * MM:.3f}, {c[1] * MM:.3f}, {c[2] * MM:.3f}) mm")
        fixed = m.get("fixed", {})
        if fixed:
            lines += ["", "Fixed parameters:", ""]
            lines += [f"- `{k}`: {v}" for k, v in fixed.items()]
        if not params.empty:
            p = params[params.model == m["label"]]
            rows = []
            for _, r in p.iterrows():
                ang = r.parameter.startswith(("alpha", "theta", "base_r"))
                f = np.degrees(1.0) if ang else MM
                unit = "°" if ang else "mm"
                rows.append([r.parameter, unit, _fmt(r.nominal * f, 4), _fmt(r.identified * f, 4),
                             _fmt(r.delta * f, 4), _fmt(r["std"] * f if r["std"] is not None and np.isfinite(r["std"]) else None, 4),
                             r.status])
            lines += ["", "Parameters (Δ = identified − nominal; 1σ from the residual covariance):", ""]
            lines += md_table(["parameter", "unit", "nominal", "identified", "Δ", "1σ", "status"], rows)
        lines.append("")
    sub = stats[stats.dataset.isin([ds, "nominal"])]
    lines += validation_rows(sub)
    lines += ["", "![errors](errors.png)", ""]
    return "\n".join(lines) + "\n"


def error_plot(catalog, ds: str, path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frames = []
    for name in (ds, "nominal"):
        f = catalog.results_file(f"{name}_errors")
        if f.exists():
            frames.append(read_parquet(f)[0])
    if not frames:
        return
    df = pd.concat(frames)
    df = df[(df.model.isin(["pooled", "nominal"]))]
    entries = list(dict.fromkeys(df.validation))
    fig, axes = plt.subplots(1, max(len(entries), 1), figsize=(5 * max(len(entries), 1), 3.6), squeeze=False)
    for ax, entry in zip(axes[0], entries):
        g = df[df.validation == entry]
        hi = np.nanpercentile(g.error * MM, 99.5) if len(g) else 1.0
        for (dname, model), gg in g.groupby(["dataset", "model"]):
            ax.hist(gg.error * MM, bins=40, range=(0, hi), alpha=0.6,
                    label=f"{'nominal' if dname == 'nominal' else ds} (mean {gg.error.mean() * MM:.3f} mm)")
        ax.set_xlabel("position error [mm]")
        ax.set_ylabel("samples")
        ax.set_title(f"{ds}: validation on {entry}")
        ax.legend(fontsize=8)
    fig.tight_layout()
    from pipeline.io.files import atomic_path
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


def write_reports(ctx, task, *records):
    """The report task: summary.md, every dataset's report.md, the summary table."""
    cat = ctx.catalog
    ok = [r["payload"] for r in records if r["status"] in ("ran", "cached")]
    failed = [r for r in records if r["status"] not in ("ran", "cached")]
    stats = pd.DataFrame([row for p in ok for row in p["stats"]])
    models = {p["dataset"]: p.get("models", []) for p in ok if p["dataset"] != "nominal"}
    lines = ["# Calibration summary", "",
             "Every model (nominal included) on every validation set: position error ‖e_p‖ per "
             "sample, mean / std / max in mm. Closed-chain sets: distance of each ball position from "
             "its socket centre (as predicted by the model); mocap sets: distance between predicted and "
             "measured tool points in the robot base frame of the markers. Models whose base is not "
             "known in that frame — the nominal one and those identified in a closed chain — are scored after "
             "the best rigid (6-dof) registration of their base on each set, and models calibrated with another "
             "tool (the ball) also get this set's tool offset fitted (3 per point), so that the score is the "
             "robot's accuracy; models identified from mocap are scored with their own base and tool.",
             "", "## Verdicts", ""]
    for ds, ms in models.items():
        lines.append(verdict(ds, ms, stats))
    for r in failed:
        lines.append(f"- **{r['key']}**: {r['status']} — {r.get('error', '')}")
    if not stats.empty:
        lines += ["", "## Validation matrix"] + validation_rows(stats) + repetition_table(stats)
        write_parquet(stats, cat.results_file("summary"), units={"mean": "m", "std": "m", "max": "m", "rms": "m"})
    atomic_write_text(cat.summary_file(), "\n".join(lines) + "\n")
    for ds, ms in models.items():
        d = cat.report_dir(ds)
        error_plot(cat, ds, d / "errors.png")
        atomic_write_text(d / "report.md", dataset_report(cat, ds, ms, stats))
    return {"datasets": list(models), "failed": [r["key"] for r in failed]}
