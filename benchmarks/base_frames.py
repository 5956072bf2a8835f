"""Base-frame accuracy per mocap sample on simulated sessions (issue 4): error of
``T_base_world`` against the true swaying base pose ≤ 0.05 mm (origin) and ≤ 0.01° (rotation)
on every sample.

Same data as ``benchmarks/sync.py`` (simulated C, R, G sessions of a few seeds, read with the
pipeline's readers). Per session: the labelled plate markers M1–M6 are cleaned
(:func:`pipeline.stages.clean.clean_markers`, one rigid group) and turned into frames by
:func:`pipeline.stages.base.base_frames` with its defaults (rigid refit + 4 Hz zero-phase
low-pass) and, for reference, by the bare per-sample [3.1–3.3] (``refine="none"``, no
smoothing). Truth: ``raw/_truth/sessions/<name>_base_pose.parquet`` (the simulator's Y-up
world), turned into the readers' Z-up world with ``R_WORLD_FILE``. ``b`` is the true offset
from ``world.yaml`` (the pipeline estimates or configures it).
"""
from _common import single_core

import time

import numpy as np

from pipeline.geometry import make_transform
from pipeline.io.motive import R_WORLD_FILE
from pipeline.stages.base import base_frames, frame_errors
from pipeline.stages.clean import clean_markers
from sync import finish, parse_args, simulated_sessions

TARGETS = {"position_mm": 0.05, "angle_deg": 0.01}


def stats(dp: np.ndarray, da: np.ndarray) -> dict:
    dp, da = dp[np.isfinite(dp)] * 1e3, np.degrees(da[np.isfinite(da)])
    return {"pos_rms_mm": float(np.sqrt(np.mean(dp ** 2))), "pos_p95_mm": float(np.percentile(dp, 95)),
            "pos_max_mm": float(dp.max()), "ang_rms_deg": float(np.sqrt(np.mean(da ** 2))),
            "ang_p95_deg": float(np.percentile(da, 95)), "ang_max_deg": float(da.max())}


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
    worst_p = max(r["base_frames"]["pos_max_mm"] for r in results)
    worst_a = max(r["base_frames"]["ang_max_deg"] for r in results)
    all_valid = all(r["valid"] == r["samples"] for r in results)
    met = worst_p <= TARGETS["position_mm"] and worst_a <= TARGETS["angle_deg"] and all_valid
    finish("base_frames", f"Base frames per sample on {len(results)} simulated sessions "
           "(defaults: clean → [3.1-3.3] → rigid refit → 4 Hz zero-phase low-pass)", rows,
           f"worst sample: {worst_p:.4f} mm (target {TARGETS['position_mm']} mm), {worst_a:.5f}° "
           f"(target {TARGETS['angle_deg']}°); every sample has a frame: {all_valid}", met,
           {"targets": TARGETS, "sessions": results, "worst_position_mm": worst_p, "worst_angle_deg": worst_a}, args)


if __name__ == "__main__":
    main()
