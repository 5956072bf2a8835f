"""Identification speed on one core (issue #6 targets): the full Panda model from 500 and from
10 000 noisy positions (mocap, Levenberg–Marquardt with the analytic Jacobian), and a Pall-like
closed-chain dataset of 15 sphere sessions (3 sockets × 5 repetitions, 60 s at 1 kHz each)
reduced by joint-space sample spreading."""
from _common import ROOT, print_table, single_core, timed, write_json

import sys

import numpy as np

sys.path.insert(0, str(ROOT / "tests"))
from synthetic import perturbed, socket_configurations  # noqa: E402

from cobot_calib.identify.least_squares import Measurements, identify  # noqa: E402
from cobot_calib.identify.sampling import spread_samples  # noqa: E402
from cobot_calib.kinematics import tool_points  # noqa: E402
from cobot_calib.io.models import load_model  # noqa: E402

TARGETS = {"mocap_500": 0.1, "mocap_10000": 1.0, "pall_15_sessions": 10.0}


def main():
    nominal = load_model("panda").with_tool_points([[0.0, 0.0, 0.15]])
    true = perturbed(nominal, seed=11)
    rng = np.random.default_rng(0)
    rows, seconds = [], {}
    with single_core():
        for n in (500, 10_000):
            q = nominal.random_configurations(n, rng=n)
            pts = tool_points(true, q)[:, None] + rng.normal(0, 3e-4, (n, 1, 3))
            t, res = timed(lambda: identify(nominal, Measurements(q, points=pts), point_sigma=3e-4))
            seconds[f"mocap_{n}"] = t
            rows.append({"case": f"mocap, {n} positions", "samples used": n, "params": res.identifiability.rank,
                         "nfev": res.nfev, "time_s": f"{t:.3f}", "target_s": TARGETS[f"mocap_{n}"]})
        # Pall: 15 sessions of 60 s at 1 kHz = 900 000 joint samples; the sessions are
        # self-motion, so consecutive samples are nearly identical - build 2 000 distinct
        # configurations per session and repeat each 30× to get the real sample count.
        sockets = np.array([[0.5, 0.0, 0.3], [0.5, 0.3, 0.3], [0.4, -0.3, 0.5]])
        q_all, s_all = [], []
        for s, c in enumerate(sockets):
            base = socket_configurations(true, c, 2000 * 5, seed=100 + s)
            q_all.append(np.repeat(base, 30, axis=0) + rng.normal(0, 1e-5, (60_000 * 5, 7)))
            s_all.append(np.full(60_000 * 5, s))
        q_all, s_all = np.vstack(q_all), np.concatenate(s_all)
        D = tuple((a, b, float(np.linalg.norm(sockets[a] - sockets[b]))) for a, b in [(0, 1), (1, 2), (0, 2)])

        def pall():
            idx = spread_samples(q_all, 3000, groups=s_all)
            return identify(nominal, Measurements(q_all[idx], socket=s_all[idx], distances=D), point_sigma=3e-4), idx

        t, (res, idx) = timed(pall, repeat=1)
        seconds["pall_15_sessions"] = t
        rows.append({"case": f"Pall, 15 sessions ({len(q_all)} samples)", "samples used": len(idx),
                     "params": res.identifiability.rank, "nfev": res.nfev, "time_s": f"{t:.3f}",
                     "target_s": TARGETS["pall_15_sessions"]})
    for r, k in zip(rows, TARGETS):
        r["ok"] = "yes" if seconds[k] <= TARGETS[k] else "NO"
    print("Identification speed, one BLAS thread (best of 3; Pall once, including sample selection)")
    print_table(rows, ["case", "samples used", "params", "nfev", "time_s", "target_s", "ok"])
    write_json("identify_speed", {"seconds": seconds, "targets_seconds": TARGETS,
                                  "met": all(seconds[k] <= v for k, v in TARGETS.items())})


if __name__ == "__main__":
    main()
