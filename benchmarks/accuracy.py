"""Identification accuracy (issue #6, DESIGN.md §8; docs/benchmarks_accuracy.md).

Part 1 — the thesis's simulation protocol (METHOD.md §6, Table 3.1): per socket point P1, P2,
P3 (configs/simulation.yaml), 10 motion sets of 500 random configurations with the ball in the
socket (independent: uniform random starts within the joint limits projected onto the
socket); LS also on 500 spread samples of the simulator's null-space self-motion sessions
[3.18] (what the pipeline's sphere recordings give); a true robot per set
(nominal + seeded errors); identification from the nominal (wrong) parameters, without and
with Gaussian noise σ = 0.3 mm per coordinate on the ball position ("N" rows); error of the
identified model against the true one on random workspace configurations after a rigid
alignment (the base pose is unobservable in a closed chain). Least squares (the targets),
PSO and the thesis's nominal-mean baseline; plus LS-only diagnostics.

Part 2 — open-loop (mocap) identification against the Cramér–Rao bound σ²(JᵀJ)⁻¹ from the
same Jacobian: Monte Carlo over noise draws on fixed configurations.

    PYTHONPATH=. python benchmarks/accuracy.py [--quick]
"""
from _common import ROOT, print_table, single_core, write_json

import argparse
import time
import types
from dataclasses import dataclass

import numpy as np

from cobot_calib.catalog import packaged
from cobot_calib.geometry import fit_rigid_transform, transform_points
from cobot_calib.identify import design as DES
from cobot_calib.identify.least_squares import Measurements, fit_nominal_mean, identify, prepare, prior_sigmas
from cobot_calib.identify.pso import identify_pso
from cobot_calib.identify.sampling import spread_samples
from cobot_calib.identify.uncertainty import prediction_sigma
from cobot_calib.identify.validation import joint_coverage, repetition_stats
from cobot_calib.kinematics import identification_jacobian, tool_points
from cobot_calib.io.models import load_model
from cobot_calib.simulate import motions
from cobot_calib.simulate.config import Random, Sphere, TrueRobot, load_simulation_config
from cobot_calib.simulate.sessions import rng_for
from cobot_calib.simulate.world import smooth_noise, true_robot

MM = 1e3
SIGMA = 3e-4                 # m, per coordinate (Table 3.1 "N")
N_SETS = 10
N_CONF = 500
N_VALID = 2000               # random workspace configurations for the error metric
LONG_FACTOR = 5              # diagnostic: sessions this many times the configured duration
PSO = {"samples": 150, "n_particles": 64, "iterations": 500}
N_MC = 1000                  # CRB Monte Carlo draws
POINTS = ("P1", "P2", "P3")

# METHOD.md §6, Table 3.1 (mm): per-set mean error (mean, std, max), per-set max error (mean, std, max)
THESIS = {
    "P1": (0.00, 0.00, 0.02, 0.01, 0.01, 0.03),
    "P2": (0.10, 0.04, 0.19, 0.13, 0.13, 0.62),
    "P3": (0.01, 0.01, 0.03, 0.03, 0.03, 0.10),
    "P1N": (0.24, 0.12, 0.49, 0.26, 0.26, 1.07),
    "P2N": (0.99, 0.78, 3.02, 2.20, 2.20, 8.67),
    "P3N": (0.27, 0.08, 0.38, 0.22, 0.22, 1.19),
}
# DESIGN.md §8 (least squares): mean of the per-set mean error, metres; noise-free: every error
TARGETS = {"P1": 1e-6, "P2": 1e-6, "P3": 1e-6, "P1N": 0.12e-3, "P2N": 0.5e-3, "P3N": 0.12e-3}

SCALE_NOTE = ("single socket, no known distance: the scale is unobservable and identify() pins the "
              "largest nominal length d5 at its start (nominal) value; the true robots therefore keep "
              "d5 = nominal (0.384 m) and carry errors on every other parameter. Pinning the true value "
              "is the same as giving the identification one known length, so the benchmark measures "
              "everything else; the alternative (a similarity alignment) would hide a wrong scale.")

# documented defaults (configs/simulation.yaml) if the config cannot be read
FALLBACK = {
    "seed": 20240514, "robot": "panda", "ball": (0.0, 0.0, 0.105), "ball_sigma": 3e-4,
    "markers": ((0.060, 0.000, 0.050), (-0.030, 0.055, 0.070), (-0.040, -0.045, 0.060), (0.015, -0.020, 0.110)),
    "sphere": {"points": {"P1": (0.50, 0.00, 0.70), "P2": (0.00, 0.60, 0.40), "P3": (0.35, -0.35, -0.05)},
               "duration_s": 60.0, "redraw_s": 2.0, "blend_s": 0.5, "speed_rad_s": 0.7,
               "integration_rate": 200.0, "limit_margin_fraction": 0.08, "socket_play_sigma": 3e-4,
               "socket_play_time_constant_s": 0.5, "start_spread_rad": 0.6,
               "seed_configuration": [0.0, -0.4, 0.0, -2.0, 0.0, 1.7, 0.785]},
    "random": {"count": 80, "margin_fraction": 0.08, "min_height": 0.10, "min_radius": 0.30},
}


# ----------------------------------------------------------------------------- shared helpers
@dataclass(frozen=True)
class Setup:
    """What the benchmarks take from the simulation config."""

    source: str
    seed: int
    robot: str
    ball: np.ndarray
    ball_sigma: float
    markers: np.ndarray
    sphere: Sphere
    random: Random
    true_robot: TrueRobot


def load_setup() -> Setup:
    """The simulator's configuration through its own loader; the documented defaults if the
    file cannot be read (the source is reported)."""
    path = packaged("simulation.yaml")
    try:
        cfg = load_simulation_config(path)
        return Setup(str(path.relative_to(ROOT)), cfg.seed, cfg.robot, np.asarray(cfg.tool.ball, float),
                     cfg.tool.ball_sigma, np.asarray(cfg.tool.markers, float), cfg.sphere, cfg.random,
                     cfg.true_robot)
    except Exception as exc:   # noqa: BLE001 - any failure: use the documented defaults, say so
        print(f"warning: {path} not usable ({exc}); using the documented defaults")
        f = FALLBACK
        return Setup("documented defaults (benchmarks/accuracy.py FALLBACK)", f["seed"], f["robot"],
                     np.asarray(f["ball"]), f["ball_sigma"], np.asarray(f["markers"]), Sphere(**f["sphere"]),
                     Random(**f["random"]), TrueRobot())


def draw_truth(nominal, setup: Setup, rng: np.random.Generator, keep_d5: bool = False):
    """The simulator's true robot (a, d ~0.5 mm, α, θ ~0.05°) with a true ball = nominal +
    N(0, ball_sigma²); ``keep_d5``: d5 at its nominal value (the scale pin)."""
    true = true_robot(nominal, types.SimpleNamespace(true_robot=setup.true_robot), rng)
    true = true.with_tool_points(nominal.tool_points + rng.normal(0.0, setup.ball_sigma, nominal.tool_points.shape))
    if keep_d5:
        d = true.d.copy()
        d[4] = nominal.d[4]
        true = true.replace(d=d)
    return true


def workspace_error(model, true, q_valid: np.ndarray, align: bool = True) -> np.ndarray:
    """Tool-point distance identified vs true model on ``q_valid``, after the least-squares
    rigid alignment of the identified predictions onto the true ones (as
    tests/test_identify.py::workspace_error(align=True))."""
    a, b = tool_points(model, q_valid), tool_points(true, q_valid)
    if align:
        T, _ = fit_rigid_transform(a, b)
        a = transform_points(T, a)
    return np.linalg.norm(a - b, axis=1)


def start_configuration(model, socket: np.ndarray, sphere: Sphere, rng, attempts: int = 30) -> np.ndarray:
    """A configuration with ``model``'s ball in ``socket`` (DLS IK from the seed pose plus a
    random spread, as the simulator's ``sphere_start``)."""
    seed = np.asarray(sphere.seed_configuration, float)
    for _ in range(attempts):
        q0 = np.clip(seed + rng.normal(0.0, sphere.start_spread_rad, seed.shape), model.q_min, model.q_max)
        q, ok = motions.ik_position(model, socket[None], q0[None])
        if ok[0]:
            return q[0]
    raise RuntimeError(f"socket {socket.tolist()} not reachable")


def onto_socket(true, q: np.ndarray, targets: np.ndarray, iterations: int = 6) -> np.ndarray:
    """Configurations near ``q`` whose TRUE ball is exactly at ``targets`` (minimum-norm
    Newton; the socket constrains the true robot, whatever model drove the motion)."""
    q = motions.project_to_points(true, q, targets, iterations)
    err = np.abs(tool_points(true, q) - targets).max()
    if err > 1e-9:
        raise RuntimeError(f"projection onto the socket did not converge ({err:.2g} m)")
    return q


def iid_socket_configurations(true, centre, n, rng, iterations=25) -> np.ndarray:
    """``n`` independent random configurations inside the limits with the true ball exactly at
    ``centre`` (uniform random starts projected by Gauss–Newton)."""
    out, have = [], 0
    while have < n:
        q = true.random_configurations(4 * n, rng=rng)
        q = motions.project_to_points(true, q, np.broadcast_to(centre, (len(q), 3)), iterations)
        ok = (np.linalg.norm(tool_points(true, q) - centre, axis=1) < 1e-10) & true.within_limits(q)
        out.append(q[ok])
        have += int(ok.sum())
    return np.vstack(out)[:n]


def expected_workspace_rms(true, q, kept, q_valid, sigma) -> float:
    """RMS workspace error (after a rigid alignment, linearised) that any unbiased estimator
    reaches at best from these single-socket data: the Cramér–Rao covariance
    ``σ² (JᵀJ)⁺`` of the kept parameters with the socket centre as nuisance, at the truth,
    mapped through the validation Jacobian with the rigid-motion directions projected out
    (the pseudo-inverse because gauge directions, e.g. θ1 in a closed chain, are singular at
    the truth; they move the model rigidly and the alignment removes them)."""
    names = true.parameter_names()
    idx = [names.index(nm) for nm in kept]
    p, N = len(idx), len(q)
    _, J = identification_jacobian(true, q)
    Jf = np.hstack([J[:, 0][..., idx].reshape(-1, p), np.tile(-np.eye(3), (N, 1))])
    C = sigma ** 2 * np.linalg.pinv(Jf.T @ Jf, rcond=1e-10)[:p, :p]
    return prediction_sigma(true, kept, C, q_valid, rigid_free=True)


def provenance() -> dict:
    """The commit and whether the identification core differs from it (results depend on it)."""
    import subprocess

    def git(*a):
        try:
            return subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True, timeout=10).stdout.strip()
        except Exception:   # noqa: BLE001 - no git: no provenance
            return ""
    return {"commit": git("rev-parse", "HEAD"),
            "uncommitted_core_files": git("status", "--porcelain", "cobot_calib/identify", "cobot_calib/kinematics",
                                          "cobot_calib/simulate").splitlines()}


def mm(x, nd=4) -> str:
    return f"{x * MM:.{nd}f}"


# ----------------------------------------------------------------------------- part 1
def simulate_motion_sets(nominal, setup: Setup, n_sets: int, long_factor: int):
    """Self-motion [3.18] of all (set, point) arms in one lockstep integration, driven by the
    nominal model (the controller's), without socket play (noise is added per protocol).
    Returns ``{(set, point): (q_session, q_long)}`` joint trajectories at the integration
    rate: the configured session length, and ``long_factor`` × as long (same motion)."""
    sph = setup.sphere.model_copy(update={"socket_play_sigma": 0.0,
                                          "duration_s": setup.sphere.duration_s * long_factor})
    keys = [(s, p) for s in range(n_sets) for p in POINTS]
    sockets = np.array([setup.sphere.points[p] for _, p in keys], float)
    rngs = [rng_for(setup.seed, f"accuracy_motion_{s}_{p}") for s, p in keys]
    q0 = np.array([start_configuration(nominal, c, setup.sphere, r) for c, r in zip(sockets, rngs)])
    t, q, _ = motions.sphere_self_motion(nominal, sockets, q0, sph, rngs)
    session = t <= setup.sphere.duration_s + 1e-9
    return {k: (q[i][session], q[i]) for i, k in enumerate(keys)}, float(t[-1])


def identify_all(nominal, true, meas: Measurements, noise: float, q_valid, pso_seed: int, do_pso: bool,
                 prior: dict | None = None):
    """Every method on one motion set → ``{method: (error stats, info)}``."""
    out = {}
    ps = noise if noise > 0 else 1e-4

    def record(name, res, t):
        e = workspace_error(res.model, true, q_valid)
        out[name] = {"mean": float(e.mean()), "max": float(e.max()), "rms_workspace": float(np.sqrt(np.mean(e ** 2))),
                     "seconds": t, "rank": res.identifiability.rank,
                     "condition_number": res.identifiability.condition_number, "rms": res.rms,
                     "rms_start": res.rms_start,
                     "trusted": res.trusted, "warnings": list(res.warnings), "nfev": res.nfev}
        return res

    t0 = time.perf_counter()
    ls = record("least_squares", identify(nominal, meas, point_sigma=ps), time.perf_counter() - t0)
    out["least_squares"]["fixed"] = list(ls.identifiability.fixed)
    out["least_squares"]["kept"] = list(ls.identifiability.kept)
    t0 = time.perf_counter()
    record("closed_chain_nominal_mean", fit_nominal_mean(nominal, meas, point_sigma=ps), time.perf_counter() - t0)
    if do_pso:
        sub = meas.subset(spread_samples(meas.q, PSO["samples"]))
        t0 = time.perf_counter()
        record("pso", identify_pso(nominal, sub, n_particles=PSO["n_particles"], iterations=PSO["iterations"],
                                   seed=pso_seed, point_sigma=ps), time.perf_counter() - t0)
    # diagnostic: the identifiability re-analysed at the first solution (see the docs)
    t0 = time.perf_counter()
    two = record("ls_two_pass", identify(ls.model, meas, point_sigma=ps), time.perf_counter() - t0)
    out["ls_two_pass"]["fixed"] = list(two.identifiability.fixed)
    if prior:   # diagnostic: the optional prior around nominal (MAP)
        t0 = time.perf_counter()
        record("ls_prior", identify(nominal, meas, point_sigma=ps, prior=prior), time.perf_counter() - t0)
    return out


def ls_only(nominal, true, q, noisy: bool, q_valid) -> dict:
    """Least squares alone on one configuration source (the self-motion variants)."""
    t0 = time.perf_counter()
    r = identify(nominal, Measurements(q, socket=np.zeros(len(q), int)), point_sigma=SIGMA if noisy else 1e-4)
    e = workspace_error(r.model, true, q_valid)
    return {"mean": float(e.mean()), "max": float(e.max()), "rms_workspace": float(np.sqrt(np.mean(e ** 2))),
            "seconds": time.perf_counter() - t0, "rank": r.identifiability.rank,
            "condition_number": r.identifiability.condition_number, "kept": list(r.identifiability.kept),
            "coverage": joint_coverage(q, nominal.q_min, nominal.q_max)[0].tolist()}


def part1(nominal, setup: Setup, n_sets: int, do_pso: bool):
    """Per set and socket: the protocol's 500 random configurations with the ball in the socket
    (every method), and, LS only, 500 spread samples of a self-motion session of the configured
    length and of one ``LONG_FACTOR`` × longer; without and with noise. Each "N" record carries
    the Cramér–Rao expectation of its own configurations."""
    t_start = time.perf_counter()
    q_valid = nominal.random_configurations(N_VALID, rng=rng_for(setup.seed, "accuracy_validation"))
    motion, long_s = simulate_motion_sets(nominal, setup, n_sets, LONG_FACTOR)
    t_motion = time.perf_counter() - t_start
    # the simulator's true-robot error sizes as the prior's 1σ (the truth is drawn from it)
    prior = prior_sigmas(nominal, setup.true_robot.length_sigma, np.radians(setup.true_robot.angle_sigma_deg),
                         tool=setup.ball_sigma)
    runs = []          # one record per (point, noise, set)
    for s in range(n_sets):
        true = draw_truth(nominal, setup, rng_for(setup.seed, f"accuracy_truth_{s}"), keep_d5=True)
        for p in POINTS:
            centre = np.asarray(setup.sphere.points[p], float)
            q_sess, q_long = motion[(s, p)]
            sources = {
                "random": iid_socket_configurations(true, centre, N_CONF, rng_for(setup.seed, f"accuracy_iid_{s}_{p}")),
                "session": q_sess[spread_samples(q_sess, N_CONF, rng=s)],
                "long_session": q_long[spread_samples(q_long, N_CONF, rng=s)],
            }
            noise_draw = rng_for(setup.seed, f"accuracy_noise_{s}_{p}").normal(0.0, SIGMA, (N_CONF, 3))
            for noisy in (False, True):
                row = p + ("N" if noisy else "")
                targets = centre + (noise_draw if noisy else 0.0)
                q = {k: onto_socket(true, v, targets) for k, v in sources.items()}
                meas = Measurements(q["random"], socket=np.zeros(N_CONF, int), socket_names=(p,))
                res = identify_all(nominal, true, meas, SIGMA if noisy else 0.0, q_valid, pso_seed=s, do_pso=do_pso,
                                   prior=prior)
                res["ls_self_motion"] = ls_only(nominal, true, q["session"], noisy, q_valid)
                res["ls_self_motion_long"] = ls_only(nominal, true, q["long_session"], noisy, q_valid)
                if noisy:
                    for m, src in (("least_squares", "random"), ("ls_self_motion", "session")):
                        res[m]["crb_rms_workspace"] = expected_workspace_rms(true, q[src], res[m]["kept"], q_valid, SIGMA)
                for m in ("least_squares", "ls_self_motion", "ls_self_motion_long"):
                    del res[m]["kept"]
                e0 = workspace_error(nominal, true, q_valid)
                res["nominal_start"] = {"mean": float(e0.mean()), "max": float(e0.max())}
                lim = float(np.max(np.maximum(nominal.q_min - q["session"], q["session"] - nominal.q_max).clip(0)))
                runs.append({"row": row, "point": p, "set": s, "noise_sigma": SIGMA if noisy else 0.0,
                             "coverage": joint_coverage(q["random"], nominal.q_min, nominal.q_max)[0].tolist(),
                             "session_limit_violation_rad": lim, "methods": res})
        print(f"  set {s + 1}/{n_sets} done ({time.perf_counter() - t_start:.0f} s)", flush=True)
    rows = ["P1", "P2", "P3", "P1N", "P2N", "P3N"]
    methods = list(runs[0]["methods"])
    stats = {m: {r: repetition_stats([x["methods"][m] for x in runs if x["row"] == r]) for r in rows}
             for m in methods}
    coverage = {p: {src: np.mean([x["coverage"] if src == "random" else x["methods"][m]["coverage"]
                                  for x in runs if x["row"] == p], axis=0).tolist()
                    for src, m in (("random", None), ("session", "ls_self_motion"))} for p in POINTS}
    return {"runs": runs, "stats": stats, "coverage_mean": coverage, "long_session_s": long_s,
            "seconds_motion": t_motion, "seconds": time.perf_counter() - t_start}


def targets_met(stats_ls: dict) -> dict:
    met = {}
    for r, lim in TARGETS.items():
        val = stats_ls[r]["max_of_max"] if "N" not in r else stats_ls[r]["mean_of_mean"]
        met[r] = {"metric": "max_of_max" if "N" not in r else "mean_of_mean", "value_m": val,
                  "target_m": lim, "met": bool(val <= lim)}
    return met


def print_part1(res: dict, n_sets: int):
    labels = {"least_squares": "least squares (LM)", "pso": "PSO", "closed_chain_nominal_mean": "nominal-mean baseline"}
    rows = ["P1", "P2", "P3", "P1N", "P2N", "P3N"]
    met = targets_met(res["stats"]["least_squares"])
    for m, label in labels.items():
        if m not in res["stats"]:
            continue
        print(f"\nTable 3.1 layout, {label}: ours vs thesis (mm; {n_sets} sets × {N_CONF} configurations; "
              f"error on {N_VALID} random workspace configurations after rigid alignment)")
        table = []
        for r in rows:
            s = res["stats"][m][r]
            th = THESIS[r]
            row = {"set": r,
                   "mean ē (mean/std/max)": f"{mm(s['mean_of_mean'])} / {mm(s['std_of_mean'])} / {mm(s['max_of_mean'])}",
                   "max e (mean/std/max)": f"{mm(s['mean_of_max'])} / {mm(s['std_of_max'])} / {mm(s['max_of_max'])}",
                   "thesis mean ē": f"{th[0]:.2f} / {th[1]:.2f} / {th[2]:.2f}",
                   "thesis max e": f"{th[3]:.2f} / {th[4]:.2f} / {th[5]:.2f}"}
            if m == "least_squares":
                t = met[r]
                row["target"] = (f"max ≤ {TARGETS[r] * 1e6:.0f} µm" if "N" not in r else f"mean ≤ {TARGETS[r] * MM:.2f}")
                row["met"] = "yes" if t["met"] else "NO"
            table.append(row)
        print_table(table, list(table[0]))
    print("\nLS diagnostics (mean of per-set mean error / max of per-set max error, mm)")
    diag = {"least_squares": "as above: 500 random configurations in the socket (the protocol)",
            "ls_two_pass": "identify() again from the 1st result (identifiability re-analysed there)",
            "ls_prior": "MAP: prior 1σ = the true-robot error sizes (lengths, angles, ball)",
            "ls_self_motion": f"500 spread samples of one {setup_duration(res)} s self-motion session [3.18]",
            "ls_self_motion_long": f"500 spread samples of one {res['long_session_s']:.0f} s self-motion session"}
    table = []
    for m, what in diag.items():
        row = {"variant": m, "what": what}
        for r in rows:
            s = res["stats"][m][r]
            row[r] = f"{mm(s['mean_of_mean'])}/{mm(s['max_of_max'])}"
        table.append(row)
    s0 = {r: np.mean([x["methods"]["nominal_start"]["mean"] for x in res["runs"] if x["row"] == r]) for r in rows}
    table.append({"variant": "nominal (start)", "what": "no identification", **{r: mm(s0[r], 3) for r in rows}})
    print_table(table, ["variant", "what"] + rows)
    print("\nLS noisy rows against the Cramér–Rao expectation of each set (RMS workspace error after alignment, "
          "linearised, from the set's own Jacobian at the truth; mm, over sets)")
    table = []
    for m, what in (("least_squares", "random configurations"), ("ls_self_motion", "self-motion session")):
        for r in ("P1N", "P2N", "P3N"):
            xs = [x["methods"][m] for x in res["runs"] if x["row"] == r]
            obs = np.sqrt(np.mean([x["rms_workspace"] ** 2 for x in xs]))
            exp = np.sqrt(np.mean([x["crb_rms_workspace"] ** 2 for x in xs]))
            res.setdefault("crb_closed_chain", {}).setdefault(m, {})[r] = {"observed_rms_m": float(obs),
                                                                           "crb_rms_m": float(exp)}
            table.append({"data": what, "set": r, "observed RMS": mm(obs), "CRB-expected RMS": mm(exp),
                          "ratio": f"{obs / exp:.2f}"})
    print_table(table, list(table[0]))
    print("\nmean joint-range coverage (fraction of 20 bins visited), q1..q7:")
    for p, c in res["coverage_mean"].items():
        for src, v in c.items():
            print(f"  {p} {src:8s}: " + " ".join(f"{x:.2f}" for x in v))


def setup_duration(res) -> str:
    return f"{res['long_session_s'] / LONG_FACTOR:.0f}"


# ----------------------------------------------------------------------------- part 1b: design
DESIGN_POINT = "P3"
DESIGN_CANDIDATES = 4 * N_CONF        # the D-optimal choice of N_CONF among these
DESIGN_STOP_S = 1.0                   # executable trajectory: stop at each configuration …
DESIGN_SPEED = 0.2                    # … moves at this fraction of the maximum joint velocities
DESIGN_RATE = 100.0


def _ls_record(nominal, true, q, q_valid) -> dict:
    r = identify(nominal, Measurements(q, socket=np.zeros(len(q), int)), point_sigma=SIGMA)
    e = workspace_error(r.model, true, q_valid)
    return {"mean": float(e.mean()), "max": float(e.max()), "rms_workspace": float(np.sqrt(np.mean(e ** 2))),
            "crb_rms_workspace": expected_workspace_rms(true, q, list(r.identifiability.kept), q_valid, SIGMA),
            "trusted": r.trusted, "coverage": joint_coverage(q, nominal.q_min, nominal.q_max)[0].tolist()}


def part_design(nominal, setup: Setup, n_sets: int) -> dict:
    """What designed configurations buy (``pipeline design``, cobot_calib.identify.design): per
    set, the protocol's P3N (500 random configurations in the socket, same truth and noise
    draws as part 1) against 500 D-optimal configurations chosen among 2000 random ones in the
    socket (designed on the NOMINAL model's identification Jacobian: the truth is unknown
    when designing). Two noise models: (a) the protocol's independent N(0, σ²) per
    configuration; (b) real-like: the simulator's smooth socket play (σ, τ from
    ``sphere``) along the executable trajectory (nearest neighbour + 2-opt order, septic moves
    at 20 % of the maximum velocities, 1 s stops), one sample per stop, the same play process
    for random and designed configurations."""
    t0 = time.perf_counter()
    q_valid = nominal.random_configurations(N_VALID, rng=rng_for(setup.seed, "accuracy_validation"))
    centre = np.asarray(setup.sphere.points[DESIGN_POINT], float)
    v = nominal.v_max
    tau, play_sigma = setup.sphere.socket_play_time_constant_s, setup.sphere.socket_play_sigma
    runs = []
    for s in range(n_sets):
        true = draw_truth(nominal, setup, rng_for(setup.seed, f"accuracy_truth_{s}"), keep_d5=True)
        random_q = iid_socket_configurations(true, centre, N_CONF, rng_for(setup.seed, f"accuracy_iid_{s}_{DESIGN_POINT}"))
        cand = iid_socket_configurations(true, centre, DESIGN_CANDIDATES,
                                         rng_for(setup.seed, f"accuracy_design_candidates_{s}_{DESIGN_POINT}"))
        td = time.perf_counter()
        info = DES.information(nominal, Measurements(cand, socket=np.zeros(len(cand), int)))
        des = DES.d_optimal(info, N_CONF)
        t_design = time.perf_counter() - td
        info_r = DES.information(nominal, Measurements(random_q, socket=np.zeros(N_CONF, int)))
        sources = {"random": random_q, "designed": cand[des.index]}
        noise_draw = rng_for(setup.seed, f"accuracy_noise_{s}_{DESIGN_POINT}").normal(0.0, SIGMA, (N_CONF, 3))
        rec = {"set": s, "design_seconds": t_design, "log_det_designed": des.log_det,
               "log_det_greedy": des.log_det_greedy, "exchanges": des.exchanges,
               # the random set's log det on the candidates' column scale (comparable)
               "log_det_random": float(np.linalg.slogdet(np.einsum("nrp,nrq->pq", info_r.blocks * info_r.scale / info.scale,
                                                                   info_r.blocks * info_r.scale / info.scale))[1])}
        for name, q in sources.items():
            rec[f"{name}_iid"] = _ls_record(nominal, true, onto_socket(true, q, centre + noise_draw), q_valid)
            order = DES.path_order(q[0], q, v)
            qo = q[order]
            traj = DES.trajectory(nominal, qo[0], qo, speed_fraction=DESIGN_SPEED, stop_s=DESIGN_STOP_S, rate=DESIGN_RATE)
            K = len(traj.t)
            play = smooth_noise(rng_for(setup.seed, f"accuracy_design_play_{s}"), K, 3, DESIGN_RATE, tau) * play_sigma
            rec[f"{name}_play"] = _ls_record(nominal, true, onto_socket(true, qo, centre + play[traj.stop_index]), q_valid)
            rec[f"{name}_play"]["trajectory_s"] = float(traj.t[-1])
        runs.append(rec)
        print(f"  design set {s + 1}/{n_sets} done ({time.perf_counter() - t0:.0f} s)", flush=True)
    keys = ["random_iid", "designed_iid", "random_play", "designed_play"]
    stats = {k: repetition_stats([r[k] for r in runs]) for k in keys}
    crb = {k: float(np.sqrt(np.mean([r[k]["crb_rms_workspace"] ** 2 for r in runs]))) for k in keys}
    obs = {k: float(np.sqrt(np.mean([r[k]["rms_workspace"] ** 2 for r in runs]))) for k in keys}
    cov = {k: np.mean([r[k]["coverage"] for r in runs], axis=0).tolist() for k in ("random_iid", "designed_iid")}
    target = TARGETS[DESIGN_POINT + "N"]
    return {"point": DESIGN_POINT, "candidates": DESIGN_CANDIDATES, "configurations": N_CONF, "sets": n_sets,
            "stop_s": DESIGN_STOP_S, "speed_fraction": DESIGN_SPEED, "play_sigma_m": play_sigma, "play_tau_s": tau,
            "stats_m": stats, "observed_rms_m": obs, "crb_rms_m": crb, "coverage_mean": cov, "runs": runs,
            "target_m": target, "met": bool(stats["designed_iid"]["mean_of_mean"] <= target),
            "seconds": time.perf_counter() - t0}


def print_design(d: dict):
    print(f"\nDesigned vs random configurations, {d['point']}N ({d['sets']} sets × {d['configurations']} "
          f"configurations; designed = D-optimal of {d['candidates']} random ones in the socket, on the nominal "
          f"Jacobian; mm)")
    labels = {"random_iid": "random, independent noise (= the protocol's P3N)",
              "designed_iid": "designed, independent noise",
              "random_play": f"random, socket play along the trajectory (σ {d['play_sigma_m'] * MM:.1f} mm, "
                             f"τ {d['play_tau_s']:.1f} s, {d['stop_s']:.0f}-s stops)",
              "designed_play": "designed, socket play along the trajectory"}
    rows = []
    for k, what in labels.items():
        s = d["stats_m"][k]
        rows.append({"configurations": what,
                     "mean ē (mean/std/max)": f"{mm(s['mean_of_mean'])} / {mm(s['std_of_mean'])} / {mm(s['max_of_mean'])}",
                     "max e (mean/max)": f"{mm(s['mean_of_max'])} / {mm(s['max_of_max'])}",
                     "RMS observed / CRB": f"{mm(d['observed_rms_m'][k])} / {mm(d['crb_rms_m'][k])}"})
    print_table(rows, list(rows[0]))
    ld = np.mean([r["log_det_designed"] - r["log_det_random"] for r in d["runs"]])
    print(f"log det designed − random (mean over sets): {ld:.2f}; target designed P3N mean ≤ "
          f"{d['target_m'] * MM:.2f} mm: {'met' if d['met'] else 'NOT met'}; coverage q1..q7 random "
          + " ".join(f"{x:.2f}" for x in d["coverage_mean"]["random_iid"]) + ", designed "
          + " ".join(f"{x:.2f}" for x in d["coverage_mean"]["designed_iid"]))


# ----------------------------------------------------------------------------- part 2
def part2(setup: Setup, n_mc: int):
    """Open-loop mocap identification vs the Cramér–Rao bound."""
    t_start = time.perf_counter()
    tool = setup.markers.mean(axis=0)               # the Motive tool body origin (marker centroid)
    nominal = load_model(setup.robot).with_tool_points(tool[None])
    rcfg = setup.random.model_copy(update={"count": 500})
    q = motions.random_configurations(nominal, rcfg, rng_for(setup.seed, "crb_configurations"))
    q_val = motions.random_configurations(nominal, rcfg.model_copy(update={"count": 1000}),
                                          rng_for(setup.seed, "crb_validation"))
    _, _, ident = prepare(nominal, Measurements(q, points=tool_points(nominal, q)[:, None]))
    names = nominal.parameter_names()
    kept = list(ident.kept)
    idx = np.array([names.index(nm) for nm in kept])
    # truth: errors on the identifiable parameters only; the fixed ones (not identifiable from
    # any mocap data of this kind, or the measured base) stay nominal, so the truth lies in the
    # identified parametrisation and "the Jacobian at the truth" is well defined
    rng = rng_for(setup.seed, "crb_truth")
    x_true = nominal.parameter_vector().copy()
    for i in idx:
        nm = names[i]
        if nm.startswith(("alpha", "theta")):
            x_true[i] += np.radians(rng.normal(0.0, setup.true_robot.angle_sigma_deg))
        elif nm.startswith("tool"):
            x_true[i] += rng.normal(0.0, setup.ball_sigma)
        else:
            x_true[i] += rng.normal(0.0, setup.true_robot.length_sigma)
    true = nominal.with_parameter_vector(x_true)
    p_true = tool_points(true, q)[:, None]
    exact = identify(nominal, Measurements(q, points=p_true))
    exact_err = float(np.abs(exact.model.parameter_vector()[idx] - x_true[idx]).max())
    _, J = identification_jacobian(true, q)
    J = J[:, 0][..., idx].reshape(-1, len(idx))
    crb = SIGMA ** 2 * np.linalg.inv(J.T @ J)
    _, Jv = identification_jacobian(true, q_val)
    Jv = Jv[:, 0][..., idx]                              # (M, 3, p)
    rng_n = rng_for(setup.seed, "crb_noise")
    X = np.empty((n_mc, len(idx)))
    pred = np.empty((n_mc, len(q_val), 3))
    reported_sd = np.empty((n_mc, len(idx)))
    for k in range(n_mc):
        pts = p_true + rng_n.normal(0.0, SIGMA, p_true.shape)
        r = identify(nominal, Measurements(q, points=pts), point_sigma=SIGMA)
        if r.free != kept:
            raise RuntimeError("the kept parameter set changed between noise draws")
        X[k] = r.model.parameter_vector()[idx]
        reported_sd[k] = [r.std[nm] for nm in kept]
        pred[k] = tool_points(r.model, q_val)
    C = np.cov(X, rowvar=False, ddof=1)

    def pv(Cm):   # mean over validation configurations of tr(Jv C Jvᵀ), m²
        return float(np.mean(np.einsum("mip,pq,miq->m", Jv, Cm, Jv)))

    emp_direct = float(np.mean(pred.var(axis=0, ddof=1).sum(axis=-1)))
    crb_inv = np.linalg.inv(crb)
    ratios = {
        "trace": float(np.trace(C) / np.trace(crb)),
        "trace_normalised": float(np.trace(crb_inv @ C) / len(idx)),
        "prediction_variance_linearised": pv(C) / pv(crb),
        "prediction_variance_direct": emp_direct / pv(crb),
    }
    # Monte Carlo uncertainty of the ratios: bootstrap over the draws
    brng = np.random.default_rng(0)
    boot = {k: [] for k in ratios}
    for _ in range(200):
        b = brng.integers(0, n_mc, n_mc)
        Cb = np.cov(X[b], rowvar=False, ddof=1)
        boot["trace"].append(np.trace(Cb) / np.trace(crb))
        boot["trace_normalised"].append(np.trace(crb_inv @ Cb) / len(idx))
        boot["prediction_variance_linearised"].append(pv(Cb) / pv(crb))
        boot["prediction_variance_direct"].append(np.mean(pred[b].var(axis=0, ddof=1).sum(axis=-1)) / pv(crb))
    ci = {k: [float(np.percentile(v, 2.5)), float(np.percentile(v, 97.5))] for k, v in boot.items()}
    var_ratio = np.diag(C) / np.diag(crb)
    z = (X.mean(axis=0) - x_true[idx]) / np.sqrt(np.diag(crb) / n_mc)
    return {
        "tool_point_flange": tool.tolist(), "n_configurations": len(q), "n_validation": len(q_val),
        "noise_sigma_m": SIGMA, "n_draws": n_mc, "kept": kept, "fixed": ident.fixed, "rank": ident.rank,
        "condition_number": ident.condition_number, "noise_free_parameter_error": exact_err,
        "ratios": ratios, "ratios_95ci": ci,
        "per_parameter_variance_ratio": {"median": float(np.median(var_ratio)), "min": float(var_ratio.min()),
                                         "max": float(var_ratio.max())},
        "bias_z_max": float(np.abs(z).max()),
        "reported_std_over_crb_std_median": float(np.median(reported_sd.mean(axis=0) / np.sqrt(np.diag(crb)))),
        "crb_prediction_rms_mm": float(np.sqrt(pv(crb)) * MM),
        "met": bool(abs(ratios["trace"] - 1) <= 0.1 and abs(ratios["prediction_variance_direct"] - 1) <= 0.1),
        "seconds": time.perf_counter() - t_start,
    }


def print_part2(c: dict):
    print(f"\nCramér–Rao bound: open-loop mocap, {c['n_configurations']} R-style configurations, σ = "
          f"{c['noise_sigma_m'] * MM:.1f} mm per coordinate, {c['n_draws']} noise draws, {c['rank']} kept "
          f"parameters (condition number {c['condition_number']:.3g}); noise-free fit error "
          f"{c['noise_free_parameter_error']:.1e}")
    names = {"trace": "tr(C_MC) / tr(CRB)  (SI units)", "trace_normalised": "tr(CRB⁻¹ C_MC) / p",
             "prediction_variance_linearised": "workspace prediction variance, J C Jᵀ",
             "prediction_variance_direct": "workspace prediction variance, FK of MC models"}
    rows = [{"quantity": names[k], "ratio MC / CRB": f"{v:.3f}",
             "95 % CI (bootstrap)": f"{c['ratios_95ci'][k][0]:.3f} – {c['ratios_95ci'][k][1]:.3f}",
             "within 10 %": "yes" if abs(v - 1) <= 0.1 else "NO"} for k, v in c["ratios"].items()]
    print_table(rows, list(rows[0]))
    pv = c["per_parameter_variance_ratio"]
    print(f"per-parameter variance ratio median {pv['median']:.3f} (min {pv['min']:.3f}, max {pv['max']:.3f}); "
          f"largest |bias| {c['bias_z_max']:.2f} MC standard errors; identify()'s reported σ / CRB σ "
          f"(median) {c['reported_std_over_crb_std_median']:.3f}; CRB workspace prediction RMS "
          f"{c['crb_prediction_rms_mm']:.4f} mm")


# ----------------------------------------------------------------------------- main
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smoke run: 1 motion set, fewer Monte Carlo draws")
    ap.add_argument("--no-pso", action="store_true", help="skip the PSO baseline")
    ap.add_argument("--design-only", action="store_true",
                    help="only the designed-vs-random part (writes accuracy_design.json)")
    args = ap.parse_args(argv)
    n_sets = 1 if args.quick else N_SETS
    n_mc = 100 if args.quick else N_MC
    t0 = time.perf_counter()
    setup = load_setup()
    nominal = load_model(setup.robot).with_tool_points(setup.ball[None])
    if args.design_only:
        with single_core():
            des = part_design(nominal, setup, n_sets)
        print_design(des)
        write_json("accuracy_design", {"quick": args.quick, "config": setup.source, "seed": setup.seed,
                                       "provenance": provenance(), "design": des,
                                       "seconds": time.perf_counter() - t0})
        return
    print(f"accuracy benchmark: config {setup.source}, seed {setup.seed}; sockets "
          + ", ".join(f"{p} {list(setup.sphere.points[p])}" for p in POINTS))
    print("scale: " + SCALE_NOTE)
    print(f"PSO: {PSO['n_particles']} particles × {PSO['iterations']} iterations on {PSO['samples']} of the "
          f"{N_CONF} configurations (farthest-point spread), bounds ±2 mm / ±0.3° around nominal")
    with single_core():
        p1 = part1(nominal, setup, n_sets, do_pso=not args.no_pso)
        print_part1(p1, n_sets)
        des = part_design(nominal, setup, n_sets)
        print_design(des)
        crb = part2(setup, n_mc)
        print_part2(crb)
    seconds = time.perf_counter() - t0
    met = targets_met(p1["stats"]["least_squares"])
    print("\ntargets (least squares): " + ", ".join(f"{r} {'met' if v['met'] else 'NOT met'}" for r, v in met.items())
          + f"; CRB within 10 %: {'met' if crb['met'] else 'NOT met'}")
    print(f"total {seconds:.0f} s (self-motion {p1['seconds_motion']:.0f} s, protocol {p1['seconds']:.0f} s, "
          f"CRB {crb['seconds']:.0f} s)")
    write_json("accuracy", {
        "quick": args.quick, "config": setup.source, "seed": setup.seed, "provenance": provenance(),
        "protocol": {
            "sets": n_sets, "configurations_per_set": N_CONF, "validation_configurations": N_VALID,
            "noise_sigma_m_per_coordinate": SIGMA, "noise_model": "true ball at socket + N(0, σ² I) per sample",
            "sockets": {p: list(setup.sphere.points[p]) for p in POINTS},
            "session_s": setup.sphere.duration_s, "long_session_s": p1["long_session_s"],
            "motion": "500 random configurations with the true ball in the socket (uniform random starts "
                      "within the joint limits, Gauss-Newton projection, kept if within the limits); LS also on "
                      "500 farthest-point spread samples of the simulator's null-space self-motion [3.18] "
                      "(cobot_calib.simulate.motions.sphere_self_motion, driven by the nominal model, projected "
                      "onto each set's true robot), sessions of the configured length and LONG_FACTOR x longer",
            "truth": "simulator true_robot errors (a, d, alpha, theta) + ball error, one true robot per set; d5 nominal",
            "scale": SCALE_NOTE, "error_metric": "workspace tool-point error after rigid alignment",
            "pso": PSO},
        "thesis_table_3_1_mm": THESIS, "targets_m": TARGETS,
        "stats_m": p1["stats"], "targets_met": met, "coverage_mean": p1["coverage_mean"],
        "closed_chain_vs_crb": p1.get("crb_closed_chain"),
        "runs": p1["runs"], "crb": crb, "design": des, "seconds": seconds,
        "all_targets_met": bool(all(v["met"] for v in met.values()) and crb["met"]),
    })


if __name__ == "__main__":
    main()
