"""Geometric identification from C-trajectories (METHOD.md §4, §2 [3.4–3.5], issue 5).

The C sessions are synthesised with the kinematics core: a true Panda (seeded DH errors, joint
offsets, and a marker base frame F0 tilted and offset from the robot's own base), two tool
points off every axis, each joint swept over most of its range while the others hold a
non-zero configuration (so the zero-configuration correction matters).
"""
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cobot_calib.errors import InputError
from cobot_calib.geometry import invert_transform, make_transform, orthonormal_basis, rodrigues, unit
from cobot_calib.identify.geometric import (AxisFitError, DegenerateAxesWarning, FewPointsWarning, FitLimits,
                                         GeometricWarning, HeldJointsMovedWarning, JointSegment,
                                         LargeResidualWarning, ShortArcWarning, AngleMismatchWarning,
                                         axes_to_zero, base_correction, circle_sweeps, fit_joint_axis,
                                         identify_geometric, points_to_zero)
from cobot_calib.kinematics import fk, joint_axes, tool_points
from cobot_calib.io.models import load_model
from synthetic import perturbed

TOOL = np.array([[0.05, 0.03, 0.15], [-0.04, 0.05, 0.12]])  # frame 7; no axis passes through them
Q_HOLD = np.array([0.3, -0.4, 0.2, -1.9, 0.25, 1.6, 0.5])
NOMINAL = load_model("panda").with_tool_points(TOOL)
ZERO = np.zeros(7)


def true_panda(nominal=NOMINAL, seed=3):
    """Nominal + seeded errors (~0.5 mm, ~0.05°, offsets); F0 tilted 0.3° and offset ~2 mm."""
    tilt = rodrigues([1.0, -2.0, 0.0], np.radians(0.3))
    return perturbed(nominal, seed).replace(T_world_base=make_transform(tilt, [0.002, -0.0015, 0.001]))


def c_session(truth, n_samples=120, noise=0.0, seed=0, reverse=(2,)):
    """One JointSegment per joint; the sweeps in ``reverse`` run with decreasing q."""
    rng = np.random.default_rng(seed)
    segs = []
    for j, q in enumerate(circle_sweeps(truth, Q_HOLD, n_samples=n_samples)):
        q = q[::-1] if j in reverse else q
        p = tool_points(truth, q)
        segs.append(JointSegment(j, p + rng.normal(0, noise, p.shape), q))
    return segs


def line_distance(p, d, points):
    """Distance of ``points`` from the line (p, d)."""
    return np.linalg.norm(np.cross(np.asarray(points) - p, unit(d)), axis=-1)


@pytest.fixture(scope="module")
def truth():
    return true_panda()


@pytest.fixture(scope="module")
def identified(truth):
    with warnings.catch_warnings():
        warnings.simplefilter("error", GeometricWarning)  # a clean session raises no warning
        return identify_geometric(c_session(truth), NOMINAL)


# ------------------------------------------------------------------ zero configuration
def test_axes_to_zero_undoes_earlier_joints_in_order(truth):
    """Exact axes at each segment's held configuration → exactly the axes at q = 0."""
    q_held = np.array([np.where(np.arange(7) == j, 0.7, Q_HOLD) for j in range(7)])
    pts = np.array([joint_axes(truth, q_held[j])[0][0, j] for j in range(7)])
    dirs = np.array([joint_axes(truth, q_held[j])[1][0, j] for j in range(7)])
    P0, D0 = axes_to_zero(pts, dirs, q_held)
    P, D = (v[0] for v in joint_axes(truth, ZERO))
    assert np.abs(D0 - D).max() < 1e-12
    assert line_distance(P0, D0, P).max() < 1e-12
    assert np.abs(pts - P).max() > 0.05  # the held configuration really moved the axes
    q = truth.random_configurations(50, rng=1)
    back = points_to_zero(tool_points(truth, q), q, P, D)
    assert np.abs(back - tool_points(truth, ZERO)).max() < 1e-12


# ------------------------------------------------------------------ noise-free identification
def test_noise_free_axes_and_model_are_exact(truth, identified):
    model, diag = identified
    P, D = (v[0] for v in joint_axes(truth, ZERO))
    assert np.abs(diag.axis_directions - D).max() < 1e-9
    assert line_distance(diag.axis_points, diag.axis_directions, P).max() < 1e-9
    assert diag.ok and diag.degenerate == () and diag.kinds[-1] == "nominal"
    assert diag.tool_point_rms.max() < 1e-9
    q = truth.random_configurations(2000, rng=5)
    err = np.linalg.norm(tool_points(model, q) - tool_points(truth, q), axis=-1)
    assert err.max() < 1e-6 and model.n_tool_points == 2
    assert np.linalg.norm(tool_points(NOMINAL, q) - tool_points(truth, q), axis=-1).mean() > 1e-3
    # every joint axis, in every configuration, is the true one
    (pm, dm), (pt, dt) = joint_axes(model, q), joint_axes(truth, q)
    assert np.abs(dm - dt).max() < 1e-9 and line_distance(pm, dm, pt).max() < 1e-9
    # the nominal's representation: rows 2..6 are the truth's; row 1 differs only by frame 0
    rows = slice(1, 6)
    for k in ("a", "alpha", "d", "theta"):
        assert np.allclose(getattr(model, k)[rows], getattr(truth, k)[rows], atol=1e-9), k
    assert abs(model.a[0] - truth.a[0]) < 1e-9 and abs(model.alpha[0] - truth.alpha[0]) < 1e-9
    # frame 0 is the joint-1-corrected base F0' [3.4–3.5]
    assert np.allclose(model.T_world_base, invert_transform(diag.base_correction), atol=1e-12)
    assert np.allclose(model.T_world_base[:3, 2], D[0], atol=1e-9)


def test_measured_tool_pose_gives_the_full_chain(truth):
    """With the tool frame measured at q = 0, eq. 2.5 gives the last row: full FK equal."""
    hand = make_transform(rodrigues([0, 0, 1], -np.pi / 4), [0, 0, 0.1034])
    true_h, nominal_h = truth.replace(T_last_tool=hand), NOMINAL.replace(T_last_tool=hand)
    model, diag = identify_geometric(c_session(true_h), nominal_h, T_base_tool_zero=fk(true_h, ZERO)[0])
    assert diag.kinds[-1] == "measured"
    q = truth.random_configurations(1000, rng=6)
    A, B = fk(model, q), fk(true_h, q)
    assert np.abs(A[:, :3, 3] - B[:, :3, 3]).max() < 1e-6 and np.abs(A[:, :3, :3] - B[:, :3, :3]).max() < 1e-9
    assert np.abs(tool_points(model, q) - tool_points(true_h, q)).max() < 1e-6


def test_modified_dh_template_keeps_its_convention(truth):
    craig = load_model("panda_craig").with_tool_points(TOOL)
    model, _ = identify_geometric(c_session(truth), craig)
    assert model.convention == "modified_dh"
    q = truth.random_configurations(500, rng=7)
    assert np.abs(tool_points(model, q) - tool_points(truth, q)).max() < 1e-6


def test_parallel_axes_are_handled_and_reported():
    aubo = load_model("aubo_i5").with_tool_points([[0.05, 0.03, 0.15]])  # axes 2, 3, 4 parallel
    q_hold = np.radians([20, -30, 40, -50, 30, 60])
    segs = [JointSegment(j, tool_points(aubo, q), q)
            for j, q in enumerate(circle_sweeps(aubo, q_hold, n_samples=100))]
    with pytest.warns(DegenerateAxesWarning) as rec:
        model, diag = identify_geometric(segs, aubo)
    assert [str(w.message).split(":")[0] for w in rec] == ["row2.parallel", "row3.parallel"]
    assert diag.kinds[1:3] == ("parallel", "parallel") and diag.degenerate == (2, 3)
    assert {"row2.parallel", "row3.parallel"} <= set(diag.flags) and not diag.ok
    q = aubo.random_configurations(500, rng=8)
    assert np.abs(tool_points(model, q) - tool_points(aubo, q)).max() < 1e-6


# ------------------------------------------------------------------ axis fit
def arc(seed, arc_angle, n, radius, sense, noise=0.0):
    """Points rotating about a random axis by t ∈ [0, arc]; recorded q = q0 + sense·t, so the
    right-hand-rule axis for increasing q is ``sense × axis``. Samples shuffled."""
    rng = np.random.default_rng(seed)
    axis, centre = unit(rng.normal(size=3)), rng.uniform(-1, 1, 3)
    u, _ = orthonormal_basis(axis)
    t = np.linspace(0, arc_angle, n)
    start = centre + rng.uniform(-0.3, 0.3) * axis + radius * u
    p = np.array([centre + rodrigues(axis, ti) @ (start - centre) for ti in t])
    order = rng.permutation(n)
    return (p + rng.normal(0, noise, p.shape))[order], (rng.uniform(-2, 2) + sense * t)[order], sense * axis, centre


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), arc_deg=st.floats(30, 350), n=st.integers(30, 150),
       radius=st.floats(0.02, 0.5), sense=st.sampled_from([-1, 1]))
def test_fit_joint_axis_on_random_arcs(seed, arc_deg, n, radius, sense):
    p, q, axis, centre = arc(seed, np.radians(arc_deg), n, radius, sense)
    fit = fit_joint_axis(p, q)
    assert np.abs(fit.direction - axis).max() < 1e-9  # right-hand rule for either sense
    assert line_distance(fit.point, fit.direction, centre) < 1e-9
    # the arc is 2π minus the largest gap between points (the closing gap or one sample step)
    covered = 2 * np.pi - max(2 * np.pi - np.radians(arc_deg), np.radians(arc_deg) / (n - 1))
    assert fit.arc == pytest.approx(covered, abs=1e-9)
    assert fit.joint_range == pytest.approx(np.radians(arc_deg), abs=1e-9)
    assert fit.residual_rms < 1e-9 and fit.tangential_rms < 1e-9 and fit.n_points == n and fit.ok


def test_axis_uncertainty_matches_the_scatter():
    """The reported 1σ (direction, position) agree with the actual errors under noise."""
    dir_err, dir_std, pos_err, pos_std = [], [], [], []
    for seed in range(60):
        p, q, axis, centre = arc(seed, np.radians(120), 300, 0.15, 1, noise=1e-4)
        f = fit_joint_axis(p, q)
        dir_err.append(np.arccos(min(1.0, f.direction @ axis)))
        dir_std.append(f.direction_std)
        pos_err.append(line_distance(f.point, f.direction, centre))  # centre error ⊥ axis
        pos_std.append(f.position_std)
    assert 0.6 < np.sqrt(np.mean(np.square(dir_err)) / np.mean(np.square(dir_std))) < 1.6
    assert 0.6 < np.sqrt(np.mean(np.square(pos_err)) / np.mean(np.square(pos_std))) < 1.6


def test_short_arc_warns_and_flags(truth):
    p, q, axis, _ = arc(1, np.radians(15), 100, 0.2, 1)
    with pytest.warns(ShortArcWarning, match="arc 15.0° < 30.0°"):
        fit = fit_joint_axis(p, q, joint="joint4")
    assert "short_arc" in fit.flags and not fit.ok
    assert np.abs(fit.direction - axis).max() < 1e-6  # noise-free it is still right, but flagged
    segs = c_session(truth)
    s = segs[6]
    keep = np.abs(s.q[:, 6] - s.q[0, 6]) < np.radians(15)
    segs[6] = JointSegment(6, s.points[keep], s.q[keep])
    with pytest.warns(GeometricWarning) as rec:  # (the cut segment also has few points)
        model, diag = identify_geometric(segs, NOMINAL)
    assert any(w.category is ShortArcWarning and "joint7: arc" in str(w.message) for w in rec)
    assert "joint7.short_arc" in diag.flags and not diag.ok and not diag.axes[6].ok
    assert "short_arc" in diag.rows()[6]["flags"]


def test_nan_rows_are_skipped():
    p, q, axis, centre = arc(2, np.radians(200), 80, 0.1, -1)
    clean = fit_joint_axis(p, q)
    p2, q2 = np.insert(p, [5, 20, 20], np.nan, axis=0), np.insert(q, [5, 20, 20], 0.3)
    q2[40] = np.nan
    dirty = fit_joint_axis(p2, q2)
    assert dirty.n_points == 79 and np.abs(dirty.direction - axis).max() < 1e-9
    assert line_distance(dirty.point, dirty.direction, centre) < 1e-9
    assert np.abs(fit_joint_axis(p2[np.isfinite(q2)], q2[np.isfinite(q2)]).point - dirty.point).max() < 1e-15
    assert clean.n_points == 80


def test_gaps_per_marker_and_in_joint_logs(truth):
    segs = c_session(truth)
    rng = np.random.default_rng(4)
    gappy = []
    for s in segs:
        p, q = s.points.copy(), s.q.copy()
        p[rng.random(len(p)) < 0.2, 0] = np.nan  # occlusions of marker 0
        p[30:45, 1] = np.nan                     # a gap of marker 1
        q[rng.random(len(q)) < 0.05] = np.nan    # rejected joint samples
        gappy.append(JointSegment(s.joint, p, q))
    model, diag = identify_geometric(gappy, NOMINAL)
    q = truth.random_configurations(500, rng=9)
    assert np.abs(tool_points(model, q) - tool_points(truth, q)).max() < 1e-6
    assert all(f.n_points < 120 for f in diag.axes)


def test_unfittable_axes_raise():
    p, q, _, _ = arc(3, np.radians(90), 50, 0.1, 1)
    with pytest.raises(AxisFitError, match="3 valid samples"):
        fit_joint_axis(p[:3], q[:3], joint="joint2")
    with pytest.raises(AxisFitError, match="does not change"):
        fit_joint_axis(p, np.full(len(p), 0.4))
    with pytest.raises(AxisFitError, match="no tool point defines a circle") as exc:
        fit_joint_axis(np.tile(p[0], (50, 1)), q, joint="joint5")  # the tool point sits on the axis
    assert isinstance(exc.value, InputError) and isinstance(exc.value, ValueError) and exc.value.joint == "joint5"
    with pytest.raises(ValueError, match="expected points"):
        fit_joint_axis(p, q[:-1])


def test_segments_must_cover_every_joint_once(truth):
    segs = c_session(truth, n_samples=40)
    with pytest.raises(ValueError, match=r"no segment for joint\(s\) \[4\]"):
        identify_geometric(segs[:3] + segs[4:], NOMINAL)
    with pytest.raises(ValueError, match="repeated"):
        identify_geometric(segs + [segs[0]], NOMINAL)


def test_other_quality_flags(truth):
    p, q, _, _ = arc(5, np.radians(200), 200, 0.2, 1)
    noisy = p + np.random.default_rng(0).normal(0, 2e-3, p.shape)
    with pytest.warns(GeometricWarning) as rec:  # (so noisy that the angles disagree too)
        assert "large_residual" in fit_joint_axis(noisy, q).flags
    assert LargeResidualWarning in [w.category for w in rec]
    with pytest.warns(FewPointsWarning):
        assert "few_points" in fit_joint_axis(p[:10], q[:10]).flags
    with pytest.warns(AngleMismatchWarning):  # encoder reading scaled 5 %: points off the recorded angle
        assert "angle_mismatch" in fit_joint_axis(p, 1.05 * q).flags
    limits = FitLimits(min_arc=np.radians(250), max_residual=1e-12)
    with pytest.warns(GeometricWarning):
        assert {"short_arc"} <= set(fit_joint_axis(p, q, limits=limits).flags)
    segs = c_session(truth, n_samples=60)
    s = segs[2]
    q_bad = s.q.copy()
    q_bad[:, 0] += np.radians(1.0) * np.sin(np.linspace(0, 6, len(q_bad)))  # joint 1 wanders
    segs[2] = JointSegment(2, s.points, q_bad)
    with pytest.warns(HeldJointsMovedWarning, match="joint3"):
        _, diag = identify_geometric(segs, NOMINAL)
    assert "joint3.held_joints_moved" in diag.flags and diag.held_motion[2] > np.radians(0.9)


# ------------------------------------------------------------------ base correction [3.4–3.5]
def test_base_correction_recovers_tilt_and_offset():
    tilt_axis, tilt = unit([0.3, -1.0, 0.0]), np.radians(0.7)
    a1 = rodrigues(tilt_axis, tilt) @ [0, 0, 1.0]
    origin = np.array([0.004, -0.003, 0.0])
    for direction in (a1, -a1):  # the axis' sign does not matter
        T = base_correction(origin + 0.5 * a1, direction)
        T_base_new = invert_transform(T)
        assert np.allclose(T_base_new[:3, 2], a1, atol=1e-12) and np.allclose(T_base_new[:3, 3], origin, atol=1e-12)
        R = T_base_new[:3, :3]
        assert np.arccos((np.trace(R) - 1) / 2) == pytest.approx(tilt, abs=1e-12)  # smallest rotation
        assert np.allclose(R @ tilt_axis, tilt_axis, atol=1e-12)
    # a plate plane given explicitly (not F0's xy-plane): origin on it, z along a1
    n0 = rodrigues([1.0, 0, 0], np.radians(0.2)) @ [0, 0, 1.0]
    T = invert_transform(base_correction(origin + 0.5 * a1, a1, plane_point=[0, 0, 0.01], plane_normal=n0))
    assert abs((T[:3, 3] - [0, 0, 0.01]) @ n0) < 1e-12 and np.allclose(T[:3, 2], a1, atol=1e-12)
    assert line_distance(origin, a1, T[:3, 3]) < 1e-12
    with pytest.raises(ValueError, match="parallel to the plate plane"):
        base_correction([0, 0, 0], [1.0, 0, 0])


def test_base_correction_from_identified_joint1(truth, identified):
    """The correction from the measured a1 takes F0 to the true axis-1 frame's z and plane."""
    _, diag = identified
    P, D = (v[0] for v in joint_axes(truth, ZERO))
    T_base_new = invert_transform(diag.base_correction)
    assert np.allclose(T_base_new[:3, 2], D[0], atol=1e-9)
    assert abs(T_base_new[2, 3]) < 1e-12 and line_distance(P[0], D[0], T_base_new[:3, 3]) < 1e-9


def test_circle_sweeps_follow_the_c_trajectory_protocol():
    sweeps = circle_sweeps(NOMINAL, Q_HOLD)  # 10 % speed, 240 Hz
    j1 = sweeps[0]
    assert len(j1) == int(np.ceil((2 * 2.8973 - 0.2) / 0.2175 * 240)) + 1
    assert np.allclose(j1[:, 1:], Q_HOLD[1:]) and j1[0, 0] == pytest.approx(-2.7973)
