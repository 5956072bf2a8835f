"""Markdown reports (DESIGN.md §6; how to read them: ``docs/reports.md``): ``reports/summary.md`` (every
model × every validation set in the thesis-table layout, one verdict line per dataset, the
models, the failures) and ``reports/<dataset>/report.md`` (identifiability, parameter
correlation, joint coverage, parameters with Δ and 1σ, validation, plots).

Every number comes from the validate payloads and ``processed/results/*.parquet`` (positions
and errors in mm with 3 decimals, parameters in mm / degrees with 4); the figures are drawn by
:mod:`cobot_calib.report.plots`."""
from __future__ import annotations

import os
import time

import numpy as np
import pandas as pd

from cobot_calib.identify.validation import RANGE_MARGIN, repetition_stats
from cobot_calib.identify.uncertainty import expected_improvement
from cobot_calib.io.files import atomic_write_text
from cobot_calib.io.parquet import hash_sources, read_parquet, write_parquet
from cobot_calib.report import plots as P
from cobot_calib.report.markdown import table as md_table
from cobot_calib.tasks.validate import STATS_COLUMNS, STATS_UNITS

MM = 1e3
MAX_PAIRS = 25            # strongly correlated pairs listed in a report
FIGURES = {"errors": "errors.png", "residuals": "residuals.png", "correlation": "correlation.png",
           "coverage": "coverage.png", "tool_path": "tool_path.png", "sway": "base_sway.png",
           "repetitions": "repetitions.png"}


def _fmt(v, digits=3) -> str:
    if v is None:
        return "—"
    try:
        v = float(v)
    except (TypeError, ValueError):
        return str(v)
    return f"{v:.{digits}f}" if np.isfinite(v) else "—"


def _g(v) -> str:
    """A condition number (3 significant digits) or a rank; ``—`` when unknown."""
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "—"
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def _pooled(models: list[dict]) -> dict | None:
    return next((m for m in models if m["label"] == "pooled"), models[0] if models else None)


# --------------------------------------------------------------------------- summary.md
def validation_rows(stats: pd.DataFrame) -> list[str]:
    """The validation matrix, one table per validation set (thesis layout, mm)."""
    lines = []
    for entry, g in stats.groupby("validation", sort=False):
        rot = _has_orientation(g)
        lines += ["", f"### Validation on `{entry}` (position error, mm{'; orientation error e_R, deg' if rot else ''})", ""]
        rows = [[r["dataset"], r["model"], r["n"], _fmt(r["mean"] * MM), _fmt(r["std"] * MM), _fmt(r["max"] * MM)]
                + (_rot_cells(r) if rot else []) for _, r in g.iterrows()]
        lines += md_table(["dataset", "model", "samples", "mean", "std", "max"] + (ROT_HEADERS if rot else []), rows)
    return lines


ROT_HEADERS = ["e_R mean", "e_R max"]
RANGE_HEADERS = ["beyond training range", "RMS inside / outside"]


def _has(g: pd.DataFrame, col: str) -> bool:
    """Whether some row of a validation set has a value in ``col``."""
    return col in g and bool(np.isfinite(pd.to_numeric(g[col], errors="coerce")).any())


def _num(v) -> float:
    return float(pd.to_numeric(pd.Series([v]), errors="coerce").iloc[0])


def _range_cells(r) -> list[str]:
    share = _num(r.get("outside_share"))
    if not np.isfinite(share):
        return ["—", "—"]
    return [f"{share * 100:.0f} %", f"{_fmt(r['rms_inside'] * MM)} / {_fmt(r['rms_outside'] * MM)}"]


def _has_orientation(g: pd.DataFrame) -> bool:
    """Whether a validation set's rows carry an orientation error [4.4] (a tool rigid body)."""
    return _has(g, "rot_mean")


def _rot_cells(r) -> list[str]:
    """Mean and max orientation error in degrees, — where the row has none."""
    return [_fmt(np.degrees(r[k])) if r.get(k) is not None and np.isfinite(r[k]) else "—" for k in ("rot_mean", "rot_max")]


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


def improvements(ds: str, label: str, stats: pd.DataFrame) -> list[dict]:
    """Per validation set: nominal mean, the model's mean and the factor k = nominal / model."""
    nom = stats[stats.dataset == "nominal"].set_index("validation")
    mine = stats[(stats.dataset == ds) & (stats.model == label)]
    out = []
    for _, r in mine.iterrows():
        entry = r["validation"]
        if entry in nom.index and np.isfinite(r["mean"]) and r["mean"] > 0:
            out.append({"entry": entry, "nominal": nom.loc[entry, "mean"], "model": r["mean"],
                        "k": nom.loc[entry, "mean"] / r["mean"]})
    return out


def _word(k: float) -> str:
    return "improved" if k > 1.05 else ("unchanged" if k > 0.95 else "WORSE")


def verdict(ds: str, models: list[dict], stats: pd.DataFrame, own: set | frozenset = frozenset(),
            link: str | None = None, method: str | None = None) -> str:
    """One line: the pooled model against the nominal — on one validation set its factor, on
    several how many improved, the range of factors and the best and worst set; ``own``: sets
    that are (partly) the dataset's own data, marked; or why the model is not trusted."""
    head = f"- **{ds}**" + (f" — [report]({link})" if link else "")
    pooled = _pooled(models)
    if pooled is None:
        return f"{head}: no model"
    meth = method or pooled.get("method", "")
    if method and pooled.get("method") and pooled["method"] != method:
        meth = f"{method}, {pooled['method']}"
    untrusted = [w for w in pooled.get("warnings", []) if w.startswith("untrusted")]
    if untrusted:
        return f"{head} ({meth}): **not trusted** — {untrusted[0]}"
    imp = improvements(ds, pooled["label"], stats)

    def one(i):
        tag = " (own data)" if i["entry"] in own else ""
        return f"`{i['entry']}`{tag} {i['nominal'] * MM:.3f} → {i['model'] * MM:.3f} mm (×{i['k']:.2f})"

    if not imp:
        text = "no validation set shared with the nominal"
    elif len(imp) == 1:
        text = f"{_word(imp[0]['k'])} ×{imp[0]['k']:.2f} on `{imp[0]['entry']}`" + \
               (" (own data)" if imp[0]["entry"] in own else "") + \
               f" ({imp[0]['nominal'] * MM:.3f} → {imp[0]['model'] * MM:.3f} mm mean)"
    else:
        ks = [i["k"] for i in imp]
        words = [_word(k) for k in ks]
        best, worst = imp[int(np.argmax(ks))], imp[int(np.argmin(ks))]
        counts = ", ".join(f"{w} on {words.count(w)}" for w in ("WORSE", "unchanged", "improved") if w in words)
        text = (f"{counts} of {len(imp)} validation sets (×{min(ks):.2f} … ×{max(ks):.2f}, mean error); "
                f"best {one(best)}, worst {one(worst)}")
    doubt = [w for w in pooled.get("warnings", []) if not w.startswith("untrusted")]
    tail = f"; note: {doubt[0]}" + (f" (+{len(doubt) - 1} more)" if len(doubt) > 1 else "") if doubt else ""
    return f"{head} ({meth}): {text}{tail}"


def _n_parameters(catalog, ds: str, label: str, model: dict) -> int | None:
    params = _parameters(catalog, ds)
    if not params.empty:
        n = int((params.model == label).sum())
        if n:
            return n
    n = len(model.get("free") or []) + len(model.get("fixed") or {})
    return n or None


def _parameters(catalog, ds: str) -> pd.DataFrame:
    """``<ds>_parameters.parquet`` (cached per file version within a process)."""
    from cobot_calib.io.file_cache import cached

    f = catalog.results_file(f"{ds}_parameters")
    if not f.exists():
        return pd.DataFrame()
    return cached("parameters", [f], lambda: read_parquet(f)[0])


def _method(ctx, ds: str, model: dict) -> str:
    spec = ctx.scope.datasets.get(ds) if ctx is not None else None
    return spec.method if spec is not None else model.get("method", "")


def models_table(ctx, models: dict[str, list[dict]]) -> list[str]:
    rows = []
    for ds, ms in models.items():
        p = _pooled(ms)
        if p is None:
            continue
        n = _n_parameters(ctx.catalog, ds, p["label"], p)
        reps = sum(m["label"] != p["label"] for m in ms)
        rank = "—" if p.get("rank") is None else f"{p['rank']}" + (f" / {n}" if n else "")
        sig, _, k = _workspace(p)
        rows.append([ds, _method(ctx, ds, p), "pooled" + (f" + {reps} repetitions" if reps else ""),
                     f"{p.get('samples')} / {p.get('samples_available')}", rank, _g(p.get("condition_number")),
                     _fmt(sig * MM), "—" if not np.isfinite(k) else f"×{k:.1f}",
                     "yes" if p.get("trusted", True) else "**no**", f"[report]({ds}/report.md)"])
    return md_table(["dataset", "method", "models", "samples used / available", "rank / parameters",
                     "condition number", "workspace 1σ [mm]", "expected ×", "trusted", "report"], rows)


def _workspace(m: dict) -> tuple[float, float, float]:
    """A model record's workspace 1σ and correction (m) and the expected improvement over the
    nominal they imply (NaN when not computed, e.g. geometric models)."""
    sig, corr = (np.nan if m.get(k) is None else float(m[k]) for k in ("workspace_sigma", "workspace_correction"))
    k = expected_improvement(sig, corr) if np.isfinite(sig) and np.isfinite(corr) else np.nan
    return sig, corr, k


def _failed_name(rec: dict) -> str:
    parts = rec["key"].split("/")
    return parts[1] if len(parts) > 2 and parts[0] == "dataset" else rec["key"]


def _own_sets(ctx, ds: str) -> set:
    spec = ctx.scope.datasets.get(ds)
    if spec is None:
        return set()
    mine = set(spec.sessions)
    return {e for e in ctx.scope.validation if mine & set(ctx.scope.validation_sessions(e))}


def summary_markdown(ctx, models: dict[str, list[dict]], stats: pd.DataFrame, failed: list[dict],
                     unavailable: dict[str, str] | None = None) -> str:
    lines = ["# Calibration summary", "",
             "Every model (nominal included) on every validation set: position error ‖e_p‖ per "
             "sample, mean / std / max in mm. Closed-chain sets: distance of each ball position from "
             "its socket centre (as predicted by the model); mocap sets: distance between predicted and "
             "measured tool points in the robot base frame of the markers. Models whose base is not "
             "known in that frame — the nominal one and those identified in a closed chain — are scored after "
             "the best rigid (6-dof) registration of their base on each set, and models calibrated with another "
             "tool (the ball) also get this set's tool offset fitted (3 per point), so that the score is the "
             "robot's accuracy; models identified from mocap are scored with their own base and tool.", ""]
    names = [_failed_name(r) for r in failed]
    if failed:
        lines += [f"**FAILED: {', '.join(names)}** ({len(failed)} of {len(failed) + len(models)} datasets) — "
                  "no model or no validation for "
                  f"{'them' if len(failed) > 1 else 'it'}; the cause is under [Failed](#failed).", ""]
    lines += ["## Verdicts", "",
              "The pooled model of each dataset against the nominal model: ×k = nominal mean error / "
              "model mean error on a validation set; *own data*: the set shares sessions with the dataset "
              "(not a held-out test).", ""]
    for ds, ms in models.items():
        lines.append(verdict(ds, ms, stats, own=_own_sets(ctx, ds), link=f"{ds}/report.md",
                             method=_method(ctx, ds, _pooled(ms) or {})))
    for r, nm in zip(failed, names):
        lines.append(f"- **{nm}**: **FAILED** — `{r['key']}` {r['status']}: {r.get('error', '')}")
    if models:
        lines += ["", "## Models", "", "The pooled model of each dataset (details in its report).", ""]
        lines += models_table(ctx, models)
    if not stats.empty:
        lines += ["", "## Validation matrix"] + validation_rows(stats) + repetition_table(stats)
    elif not ctx.scope.validation:
        lines += ["", "## Validation matrix", "", "No validation sets are configured (`validation: []`): "
                  "the models are calibrated but not scored on held-out data.", ""]
    if unavailable:
        lines += ["", "## Unavailable validation sets", "",
                  "These sets were not scored (their recordings failed upstream); every other set and "
                  "every model is unaffected.", ""]
        lines += md_table(["validation set", "why"], [[e, why.splitlines()[0]] for e, why in unavailable.items()])
    if failed:
        lines += ["", "## Failed", "",
                  "A skipped validation's cause is its upstream task's error (printed by `pipeline run`).", ""]
        lines += md_table(["dataset", "task", "status", "error"],
                          [[nm, f"`{r['key']}`", r["status"], (r.get("error") or "").splitlines()[0] if r.get("error") else ""]
                           for r, nm in zip(failed, names)])
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- report.md
def _rel(path, start) -> str:
    try:
        return os.path.relpath(path, start)
    except (TypeError, ValueError):
        return str(path)


def identifiability_table(models: list[dict], catalog, ds: str) -> list[str]:
    """One row per model; *workspace 1σ / correction*: the model's own position uncertainty and
    its change from the nominal, RMS over the joint range; *expected ×*: the improvement over
    the nominal these imply (``identify.uncertainty.expected_improvement``)."""
    rows = []
    for m in models:
        n = _n_parameters(catalog, ds, m["label"], m)
        rank = "—" if m.get("rank") is None else f"{m['rank']}" + (f" / {n}" if n else "")
        sig, corr, k = _workspace(m)
        rows.append([m["label"], f"{m.get('samples')} / {m.get('samples_available')}",
                     f"{_fmt(m.get('rms_start', np.nan) * MM)} → {_fmt(m.get('rms', np.nan) * MM)}", rank,
                     _g(m.get("condition_number")), len(m.get("fixed") or {}),
                     f"{_fmt(sig * MM)} / {_fmt(corr * MM)}", "—" if not np.isfinite(k) else f"×{k:.1f}",
                     "yes" if m.get("trusted", True) else "**no**", len(m.get("warnings") or [])])
    return md_table(["model", "samples used / available", "residual RMS start → end [mm]", "rank / parameters",
                     "condition number", "fixed", "workspace 1σ / correction [mm]", "expected ×",
                     "trusted", "warnings"], rows)


def axes_section(models: list[dict]) -> list[str]:
    """The geometric method's joint-axis fits (its identifiability: no Jacobian, one circle fit
    per joint; ``axes`` of its payload, also in ``<dataset>_axes.parquet``)."""
    pooled = _pooled(models)
    axes = (pooled or {}).get("axes") or []
    if not axes:
        return []
    deg = np.degrees(1.0)
    rows = [[a.get("joint"), a.get("n_points"), _fmt(a.get("residual_rms", np.nan) * MM), _fmt(a.get("arc", np.nan) * deg, 1),
             f"{100 * a['coverage']:.0f} %" if a.get("coverage") is not None else "—",
             _fmt(a.get("direction_std", np.nan) * deg, 4), _fmt(a.get("position_std", np.nan) * MM),
             a.get("dh_kind", ""), ", ".join(a.get("flags") or []) or "—"] for a in axes]
    return ["", "Geometric method: no identification Jacobian; each joint axis is a circle fit of the tool "
            "points while that joint moves alone. Per axis (1σ of the fitted direction and position):", ""] + \
        md_table(["joint", "points", "circle residual RMS [mm]", "arc [°]", "of range", "direction 1σ [°]",
                  "position 1σ [mm]", "DH", "flags"], rows)


def fixed_section(models: list[dict]) -> list[str]:
    pooled = _pooled(models)
    fixed = (pooled or {}).get("fixed") or {}
    if not fixed:
        return []
    lines = ["", f"Parameters fixed at nominal in the `{pooled['label']}` model (not identifiable from these "
             "data, or fixed by the config), and why:", ""]
    lines += md_table(["parameter", "reason"], [[f"`{k}`", v] for k, v in fixed.items()])
    others = [m for m in models if m is not pooled]
    if others:
        same = [m["label"] for m in others if set(m.get("fixed") or {}) == set(fixed)]
        diff = [m for m in others if set(m.get("fixed") or {}) != set(fixed)]
        lines.append("")
        if same:
            lines.append(f"- {', '.join(same)}: the same parameters fixed")
        for m in diff:
            f = set(m.get("fixed") or {})
            extra, less = sorted(f - set(fixed)), sorted(set(fixed) - f)
            parts = ([f"also fixes {', '.join(f'`{x}`' for x in extra)}"] if extra else []) + \
                    ([f"identifies {', '.join(f'`{x}`' for x in less)}"] if less else [])
            lines.append(f"- {m['label']}: {'; '.join(parts)}")
    return lines


def selection_section(models: list[dict]) -> list[str]:
    """``select: cv``: the cross-validation table of the candidates and why the model won."""
    sel = (_pooled(models) or {}).get("selection")
    if not sel:
        return []
    lines = ["", "## Model selection (cross-validation)", "",
             f"`select: cv`: {sel['folds']}-fold cross-validation on the training data only, grouped by "
             f"{sel.get('grouped_by', 'group')} ({sel['groups']} groups; a group never on both sides), "
             "each candidate fitted on the other folds and scored on the held-out one (RMS, mm); the "
             "lowest CV RMS wins and is refitted on all the training data. Validation sets are not read.", ""]
    rows = []
    for r in sorted(sel["table"], key=lambda r: np.inf if r["cv_rms"] is None else r["cv_rms"]):
        folds = ", ".join("—" if v is None else f"{v * MM:.3f}" for v in r["fold_rms"])
        cv = "failed" if r["cv_rms"] is None else f"{r['cv_rms'] * MM:.3f}"
        rows.append([("**" + r["candidate"] + "** (selected)") if r["candidate"] == sel["best"] else r["candidate"],
                     cv, folds, str(r.get("failed_folds", 0))])
    lines += md_table(["candidate", "CV RMS (mm)", "per fold (mm)", "failed folds"], rows)
    lines += ["", f"Why: {sel['reason']}."]
    return lines


def compliance_section(models: list[dict]) -> list[str]:
    """Joint compliances under gravity (``compliance:`` or a ``select: cv`` winner with it)."""
    rows = []
    for m in models:
        c = m.get("compliance")
        if not c:
            continue
        sd = m.get("compliance_std") or [None] * len(c)
        rows.append([m["label"]] + [("fixed" if s is None else f"{v * MM:.4f} ± {s * MM:.4f}") for v, s in zip(c, sd)])
    if not rows:
        return []
    n = len(rows[0]) - 1
    return (["", "## Joint compliance", "",
             "q_eff = q + c·τ(q), τ the gravity torques of the robot's inertials (METHOD.md §5); c_i in "
             "mrad/(N·m) ± 1σ (*fixed*: not estimated — no effect in these data, or not asked for). Every "
             "consumer of the model (validation, `evaluate`, the API, recordings, `compensate`) applies it.", ""]
            + md_table(["model"] + [f"c{i + 1}" for i in range(n)], rows))


def warnings_section(models: list[dict]) -> list[str]:
    seen: dict[str, list[str]] = {}
    for m in models:
        for w in m.get("warnings") or []:
            seen.setdefault(w, []).append(m["label"])
    if not seen:
        return []
    return ["", "Warnings:", ""] + [f"- **{', '.join(labels)}**: {w}" for w, labels in seen.items()]


def strong_pairs(names: list[str], corr, threshold: float = P.STRONG_CORRELATION) -> list[tuple[str, str, float]]:
    """Parameter pairs with |ρ| > ``threshold``, strongest first."""
    c = np.asarray(corr, float)
    if c.ndim != 2 or c.shape[0] != len(names) or not len(names):
        return []
    i, j = np.triu_indices(len(names), 1)
    r = c[i, j]
    sel = np.flatnonzero(np.isfinite(r) & (np.abs(r) > threshold))
    sel = sel[np.argsort(-np.abs(r[sel]), kind="stable")]
    return [(names[i[s]], names[j[s]], float(r[s])) for s in sel]


def correlation_section(models: list[dict], figs: dict) -> list[str]:
    pooled = _pooled(models)
    lines = ["", "### Parameter correlation", ""]
    names, corr = (pooled or {}).get("free") or [], (pooled or {}).get("correlation") or []
    c = np.asarray(corr, float)
    if not len(names) or c.shape != (len(names), len(names)) or not np.isfinite(c).any():
        why = "the method has no covariance" if names else "no identified parameters with a covariance"
        return lines + [f"Not available for this model ({why})."]
    lines += [f"Correlation of the {len(names)} identified parameters of the `{pooled['label']}` model, from the "
              "residual covariance (σ² (JᵀJ)⁻¹). |ρ| near 1: the data hardly separate the two parameters — "
              "their errors compensate each other.", ""]
    if "correlation" in figs:
        lines += [f"![parameter correlation]({figs['correlation']})", ""]
    pairs = strong_pairs(names, c)
    if not pairs:
        return lines + [f"No pair with |ρ| > {P.STRONG_CORRELATION:g}."]
    lines += [f"{len(pairs)} strongly correlated pair(s), |ρ| > {P.STRONG_CORRELATION:g}:", ""]
    lines += md_table(["parameter", "parameter", "ρ"], [[f"`{a}`", f"`{b}`", f"{r:+.3f}"] for a, b, r in pairs[:MAX_PAIRS]])
    if len(pairs) > MAX_PAIRS:
        lines.append(f"\n… and {len(pairs) - MAX_PAIRS} more (see the figure).")
    return lines


def coverage_section(cov: dict | None, figs: dict) -> list[str]:
    lines = ["", "## Joint coverage", ""]
    if cov is None:
        return lines + ["Not available (no joint samples)."]
    model, frac = cov["model"], cov["frac"]
    lines += [f"All {cov['n']} joint samples of the dataset's sessions (the identification uses "
              "the spread subset counted in *samples used*), as a percentage per bin of each joint's range "
              "(thesis Fig. 4.7). *Covered*: share of the range's bins that hold a sample.", ""]
    if "coverage" in figs:
        lines += [f"![joint coverage]({figs['coverage']})", ""]
    rows = []
    for j, nm in enumerate(model.joint_names):
        f, unit = P.joint_unit(model.joint_types[j])
        seen = np.isfinite(cov["lo"][j]) and np.isfinite(cov["hi"][j])
        rows.append([nm, unit, f"{model.q_min[j] * f:.1f} … {model.q_max[j] * f:.1f}",
                     f"{cov['lo'][j] * f:.1f} … {cov['hi'][j] * f:.1f}" if seen else "—", f"{100 * frac[j]:.0f} %"])
    return lines + md_table(["joint", "unit", "limits", "visited", "covered"], rows)


def parameter_rows(p: pd.DataFrame) -> list[list]:
    rows = []
    for _, r in p.iterrows():
        f, unit = _unit(r.parameter)
        sd = r["std"]
        rows.append([r.parameter, unit, _fmt(r.nominal * f, 4), _fmt(r.identified * f, 4), _fmt(r.delta * f, 4),
                     _fmt(sd * f if sd is not None and np.isfinite(sd) else None, 4), r.status])
    return rows


def _unit(parameter: str) -> tuple[float, str]:
    return (np.degrees(1.0), "°") if parameter.startswith(("alpha", "theta", "base_r")) else (MM, "mm")


PARAM_HEADER = ["parameter", "unit", "nominal", "identified", "Δ", "1σ", "status"]


def parameters_section(catalog, ds: str, models: list[dict]) -> list[str]:
    params = _parameters(catalog, ds)
    if params.empty:
        return []
    pooled = _pooled(models)
    lines = ["", "## Parameters", "",
             "Δ = identified − nominal; 1σ from the residual covariance; lengths in mm, angles in degrees.", ""]
    p = params[params.model == pooled["label"]]
    lines += [f"### Model `{pooled['label']}`", ""] + md_table(PARAM_HEADER, parameter_rows(p))
    others = [m["label"] for m in models if m is not pooled and (params.model == m["label"]).any()]
    if others:
        free = params.status == "identified"
        delta = params[free].pivot_table(index="parameter", columns="model", values="delta", sort=False)
        labels = [pooled["label"]] + others
        rows = []
        for nm in [x for x in p.parameter if x in delta.index]:
            f, unit = _unit(nm)
            vals = {lab: delta.loc[nm, lab] * f if lab in delta.columns else np.nan for lab in labels}
            reps = np.array([vals[lab] for lab in others], float)
            reps = reps[np.isfinite(reps)]
            rows.append([nm, unit] + [_fmt(vals[lab], 4) for lab in labels]
                        + [_fmt(np.std(reps, ddof=1) if len(reps) > 1 else np.nan, 4)])
        lines += ["", f"### Δ per model ({', '.join(others)})", "",
                  "Δ of every parameter identified by some model (— where that model fixed it); *spread*: "
                  "standard deviation of Δ over the other models (the repeatability over repetitions).", ""]
        lines += md_table(["parameter", "unit", pooled["label"]] + others + ["spread"], rows)
        for label in others:
            lines += ["", f"<details><summary>Model <code>{label}</code>: full parameter table</summary>", ""]
            lines += md_table(PARAM_HEADER, parameter_rows(params[params.model == label])) + ["", "</details>"]
    return lines


def sockets_section(models: list[dict]) -> list[str]:
    rows = [[m["label"], nm, *(f"{v * MM:.3f}" for v in c)]
            for m in models if m.get("sockets") for nm, c in zip(m.get("socket_names") or [], m["sockets"])]
    if not rows:
        return []
    return ["", "### Socket centres (base frame, mm)", ""] + md_table(["model", "socket", "x", "y", "z"], rows)


def report_validation(ds: str, stats: pd.DataFrame, distances: pd.DataFrame | None = None) -> list[str]:
    """Per validation set: the position-error table and, for a closed-chain set with known
    distances, the distance between each model's socket centres against the known one."""
    lines = []
    sub = stats[stats.dataset.isin([ds, "nominal"])]
    if _has(sub, "outside_share"):
        lines += ["", "*Beyond training range*: the share of samples with a joint outside the range of the "
                  f"model's training configurations (± {RANGE_MARGIN['revolute']:g} rad, "
                  f"{RANGE_MARGIN['prismatic'] * MM:g} mm prismatic), and the RMS error of the samples inside / "
                  "outside it, mm. Errors outside measure extrapolation: to lower them, record postures that "
                  "cover those joint ranges."]
    if _has(sub, "sigma_rms"):
        lines += ["", "*Own 1σ*: the model's own prediction uncertainty on these samples (its parameter covariance "
                  "propagated to the points, RMS over the samples; what the validation cannot see — a socket's "
                  "centre, a registration — removed), mm. A model as good as its training data allow scores about "
                  "√(training RMS² + own 1σ²); an error well above that is something the model does not describe."]
    for entry, g in sub.groupby("validation", sort=False):
        nom = g[g.dataset == "nominal"]["mean"]
        ref = float(nom.iloc[0]) if len(nom) else np.nan
        rot = _has_orientation(g)
        lines += ["", f"### Validation on `{entry}` (position error, mm{'; orientation error e_R, deg' if rot else ''})", ""]
        ranged, sig = _has(g, "outside_share"), _has(g, "sigma_rms")
        rows = [[r["dataset"], r["model"], r["n"], _fmt(r["mean"] * MM), _fmt(r["std"] * MM), _fmt(r["max"] * MM),
                 f"×{ref / r['mean']:.2f}" if np.isfinite(ref) and r["mean"] > 0 else "—"]
                + (_rot_cells(r) if rot else []) + (_range_cells(r) if ranged else [])
                + ([_fmt(_num(r.get("sigma_rms")) * MM)] if sig else []) for _, r in g.iterrows()]
        lines += md_table(["dataset", "model", "samples", "mean", "std", "max", "nominal / model"]
                          + (ROT_HEADERS if rot else []) + (RANGE_HEADERS if ranged else [])
                          + (["own 1σ (RMS)"] if sig else []), rows)
        d = distances[(distances.validation == entry) & distances.dataset.isin([ds, "nominal"])] \
            if distances is not None and not distances.empty else ()
        if len(d):
            lines += ["", f"Known distances on `{entry}`: between the model's socket centres (the mean of its "
                      "predicted ball positions per socket) against the configured value, mm. The spread above "
                      "cannot see a wrong scale; this can.", ""]
            lines += md_table(["dataset", "model", "between", "known", "model's", "error"],
                              [[r["dataset"], r["model"], f"{r['point_a']} – {r['point_b']}", _fmt(r["known"] * MM),
                                _fmt(r["predicted"] * MM), _fmt(r["error"] * MM)] for _, r in d.iterrows()])
    return lines


FIGURE_TEXT = {
    "errors": ("error distributions", "Per validation set, the share of samples per error bin (log-spaced bins: "
               "the nominal and the calibrated errors differ by orders of magnitude); dashed: the means."),
    "residuals": ("residuals along the validation sessions", "Per-sample error along each validation set's "
                  "sessions (back to back, dotted separators); a long session is drawn as its binned mean with a "
                  "min–max band. Structure over time (drift, one bad stretch) shows here, not in the tables."),
    "tool_path": ("measured vs nominal vs calibrated tool positions", "Thesis Fig. 4.10: top, the measured tool "
                  "position (green) and the two models' predictions per coordinate; bottom, prediction − measurement."),
    "sway": ("base sway over time", "Thesis Fig. 3.3: per mocap session of the dataset, the robot base frame in the "
             "mocap world relative to its session mean (from the base stage's per-sample `T_base_world`): top, the "
             "origin's displacement; bottom, the tilt about the world x and y axes and the yaw."),
    "repetitions": ("DH parameter deviations over repetitions", "Thesis Fig. 3.9: per identified parameter, box and "
                    "whiskers of the repetition models' deviation from nominal (dots: each repetition), beside the "
                    "pooled model's deviation ± 1σ and the repetitions' mean ±1σ (grey)."),
}


def dataset_report(catalog, ds: str, models: list[dict], stats: pd.DataFrame, figs: dict | None = None,
                   extra: dict | None = None) -> str:
    """``reports/<ds>/report.md``. ``figs``: figure key → PNG file name (in the report's folder);
    ``extra``: ``verdict`` line, ``method``, ``sessions``, ``coverage`` data, ``tool_path`` set,
    ``notes``, ``distances`` (the validate tasks' known-distance rows)."""
    figs, extra = figs or {}, extra or {}
    out_dir = catalog.report_dir(ds)
    sessions = extra.get("sessions") or []
    lines = [f"# Dataset {ds}", "", "[← summary](../summary.md)", ""]
    if extra.get("method") or sessions:
        lines.append(f"- method: {extra.get('method', '')}" + (f"; {len(sessions)} session(s): "
                     f"{', '.join(f'`{s}`' for s in sessions)}" if sessions else ""))
    if extra.get("verdict"):
        lines.append("- verdict: " + extra["verdict"].split(":", 1)[-1].strip() if ":" in extra["verdict"] else extra["verdict"])
    prior = (_pooled(models) or {}).get("prior")
    if prior and prior.get("from") == "evidence":
        text = {"length": lambda v: f"{v * MM:.3g} mm on the DH lengths",
                "twist": lambda v: f"{np.degrees(v):.3g}° on the twists",
                "offset": lambda v: f"{np.degrees(v):.3g}° on the joint offsets",
                "compliance": lambda v: f"{v * 1e3:.3g} mrad/N·m on the joint compliances (around the rigid robot)"}
        lines.append("- prior (MAP around nominal, 1σ chosen by the evidence of the training data): "
                     + ", ".join(text[g](prior[g]) for g in text if g in prior) + "; the σ below are posterior")
    elif prior:
        lines.append(f"- prior (MAP around nominal, 1σ): {prior['length'] * MM:g} mm on the DH lengths, "
                     f"{np.degrees(prior['angle']):g}° on the DH angles"
                     + (f", {prior['tool'] * MM:g} mm on the tool point" if prior.get("tool") else "")
                     + "; the σ below are posterior")
    lines.append("- models: " + ", ".join(f"[`{m['label']}`]({_rel(m['model_yaml'], out_dir)})"
                                         for m in models if m.get("model_yaml")))
    lines += ["", "## Identifiability", "",
              "Rank of the column-scaled identification Jacobian (SVD / pivoted QR) against the number of "
              "parameters; the condition number is that of the identified columns.", ""]
    lines += identifiability_table(models, catalog, ds)
    lines += axes_section(models)
    lines += fixed_section(models) + warnings_section(models)
    lines += selection_section(models) + compliance_section(models)
    lines += correlation_section(models, figs)
    lines += sockets_section(models)
    lines += coverage_section(extra.get("coverage"), figs)
    lines += parameters_section(catalog, ds, models)
    lines += ["", "## Validation", "", "Every model of this dataset and the nominal one on every validation set; "
              "*nominal / model*: the improvement factor."]
    lines += report_validation(ds, stats, extra.get("distances"))
    reps = repetition_table(stats[stats.dataset == ds]) if not stats.empty else []
    lines += [x.replace("## Over", "### Over") for x in reps]
    for key in ("errors", "residuals", "tool_path", "sway", "repetitions"):
        if key in figs:
            title, text = FIGURE_TEXT[key]
            if key == "tool_path" and extra.get("tool_path"):
                title += f" on `{extra['tool_path']}`"
            lines += ["", f"### Plot: {title}", "", text, "", f"![{title}]({figs[key]})"]
    if extra.get("notes"):
        lines += ["", "## Notes", ""] + [f"- {n}" for n in extra["notes"]]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- figures of a dataset
def _entry_errors(df: pd.DataFrame, entry: str, label: str) -> pd.DataFrame:
    return df[(df.validation == entry) & (df.model == label)]


def _residual_axis(catalog, g: pd.DataFrame, times: dict):
    """x of each per-sample error of one (validation set, model): the sessions' clocks back to
    back (or sample indices when a session has none), and the session starts."""
    parts, bounds, offset, use_time = [], [], 0.0, True
    counts = g.groupby("session", sort=False, observed=True).size()
    sessions = list(counts.index)
    for s in sessions:
        key = (s, int(counts[s]))
        if key not in times:
            times[key] = P.sample_times(catalog, s, int(counts[s]))
        use_time &= times[key] is not None
    for s in sessions:
        n = int(counts[s])
        x = times[(s, n)] if use_time else np.arange(n, dtype=float)
        bounds.append((offset, s))
        parts.append(offset + x)
        span = float(x[-1]) if len(x) else 0.0
        offset += span + max(0.02 * span, 1.0)
    xlabel = "time in session [s] (sessions back to back)" if use_time else "validation sample (sessions back to back)"
    return (np.concatenate(parts) if parts else np.array([])), bounds, xlabel


def dataset_figures(ctx, ds: str, models: list[dict], nominal_entry: dict | None, errors: dict,
                    caches: dict, renderer: P.Renderer) -> dict:
    """Gather what a dataset's figures show and hand them to ``renderer`` (keys ``(ds, figure)``);
    returns ``extra`` for :func:`dataset_report` (notes, coverage, the tool-path set)."""
    cat = ctx.catalog
    out_dir = cat.report_dir(ds).resolve()
    spec = ctx.scope.datasets.get(ds)
    sessions = list(spec.sessions) if spec is not None else []
    pooled = _pooled(models)
    extra = {"notes": [], "sessions": sessions}
    nominal, mine = errors.get("nominal"), errors.get(ds)
    label = pooled["label"] if pooled else None
    entries = list(ctx.scope.validation)

    def submit(key, fn, *args):
        renderer.submit((ds, key), fn, *args, out_dir / FIGURES[key])

    # error distributions and residuals: nominal vs the pooled model
    dist, resid = {}, {}
    for entry in entries:
        pair = {}
        for name, df, lab in (("nominal", nominal, "nominal"), (f"{ds} {label}", mine, label)):
            if df is not None and lab is not None:
                g = _entry_errors(df, entry, lab)
                if len(g):
                    pair[name] = g
        if not pair:
            continue
        dist[entry] = {k: g.error.to_numpy() for k, g in pair.items()}
        xs = {k: _residual_axis(cat, g, caches.setdefault("times", {})) for k, g in pair.items()}
        first = next(iter(xs.values()))
        if all(len(x[0]) == len(first[0]) for x in xs.values()):
            resid[entry] = {"x": first[0], "bounds": first[1], "xlabel": first[2], "models": dist[entry]}
    if dist:
        submit("errors", P.error_distributions, dist, f"{ds}: position error per validation set")
    if resid:
        submit("residuals", P.residuals, resid, f"{ds}: per-sample position error along the validation sessions")
    # parameter correlation
    names = (pooled or {}).get("free") or []
    corr = np.asarray((pooled or {}).get("correlation") or [], float)
    if len(names) > 1 and corr.shape == (len(names), len(names)) and np.isfinite(corr).any():
        submit("correlation", P.correlation_heatmap, names, corr, f"{ds}: parameter correlation (pooled model)")
    # joint coverage of the identification samples
    if sessions:
        try:
            cov = P.dataset_coverage(cat, sessions, caches.setdefault("coverage", {}))
            extra["coverage"] = cov
            submit("coverage", P.joint_coverage_plot, P.joint_axes(cov["model"]), cov["hist"], cov["frac"],
                   cov["groups"], f"{ds}: joint coverage of the identification samples (thesis Fig. 4.7)")
        except Exception as exc:  # noqa: BLE001 - the report goes on without it
            extra["notes"].append(f"joint coverage not computed: {type(exc).__name__}: {exc}")
    # thesis Fig. 4.10 on a mocap validation set (a held-out one when there is one)
    if pooled is not None and pooled.get("model_yaml"):
        mocap = [e for e in entries if all(P.session_kind(cat, s) != "sphere" for s in ctx.scope.validation_sessions(e))]
        held_out = [e for e in mocap if not set(ctx.scope.validation_sessions(e)) & set(sessions)]
        entry = (held_out or mocap or [None])[0]
        if entry is None:
            extra["notes"].append("no mocap validation set: no tool-path figure (thesis Fig. 4.10)")
        else:
            paths = P.tool_paths(entry, mine, nominal, label)
            if paths is None:
                extra["notes"].append(f"tool-path figure not drawn: no validation errors of both models on `{entry}`")
            else:
                pts = f" (tool point 1 of {paths['points']})" if paths.get("points", 1) > 1 else ""
                submit("tool_path", P.tool_path_plot, paths,
                       f"{ds}: tool position on validation set {entry}{pts}, in the frame of the measurements")
                extra["tool_path"] = entry
    # thesis Fig. 3.3 (mocap datasets) and Fig. 3.9 (datasets with repetitions)
    sway = P.base_sway(cat, sessions) if sessions else None
    if sway is not None:
        submit("sway", P.base_sway_plot, sway, f"{ds}: base sway per session (thesis Fig. 3.3)")
    dev = P.repetition_deviations(_parameters(cat, ds))
    if dev is not None:
        submit("repetitions", P.repetitions_plot, dev,
               f"{ds}: DH parameter deviations over {len(dev['reps'])} repetitions (thesis Fig. 3.9)")
    return extra


# --------------------------------------------------------------------------- the DAG task
def write_reports(run, task, *records):
    """The report task: summary.md, every dataset's report.md and figures, the summary table."""
    from cobot_calib.tasks.scope import ReportEnv, Scope

    ctx = ReportEnv(run.catalog, Scope.from_params(task.params))
    cat = ctx.catalog
    t0 = time.perf_counter()
    ok = [r["payload"] for r in records if r["status"] in ("ran", "cached")]
    failed = [r for r in records if r["status"] not in ("ran", "cached")]
    order = {name: i for i, name in enumerate(task.params["order"])}    # the config's order
    ok.sort(key=lambda p: order.get(p["dataset"], len(order)))
    failed.sort(key=lambda r: order.get(_failed_name(r), len(order)))
    stats = pd.DataFrame([row for p in ok for row in p.get("stats", [])], columns=STATS_COLUMNS)
    distances = pd.DataFrame([row for p in ok for row in p.get("distances", [])])
    unavailable = {e: why for p in ok for e, why in (p.get("unavailable") or {}).items()}
    models = {p["dataset"]: p.get("models", []) for p in ok if p["dataset"] != "nominal"}
    nominal_entry = next(((p.get("models") or [None])[0] for p in ok if p["dataset"] == "nominal"), None)
    # figures only for what changed: a figure whose data and code are those it was drawn from is kept
    with P.Renderer(state=cat.manifest_dir() / "state" / "figures.json", reuse=not getattr(run, "force", False)) as renderer:
        if not stats.empty:
            write_parquet(stats, cat.results_file("summary"), units=STATS_UNITS,
                          sources=hash_sources([cat.results_file(f"{p['dataset']}_validation") for p in ok],
                                               cat.processed))     # the tables these rows come from
        atomic_write_text(cat.summary_file(), summary_markdown(ctx, models, stats, failed, unavailable))
        errors = {"nominal": P.read_errors(cat, "nominal")}
        caches: dict = {}
        extras = {}
        for ds, ms in models.items():
            errors[ds] = P.read_errors(cat, ds)
            extras[ds] = dataset_figures(ctx, ds, ms, nominal_entry, errors, caches, renderer)
            del errors[ds]
        t1 = time.perf_counter()
        drawn = renderer.results()
        parallel, unchanged = renderer.was_parallel, list(renderer.unchanged)
    files = []
    for ds, ms in models.items():
        extra = extras[ds]
        figs = {}
        for (d, key), (err, _) in drawn.items():
            if d != ds:
                continue
            if err is None:
                figs[key] = FIGURES[key]
            else:
                extra["notes"].append(f"figure `{FIGURES[key]}` not drawn: {err}")
        extra.update(verdict=verdict(ds, ms, stats, own=_own_sets(ctx, ds)), method=_method(ctx, ds, _pooled(ms) or {}),
                     distances=distances)
        atomic_write_text(cat.report_dir(ds) / "report.md", dataset_report(cat, ds, ms, stats, figs, extra))
        files += [cat.report_dir(ds) / "report.md"] + [cat.report_dir(ds) / f for f in figs.values()]
    for r in failed:              # a failed dataset keeps no report of an earlier run
        name = _failed_name(r)
        if name in order and name not in models:
            for f in ["report.md", *FIGURES.values()]:
                cat.report_dir(name).joinpath(f).unlink(missing_ok=True)
    per_figure: dict[str, float] = {}
    for dk, (_, sec) in drawn.items():
        if dk not in unchanged:
            per_figure[dk[1]] = per_figure.get(dk[1], 0.0) + sec
    return {"datasets": list(models), "failed": [r["key"] for r in failed], "files": [str(f) for f in files],
            "seconds": {"data": round(t1 - t0, 3), "figures (wall)": round(time.perf_counter() - t1, 3),
                        "drawing in workers" if parallel else "drawing": {k: round(v, 3) for k, v in per_figure.items()}},
            "figures unchanged": ["/".join(k) for k in unchanged]}
