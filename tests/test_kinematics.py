"""Kinematics core against independent truth: explicit 4×4 products, published tables,
finite differences, exact round trips."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from cobot_calib.kinematics import (convert, dh_from_axes, dh_transform, fk, frame_jacobian, frames,
                                 identification_jacobian, joint_axes, model_from_axes,
                                 point_jacobian, pose_error, pose_errors, to_modified, to_standard,
                                 tool_points)
from cobot_calib.io.models import load_model
from strategies import robot_models

seeds = st.integers(0, 2**32 - 1)


# the elementary transforms, written here independently of cobot_calib.kinematics.dh
def Rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def Rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def Tx(x):
    T = np.eye(4)
    T[0, 3] = x
    return T


def Tz(z):
    T = np.eye(4)
    T[2, 3] = z
    return T


def reference_link(convention, a, alpha, d, theta):
    """[2.17]: Rz(θ) Tz(d) Tx(a) Rx(α); [1.1]: Rx(α) Tx(a) Rz(θ) Tz(d) — explicit 4x4 products."""
    if convention == "standard_dh":
        return Rz(theta) @ Tz(d) @ Tx(a) @ Rx(alpha)
    return Rx(alpha) @ Tx(a) @ Rz(theta) @ Tz(d)


def reference_fk(model, q):
    """FK by explicit 4x4 products of [2.17] / [1.1], one sample at a time (the slow truth)."""
    out = []
    for qs in np.atleast_2d(q):
        T = model.T_world_base.copy()
        for i in range(model.n_joints):
            pr = model.joint_types[i] == "prismatic"
            T = T @ reference_link(model.convention, model.a[i], model.alpha[i],
                                   model.d[i] + (qs[i] if pr else 0.0),
                                   model.theta[i] + (0.0 if pr else qs[i]))
        out.append(T @ model.T_last_tool)
    return np.array(out)


# ------------------------------------------------------------------ published robots
def test_panda_matches_craig_table_and_flange_at_zero():
    std, craig = load_model("panda"), load_model("panda_craig")
    assert std.convention == "standard_dh" and craig.convention == "modified_dh"
    q = std.random_configurations(1000, rng=0)
    assert np.abs(fk(std, q) - fk(craig, q)).max() <= 1e-12
    assert np.allclose(fk(std, np.zeros(7))[0, :3, 3], [0.088, 0.0, 0.926], atol=1e-12)
    assert np.allclose(tool_points(craig, np.zeros(7))[0], [0.088, 0.0, 0.926], atol=1e-12)


def test_aubo_flange_at_zero():
    aubo = load_model("aubo_i5")
    assert aubo.n_joints == 6 and aubo.convention == "modified_dh"
    assert np.allclose(fk(aubo, np.zeros(6))[0, :3, 3], [0.0, -0.2155, 1.0085], atol=1e-12)
    assert np.allclose(aubo.q_max, np.radians(175))


def test_panda_limits_from_method():
    p = load_model("panda")
    assert p.q_min[3] == -3.0718 and p.q_max[5] == 3.7525
    assert np.allclose(p.v_max, [2.175] * 4 + [2.61] * 3)


# ------------------------------------------------------------------ FK
@settings(max_examples=40, deadline=None)
@given(model=robot_models(), seed=seeds)
def test_batched_fk_equals_explicit_products(model, seed):
    q = model.random_configurations(20, rng=seed)
    assert np.abs(fk(model, q) - reference_fk(model, q)).max() < 1e-12
    T_last = reference_fk(model.replace(T_last_tool=np.eye(4)), q)
    pts = tool_points(model, q).reshape(20, -1, 3)
    expected = np.einsum("nij,kj->nki", T_last[:, :3, :3], model.tool_points) + T_last[:, None, :3, 3]
    assert np.abs(pts - expected).max() < 1e-12


def test_fk_large_batches_cross_block_boundaries():
    m = load_model("panda")
    q = m.random_configurations(20000, rng=1)
    T = fk(m, q)
    assert T.shape == (20000, 4, 4)
    idx = [0, 8191, 8192, 16383, 16384, 19999]
    assert np.abs(T[idx] - reference_fk(m, q[idx])).max() < 1e-12
    fr = frames(m, q)
    assert np.abs(fr.o[-1][idx] - T[idx, :3, 3]).max() < 1e-12


@settings(max_examples=40, deadline=None)
@given(seed=seeds, convention=st.sampled_from(["standard_dh", "modified_dh"]), prismatic=st.booleans())
def test_dh_transform_batched_equals_the_explicit_products(seed, convention, prismatic):
    rng = np.random.default_rng(seed)
    a, d = rng.uniform(-1, 1, (2, 5))
    alpha, theta, q = rng.uniform(-4, 4, (3, 5))
    T = dh_transform(convention, a, alpha, d, theta, q=q, prismatic=prismatic)
    assert T.shape == (5, 4, 4)
    for i in range(5):
        ref = reference_link(convention, a[i], alpha[i], d[i] + (q[i] if prismatic else 0.0),
                             theta[i] + (0.0 if prismatic else q[i]))
        assert np.abs(T[i] - ref).max() < 1e-14
    # scalars give one 4x4; broadcasting a scalar parameter against an array
    assert dh_transform(convention, a[0], alpha[0], d[0], theta[0]).shape == (4, 4)
    assert np.array_equal(dh_transform(convention, a[0], alpha[0], d[0], theta)[3],
                          dh_transform(convention, a[0], alpha[0], d[0], theta[3]))


def test_fk_is_the_product_of_dh_transforms_bit_for_bit():
    """One link transform for everything: FK composes exactly what dh_transform returns (the
    AUBO IK and the URDF export use the latter)."""
    for name in ("panda", "panda_craig", "aubo_i5"):
        m = load_model(name)
        q = m.random_configurations(50, rng=3)
        T = np.broadcast_to(m.T_world_base, (50, 4, 4))
        for i in range(m.n_joints):
            T = T @ dh_transform(m.convention, m.a[i], m.alpha[i], m.d[i], m.theta[i] + q[:, i])
        assert np.abs(fk(m, q) - T @ m.T_last_tool).max() < 1e-14


def test_fk_rejects_wrong_joint_count():
    with pytest.raises(ValueError, match=r"\(N, 7\)"):
        fk(load_model("panda"), np.zeros((3, 6)))


# ------------------------------------------------------------------ Jacobians
def numeric_point_jacobian(model, q, k, h=1e-6):
    cols = []
    for j in range(model.n_joints):
        dq = np.zeros(model.n_joints)
        dq[j] = h
        a = tool_points(model, q + dq).reshape(len(q), -1, 3)[:, k]
        b = tool_points(model, q - dq).reshape(len(q), -1, 3)[:, k]
        cols.append((a - b) / (2 * h))
    return np.stack(cols, axis=-1)


@settings(max_examples=40, deadline=None)
@given(model=robot_models(), seed=seeds)
def test_point_jacobian_matches_finite_differences(model, seed):
    q = model.random_configurations(5, rng=seed)
    k = model.n_tool_points - 1
    J = point_jacobian(model, q, point_index=k)
    assert J.shape == (5, 3, model.n_joints)
    assert np.abs(J - numeric_point_jacobian(model, q, k)).max() < 1e-7


@settings(max_examples=30, deadline=None)
@given(model=robot_models(), seed=seeds)
def test_frame_jacobian_matches_finite_differences(model, seed):
    q = model.random_configurations(4, rng=seed)
    J = frame_jacobian(model, q)
    h = 1e-6
    for j in range(model.n_joints):
        dq = np.zeros(model.n_joints)
        dq[j] = h
        Tp, Tm = fk(model, q + dq), fk(model, q - dq)
        v = (Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * h)
        w = Rotation.from_matrix(Tp[:, :3, :3] @ np.swapaxes(Tm[:, :3, :3], 1, 2)).as_rotvec() / (2 * h)
        assert np.abs(J[:, :3, j] - v).max() < 1e-7
        assert np.abs(J[:, 3:, j] - w).max() < 1e-7


@settings(max_examples=40, deadline=None)
@given(model=robot_models(), seed=seeds)
def test_identification_jacobian_matches_finite_differences(model, seed):
    q = model.random_configurations(4, rng=seed)
    p, J = identification_jacobian(model, q)
    x = model.parameter_vector()
    assert J.shape == (4, model.n_tool_points, 3, len(x)) == (4, model.n_tool_points, 3, len(model.parameter_names()))
    assert np.abs(p - tool_points(model, q).reshape(p.shape)).max() < 1e-12
    h = 1e-6
    for j in range(len(x)):
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        num = (tool_points(model.with_parameter_vector(xp), q).reshape(p.shape)
               - tool_points(model.with_parameter_vector(xm), q).reshape(p.shape)) / (2 * h)
        assert np.abs(J[..., j] - num).max() < 1e-7, model.parameter_names()[j]


# ------------------------------------------------------------------ model object
def test_model_is_immutable_and_updates_return_new_models():
    m = load_model("panda")
    with pytest.raises(ValueError):
        m.a[0] = 1.0
    m2 = m.with_parameters({"d1": 0.34, "tool1_z": 0.1})
    assert m.d[0] == 0.333 and m2.d[0] == 0.34 and m2.tool_points[0, 2] == 0.1
    with pytest.raises(KeyError, match="unknown parameter"):
        m.with_parameters({"d9": 0.0})
    assert np.allclose(m.with_parameter_vector(m.parameter_vector()).T_world_base, m.T_world_base)


# ------------------------------------------------------------------ conversions
@settings(max_examples=40, deadline=None)
@given(model=robot_models(), seed=seeds)
def test_standard_modified_round_trip_same_fk(model, seed):
    q = model.random_configurations(10, rng=seed)
    other = to_modified(model) if model.convention == "standard_dh" else to_standard(model)
    assert other.convention != model.convention
    assert np.abs(fk(other, q) - fk(model, q)).max() < 1e-12
    assert np.abs(tool_points(other, q) - tool_points(model, q)).max() < 1e-12
    back = convert(other, model.convention)
    assert np.abs(fk(back, q) - fk(model, q)).max() < 1e-12


# ------------------------------------------------------------------ axes -> DH (eq. 2.1-2.5)
@settings(max_examples=60, deadline=None)
@given(model=robot_models(conventions=("standard_dh",), max_tool_points=1), seed=seeds)
def test_axes_to_dh_round_trip(model, seed):
    """Axes at q = 0 → DH → same FK everywhere, same axes, and — with the model's own frames
    as hints — the same parameters (when no consecutive axes are parallel)."""
    zero = np.zeros(model.n_joints)
    pts, dirs = joint_axes(model, zero)
    fr = frames(model, zero)
    new, res = model_from_axes(model, pts[0], dirs[0], fk(model, zero)[0],
                               T_world_ref=model.T_world_base, x_hints=fr.x[:, 0],
                               tool_points_world=tool_points(model, zero))
    q = model.random_configurations(50, rng=seed)
    assert np.abs(fk(new, q) - fk(model, q)).max() < 1e-9
    assert np.abs(tool_points(new, q) - tool_points(model, q)).max() < 1e-9
    p2, d2 = joint_axes(new, zero)
    assert np.allclose(d2, dirs, atol=1e-9)
    assert np.abs(np.cross(p2 - pts, dirs)).max() < 1e-9  # same lines
    if not res.degenerate:
        # representation fixed by the hints: identical DH rows 1..n-1; row n also when the tool
        # frame is frame n itself (otherwise frame n is re-chosen on the tool's z line, eq. 2.5)
        flange = model.replace(T_last_tool=np.eye(4))
        again, _ = model_from_axes(flange, pts[0], dirs[0], fk(flange, zero)[0],
                                   T_world_ref=model.T_world_base, x_hints=fr.x[:, 0])
        for m2, rows in ((new, slice(0, -1)), (again, slice(None))):
            assert np.allclose(m2.a[rows], model.a[rows], atol=1e-9)
            assert np.allclose(m2.d[rows], model.d[rows], atol=1e-9)
            assert np.allclose(np.cos(m2.alpha[rows] - model.alpha[rows]), 1, atol=1e-12)
            assert np.allclose(np.cos(m2.theta[rows] - model.theta[rows]), 1, atol=1e-12)


def test_axes_to_dh_reproduces_panda_table():
    panda = load_model("panda")
    zero = np.zeros(7)
    pts, dirs = joint_axes(panda, zero)
    res = dh_from_axes(pts[0], dirs[0], fk(panda, zero)[0], x_hints=frames(panda, zero).x[:, 0])
    assert res.degenerate == []
    assert np.allclose(res.a, panda.a, atol=1e-12) and np.allclose(res.d, panda.d, atol=1e-12)
    assert np.allclose(res.alpha, panda.alpha, atol=1e-12) and np.allclose(res.theta, 0, atol=1e-12)
    assert np.allclose(res.T_world_base, np.eye(4), atol=1e-12)
    assert np.allclose(res.T_last_tool, np.eye(4), atol=1e-12)


def test_axes_to_dh_flags_parallel_axes():
    aubo = to_standard(load_model("aubo_i5"))  # axes 2, 3, 4 are parallel
    zero = np.zeros(6)
    pts, dirs = joint_axes(aubo, zero)
    res = dh_from_axes(pts[0], dirs[0], fk(aubo, zero)[0])
    assert res.kinds[1] == "parallel" and res.kinds[2] == "parallel"
    assert 2 in res.degenerate and 3 in res.degenerate
    new = aubo.replace(a=res.a, alpha=res.alpha, d=res.d, theta=res.theta,
                       T_world_base=res.T_world_base, T_last_tool=res.T_last_tool)
    q = aubo.random_configurations(100, rng=2)
    assert np.abs(fk(new, q) - fk(aubo, q)).max() < 1e-9


# ------------------------------------------------------------------ pose errors [4.3, 4.4]
@settings(max_examples=60, deadline=None)
@given(seed=seeds, angle=st.one_of(st.floats(0.0, 3.1), st.floats(1e-12, 1e-6)))
def test_pose_error_recovers_a_known_rotation_vector_and_offset(seed, angle):
    """T̂ = (δR R, p + δp) with δR = exp([ω]x) of a known rotation vector: e_R = ω exactly
    (world frame, [4.4]) — also for tiny angles, where acos of the trace would lose them."""
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    w = angle * axis
    R = Rotation.random(random_state=seed % 2**32).as_matrix()
    p, dp = rng.normal(size=3), rng.normal(size=3)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    T_hat = np.eye(4)
    T_hat[:3, :3], T_hat[:3, 3] = Rotation.from_rotvec(w).as_matrix() @ R, p + dp
    e_p, e_R = pose_error(T_hat, T)
    np.testing.assert_allclose(e_p, dp, atol=1e-15 * (1 + np.abs(p).max()) * 4)
    np.testing.assert_allclose(e_R, w, atol=2e-15)
    n_p, n_R = pose_errors(T_hat[None], T[None])
    assert n_p.shape == n_R.shape == (1,)
    assert n_R[0] == pytest.approx(angle, abs=2e-15)


@settings(max_examples=60, deadline=None)
@given(seed=seeds)
def test_pose_errors_are_the_norms_of_pose_error(seed):
    """The sizes use the chord formula for the angle: the same as ‖log(R̂Rᵀ)‖ for every pair,
    near 0, in between and near π."""
    rng = np.random.default_rng(seed)
    R = Rotation.random(50, random_state=seed % 2**32).as_matrix()
    angles = np.concatenate([10.0 ** rng.uniform(-12, -3, 20), rng.uniform(0, np.pi, 20),
                             np.pi - 10.0 ** rng.uniform(-6, -1, 10)])
    w = angles[:, None] * Rotation.random(50, random_state=(seed + 7) % 2**32).as_rotvec() / \
        np.linalg.norm(Rotation.random(50, random_state=(seed + 7) % 2**32).as_rotvec(), axis=1)[:, None]
    T = np.tile(np.eye(4), (50, 1, 1))
    T[:, :3, :3], T[:, :3, 3] = R, rng.normal(size=(50, 3))
    T_hat = T.copy()
    T_hat[:, :3, :3] = Rotation.from_rotvec(w).as_matrix() @ R
    e_p, e_R = pose_error(T_hat, T)
    n_p, n_R = pose_errors(T_hat, T)
    np.testing.assert_allclose(n_p, np.linalg.norm(e_p, axis=1), atol=0)
    np.testing.assert_allclose(n_R, np.linalg.norm(e_R, axis=1), rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(n_R, angles, rtol=1e-9, atol=1e-15)


def test_pose_errors_broadcast_and_nan():
    m = load_model("aubo_i5")
    q = m.random_configurations(7, rng=2)
    T = fk(m, q)
    e_p, e_R = pose_errors(T, T[0])                        # (7,) against one pose
    assert e_p.shape == e_R.shape == (7,) and e_p[0] == 0.0 and e_R[0] == 0.0
    assert (e_p[1:] > 0).all() and (e_R[1:] > 0).all() and (e_R <= np.pi).all()
    bad = T.copy()
    bad[3] = np.nan
    e_p, e_R = pose_errors(bad, T)
    assert np.isnan(e_p[3]) and np.isnan(e_R[3]) and np.isfinite(np.delete(e_R, 3)).all()
