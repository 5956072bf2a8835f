"""Kinematics speed on one core: batched FK of 100 000 Panda configurations and the
identification Jacobian of 10 000 samples × all parameters (issue #2 targets)."""
from _common import best_time, print_table, single_core, write_json


from cobot_calib.kinematics import fk, identification_jacobian, point_jacobian, tool_points
from cobot_calib.io.models import load_model

TARGETS = {"fk_100k": 0.050, "identification_jacobian_10k": 0.150}


def main():
    panda = load_model("panda").with_tool_points([[0.0, 0.0, 0.1034]])
    q100k = panda.random_configurations(100_000, rng=0)
    q10k = q100k[:10_000]
    with single_core():
        cases = {
            "fk_100k": lambda: fk(panda, q100k),
            "tool_points_100k": lambda: tool_points(panda, q100k),
            "point_jacobian_10k": lambda: point_jacobian(panda, q10k),
            "identification_jacobian_10k": lambda: identification_jacobian(panda, q10k),
        }
        results = {name: best_time(f) for name, f in cases.items()}
    n_params = len(panda.parameter_names())
    rows = []
    for name, t in results.items():
        target = TARGETS.get(name)
        rows.append({"case": name, "time_ms": f"{1e3 * t:.1f}",
                     "target_ms": "" if target is None else f"{1e3 * target:.0f}",
                     "ok": "" if target is None else ("yes" if t <= target else "NO")})
    print(f"Panda, {n_params} identification parameters, one BLAS thread, best of 7")
    print_table(rows, ["case", "time_ms", "target_ms", "ok"])
    write_json("kinematics", {"seconds": results, "targets_seconds": TARGETS,
                              "n_parameters": n_params,
                              "met": all(results[k] <= v for k, v in TARGETS.items())})


if __name__ == "__main__":
    main()
