"""Dual-robot base calibration (cobot_calib/apps/dualbase/, METHOD.md §7)."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from hypothesis import assume, given, settings, strategies as st

from cobot_calib.apps.dualbase.calibration import calibrate
from cobot_calib.apps.dualbase.cli import command
from cobot_calib.apps.dualbase.config import load_config
from cobot_calib.apps.dualbase.frames import (POINTS, average_rotation, frame_from_points,
                                           frame_G_in_base, nominal_points, relative_transform,
                                           repeatability, tool_frame)
from cobot_calib.apps.dualbase.multilateration import (DegenerateGeometry, FitSettings,
                                                    _least_squares, multilaterate,
                                                    multilaterate_linear)
from cobot_calib.apps.dualbase.results import MATRIX_COLUMNS
from cobot_calib.apps.dualbase.run import run
from cobot_calib.apps.dualbase.synthetic import synthetic_table
from cobot_calib.errors import InputError
from cobot_calib.geometry import (euler_zyx, make_transform, rodrigues, rotation_zyx, transform_points,
                               unit, wrap_angle)

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "configs" / "examples" / "dualbase"
MM = 1e-3
SIGMA = 0.1 * MM
NOMINAL = nominal_points(0.45, 0.15, 0.30)
seeds = st.integers(0, 2**32 - 1)


def random_rotation(rng, scale=np.pi):
    return rodrigues(rng.normal(size=3), rng.uniform(-scale, scale))


def truth_bases(rng):
    """Two bases facing each other ~3.1 m apart and {G} between them (METHOD.md §7)."""
    T_B2_B1 = make_transform(rodrigues([0, 0, 1], np.pi + rng.normal() * 0.01)
                             @ random_rotation(rng, 0.002), [3.124, -0.178, 0.145])
    T_B1_G = make_transform(rodrigues([0, 0, 1], rng.uniform(-0.5, 0.5))
                            @ random_rotation(rng, 0.002), [1.55, -0.09, -0.15])
    return {"B1": T_B1_G, "B2": T_B2_B1 @ T_B1_G}, T_B2_B1


def one_point(rng, n=14, sigma=SIGMA):
    """Teach points around a calibration point, as in the shipped example."""
    p = np.array([1.55, -0.09, 0.0]) + rng.normal(size=3) * 0.05
    t = p + np.array([-0.45, 0, 0.3]) + rng.uniform([-0.2, -0.35, -0.3], [0.2, 0.35, 0.3], (n, 3))
    L_true = np.linalg.norm(t - p, axis=1)
    return p, t, L_true, L_true + rng.normal(size=n) * sigma


def write_config(path: Path, text: str | None = None, **geometry) -> Path:
    g = {"z1_mm": 450.0, "z2_mm": 150.0, "x3_mm": 300.0, **geometry}
    path.write_text(text or (
        "robots:\n  - name: B1\n  - name: B2\n"
        f"geometry: {{z1_mm: {g['z1_mm']}, z2_mm: {g['z2_mm']}, x3_mm: {g['x3_mm']}}}\n"))
    return path


def write_table(path: Path, tab: pd.DataFrame, fmt: str = "%.17g") -> Path:
    out = pd.DataFrame({c: tab[c] for c in ("robot", "point", "teach", "group")})
    for c in ("length", "x", "y", "z"):
        out[f"{c}_mm"] = tab[c] / MM
    out.to_csv(path, index=False, float_format=fmt)
    return path


# ------------------------------------------------------------------ multilateration [3.13, 4.6]
@settings(max_examples=30, deadline=None)
@given(seeds)
def test_noise_free_lengths_give_the_point_exactly(seed):
    rng = np.random.default_rng(seed)
    p, t, L, _ = one_point(rng, n=int(rng.integers(4, 15)))
    s = np.linalg.svd(t - t.mean(axis=0), compute_uv=False)
    # random draws of 4 teach points can be nearly coplanar (seen: 0.9 mm out of plane over
    # 0.5 m); the mirror-ambiguity check then rightly refuses them — this test is about the rest
    assume(s[2] > 0.02 * s[0])
    np.testing.assert_allclose(multilaterate_linear(t, L), p, atol=1e-9)
    fit = multilaterate(t, L)
    np.testing.assert_allclose(fit.point, p, atol=1e-12)
    assert not fit.gross.any() and fit.rms < 1e-12


def test_estimate_and_covariance_agree_with_the_noise():
    """Over 100 noisy sets, (p̂ − p) is distributed as N(0, σ²(JᵀJ)⁻¹) at the truth: the mean
    χ²(3) statistic is 3 ± 0.25 (1σ for 100 samples), and the reported covariance σ̂²(JᵀJ)⁻¹
    is unbiased: σ̂²/σ² with 11 degrees of freedom averages 1 ± 0.043 (1σ for 100 samples)."""
    rng = np.random.default_rng(7)
    chi2, var_ratio, err = [], [], []
    for _ in range(100):
        p, t, _, L = one_point(rng)
        fit = multilaterate(t, L)
        J = unit(p - t)
        cov_true = SIGMA ** 2 * np.linalg.inv(J.T @ J)
        e = fit.point - p
        chi2.append(e @ np.linalg.solve(cov_true, e))
        var_ratio.append(np.trace(fit.covariance) / np.trace(cov_true))
        err.append(np.linalg.norm(e))
        assert not fit.gross.any()
    assert 2.25 < np.mean(chi2) < 3.75
    assert max(chi2) < 25          # P(χ²₃ > 25) ≈ 1.6e-5 per set
    assert 0.87 < np.mean(var_ratio) < 1.13
    # with 14 points spread over ~0.6 m the point error is a fraction of the length noise
    assert np.sqrt(np.mean(np.square(err))) < 1.5 * SIGMA


@pytest.mark.parametrize("seed", range(12))
def test_two_gross_errors_are_flagged_and_do_not_move_the_point(seed):
    rng = np.random.default_rng(100 + seed)
    p, t, _, L = one_point(rng)
    clean = multilaterate(t, L)
    bad = L.copy()
    bad[[3, 9]] += [5.0 * MM, -3.0 * MM]
    fit = multilaterate(t, bad)
    assert list(np.flatnonzero(fit.gross)) == [3, 9]
    assert fit.n_used == 12
    # the final estimate is the plain least-squares fit of the other 12 teach points …
    keep = np.setdiff1d(np.arange(14), [3, 9])
    np.testing.assert_allclose(fit.point, multilaterate(t[keep], L[keep]).point, atol=1e-10)
    # … so it moves from the clean estimate only by what dropping two good rows does (3σ of
    # that change), less than the estimate's own 1σ noise; a non-robust fit moves > 5× more
    J = unit(p - t)
    var14 = np.trace(SIGMA ** 2 * np.linalg.inv(J.T @ J))
    var12 = np.trace(SIGMA ** 2 * np.linalg.inv(J[keep].T @ J[keep]))
    shift = np.linalg.norm(fit.point - clean.point)
    assert shift < 3 * np.sqrt(var12 - var14) and shift < np.sqrt(var14)
    plain = _least_squares(clean.point, t, bad).x
    assert np.linalg.norm(plain - clean.point) > 5 * np.sqrt(var14)
    np.testing.assert_allclose(fit.residuals[[3, 9]] / MM, [-5, 3], atol=0.5)


def test_clean_data_has_no_false_gross_errors():
    rng = np.random.default_rng(3)
    flagged = sum(multilaterate(t, L).gross.sum() for _, t, _, L in
                  (one_point(rng, sigma=0.15 * MM) for _ in range(40)))
    assert flagged == 0


def test_coplanar_teach_points_are_rejected():
    rng = np.random.default_rng(1)
    p, t, _, _ = one_point(rng)
    t[:, 2] = 0.3                                # all taught at the same height
    L = np.linalg.norm(t - p, axis=1)
    with pytest.raises(DegenerateGeometry, match="coplanar") as exc:
        multilaterate(t, L)
    assert "mirror" in str(exc.value)


def test_too_few_teach_points_are_rejected():
    rng = np.random.default_rng(2)
    p, t, L, _ = one_point(rng, n=3)
    with pytest.raises(DegenerateGeometry, match="at least 4"):
        multilaterate(t, L)


def test_nearly_coplanar_teach_points_are_mirror_ambiguous():
    rng = np.random.default_rng(4)
    p, t, _, _ = one_point(rng)
    t[:, 2] = 0.3 + rng.normal(size=len(t)) * 0.05 * MM  # 0.05 mm out of plane
    L = np.linalg.norm(t - p, axis=1) + rng.normal(size=len(t)) * 0.05 * MM
    with pytest.raises(DegenerateGeometry, match="mirror ambiguity"):
        multilaterate(t, L, FitSettings(coplanar_tol=1e-6))


# ------------------------------------------------------------------ frames [3.12, 3.14, 3.15]
def test_frame_of_nominal_points_is_G():
    np.testing.assert_allclose(frame_from_points(*NOMINAL), np.eye(4), atol=1e-15)


@settings(max_examples=40, deadline=None)
@given(seeds, st.sampled_from([(0.45, 0.15, 0.3), (0.15, 0.45, 0.3), (0.4, 0.1, -0.25)]))
def test_G_in_base_recovers_any_rigid_pose(seed, geometry):
    rng = np.random.default_rng(seed)
    T_B_G = make_transform(random_rotation(rng), rng.normal(size=3))
    nominal = nominal_points(*geometry)
    T = frame_G_in_base(transform_points(T_B_G, nominal), nominal)
    np.testing.assert_allclose(T, T_B_G, atol=1e-12)


def test_origin_is_the_foot_of_the_perpendicular_from_p3():
    p1, p2, p3 = np.array([0, 0, 2.0]), np.array([0, 0, 1.0]), np.array([1.0, 0, 0.4])
    T = frame_from_points(p1, p2, p3)
    np.testing.assert_allclose(T[:3, 3], [0, 0, 0.4])
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-15)


def test_robot_to_robot_transform_maps_B1_to_B2():
    rng = np.random.default_rng(5)
    (bases, T_B2_B1) = truth_bases(rng)
    T = relative_transform(bases["B2"], bases["B1"])     # H_{B2}^{B1} [3.12]
    np.testing.assert_allclose(T, T_B2_B1, atol=1e-12)
    p_B1 = np.array([0.3, 0.2, 0.1])                         # a point given in B1 …
    np.testing.assert_allclose(transform_points(T, p_B1),     # … expressed in B2
                               transform_points(bases["B2"], transform_points(
                                   np.linalg.inv(bases["B1"]), p_B1)), atol=1e-12)


# ------------------------------------------------------------------ repeatability [4.7–4.12]
@settings(max_examples=50, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(-1.5, 1.5), st.floats(-np.pi, np.pi))
def test_zyx_euler_round_trip(a, b, c):
    R = rotation_zyx([a, b, c])
    np.testing.assert_allclose(R, rodrigues([0, 0, 1], a) @ rodrigues([0, 1, 0], b)
                               @ rodrigues([1, 0, 0], c), atol=1e-12)
    np.testing.assert_allclose(wrap_angle(euler_zyx(R) - [a, b, c]), 0, atol=1e-9)


def test_zyx_euler_matches_the_closed_form_of_4_8_to_4_10():
    """``Rotation.as_euler("ZYX")`` gives the angles of [4.8–4.10]: α = atan2(n21, n11),
    β = asin(−n31), γ = atan2(n32, n33), on stacks too (away from β = ±90°)."""
    rng = np.random.default_rng(21)
    R = np.stack([random_rotation(rng) for _ in range(200)])
    R = R[np.abs(R[:, 2, 0]) < 0.999]                     # gimbal lock: α, γ not separable
    closed = np.stack([np.arctan2(R[:, 1, 0], R[:, 0, 0]), np.arcsin(-R[:, 2, 0]),
                       np.arctan2(R[:, 2, 1], R[:, 2, 2])], axis=-1)
    np.testing.assert_allclose(euler_zyx(R), closed, atol=1e-12)
    k = len(R) // 2 * 2                                   # (…, 3, 3) stacks keep their shape
    np.testing.assert_allclose(euler_zyx(R[:k].reshape(-1, 2, 3, 3)),
                               closed[:k].reshape(-1, 2, 3), atol=1e-12)
    np.testing.assert_allclose(rotation_zyx(closed), R, atol=1e-12)


def test_repeatability_of_known_offsets():
    T1 = make_transform(rotation_zyx([np.pi - 0.001, 0.01, 0.0]), [1.0, 2.0, 3.0])
    T2 = make_transform(rotation_zyx([-np.pi + 0.002, 0.01, -0.004]), [1.0, 2.003, 3.004])
    dp, da = repeatability(T1, T2)
    assert dp == pytest.approx(0.005, abs=1e-12)
    assert da == pytest.approx(0.005, abs=1e-9)      # ‖(0.003, 0, 0.004)‖ across ±π


# ------------------------------------------------------------------ tool frame [3.9, 3.10]
def test_tool_frame_recovers_truth_and_reports_the_noise():
    rng = np.random.default_rng(6)
    T_E_T = make_transform(random_rotation(rng, 0.01), [0.001, -0.002, 0.15])
    T_B_E = make_transform(np.stack([random_rotation(rng) for _ in range(8)]),
                           rng.uniform(-1, 1, (8, 3)))
    exact = tool_frame(T_B_E @ T_E_T, T_B_E)
    np.testing.assert_allclose(exact.T_E_T, T_E_T, atol=1e-12)
    assert exact.position_rms < 1e-12 and exact.angle_rms < 1e-12
    # poses turned by ±θ about one tool axis: the mean is the truth, each residual is θ
    theta, turn = 0.003, np.eye(4)
    turned = []
    for sign in (1, -1, 1, -1, 1, -1, 1, -1):
        turn[:3, :3] = rodrigues([0.3, -0.5, 0.8], sign * theta)
        turned.append(T_E_T @ turn)
    tf = tool_frame(T_B_E @ np.stack(turned), T_B_E)
    np.testing.assert_allclose(tf.T_E_T, T_E_T, atol=1e-12)
    np.testing.assert_allclose(tf.angle_residuals, theta, rtol=1e-9)
    assert tf.position_rms < 1e-12
    noisy = T_B_E @ T_E_T
    noisy[:, :3, 3] += rng.normal(size=(8, 3)) * 0.05 * MM
    tf = tool_frame(noisy, T_B_E)
    assert np.linalg.norm(tf.T_E_T[:3, 3] - T_E_T[:3, 3]) < 3 * 0.05 * MM
    assert 0.5 * 0.05 * MM < tf.position_rms < 2.5 * 0.05 * MM


def test_average_rotation_projects_onto_SO3():
    rng = np.random.default_rng(8)
    R0 = random_rotation(rng)
    Rs = np.stack([R0 @ random_rotation(rng, 1e-3) for _ in range(50)])
    R = average_rotation(Rs)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    assert np.degrees(np.arccos((np.trace(R0.T @ R) - 1) / 2)) < 0.01
    half_turns = np.stack([np.diag(d) for d in ([1, -1, -1], [-1, 1, -1], [-1, -1, 1])])
    assert np.linalg.det(average_rotation(half_turns)) == pytest.approx(1.0)  # sum: −I


# ------------------------------------------------------------------ whole calibration
def test_synthetic_dual_robot_truth_is_recovered_within_the_noise():
    rng = np.random.default_rng(11)
    bases, T_B2_B1 = truth_bases(rng)
    tab = synthetic_table(bases, NOMINAL, rng, length_noise=SIGMA)
    res = calibrate(tab, ["B1", "B2"], NOMINAL)
    worst = 0.0                                               # largest point 1σ (m)
    for robot, T in bases.items():
        for k, point in enumerate(POINTS):
            f = res.point(robot, point)
            p = transform_points(T, NOMINAL[k])
            J = unit(p - tab[["x", "y", "z"]].to_numpy()[f.rows])
            cov = SIGMA ** 2 * np.linalg.inv(J.T @ J)          # at the truth, known σ
            e = f.fit.point - p
            assert e @ np.linalg.solve(cov, e) < 16           # χ²(3) < 16: p ≈ 1e-3
            assert 0.5 < np.sqrt(np.trace(f.fit.covariance) / np.trace(cov)) < 2
            worst = max(worst, np.sqrt(np.linalg.eigvalsh(cov)[-1]))
        # {G} from three points ≥ 0.3 m apart, each within 4σ: origin within ~2 × 4σ, axes
        # within 2 × 4σ / 0.3 m
        dp, da = repeatability(res.frame(robot, "G"), T)
        assert dp < 8 * worst and da < 8 * worst / 0.3
    dp, da = repeatability(res.frame("B2", "B1"), T_B2_B1)
    assert da < np.sqrt(2) * 8 * worst / 0.3                  # two independent {G} estimates
    assert dp < 1.7 * da + np.sqrt(2) * 8 * worst            # base origins ~1.6 m from {G}
    np.testing.assert_allclose(res.frame("B1", "B2"), np.linalg.inv(res.frame("B2", "B1")),
                               atol=1e-12)
    assert set(res.groups) == {"all", "A", "B"}
    assert len(res.repeatability) == 4 + 6


def test_noise_free_table_in_mm_is_exact(tmp_path):
    """Millimetres in the table, metres inside, millimetres out: no scale slips."""
    rng = np.random.default_rng(12)
    bases, _ = truth_bases(rng)
    tab = synthetic_table(bases, NOMINAL, rng, length_noise=0.0)
    cfg = write_config(tmp_path / "dualbase.yaml")
    out = run(cfg, write_table(tmp_path / "m.csv", tab), tmp_path / "out", tmp_path / "rep")
    pts = pd.read_parquet(tmp_path / "out" / "points.parquet")
    for row in pts.itertuples():
        k = POINTS.index(row.point)
        truth_mm = transform_points(bases[row.robot], NOMINAL[k]) / MM
        np.testing.assert_allclose([row.x_mm, row.y_mm, row.z_mm], truth_mm, atol=1e-9, rtol=0)
    frames = pd.read_parquet(tmp_path / "out" / "frames.parquet").set_index(["name", "group"])
    m = frames.loc[("T_B1_G", "all"), list(MATRIX_COLUMNS)].to_numpy(float).reshape(4, 4)
    np.testing.assert_allclose(m[:3, 3], bases["B1"][:3, 3] / MM, atol=1e-9, rtol=0)
    np.testing.assert_allclose(m[:3, :3], bases["B1"][:3, :3], atol=1e-12)
    assert out.result.point("B2", "p3").fit.rms < 1e-12


# ------------------------------------------------------------------ shipped example, CLI
def load_example_script():
    spec = importlib.util.spec_from_file_location("make_example", EXAMPLE / "make_example.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_shipped_example_is_what_the_script_writes():
    mod = load_example_script()
    fresh = mod.make_measurements(np.random.default_rng(mod.SEED))
    shipped = pd.read_csv(EXAMPLE / "measurements.csv", dtype={"teach": str})
    pd.testing.assert_frame_equal(shipped, fresh, check_dtype=False)


def test_cli_end_to_end_on_the_shipped_example(tmp_path):
    from rerun.chunk import RrdReader

    out, rep = tmp_path / "out", tmp_path / "rep"
    result = CliRunner().invoke(command, [
        "--config", str(EXAMPLE / "dualbase.yaml"), "--out", str(out), "--reports", str(rep),
        "--tool-table", str(EXAMPLE / "tool_poses.csv")])
    assert result.exit_code == 0, result.output + repr(result.exception)
    assert "T_kuka_abb" in result.output
    for name in ("points", "teach_residuals", "frames"):
        assert (out / f"{name}.parquet").stat().st_size > 0
    for name in ("report.md", "residuals.png", "dualbase.rrd"):
        assert (rep / name).stat().st_size > 0
    assert not list(out.glob(".*.tmp")) and not list(rep.glob(".*.tmp"))

    pts = pd.read_parquet(out / "points.parquet")
    assert list(pts.columns) == ["robot", "point", "group", "x_mm", "y_mm", "z_mm", "rms_mm",
                                 "n_used"]
    assert len(pts) == 2 * 3 * 3
    res = pd.read_parquet(out / "teach_residuals.parquet")
    assert list(res.columns) == ["robot", "point", "group", "teach", "residual_mm",
                                 "gross_error"]
    flagged = res[res["gross_error"]]
    assert set(zip(flagged.robot, flagged.point, flagged.teach, flagged.group)) == {
        ("kuka", "p2", 5, "all"), ("kuka", "p2", 5, "A")}
    assert flagged["residual_mm"].between(-6.4 - 0.5, -6.4 + 0.5).all()

    truth = load_example_script().ground_truth()
    frames = pd.read_parquet(out / "frames.parquet")
    assert set(frames.name) >= {"T_abb_G", "T_kuka_G", "T_kuka_abb", "T_abb_kuka", "T_E_T"}
    row = frames[(frames.name == "T_kuka_abb") & (frames.group == "all")]
    T = row[list(MATRIX_COLUMNS)].to_numpy(float).reshape(4, 4).copy()
    T[:3, 3] *= MM
    dp, da = repeatability(T, truth["T_kuka_abb"])
    assert dp < 2.0 * MM and np.degrees(da) < 0.05
    tool = frames[(frames.name == "T_E_T") & (frames.parent == "abb/E")]
    t = tool[["m03", "m13", "m23"]].to_numpy(float)[0]
    np.testing.assert_allclose(t, truth["T_E_T/abb"][:3, 3] / MM, atol=0.1)

    report = (rep / "report.md").read_text()
    for heading in ("## Calibration points", "## Gross errors", "## Frames", "## Repeatability",
                    "## Tool-centre frame", "residuals.png"):
        assert heading in report

    reader = RrdReader(rep / "dualbase.rrd")
    chunks = list(reader.stream())
    paths = {c.entity_path for c in chunks}
    assert {"/world/abb/teach/p1", "/world/kuka/spheres/p3", "/world/abb/calibration_points",
            "/world/kuka/G"} <= paths
    spheres = next(c for c in chunks if c.entity_path == "/world/abb/spheres/p1")
    assert "Ellipsoids3D:half_sizes" in spheres.to_record_batch().schema.names


def test_yaml_typo_names_the_key(tmp_path, capsys):
    from cobot_calib.cli import main

    cfg = write_config(tmp_path / "dualbase.yaml", "robots:\n  - nmae: B1\n"
                       "geometry: {z1_mm: 450, z2_mm: 150, x3_mm: 300}\n")
    with pytest.raises(InputError) as exc:
        load_config(cfg)
    msg = str(exc.value)
    assert "dualbase.yaml" in msg and "key 'robots.0.nmae'" in msg
    assert "extra inputs are not permitted" in msg and "did you mean 'name'" in msg
    with pytest.raises(SystemExit) as stop:
        main(["dualbase", "--config", str(cfg), "--table", str(EXAMPLE / "measurements.csv"),
              "--out", str(tmp_path / "out"), "--reports", str(tmp_path / "rep")])
    assert stop.value.code == 2
    assert "robots.0.nmae" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("text, key", [
    ("robots: [{name: a}]\ngeometry: {z1_mm: 1, z2_mm: 1, x3_mm: 3}\n", "geometry"),
    ("robots: [{name: a}]\ngeometry: {z1_mm: 4, z2_mm: 1, x3_mm: 3}\nfit: {nosie_mm: 1}\n",
     "fit.nosie_mm"),
    ("robots: [{name: a}, {name: a}]\ngeometry: {z1_mm: 4, z2_mm: 1, x3_mm: 3}\n", "robots"),
    ("robots: [{name: a}]\ngeometry: {z1_mm: 4, z2_mm: 1, x3_mm: 3}\ngroups: [A]\n", "groups"),
])
def test_config_errors(tmp_path, text, key):
    with pytest.raises(InputError) as exc:
        load_config(write_config(tmp_path / "c.yaml", text))
    assert f"key '{key}'" in str(exc.value)


def table_error(tmp_path, edit) -> str:
    csv = (EXAMPLE / "measurements.csv").read_text().splitlines()
    (tmp_path / "m.csv").write_text("\n".join(edit(csv)) + "\n")
    with pytest.raises(InputError) as exc:
        run(EXAMPLE / "dualbase.yaml", tmp_path / "m.csv", tmp_path / "out", tmp_path / "rep")
    assert not (tmp_path / "out").exists()
    return str(exc.value)


def test_table_errors_name_file_row_and_column(tmp_path):
    msg = table_error(tmp_path, lambda c: [c[0].replace("length_mm", "len")] + c[1:])
    assert "m.csv" in msg and "column 'length_mm'" in msg
    msg = table_error(tmp_path, lambda c: c[:5] + [c[5].replace(",A,", ",A,abc")] + c[6:])
    assert "row 6" in msg and "column 'length_mm'" in msg and "'abc" in msg
    msg = table_error(tmp_path, lambda c: c[:3] + [c[3].replace("abb", "fanuc")] + c[4:])
    assert "row 4" in msg and "column 'robot'" in msg and "fanuc" in msg
    msg = table_error(tmp_path, lambda c: c[:3] + [c[2]] + c[4:])
    assert "row 4" in msg and "appears twice" in msg


def test_coplanar_table_is_an_input_error(tmp_path):
    rng = np.random.default_rng(13)
    bases, _ = truth_bases(rng)
    tab = synthetic_table(bases, NOMINAL, rng, length_noise=SIGMA)
    sel = (tab.robot == "B2") & (tab.point == "p3")
    tab.loc[sel, "z"] = 0.5
    p3 = transform_points(bases["B2"], NOMINAL[2])
    tab.loc[sel, "length"] = np.linalg.norm(tab.loc[sel, ["x", "y", "z"]].to_numpy() - p3, axis=1)
    with pytest.raises(InputError) as exc:
        run(write_config(tmp_path / "c.yaml"), write_table(tmp_path / "m.csv", tab),
               tmp_path / "out", tmp_path / "rep")
    msg = str(exc.value)
    assert "m.csv" in msg and "coplanar" in msg and "robot 'B2', point p3, group 'all'" in msg


# ------------------------------------------------------------------ coplanar teach points, near
def pendant_point(rng, n=14, sigma=0.0):
    """A calibration point and teach points that share one x (taught on the pendant), 0.3–0.6 m
    from the point along x; the point's mirror image through that plane is the other solution."""
    p = np.array([1.55, -0.09, 0.1]) + rng.normal(size=3) * 0.05
    x = p[0] - rng.uniform(0.3, 0.6)
    t = np.column_stack([np.full(n, x), p[1] + rng.uniform(-0.35, 0.35, n),
                         p[2] + rng.uniform(-0.1, 0.5, n)])
    L = np.linalg.norm(t - p, axis=1)
    return p, t, L + rng.normal(size=n) * sigma, np.array([2 * x - p[0], p[1], p[2]])


@settings(max_examples=30, deadline=None)
@given(seeds)
def test_coplanar_teach_points_with_a_rough_position_give_the_point_exactly(seed):
    rng = np.random.default_rng(seed)
    p, t, L, mirror = pendant_point(rng, n=int(rng.integers(4, 15)))
    s = np.linalg.svd(t - t.mean(axis=0), compute_uv=False)
    assume(s[2] < 1e-12 * s[0] and s[1] > 0.05 * s[0])   # coplanar, well spread in the plane
    with pytest.raises(DegenerateGeometry, match="near_mm"):
        multilaterate(t, L)
    near = p + rng.normal(size=3) * 0.03                     # a CAD position, ~3 cm off
    fit = multilaterate(t, L, near=near)
    np.testing.assert_allclose(fit.point, p, atol=1e-9)
    np.testing.assert_allclose(fit.mirror, mirror, atol=1e-9)
    assert fit.coplanar and fit.rms < 1e-9 and fit.mirror_rms < 1e-9
    assert fit.mirror_distance == pytest.approx(2 * (p[0] - t[0, 0]), abs=1e-9)
    assert fit.near_distance == pytest.approx(np.linalg.norm(near - p), abs=1e-9)
    # a rough position on the other side picks the mirror image: near decides, not the data
    other = multilaterate(t, L, near=mirror + rng.normal(size=3) * 0.03)
    np.testing.assert_allclose(other.point, mirror, atol=1e-9)


def test_coplanar_estimate_agrees_with_its_covariance():
    """Noisy coplanar sets: (p̂ − p) ~ N(0, σ²(JᵀJ)⁻¹) at the truth (mean χ²(3) = 3 ± 0.25 for
    100 sets), so the out-of-plane coordinate is as well determined as the report says."""
    rng = np.random.default_rng(31)
    chi2 = []
    for _ in range(100):
        p, t, L, _ = pendant_point(rng, sigma=SIGMA)
        fit = multilaterate(t, L, near=p + [0.02, -0.02, 0.01])
        J = unit(p - t)
        e = fit.point - p
        chi2.append(e @ np.linalg.solve(SIGMA ** 2 * np.linalg.inv(J.T @ J), e))
        assert not fit.gross.any()
    assert 2.25 < np.mean(chi2) < 3.75 and max(chi2) < 25


def test_gross_errors_are_flagged_on_coplanar_teach_points():
    rng = np.random.default_rng(32)
    p, t, L, _ = pendant_point(rng, sigma=SIGMA)
    bad = L.copy()
    bad[6] += 4.0 * MM
    fit = multilaterate(t, bad, near=p + 0.03)
    assert list(np.flatnonzero(fit.gross)) == [6]
    keep = np.setdiff1d(np.arange(14), [6])
    np.testing.assert_allclose(fit.point, multilaterate(t[keep], L[keep], near=p + 0.03).point,
                               atol=1e-10)


def test_an_indecisive_rough_position_is_refused():
    rng = np.random.default_rng(33)
    p, t, L, mirror = pendant_point(rng)
    on_plane = (p + mirror) / 2 + [0.0, 0.2, 0.0]            # equidistant from both solutions
    with pytest.raises(DegenerateGeometry, match="does not pick a side"):
        multilaterate(t, L, near=on_plane)


def test_collinear_teach_points_are_refused_even_with_a_rough_position():
    rng = np.random.default_rng(34)
    p, t, _, _ = pendant_point(rng)
    t[:, 2] = p[2] + 0.2                                      # one x and one z: a line
    with pytest.raises(DegenerateGeometry, match="line"):
        multilaterate(t, np.linalg.norm(t - p, axis=1), near=p)


def test_nearly_coplanar_teach_points_take_the_side_of_the_rough_position():
    rng = np.random.default_rng(4)
    p, t, _, _ = one_point(rng)
    t[:, 2] = 0.3 + rng.normal(size=len(t)) * 0.05 * MM       # as in the ambiguity test above
    L = np.linalg.norm(t - p, axis=1) + rng.normal(size=len(t)) * 0.05 * MM
    loose = FitSettings(coplanar_tol=1e-6)
    fit = multilaterate(t, L, loose, near=p + [0.02, 0.0, -0.03])
    assert np.linalg.norm(fit.point - p) < 1 * MM and not fit.coplanar
    assert fit.mirror[2] > 0.3 > p[2]                         # the mirror is above the plane
    assert fit.mirror_distance == pytest.approx(2 * (0.3 - p[2]), abs=2 * MM)


# ------------------------------------------------------------------ only some points measured
def test_a_robot_with_only_some_points_gets_its_points_and_a_note():
    rng = np.random.default_rng(35)
    bases, T_B2_B1 = truth_bases(rng)
    bases["B3"] = make_transform(rodrigues([0, 0, 1], 1.2), [0.9, 0.05, 0.02])
    tab = synthetic_table(bases, NOMINAL, rng, length_noise=0.0, measured={"B3": ("p1", "p3")})
    res = calibrate(tab, ["B1", "B2", "B3"], NOMINAL)
    for k, point in enumerate(POINTS):
        assert res.has_point("B3", point) == (point != "p2")
        if point != "p2":
            np.testing.assert_allclose(res.point("B3", point, "A").fit.point,
                                       transform_points(bases["B3"], NOMINAL[k]), atol=1e-9)
    assert not res.has_frame("B3", "G") and not res.has_frame("B3", "B1")
    np.testing.assert_allclose(res.frame("B2", "B1"), T_B2_B1, atol=1e-9)
    assert any("'B3' measured only p1, p3" in n and "no T_B3_G" in n for n in res.notes)
    rep = res.repeatability.set_index("item")
    assert {"B3/p1", "B3/p3", "T_B2_B1"} <= set(rep.index) and "B3/p2" not in rep.index
    d = res.distances[(res.distances.robot == "B3") & (res.distances.group == "all")]
    assert list(d.pair) == ["p1-p3"] and abs(d.error.iloc[0]) < 1e-9


def test_a_reference_without_G_gives_no_robot_to_robot_transform(tmp_path):
    rng = np.random.default_rng(36)
    bases, _ = truth_bases(rng)
    tab = synthetic_table(bases, NOMINAL, rng, measured={"B1": ("p1", "p2")})
    res = calibrate(tab, ["B1", "B2"], NOMINAL)
    assert [f.name for f in res.frames if f.group == "all"] == ["T_B2_G"]
    assert any("reference robot 'B1' has no {G}" in n for n in res.notes)
    out = run(write_config(tmp_path / "c.yaml"), write_table(tmp_path / "m.csv", tab),
              tmp_path / "out", tmp_path / "rep")                # every output still written
    report = (tmp_path / "rep" / "report.md").read_text()
    assert "## Notes" in report and "has no {G}" in report
    assert (tmp_path / "rep" / "dualbase.rrd").stat().st_size > 0
    assert set(pd.read_parquet(out.files["frames"]).name) == {"T_B2_G"}


def test_a_point_missing_from_a_group_is_a_note():
    rng = np.random.default_rng(37)
    bases, _ = truth_bases(rng)
    tab = synthetic_table(bases, NOMINAL, rng)
    tab = tab[~((tab.robot == "B2") & (tab.point == "p3") & (tab.group == "B"))]
    res = calibrate(tab, ["B1", "B2"], NOMINAL)
    assert res.has_frame("B2", "G", "A") and not res.has_frame("B2", "G", "B")
    assert any("point p3: no teach points in group 'B'" in n for n in res.notes)
    assert "T_B2_G" not in set(res.repeatability.item) and "B2/p2" in set(res.repeatability.item)


def test_a_robot_without_rows_is_an_input_error(tmp_path):
    rng = np.random.default_rng(38)
    bases, _ = truth_bases(rng)
    tab = synthetic_table(bases, NOMINAL, rng, measured={"B2": ()})
    with pytest.raises(InputError, match="robot 'B2' has no teach points"):
        run(write_config(tmp_path / "c.yaml"), write_table(tmp_path / "m.csv", tab),
            tmp_path / "out", tmp_path / "rep")


@pytest.mark.parametrize("near, key", [("{p4: [1, 2, 3]}", "robots.0.near_mm.p4"),
                                       ("{p1: [1, 2]}", "robots.0.near_mm.p1"),
                                       ("{p1: [1, 2, .nan]}", "robots.0.near_mm")])
def test_near_mm_errors_name_the_key(tmp_path, near, key):
    text = f"robots: [{{name: a, near_mm: {near}}}]\ngeometry: {{z1_mm: 4, z2_mm: 1, x3_mm: 3}}\n"
    with pytest.raises(InputError) as exc:
        load_config(write_config(tmp_path / "c.yaml", text))
    assert f"key '{key}" in str(exc.value)


# ------------------------------------------------------------------ the thesis's protocol, CLI
def test_shipped_pendant_example_is_what_the_script_writes_and_near_is_rough():
    mod = load_example_script()
    fresh = mod.make_pendant_measurements(np.random.default_rng(mod.SEED + 1))
    shipped = pd.read_csv(EXAMPLE / "pendant_measurements.csv", dtype={"teach": str})
    pd.testing.assert_frame_equal(shipped, fresh, check_dtype=False)
    assert shipped[shipped.robot == "kuka"].x_mm.nunique() == 1       # one x on the pendant
    cfg = load_config(EXAMPLE / "pendant.yaml")
    kuka = next(r for r in cfg.robots if r.name == "kuka")
    truth = mod.ground_truth_pendant()["kuka"]
    for k, point in enumerate(POINTS):                    # "from CAD": 5–50 mm off the truth
        off = np.linalg.norm(kuka.near()[point] - transform_points(truth, NOMINAL[k]))
        assert 5 * MM < off < 50 * MM


def test_cli_on_the_pendant_example(tmp_path):
    out, rep = tmp_path / "out", tmp_path / "rep"
    result = CliRunner().invoke(command, ["--config", str(EXAMPLE / "pendant.yaml"),
                                          "--out", str(out), "--reports", str(rep)])
    assert result.exit_code == 0, result.output + repr(result.exception)
    assert "note: robot 'ur' measured only p1, p2" in result.output
    assert result.output.count("near_mm picked the solution") == 3
    report = (rep / "report.md").read_text()
    assert "## Notes" in report and "mirror solution" in report
    frames = pd.read_parquet(out / "frames.parquet")
    assert not frames.name.str.contains("ur").any()
    pts = pd.read_parquet(out / "points.parquet")
    assert set(pts[pts.robot == "ur"].point) == {"p1", "p2"}
    mod = load_example_script()
    truth = mod.ground_truth_pendant()
    for k, row in enumerate(pts[(pts.robot == "kuka") & (pts.group == "all")].itertuples()):
        err = np.array([row.x_mm, row.y_mm, row.z_mm]) * MM - transform_points(truth["kuka"],
                                                                            NOMINAL[k])
        assert np.linalg.norm(err) < 1.0 * MM                # the right side, within the noise
    row = frames[(frames.name == "T_kuka_abb") & (frames.group == "all")]
    T = row[list(MATRIX_COLUMNS)].to_numpy(float).reshape(4, 4).copy()
    T[:3, 3] *= MM
    dp, da = repeatability(T, mod.ground_truth()["T_kuka_abb"])
    # {G} angles good to ~0.1° (points ≥ 0.3 m apart, ~0.2 mm 1σ); × 1.6 m lever arm ≈ 3 mm
    assert dp < 8.0 * MM and np.degrees(da) < 0.3
    from rerun.chunk import RrdReader
    paths = {c.entity_path for c in RrdReader(rep / "dualbase.rrd").stream()}
    assert {"/unplaced/ur/calibration_points", "/world/kuka/G"} <= paths
    assert "/unplaced/ur/G" not in paths


# ------------------------------------------------------------------ published row-axes matrices
@settings(max_examples=40, deadline=None)
@given(seeds)
def test_published_row_axes_round_trip(seed):
    from cobot_calib.apps.dualbase.published import from_row_axes, to_row_axes
    rng = np.random.default_rng(seed)
    T = make_transform(random_rotation(rng), rng.normal(size=3))
    norms = rng.uniform(0.2, 3.0, 3)
    H = to_row_axes(T, norms)
    got = from_row_axes(H)
    np.testing.assert_allclose(got.T, T, atol=1e-12)
    np.testing.assert_allclose(got.row_norms, norms, rtol=1e-12)
    assert got.origin == "column" and got.skew < 1e-9
    full = np.eye(4)                                       # fully transposed (row vectors)
    full[:3, :3], full[3, :3] = T[:3, :3].T, T[:3, 3] / MM
    np.testing.assert_allclose(from_row_axes(full).T, T, atol=1e-12)
    assert from_row_axes(full).origin == "row"


def test_published_matrix_of_the_thesis_construction_converts_to_ours():
    """An independent writing of the thesis's eq 3.14 — axes as rows, Y normalised by
    ‖p3 − p2‖ instead of ‖Z × (p3 − p2)‖, X = Y × Z, published to 4 decimals in mm — converts
    to our T_B_G to the rounding, and its rows have the wrong length sin∠(Z, p3 − p2)."""
    from cobot_calib.apps.dualbase.published import compare_published, from_row_axes
    rng = np.random.default_rng(41)
    bases, _ = truth_bases(rng)
    p1, p2, p3 = transform_points(bases["B1"], NOMINAL)
    Z = (p1 - p2) / np.linalg.norm(p1 - p2)
    Y = np.cross(Z, p3 - p2) / np.linalg.norm(p3 - p2)      # the wrong normalisation
    X = np.cross(Y, Z)
    O = p2 + ((p3 - p2) @ Z) * Z
    H = np.round(np.vstack([np.column_stack([np.vstack([X, Y, Z]), O / MM]), [0, 0, 0, 1]]), 4)
    got = from_row_axes(H)
    sin = 0.3 / np.hypot(0.3, 0.15)                        # |x3| / ‖p3 − p2‖ in {G}
    np.testing.assert_allclose(got.row_norms, [sin, sin, 1.0], atol=1e-4)
    dp, da = compare_published(bases["B1"], H)
    assert dp < 1e-7 and da < 1e-4                         # the 4-decimal rounding
    np.testing.assert_allclose(got.T, frame_G_in_base(np.array([p1, p2, p3]), NOMINAL), atol=1e-4)


def test_published_matrix_errors():
    from cobot_calib.apps.dualbase.published import from_row_axes
    skewed = np.eye(4)
    skewed[0, :3] = [1.0, 0.1, 0.0]                          # X 5.7° off perpendicular to Y
    with pytest.raises(ValueError, match="perpendicular"):
        from_row_axes(skewed)
    with pytest.raises(ValueError, match="left-handed"):
        from_row_axes(np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match="row 2 is zero"):
        from_row_axes(np.diag([1.0, 0.0, 1.0, 1.0]))


def test_published_robot_to_robot_matrix_flips_the_yaw_deviation():
    """[3.12] on row-axes matrices gives R_2ᵀR_1 (conjugated by S), not R_2R_1ᵀ: for bases
    facing each other by a half-turn π + ε it reads π − ε, with its translation ~2ε‖O_1‖ off;
    converting the two published H^G first gives ours exactly."""
    from cobot_calib.apps.dualbase.published import (as_published_relative, published_relative,
                                                  to_row_axes)
    eps = np.deg2rad(0.6)
    T_B2_B1 = make_transform(rodrigues([0, 0, 1], np.pi + eps), [3.124, -0.178, 0.145])
    T_B1_G = make_transform(rodrigues([0, 0, 1], 0.3), [1.55, -0.09, -0.15])
    T_B2_G = T_B2_B1 @ T_B1_G
    norms = (0.89, 0.89, 1.0)
    H = as_published_relative(T_B2_G, T_B1_G, norms)
    yaw = np.arctan2(H[1, 0], H[0, 0])
    assert wrap_angle(yaw - (np.pi - eps)) == pytest.approx(0.0, abs=1e-12)
    off = np.linalg.norm(H[:3, 3] * MM - T_B2_B1[:3, 3])
    assert off == pytest.approx(2 * np.sin(eps) * np.linalg.norm(T_B1_G[:2, 3]), rel=1e-9)
    ours = published_relative(to_row_axes(T_B2_G, norms), to_row_axes(T_B1_G, norms))
    np.testing.assert_allclose(ours, T_B2_B1, atol=1e-12)
