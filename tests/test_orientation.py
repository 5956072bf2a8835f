"""Orientation error e_R [4.4] (issue 16 deliverable 3): the tool rigid body's orientation is
carried through the mocap stages (clean → base → segment, R_base_tool = R_base_world R_world_tool,
window means by Rotation.mean) and scored by the validation, against independent truths."""
import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from cobot_calib.catalog import Catalog, packaged
from cobot_calib.geometry import make_transform
from cobot_calib.identify.validation import orientation_errors
from cobot_calib.io.models import load_model
from cobot_calib.io.parquet import read_parquet
from cobot_calib.kinematics import fk_last
from cobot_calib.simulate.config import load_simulation_config
from cobot_calib.simulate.sessions import simulate_all
from cobot_calib.simulate.truth import load_truth
from cobot_calib.stages.base import average_orientations, tool_orientations
from cobot_calib.stages.clean import Window
from synthetic import perturbed

PANDA = load_model("panda")


def _window(start, end, t):
    return Window(start, end, float(t[start]), float(t[end - 1]))


# --------------------------------------------------------------------------- stage maths
@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_tool_orientation_in_base_composes_the_rotations(seed):
    rng = np.random.default_rng(seed)
    R_wb = Rotation.random(20, random_state=rng)       # base in the world (per sample: sway)
    R_wt = Rotation.random(20, random_state=rng)       # tool body in the world
    T_bw = np.stack([make_transform(r.inv().as_matrix(), rng.normal(size=3)) for r in R_wb])
    quat = R_wt.as_quat() * np.where(rng.random((20, 1)) < 0.5, -1.0, 1.0)   # either quaternion sign
    got = Rotation.from_quat(tool_orientations(T_bw, quat))
    want = R_wb.inv() * R_wt                               # R_base_tool
    assert (got * want.inv()).magnitude().max() < 1e-9


def test_tool_orientation_is_nan_where_either_is_undefined():
    T = np.broadcast_to(np.eye(4), (3, 4, 4)).copy()
    T[0] = np.nan
    q = np.array([[0, 0, 0, 1.0], [np.nan] * 4, [0, 0, 0, 1.0]])
    out = tool_orientations(T, q)
    assert np.isnan(out[:2]).all() and np.allclose(np.abs(out[2]), [0, 0, 0, 1])


def test_window_mean_orientation_is_sign_free_and_robust_to_gaps():
    rng = np.random.default_rng(3)
    t = np.arange(400) / 240.0
    true = Rotation.from_rotvec([[0.3, -1.2, 2.9], [2.0, 0.5, -0.4]])      # near π: quaternion averaging breaks
    noise = Rotation.from_rotvec(rng.normal(0.0, 1e-3, (400, 3)))
    R = np.where(np.arange(400)[:, None] < 200, 0, 1)
    rots = noise * Rotation.from_quat(true.as_quat()[R[:, 0]])
    quat = rots.as_quat() * np.where(rng.random((400, 1)) < 0.5, -1.0, 1.0)
    quat[50:60] = np.nan
    mean, spread = average_orientations(t, [_window(0, 200, t), _window(200, 400, t)], quat)
    err = (Rotation.from_quat(mean) * true.inv()).magnitude()
    assert err.max() < 3e-4                           # ~1e-3 / √150
    assert np.allclose(spread, 1e-3 * np.sqrt(3), rtol=0.25)


def test_window_without_orientation_is_nan():
    t = np.arange(100) / 240.0
    mean, spread = average_orientations(t, [_window(0, 100, t)], np.full((100, 4), np.nan))
    assert np.isnan(mean).all() and np.isnan(spread).all()


# --------------------------------------------------------------------------- e_R [4.4]
def test_orientation_error_of_the_true_model_is_zero_and_recovers_the_body_rotation():
    rng = np.random.default_rng(7)
    true = perturbed(PANDA, seed=4)
    q = true.random_configurations(30, rng=rng)
    X = Rotation.random(random_state=rng).as_matrix()         # Motive's arbitrary body axes
    R_meas = fk_last(true, q)[:, :3, :3] @ X
    R_meas[3] = np.nan                                        # a window without orientation
    e, X_hat = orientation_errors(true, q, R_meas)
    assert np.isnan(e[3]) and np.nanmax(e) < 1e-9 and np.allclose(X_hat, X, atol=1e-9)
    e_nom, _ = orientation_errors(PANDA, q, R_meas)           # the nominal robot: its angle errors show
    assert np.nanmean(e_nom) > 1e-4


def test_orientation_error_matches_an_analytic_rotation_offset():
    """One sample's measurement turned by a known angle about any axis: after the body fit on
    many exact samples, that sample's e_R is the angle (the fit moves by ≈ angle/N)."""
    rng = np.random.default_rng(2)
    q = PANDA.random_configurations(400, rng=rng)
    R_meas = fk_last(PANDA, q)[:, :3, :3]
    R_meas[0] = Rotation.from_rotvec([0.0, 0.01, 0.0]).as_matrix() @ R_meas[0]
    e, _ = orientation_errors(PANDA, q, R_meas)
    assert abs(e[0] - 0.01) < 1e-4 and np.median(e[1:]) < 1e-4


def test_orientation_error_without_any_orientation_is_nan():
    q = PANDA.random_configurations(4, rng=np.random.default_rng(0))
    e, X = orientation_errors(PANDA, q, np.full((4, 3, 3), np.nan))
    assert np.isnan(e).all() and np.isnan(X).all()


# --------------------------------------------------------------------------- simulated truth
@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """Small simulated recordings; the grid session's mocap stages run by the pipeline."""
    root = tmp_path_factory.mktemp("orientation")
    raw = root / "raw"
    cfg = load_simulation_config(packaged("simulation.yaml"), ["small"])
    off = {"enabled": False}
    simulate_all(cfg.model_copy(update={k: getattr(cfg, k).model_copy(update=off) for k in ("circles", "random", "sphere")}),
                 raw)                                     # the grid session only (a second)
    config = root / "pipeline.yaml"
    config.write_text("robot: panda\ndatasets:\n  G: {method: mocap, sessions: [grid]}\nvalidation: [grid]\n")
    from cobot_calib.cli import cli

    res = CliRunner().invoke(cli, ["run", "--config", str(config), "--raw", str(raw), "--processed",
                                   str(root / "processed"), "--reports", str(root / "reports"),
                                   "--scheduler", "sync", "--only", "grid", "--quiet"])
    assert res.exit_code == 0, res.output
    return Catalog(raw=raw, processed=root / "processed", reports=root / "reports", config=config)


def test_window_orientations_match_the_true_robot(simulated):
    """The true robot's flange orientation, with the body fitted on the flange, reproduces
    every window's measured orientation to the marker noise; the nominal robot does not."""
    from cobot_calib.tasks.validate import validation_points, window_rotations

    cat = simulated
    truth = load_truth(cat.raw)
    seg, meta = read_parquet(cat.stage_file("grid", "segment"))
    assert {"rot_qx", "rot_qy", "rot_qz", "rot_qw", "rot_std"} <= set(seg.columns)
    R = window_rotations(cat, "grid")
    assert R is not None and np.isfinite(R).all()
    q = seg[[c for c in seg.columns if c.startswith("q_")]].to_numpy()
    e_true, _ = orientation_errors(truth.model, q, R)
    assert np.degrees(e_true).max() < 0.03                   # 0.1 mm noise on a ~10 cm body, averaged
    g = validation_points(cat, PANDA.with_tool_points(truth.model.tool_points[:1]), "grid", "base", align="always")
    assert np.degrees(np.mean(g["rot_error"])) > 3 * np.degrees(np.mean(e_true))


# --------------------------------------------------------------------------- identification with e_R
def _pose_data(true, n, seed, X, noise_p=0.0, noise_r=0.0):
    from cobot_calib.kinematics import tool_points

    rng = np.random.default_rng(seed)
    q = true.random_configurations(n, rng=rng)
    pts = tool_points(true, q).reshape(n, -1, 3) + rng.normal(0.0, noise_p, (n, true.n_tool_points, 3))
    R = fk_last(true, q)[:, :3, :3] @ X
    if noise_r:
        R = Rotation.from_rotvec(rng.normal(0.0, noise_r, (n, 3))).as_matrix() @ R
    return q, pts, R


def test_orientation_jacobian_matches_finite_differences():
    """Variable projection: at exact data the derivative of the residual (body rotation
    re-fitted for every parameter change) is the projected Jacobian."""
    from cobot_calib.identify.orientation import orientation_residuals

    true = perturbed(PANDA, seed=9).replace(T_world_base=make_transform(Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix(),
                                                                          [0.1, 0.2, 0.3]))
    X = Rotation.from_rotvec([0.4, 1.0, -2.0]).as_matrix()
    q, _, R = _pose_data(true, 12, 1, X)
    r0, J, X_hat = orientation_residuals(true, q, R, 1.0)
    assert np.abs(r0).max() < 1e-10 and np.allclose(X_hat, X)
    x0 = true.parameter_vector()
    h = 1e-6
    for j in range(len(x0)):
        dx = np.zeros_like(x0)
        dx[j] = h
        rp = orientation_residuals(true.with_parameter_vector(x0 + dx), q, R, 1.0)[0]
        rm = orientation_residuals(true.with_parameter_vector(x0 - dx), q, R, 1.0)[0]
        np.testing.assert_allclose((rp - rm) / (2 * h), J[:, j], atol=1e-6)


def test_identification_with_orientation_recovers_the_truth():
    from cobot_calib.identify.least_squares import Measurements, identify

    true = perturbed(PANDA, seed=5).with_tool_points([[0.01, -0.02, 0.12], [-0.03, 0.01, 0.09], [0.02, 0.04, 0.1]])
    X = Rotation.from_rotvec([1.0, -0.5, 0.2]).as_matrix()
    q, pts, R = _pose_data(true, 60, 3, X)
    start = PANDA.with_tool_points(true.tool_points + 1e-3)
    res = identify(start, Measurements(q, points=pts, rotations=R), rotation_sigma=1e-3)
    res_p = identify(start, Measurements(q, points=pts))
    e, _ = orientation_errors(res.model, q, R)
    assert res.success and e.max() < 1e-8
    from cobot_calib.kinematics import tool_points
    q_test = PANDA.random_configurations(50, rng=np.random.default_rng(8))
    for r in (res, res_p):
        assert np.abs(tool_points(r.model, q_test) - tool_points(true, q_test)).max() < 1e-8
    assert len(res.free) >= len(res_p.free)                  # orientation only adds information


def test_orientation_lowers_the_parameter_uncertainty():
    from cobot_calib.identify.least_squares import Measurements, identify

    true = perturbed(PANDA, seed=6).with_tool_points([[0.0, 0.0, 0.1]])
    X = Rotation.from_rotvec([0.3, 0.2, 0.1]).as_matrix()
    q, pts, R = _pose_data(true, 40, 4, X, noise_p=1e-4, noise_r=np.radians(0.05))
    start = PANDA.with_tool_points([[0.0, 0.0, 0.1]])
    with_r = identify(start, Measurements(q, points=pts, rotations=R), rotation_sigma=np.radians(0.05))
    without = identify(start, Measurements(q, points=pts))
    common = [n for n in without.free if n in with_r.free and n.startswith(("alpha", "theta"))]
    assert common
    assert np.mean([with_r.std[n] for n in common]) < np.mean([without.std[n] for n in common])
