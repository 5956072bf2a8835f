"""How much null-space motion is enough (issue #6; docs/benchmarks_accuracy.md).

Sphere sessions P1–P3 (configs/simulation.yaml) whose self-motion [3.18] is confined to a
fraction f of each joint's range around a centre configuration (the joint limits seen by the
simulator's integrator are shrunk towards the centre: ``lo = c − f (c − q_min)``,
``hi = c + f (q_max − c)``; f = 1 is the real range). Per f, Pall-style datasets — 3 sockets ×
5 sessions of the configured length with the simulator's socket play as noise, the known
socket distances so the scale is observable — are identified by least squares from the
nominal model. Plotted against the achieved coverage (``joint_coverage``: fraction of the 20
bins of each joint's range visited, least-covered joint): the workspace error against the
true robot (after rigid alignment), the rank and the condition number. The coverage from
which every dataset reached 0.1 mm mean error is written as ``coverage_threshold_for_0_1mm``
(read by ``pipeline check`` as its warning threshold).

    PYTHONPATH=. python benchmarks/coverage.py [--quick]
"""
from _common import ROOT, print_table, single_core, write_json

import argparse
import time

import numpy as np

from accuracy import POINTS, draw_truth, load_setup, provenance, start_configuration, workspace_error
from cobot_calib.identify.least_squares import Measurements, identify, prior_sigmas
from cobot_calib.identify.sampling import spread_samples
from cobot_calib.identify.uncertainty import expected_improvement
from cobot_calib.identify.validation import joint_coverage
from cobot_calib.io.models import load_model
from cobot_calib.simulate import motions
from cobot_calib.simulate.sessions import rng_for

FRACTIONS = (0.05, 0.1, 0.2, 0.35, 0.5, 0.6, 0.75, 1.0)   # 0.6: resolution near the threshold
SESSIONS_PER_SOCKET = 5      # as the default Pall dataset (3 sockets × 5 repetitions)
REPLICATES = 2               # independent Pall datasets per fraction
SAMPLES = 3000               # farthest-point spread over the 15 sessions (as identify_speed's Pall)
N_VALID = 2000
TARGET = 1e-4                # m, mean workspace error
BINS = 20                    # joint_coverage default


def confined_sessions(true, setup, centre, socket, f, n_arms, tag):
    """``n_arms`` sphere sessions in ``socket`` from ``centre`` with the self-motion confined
    to the fraction ``f`` of every joint range around ``centre`` → ``(n_arms, K, n)``."""
    lo = centre - f * (centre - true.q_min)
    hi = centre + f * (true.q_max - centre)
    boxed = true.replace(q_min=lo, q_max=hi)
    rngs = [rng_for(setup.seed, f"{tag}_{k}") for k in range(n_arms)]
    _, q, _ = motions.sphere_self_motion(boxed, np.repeat(socket[None], n_arms, 0),
                                         np.repeat(centre[None], n_arms, 0), setup.sphere, rngs)
    return q


def threshold(runs: list[dict], key: str = "coverage_min") -> float | None:
    """Smallest coverage ``key`` (least-covered joint) from which on every run met the target."""
    order = sorted(runs, key=lambda r: r[key])
    for i, r in enumerate(order):
        if all(x["error_mean"] <= TARGET for x in order[i:]):
            return float(r[key])
    return None


def plot(runs, levels, thr, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cov = np.array([r["coverage_min"] for r in runs])
    err = np.array([r["error_mean"] for r in runs]) * 1e3
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    a1.semilogy(cov, err, "o", alpha=0.6, label="one Pall dataset (15 sessions)")
    a1.semilogy([lv["coverage_min"] for lv in levels], [lv["error_mean"] * 1e3 for lv in levels], "-",
                color="C0", label="mean per fraction f")
    for lv in levels:
        a1.annotate(f"f={lv['fraction']:g}", (lv["coverage_min"], lv["error_mean"] * 1e3),
                    textcoords="offset points", xytext=(4, 4), fontsize=7)
    a1.axhline(TARGET * 1e3, color="k", ls="--", lw=0.8, label="0.1 mm")
    if thr is not None:
        a1.axvline(thr, color="C3", ls=":", label=f"threshold {thr:.2f}")
    a1.set_xlabel("coverage of the least-covered joint (fraction of its range)")
    a1.set_ylabel("mean workspace error vs truth [mm]")
    a1.set_title("identification error vs null-space coverage")
    a1.grid(True, which="both", alpha=0.3)
    a1.legend(fontsize=8)
    a2.plot(cov, [r["rank"] for r in runs], "s", color="C2", label="rank (kept parameters)")
    a2.set_xlabel("coverage of the least-covered joint (fraction of its range)")
    a2.set_ylabel(f"rank (of {runs[0]['candidates']} candidate parameters)", color="C2")
    a2.set_ylim(0, runs[0]["candidates"] + 1)
    b = a2.twinx()
    b.semilogy(cov, [r["condition_number"] for r in runs], "o", color="C1", label="condition number")
    b.set_ylabel("condition number (column-scaled)", color="C1")
    a2.set_title("identifiability vs coverage")
    a2.grid(True, alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smoke run: 3 fractions, 1 dataset each")
    args = ap.parse_args(argv)
    fractions = (0.1, 0.5, 1.0) if args.quick else FRACTIONS
    replicates = 1 if args.quick else REPLICATES
    t0 = time.perf_counter()
    setup = load_setup()
    nominal = load_model(setup.robot).with_tool_points(setup.ball[None])
    sockets = np.array([setup.sphere.points[p] for p in POINTS], float)
    D = tuple((a, b, float(np.linalg.norm(sockets[a] - sockets[b]))) for a, b in [(0, 1), (1, 2), (0, 2)])
    sigma = setup.sphere.socket_play_sigma
    print(f"coverage benchmark: config {setup.source}; sockets {', '.join(POINTS)}; {SESSIONS_PER_SOCKET} sessions "
          f"per socket of {setup.sphere.duration_s:g} s, socket play σ {sigma * 1e3:.2f} mm "
          f"(τ {setup.sphere.socket_play_time_constant_s:g} s); {replicates} Pall datasets per fraction; "
          f"{SAMPLES} spread samples each")
    runs, n_arms = [], SESSIONS_PER_SOCKET * replicates
    with single_core():
        true = draw_truth(nominal, setup, rng_for(setup.seed, "coverage_truth"))
        prior = prior_sigmas(nominal, setup.true_robot.length_sigma, np.radians(setup.true_robot.angle_sigma_deg))
        q_valid = nominal.random_configurations(N_VALID, rng=rng_for(setup.seed, "coverage_validation"))
        ball_model = true   # the simulator drives the TRUE robot (ball held by the socket)
        centres = np.array([start_configuration(ball_model, c, setup.sphere, rng_for(setup.seed, f"coverage_centre_{p}"))
                            for c, p in zip(sockets, POINTS)])
        for f in fractions:
            tf = time.perf_counter()
            q = [confined_sessions(ball_model, setup, centres[k], sockets[k], f, n_arms, f"coverage_{f}_{POINTS[k]}")
                 for k in range(3)]
            for r in range(replicates):
                arms = range(r * SESSIONS_PER_SOCKET, (r + 1) * SESSIONS_PER_SOCKET)
                Q_all = np.vstack([q[k][a] for k in range(3) for a in arms])
                S_all = np.repeat(np.arange(3), SESSIONS_PER_SOCKET * q[0].shape[1])
                idx = spread_samples(Q_all, SAMPLES, groups=S_all, rng=r)
                meas = Measurements(Q_all[idx], socket=S_all[idx], socket_names=POINTS, distances=D)
                res = identify(nominal, meas, point_sigma=max(sigma, 1e-6))
                e = workspace_error(res.model, true, q_valid)
                # the same data with the optional prior (1σ = the simulator's true-robot error sizes)
                e_prior = workspace_error(identify(nominal, meas, point_sigma=max(sigma, 1e-6), prior=prior).model,
                                          true, q_valid)
                # and with the prior strength chosen by the data's evidence (no true sizes given)
                ev = identify(nominal, meas, point_sigma=max(sigma, 1e-6), prior="evidence")
                e_ev = workspace_error(ev.model, true, q_valid)
                cov, _ = joint_coverage(Q_all, nominal.q_min, nominal.q_max, bins=BINS)
                per_session = np.array([joint_coverage(q[k][a], nominal.q_min, nominal.q_max, bins=BINS)[0]
                                        for k in range(3) for a in arms])          # (15, n)
                box = f * (nominal.q_max - nominal.q_min)
                runs.append({"fraction": f, "replicate": r, "coverage": cov.tolist(),
                             "coverage_min": float(cov.min()), "coverage_mean": float(cov.mean()),
                             "session_coverage": per_session.tolist(),
                             "session_coverage_min": float(per_session.min()),
                             "session_coverage_min_by_socket": {p: float(per_session[i * SESSIONS_PER_SOCKET:(i + 1) * SESSIONS_PER_SOCKET].min())
                                                                for i, p in enumerate(POINTS)},
                             "visited_range_fraction": (np.ptp(Q_all, axis=0) / (nominal.q_max - nominal.q_min)).tolist(),
                             "allowed_range_fraction": float(np.mean(box / (nominal.q_max - nominal.q_min))),
                             "error_mean": float(e.mean()), "error_max": float(e.max()),
                             "error_rms": float(np.sqrt(np.mean(e ** 2))), "workspace_sigma": res.workspace_sigma,
                             "expected_improvement": expected_improvement(res.workspace_sigma, res.workspace_correction),
                             "error_mean_prior": float(e_prior.mean()), "error_max_prior": float(e_prior.max()),
                             "error_mean_evidence": float(e_ev.mean()), "error_max_evidence": float(e_ev.max()),
                             "evidence_sigmas": dict(ev.prior_groups),
                             "rank": res.identifiability.rank, "candidates": len(res.identifiability.names),
                             "condition_number": res.identifiability.condition_number,
                             "fixed": list(res.identifiability.fixed), "rms": res.rms, "trusted": res.trusted,
                             "warnings": list(res.warnings), "samples": len(idx), "seconds_fit": res.seconds})
            print(f"  f = {f:g}: {time.perf_counter() - tf:.0f} s", flush=True)
    levels = []
    for f in fractions:
        rs = [r for r in runs if r["fraction"] == f]
        levels.append({"fraction": f, "coverage_min": float(np.mean([r["coverage_min"] for r in rs])),
                       "coverage_mean": float(np.mean([r["coverage_mean"] for r in rs])),
                       "session_coverage_min": float(np.min([r["session_coverage_min"] for r in rs])),
                       "error_mean": float(np.mean([r["error_mean"] for r in rs])),
                       "error_max": float(np.max([r["error_max"] for r in rs])),
                       "error_mean_prior": float(np.mean([r["error_mean_prior"] for r in rs])),
                       "error_mean_evidence": float(np.mean([r["error_mean_evidence"] for r in rs])),
                       "error_rms": float(np.sqrt(np.mean([r["error_rms"] ** 2 for r in rs]))),
                       "workspace_sigma": float(np.sqrt(np.mean([r["workspace_sigma"] ** 2 for r in rs]))),
                       "untrusted": int(sum(not r["trusted"] for r in rs)),
                       "error_nominal": float(workspace_error(nominal, true, q_valid).mean()),
                       "rank": int(np.median([r["rank"] for r in rs])),
                       "condition_number": float(np.median([r["condition_number"] for r in rs]))})
    thr = threshold(runs)
    thr_session = threshold(runs, "session_coverage_min")
    png = ROOT / "reports" / "benchmarks" / "coverage.png"
    plot(runs, levels, thr, png)
    rows = [{"f": f"{lv['fraction']:g}", "coverage (min joint)": f"{lv['coverage_min']:.2f}",
             "coverage (mean)": f"{lv['coverage_mean']:.2f}",
             "worst session, worst joint": f"{lv['session_coverage_min']:.2f}", "mean error mm": f"{lv['error_mean'] * 1e3:.4f}",
             "max error mm": f"{lv['error_max'] * 1e3:.3f}",
             "mean error with prior mm": f"{lv['error_mean_prior'] * 1e3:.4f}",
             "with evidence prior mm": f"{lv['error_mean_evidence'] * 1e3:.4f}",
             "RMS error / reported 1σ mm": f"{lv['error_rms'] * 1e3:.3f} / {lv['workspace_sigma'] * 1e3:.3f}",
             "untrusted": f"{lv['untrusted']}/{replicates}", "rank": lv["rank"],
             "cond": f"{lv['condition_number']:.3g}", "≤ 0.1 mm": "yes" if lv["error_mean"] <= TARGET else "no"}
            for lv in levels]
    print("\nWorkspace error vs null-space coverage (Pall: 3 sockets × 5 sessions, known distances; mean over "
          f"{replicates} datasets per f)")
    print_table(rows, list(rows[0]))
    seconds = time.perf_counter() - t0
    if thr is None:
        print("coverage needed for 0.1 mm: NOT reached at any coverage in this run")
    else:
        print(f"coverage needed for 0.1 mm mean error: every dataset whose least-covered joint visited ≥ {thr:.2f} "
              f"of its range met it")
    print("per session (worst joint of the worst of the 15 sessions): "
          + (f"{thr_session:.2f}" if thr_session is not None else "not reached")
          + f" (with f = {levels[-1]['fraction']:g} the worst session still covers only "
            f"{levels[-1]['session_coverage_min']:.2f} of its worst joint)")
    print(f"nominal model: {levels[0]['error_nominal'] * 1e3:.3f} mm mean error; 'with prior': the same data "
          f"identified with identify(prior=prior_sigmas(nominal, {setup.true_robot.length_sigma * 1e3:g} mm, "
          f"{setup.true_robot.angle_sigma_deg:g}°)) — the simulator's true-robot error sizes; 'with evidence "
          f"prior': identify(prior='evidence'), the prior's strength chosen by the data")
    print(f"plot: {png.relative_to(ROOT)}; total {seconds:.0f} s")
    write_json("coverage", {
        "quick": args.quick, "config": setup.source, "seed": setup.seed, "provenance": provenance(),
        "coverage_threshold_for_0_1mm": thr,
        "threshold_definition": ("minimum over joints of joint_coverage(q, q_min, q_max, bins=20) of a DATASET's "
                                 "joint samples (all its sessions pooled) from which on every simulated Pall dataset "
                                 "(3 sockets x 5 sessions, known distances) reached a mean workspace error <= 0.1 mm"),
        "session_coverage_threshold_for_0_1mm": thr_session,
        "session_threshold_definition": ("the same, for the worst joint of the worst single session of the dataset "
                                         "(for a per-session check); coarse, because one session covers little of its "
                                         "worst joint even with unconfined self-motion (levels[-1].session_coverage_min)"),
        "target_mean_error_m": TARGET, "bins": BINS,
        "setup": {"fractions": list(fractions), "sessions_per_socket": SESSIONS_PER_SOCKET,
                  "replicates": replicates, "samples": SAMPLES, "session_s": setup.sphere.duration_s,
                  "socket_play_sigma_m": sigma, "socket_play_time_constant_s": setup.sphere.socket_play_time_constant_s,
                  "sockets": {p: list(setup.sphere.points[p]) for p in POINTS},
                  "distances_m": [list(d) for d in D], "validation_configurations": N_VALID,
                  "centres_rad": centres.tolist(),
                  "confinement": "joint limits of the integrator shrunk towards the centre: lo = c - f (c - q_min), "
                                 "hi = c + f (q_max - c)"},
        "levels": levels, "runs": runs, "plot": str(png.relative_to(ROOT)), "seconds": seconds})


if __name__ == "__main__":
    main()
