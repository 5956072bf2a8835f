"""Forward model of the wire-sensor measurement: synthetic teach-point tables with a known
truth, for the shipped example, the tests and the benchmark (SI units)."""
from __future__ import annotations

import numpy as np
import pandas as pd

from cobot_calib.apps.dualbase.frames import POINTS
from cobot_calib.apps.dualbase.multilateration import MM
from cobot_calib.geometry import unit


def synthetic_table(T_B_G: dict[str, np.ndarray], nominal: np.ndarray, rng: np.random.Generator,
                    n_teach: int = 14, groups: tuple[str, ...] = ("A", "B"),
                    length_noise: float = 0.1 * MM, length_noise_per_m: float = 0.0,
                    position_noise: float = 0.0, measured: dict[str, tuple[str, ...]] | None = None,
                    flat: dict[str, str] | None = None) -> pd.DataFrame:
    """Forward model of the measurement, for examples, tests and benchmarks (SI).

    For every robot (``T_B_G``: the true {G} in its base) and calibration point [3.15], draws
    ``n_teach`` teach points in a box between the base and the tool (0.45 m from the points'
    centroid towards the base, ±0.2 × ±0.35 m horizontally, 0–0.6 m above the centroid), the
    true rope lengths ``‖t − p‖`` plus Gaussian noise of σ = ``length_noise +
    length_noise_per_m · L`` and pendant positions with σ = ``position_noise`` per axis. Teach
    points are numbered 1…n and split into consecutive ``groups``. Columns as
    :func:`calibrate` expects, plus ``true_length``.

    ``measured``: robot → the calibration points it measures (default: p1, p2, p3).
    ``flat``: robot → ``"x"``, ``"y"`` or ``"z"``: that robot's teach points share this base
    coordinate (the value at the box's centre), as pendant teach points often do — they are
    then coplanar as the pendant shows them (``position_noise`` moves only the true teach
    points off the plane), and the calibration point lies about 0.45 m from it (with ``"x"``).
    """
    rows = []
    for robot, T in T_B_G.items():
        p = (T[:3, :3] @ np.asarray(nominal, float).T).T + T[:3, 3]
        c = p.mean(axis=0)
        toward = -unit(np.array([c[0], c[1], 0.0]))
        side = np.cross([0.0, 0.0, 1.0], toward)
        for point, pk in zip(POINTS, p):
            if measured is not None and point not in measured.get(robot, POINTS):
                continue
            u = rng.uniform([-0.2, -0.35, 0.0], [0.2, 0.35, 0.6], size=(n_teach, 3))
            t = c + 0.45 * toward + u[:, :1] * toward + u[:, 1:2] * side + u[:, 2:] * [0, 0, 1]
            if flat is not None and robot in flat:
                axis = "xyz".index(flat[robot])
                t[:, axis] = (c + 0.45 * toward + 0.3 * np.array([0.0, 0.0, 1.0]))[axis]
            L = np.linalg.norm(t - pk, axis=1)
            sigma = length_noise + length_noise_per_m * L
            rows.append(pd.DataFrame({
                "robot": robot, "point": point, "teach": np.arange(1, n_teach + 1).astype(str),
                "group": [groups[i * len(groups) // n_teach] for i in range(n_teach)]
                if groups else "",
                "length": L + rng.normal(size=n_teach) * sigma, "true_length": L,
                "x": t[:, 0], "y": t[:, 1], "z": t[:, 2]}))
            if position_noise:
                rows[-1][["x", "y", "z"]] += rng.normal(size=(n_teach, 3)) * position_noise
                if flat is not None and robot in flat:      # the pendant shows the shared value
                    rows[-1][flat[robot]] = t[0, axis]
    return pd.concat(rows, ignore_index=True)
