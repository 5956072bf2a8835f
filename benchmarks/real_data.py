"""Real recordings against issue 15's targets, through `pipeline run` on plain configs.

    PYTHONPATH=. python benchmarks/real_data.py [--units panda_3,panda_6] [--keep DIR] [--external DIR]
        [--reference CLONE_OF_platonics-delft/kinematics_calibration]

The configs are the ones `configs/examples/real/make_sessions.py` writes (what a lab writes: the
URDF, the recordings, the datasets; no `fix:` gauge lists, no starting values), into a temporary
folder; `pipeline run` runs on each; the metrics are make_sessions.py's (``mukca_heldout``,
``tiago_no_realign``). Skips (exit 0, with a message) when ``../shared/external`` is absent.

- **TIAGo** (FIGAROH held-out protocol v1, rules 1–2: fitted on the training file only, nothing
  re-estimated on the held-out files): BL norm RMSE with the model's own world→base transform
  on validation 11-26 and both confirmations, against FIGAROH's ``full_params`` 3.07 / 2.83 /
  2.44 mm. The scored model is ``tiago_cv`` (``select: cv`` with ``compliance: true``: what a
  lab writes for 37 postures, decided before any held-out number was seen); the other datasets
  are printed for information.
- **MUKCa** (units panda_2, 3, 4, 6, 7): every model trained on a single placement, scored on
  the folder's other placements: median over them of the RMS spread of the ball about each
  socket's predicted centre and of |predicted hole distance − 50 mm|; the typical training
  placement (median over the models) against the targets, and the worst model. The
  single-placement datasets carry ``compliance: true`` (the Panda's joints are elastic).

Writes ``reports/benchmarks/real_data.json``.
"""
from _common import ROOT, print_table, write_json

import argparse
import importlib.util
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import yaml

FIGAROH_FULL = {"validation": 3.07, "confirmation 14:03": 2.83, "confirmation 15:04": 2.44}   # mm, BL norm RMSE
TIAGO_HELD_OUT = {"validation": "tiago__val_2021-11-26-1105", "confirmation 14:03": "tiago__conf_2021-11-30-1403",
                  "confirmation 15:04": "tiago__conf_2021-11-30-1504"}
TIAGO_MODEL = "tiago_cv"
MUKCA_TARGETS = {"panda_2": (0.33, 0.14), "panda_3": (0.22, 0.05), "panda_4": (0.25, 0.08),
                 "panda_6": (0.23, 0.13), "panda_7": (0.26, 0.09)}   # mm: (RMS spread, |Δd|)


def external_dir(arg: Path | None) -> Path | None:
    for d in ([arg] if arg else [Path("/work/shared/external"), ROOT.parent / "shared" / "external"]):
        if d is not None and (d / "mukca_sockets").is_dir() and (d / "figaroh_tiago_mocap").is_dir():
            return d
    return None


def load_make_sessions():
    path = ROOT / "configs" / "examples" / "real" / "make_sessions.py"
    spec = importlib.util.spec_from_file_location("make_sessions", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def tiago_table(rows: list[dict]) -> tuple[list[dict], dict]:
    by = {(r["model"], r["validation"]): r for r in rows if not r["realigned"]}
    models = list(dict.fromkeys(r["model"] for r in rows))
    out, scored = [], {}
    for m in models:
        row = {"model": m}
        for label, s in TIAGO_HELD_OUT.items():
            row[label] = f"{by[(m, s)]['bl_rms_mm']:.2f}" if (m, s) in by else "—"
        out.append(row)
        if m == TIAGO_MODEL:
            scored = {label: by[(m, s)]["bl_rms_mm"] for label, s in TIAGO_HELD_OUT.items() if (m, s) in by}
    out.append({"model": "FIGAROH full_params (target: below)", **{k: f"{v:.2f}" for k, v in FIGAROH_FULL.items()}})
    return out, scored


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--external", type=Path, default=None)
    ap.add_argument("--units", default=",".join(MUKCA_TARGETS), help="MUKCa units (default: the five of the issue)")
    ap.add_argument("--keep", type=Path, default=None, help="work here (kept) instead of a temporary folder")
    ap.add_argument("--no-tiago", action="store_true")
    ap.add_argument("--no-compliance", action="store_true", help="skip the joint-compliance tables (core API)")
    ap.add_argument("--json", type=Path, default=None, help="write the JSON here (default reports/benchmarks/real_data.json)")
    ap.add_argument("--reference", type=Path, default=None,
                    help="a clone of platonics-delft/kinematics_calibration: score its calibrated_urdf/ models too")
    args = ap.parse_args(argv)
    ext = external_dir(args.external)
    if ext is None:
        print("real_data benchmark skipped: no external recordings (/work/shared/external or ../shared/external "
              "with mukca_sockets/ and figaroh_tiago_mocap/)")
        return 0
    from threadpoolctl import threadpool_limits
    threadpool_limits(1)
    ms = load_make_sessions()
    units = [u for u in args.units.split(",") if u]
    work = args.keep or Path(tempfile.mkdtemp(prefix="real-data-bench-"))
    raw, configs, processed, reports = (work / k for k in ("raw", "configs", "processed", "reports"))
    t0 = time.perf_counter()
    written = ms.write_mukca(ext, raw, configs, units) if units else []
    if not args.no_tiago:
        written.append(ms.write_tiago(ext, raw, configs))
    plain = all("fix" not in ds for c in written if c.stem.startswith("mukca_")
                for ds in yaml.safe_load(c.read_text())["datasets"].values())
    out = ms.run_all(raw, written, processed, reports, scheduler="sync", external=None)
    seconds = time.perf_counter() - t0

    mukca, rows, met = {}, [], {}
    for unit in units:
        name = f"mukca_{unit}"
        if name not in out["extras"]:
            continue
        h = ms.mukca_heldout(out["extras"][name], configs / f"{name}.yaml", unit)
        mukca[unit] = h
        ts, td = MUKCA_TARGETS.get(unit, (float("nan"), float("nan")))
        ok = h.get("typical_spread_rms_mm", 1e9) <= ts and h.get("typical_dd_mm", 1e9) <= td
        met[unit] = ok
        rows.append({"unit": unit, "models": len(h["models"]),
                     "spread RMS [mm]": f"{h['typical_spread_rms_mm']:.3f}", "target": f"≤ {ts:.2f}",
                     "|Δd| [mm]": f"{h['typical_dd_mm']:.3f}", "target ": f"≤ {td:.2f}",
                     "worst spread (model)": f"{h['worst_spread_rms_mm']:.3f} ({h['worst_spread_model']})",
                     "worst |Δd| (model)": f"{h['worst_dd_mm']:.3f} ({h['worst_dd_model']})",
                     "met": "yes" if ok else "NO"})
        if unit == "panda_3":
            b = ms.mukca_heldout(out["extras"][name], configs / f"{name}.yaml", unit, other_folders=True)
            mukca["panda_3 (held out incl. panda_3_bis)"] = b
    trusted = {}
    for c in written:
        for d in sorted((reports / c.stem).glob("*/model.yaml")):
            src = yaml.safe_load(d.read_text()).get("source", {})
            trusted[f"{c.stem}/{d.parent.name}"] = {"trusted": bool(src.get("trusted")), "rank": src.get("rank"),
                                                    "condition_number": src.get("condition_number"),
                                                    "warnings": src.get("warnings", [])}
    print(f"real data through `pipeline run` on plain configs ({work}); {seconds:.0f} s; exit codes {out['exit_codes']}")
    print(f"MUKCa configs without `fix:` lists: {plain}")
    if rows:
        print("\nMUKCa: models trained on one placement, median over the folder's other placements; "
              "typical = median over the training placements")
        print_table(rows, list(rows[0]))
        untrusted = [k for k, v in trusted.items() if k.startswith("mukca_") and not v["trusted"]]
        print(f"untrusted MUKCa models: {len(untrusted)} of {sum(k.startswith('mukca_') for k in trusted)}"
              + (f" ({', '.join(untrusted)})" if untrusted else ""))
    tiago = {}
    if "tiago" in out["extras"]:
        table, scored = tiago_table(out["extras"]["tiago"])
        print(f"\nTIAGo: BL norm RMSE [mm] without re-registration (model's own world→base); scored model: {TIAGO_MODEL}")
        print_table(table, ["model", *TIAGO_HELD_OUT])
        tiago = {"scored_model": TIAGO_MODEL, "bl_rmse_mm": scored, "figaroh_full_params_mm": FIGAROH_FULL,
                 "met": bool(scored) and all(scored[k] < FIGAROH_FULL[k] for k in FIGAROH_FULL),
                 "trusted": trusted.get(f"tiago/{TIAGO_MODEL}", {}).get("trusted"),
                 "rows": out["extras"]["tiago"]}
        gap = ", ".join(f"{k} {scored[k] - FIGAROH_FULL[k]:+.2f}" for k in FIGAROH_FULL if k in scored)
        print(f"TIAGo target (below FIGAROH full_params on all three): {'met' if tiago['met'] else 'NOT met'} ({gap} mm)")
    # joint compliance under gravity through the core API on the same data (rigid and compliant
    # side by side; `pipeline run` itself uses the configs' `compliance:` / `select: cv`)
    comp_mukca, comp_rows = {}, []
    if not args.no_compliance:
        for unit in units:
            c = ms.mukca_compliance(ext, configs, unit)
            comp_mukca[unit] = c
            ts, td = MUKCA_TARGETS.get(unit, (float("nan"), float("nan")))
            r, k, e = c["rigid"], c["compliance"], c["compliance + evidence"]
            comp_rows.append({"unit": unit, "rigid spread / |Δd|": f"{r['typical_spread_rms_mm']:.3f} / {r['typical_dd_mm']:.3f}",
                              "+ compliance": f"{k['typical_spread_rms_mm']:.3f} / {k['typical_dd_mm']:.3f}",
                              "+ compliance + evidence prior": f"{e['typical_spread_rms_mm']:.3f} / {e['typical_dd_mm']:.3f}",
                              "target": f"{ts:.2f} / {td:.2f}",
                              "worst (+ compliance + evidence)": f"{e['worst_spread_rms_mm']:.3f} / {e['worst_dd_mm']:.3f}",
                              "met": "yes" if e["typical_spread_rms_mm"] <= ts and e["typical_dd_mm"] <= td else "NO"})
        if comp_rows:
            print("\nMUKCa with joint compliance under gravity (core API; Panda inertials of example-robot-data) "
                  "and the evidence prior (the configs' choice), typical model, mm")
            print_table(comp_rows, list(comp_rows[0]))
    # the upstream MUKCa calibrations (optional clone), scored as ours, beside our model trained
    # on the same placement
    ref, ref_rows = {}, []
    if args.reference is not None and not args.no_compliance:
        for unit in units:
            r = ms.mukca_reference(ext, configs, unit, args.reference)
            if r is None:
                continue
            ref[unit] = r
            same = comp_mukca[unit]["compliance + evidence"]["models"][ms.dataset_name(unit, r["trained_on"])]
            ts, td = MUKCA_TARGETS.get(unit, (float("nan"), float("nan")))
            ref_rows.append({"unit": unit, "trained on": r["trained_on"],
                             "upstream calibration": f"{r['spread_rms_mm']:.3f} / {r['dd_mm']:.3f}",
                             "ours, same placement": f"{same['spread_rms_mm']:.3f} / {same['dd_mm']:.3f}",
                             "target": f"{ts:.2f} / {td:.2f}",
                             "target / upstream spread": f"{ts / r['spread_rms_mm']:.2f}"})
        if ref_rows:
            print(f"\nMUKCa upstream calibrations ({args.reference}), median over the other placements, "
                  "spread / |Δd| in mm, beside our model (compliance + evidence) trained on the same placement")
            print_table(ref_rows, list(ref_rows[0]))
    # what this model class reaches with nothing held out (one model on all of a unit's
    # placements, scored in-sample): a held-out target below it is out of reach of the class
    floor, floor_rows = {}, []
    if not args.no_compliance:
        for unit in units:
            f = floor[unit] = ms.mukca_floor(ext, configs, unit)
            ts, td = MUKCA_TARGETS.get(unit, (float("nan"), float("nan")))
            floor_rows.append({"unit": unit, "placements": f["placements"],
                               "in-sample spread / |Δd| (median)": f"{f['spread_rms_mm']:.3f} / {f['dd_mm']:.3f}",
                               "held-out target": f"{ts:.2f} / {td:.2f}",
                               "target below the floor": ", ".join(k for k, a, b in (("spread", ts, f["spread_rms_mm"]),
                                                                                    ("|Δd|", td, f["dd_mm"])) if a < b) or "—"})
        if floor_rows:
            print("\nMUKCa floor: one model (compliance + evidence prior) fitted on all of the unit's placements, "
                  "scored in-sample, mm")
            print_table(floor_rows, list(floor_rows[0]))
    # what the single-placement models leave on the other placements: periodic share by joint,
    # spread inside / outside the training joint ranges
    left, left_rows = {}, []
    if not args.no_compliance:
        for unit in units:
            r = left[unit] = ms.mukca_residuals(ext, configs, unit)
            g = r["by_group"]
            left_rows.append({"unit": unit, "pairs": r["pairs"],
                              "once-per-turn share, joints 1–7 (chance)":
                                  " ".join(f"{v:.2f}" for v in r["periodic_share_by_joint"]) + f" ({r['chance']:.2f})",
                              "same, training residuals": " ".join(f"{v:.2f}" for v in r["periodic_share_training_by_joint"]),
                              "spread in range / out of range": f"{g['in the training range'] or float('nan'):.3f} / "
                                                                f"{g['out of range'] or float('nan'):.3f}",
                              "out of range (samples)": f"{g['out of range (share of samples)']:.0%}",
                              "spread / own forecast": f"{r['observed_mm']:.3f} / {r['forecast_mm']:.3f} "
                                                       f"(×{r['observed_over_forecast']:.2f})"})
        if left_rows:
            print("\nMUKCa, what is left on held-out placements (compliance + evidence prior models; medians over "
                  "model × held-out placement; spread in mm, inside / outside the training joint ranges ± 0.05 rad; the "
                  "models' own forecast: training RMS ⊕ their prediction 1σ on the held-out postures)")
            print_table(left_rows, list(left_rows[0]))
    comp_tiago = []
    if not args.no_tiago and not args.no_compliance:
        comp_tiago = ms.tiago_compliance(ext)
        rows_t = [{"model": r["model"], **{k: f"{r[s]:.2f}" for k, s in TIAGO_HELD_OUT.items()},
                   "trusted": "yes" if r["trusted"] else "no"} for r in comp_tiago]
        rows_t.append({"model": "FIGAROH full_params", **{k: f"{v:.2f}" for k, v in FIGAROH_FULL.items()}, "trusted": ""})
        print("\nTIAGo with joint compliance (core API; URDF inertials), BL norm RMSE [mm], no re-registration")
        print_table(rows_t, ["model", *TIAGO_HELD_OUT, "trusted"])
    cv = {}
    if not args.no_tiago and not args.no_compliance:
        cv = ms.tiago_cv(ext)
        print(f"\nTIAGo model selection by grouped {cv['k']}-fold CV on the training file only (core API):")
        print("\n".join("  " + ln for ln in cv["lines"]))
        sc = cv["bl_rmse_mm"]
        print(f"  selected '{cv['selected']}' (trusted: {cv['trusted']}), BL norm RMSE without re-registration: "
              + " / ".join(f"{k} {sc[s]:.2f} (FIGAROH {FIGAROH_FULL[k]:.2f})" for k, s in TIAGO_HELD_OUT.items()))
        cv["met"] = all(sc[s] < FIGAROH_FULL[k] for k, s in TIAGO_HELD_OUT.items())
        print(f"  target below FIGAROH full_params on all three: {'met' if cv['met'] else 'NOT met'} ("
              + ", ".join(f"{sc[s] - FIGAROH_FULL[k]:+.2f}" for k, s in TIAGO_HELD_OUT.items()) + " mm)")
    payload = {"external": str(ext), "tiago_cv_api": cv, "compliance_api": {"mukca": comp_mukca, "tiago": comp_tiago},
               "mukca_floor": floor, "mukca_residuals": left, "mukca_reference": ref, "seconds": seconds, "exit_codes": out["exit_codes"],
                             "plain_configs": plain, "mukca_targets_mm": MUKCA_TARGETS, "mukca": mukca,
                             "mukca_met": met, "tiago": tiago, "models": trusted,
                             "met": bool(met) and all(met.values()) and bool(tiago.get("met", args.no_tiago))}
    if args.json:
        args.json.write_text(json.dumps({"benchmark": "real_data", **payload}, indent=2, default=str))
        print(f"wrote {args.json}")
    else:
        write_json("real_data", payload)
    if args.keep is None:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
