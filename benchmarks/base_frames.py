"""Base-frame accuracy per mocap sample on simulated sessions (issue 4): error of
``T_base_world`` against the true swaying base pose ≤ 0.05 mm (origin) and ≤ 0.01° (rotation)
on every sample.

Same data as ``benchmarks/sync.py`` (simulated C, R, G sessions of a few seeds, read with the
pipeline's readers). Per session: the labelled plate markers M1–M6 are cleaned
(:func:`cobot_calib.stages.clean.clean_markers`, one rigid group) and turned into frames by
:func:`cobot_calib.stages.base.base_frames` with its defaults (rigid refit + 4 Hz zero-phase
low-pass) and, for reference, by the bare per-sample [3.1–3.3] (``refine="none"``, no
smoothing). Truth: ``raw/_truth/sessions/<name>_base_pose.parquet`` (the simulator's Y-up
world), turned into the readers' Z-up world with ``R_WORLD_FILE``. ``b`` is the true offset
from ``world.yaml`` (the pipeline estimates or configures it).

Occluded samples (issue 16): the same sessions simulated with the ``occluded`` preset (two of
M1–M6 hidden together for 0.5 s, 0.5 times a second, on top of the single-marker gaps). On
every sample where a base marker was hidden (the truth's ``occlusion``/``gap`` events) the
frame of the stage's defaults with the base rigid body — the auxiliary frame [3.6] — is
compared with the truth, and with the markers-only frame (rigid layout fit of the seen markers).
"""
from _common import single_core

import time

import numpy as np

import tempfile
from pathlib import Path

from cobot_calib.catalog import packaged
from cobot_calib.config import SessionFile, load_yaml
from cobot_calib.geometry import make_transform
from cobot_calib.io.motive import R_WORLD_FILE, read_mocap
from cobot_calib.simulate.config import load_simulation_config
from cobot_calib.simulate.sessions import simulate_all
from cobot_calib.simulate.truth import load_truth
from cobot_calib.stages.base import base_frames, body_poses, frame_errors
from cobot_calib.stages.clean import clean_markers
from sync import MOCAP_SESSIONS, finish, parse_args, simulated_sessions

TARGETS = {"position_mm": 0.05, "angle_deg": 0.01}


def stats(dp: np.ndarray, da: np.ndarray) -> dict:
    dp, da = dp[np.isfinite(dp)] * 1e3, np.degrees(da[np.isfinite(da)])
    return {"pos_rms_mm": float(np.sqrt(np.mean(dp ** 2))), "pos_p95_mm": float(np.percentile(dp, 95)),
            "pos_max_mm": float(dp.max()), "ang_rms_deg": float(np.sqrt(np.mean(da ** 2))),
            "ang_p95_deg": float(np.percentile(da, 95)), "ang_max_deg": float(da.max())}


def occluded(seeds, small: bool):
    """Yield ``(seed, name, take, spec, truth)`` of the mocap sessions simulated with the
    ``occluded`` preset (a temporary folder)."""
    with tempfile.TemporaryDirectory(prefix="bench_occ_") as tmp:
        for seed in seeds:
            cfg = load_simulation_config(packaged("simulation.yaml"), (["small"] if small else []) + ["occluded"], seed)
            cfg = cfg.model_copy(update={"sphere": cfg.sphere.model_copy(update={"enabled": False}), "workers": 2})
            folder = Path(tmp) / f"seed{seed}"
            simulate_all(cfg, folder)
            truth = load_truth(folder)
            for name in MOCAP_SESSIONS:
                spec = load_yaml(SessionFile, folder / name / "session.yaml")
                yield seed, name, read_mocap(spec.mocap, folder / name), spec, truth


def occluded_rows(args, results: list, rows: list) -> None:
    for seed, name, take, spec, truth in occluded(args.seeds, args.small):
        rate = float(take.metadata.get("export_frame_rate") or 240.0)
        names = spec.mocap.base_markers
        cleaned = clean_markers({m: take.marker(c) for m, c in names.items()}, rate, groups={"base": list(names)})
        rb = take.rigid_body(spec.mocap.base_body)
        b = float(truth.world["b"])
        T_true = make_transform(R_WORLD_FILE[truth.world.get("up_axis", "y")], np.zeros(3)) @ truth.T_world_base(name)
        ev = truth.events(name)
        occ = np.zeros(len(T_true), bool)
        for _, e in ev[ev["kind"].isin(["occlusion", "gap"]) & ev["marker"].isin(list(names.values()))].iterrows():
            occ[e.frame_start:e.frame_end] = True
        aux = base_frames(cleaned.markers, b=b, rate=rate, body=body_poses(rb.quat, rb.position))
        marks = base_frames(cleaned.markers, b=b, rate=rate)
        st = stats(*(x[occ] for x in frame_errors(aux.T_base_world, T_true)))
        ref = stats(*(x[occ] for x in frame_errors(marks.T_base_world, T_true)))
        n_valid = int(aux.valid[occ].sum())
        results.append({"seed": seed, "session": f"{name} (occluded)", "samples": int(occ.sum()), "valid": n_valid,
                        "counts": aux.counts, "base_frames": st, "markers_only": ref, "occluded_samples": True})
        rows.append({"seed": seed, "session": f"{name} occl.", "samples": int(occ.sum()), "valid": n_valid,
                     "pos_rms_mm": f"{st['pos_rms_mm']:.4f}", "pos_max_mm": f"{st['pos_max_mm']:.4f}",
                     "ang_rms_deg": f"{st['ang_rms_deg']:.5f}", "ang_max_deg": f"{st['ang_max_deg']:.5f}",
                     "[3.1-3.3]_rms": f"markers only {ref['pos_rms_mm']:.4f} mm {ref['ang_rms_deg']:.5f}°",
                     "fallback": aux.counts.get("auxiliary", 0), "time_s": ""})


def main():
    args = parse_args(__doc__)
    rows, results = [], []
    with single_core():
        for s in simulated_sessions(args.seeds, args.small, args.raw):
            rate = float(s.take.metadata.get("export_frame_rate") or 240.0)
            names = s.spec.mocap.base_markers
            raw = {m: s.take.marker(col) for m, col in names.items()}
            t0 = time.perf_counter()
            cleaned = clean_markers(raw, rate, groups={"base": list(raw)})
            t1 = time.perf_counter()
            b = float(s.truth.world["b"])
            frames = base_frames(cleaned.markers, b=b, rate=rate)
            t2 = time.perf_counter()
            plate = base_frames(cleaned.markers, b=b, refine="none", smooth_hz=None)
            up = s.truth.world.get("up_axis", "y")
            T_true = make_transform(R_WORLD_FILE[up], np.zeros(3)) @ s.truth.T_world_base(s.name)
            st = stats(*frame_errors(frames.T_base_world, T_true))
            ref = stats(*frame_errors(plate.T_base_world, T_true))
            n_valid = int(frames.valid.sum())
            results.append({"seed": s.seed, "session": s.name, "samples": len(T_true), "valid": n_valid,
                            "counts": frames.counts, "clean": {r: cleaned.report.total(r) for r in
                                                               ("label_swap", "distance", "velocity", "interpolated")},
                            "base_frames": st, "plate_3_1_to_3_3": ref,
                            "seconds_clean": t1 - t0, "seconds_frames": t2 - t1})
            rows.append({"seed": s.seed, "session": s.name, "samples": len(T_true), "valid": n_valid,
                         "pos_rms_mm": f"{st['pos_rms_mm']:.4f}", "pos_max_mm": f"{st['pos_max_mm']:.4f}",
                         "ang_rms_deg": f"{st['ang_rms_deg']:.5f}", "ang_max_deg": f"{st['ang_max_deg']:.5f}",
                         "[3.1-3.3]_rms": f"{ref['pos_rms_mm']:.3f} mm {ref['ang_rms_deg']:.4f}°",
                         "fallback": frames.counts["plate3"] + frames.counts["rigid"],
                         "time_s": f"{t2 - t0:.2f}"})
        occ: list = []
        occluded_rows(args, occ, rows)           # occluded samples only, auxiliary frame [3.6]
    worst_p = max(r["base_frames"]["pos_max_mm"] for r in results)
    worst_a = max(r["base_frames"]["ang_max_deg"] for r in results)
    all_valid = all(r["valid"] == r["samples"] for r in results)   # the targets: default sessions
    results += occ
    met = worst_p <= TARGETS["position_mm"] and worst_a <= TARGETS["angle_deg"] and all_valid
    finish("base_frames", f"Base frames per sample on {len(results)} simulated sessions "
           "(defaults: clean → [3.1-3.3] → rigid refit → 4 Hz zero-phase low-pass)", rows,
           f"worst sample: {worst_p:.4f} mm (target {TARGETS['position_mm']} mm), {worst_a:.5f}° "
           f"(target {TARGETS['angle_deg']}°); every sample has a frame: {all_valid}; occluded samples "
           f"({sum(r['samples'] for r in occ)}, {sum(r['valid'] for r in occ)} with a frame): worst "
           f"{max(r['base_frames']['pos_max_mm'] for r in occ):.4f} mm, "
           f"{max(r['base_frames']['ang_max_deg'] for r in occ):.5f}° (markers only: "
           f"{max(r['markers_only']['pos_max_mm'] for r in occ):.4f} mm)", met,
           {"targets": TARGETS, "sessions": results, "worst_position_mm": worst_p, "worst_angle_deg": worst_a}, args)


if __name__ == "__main__":
    main()
