"""Closed-form AUBO-i5 IK [1.10–1.11] against forward kinematics (the truth)."""
import time

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from cobot_calib.geometry import make_transform, wrap_angle
from cobot_calib.kinematics import fk, pose_errors
from cobot_calib.io.models import load_model
from cobot_calib.kinematics.ik_aubo import (_into_limits, check_structure, equivalent_near, follow_path, ik,
                                         nearest_solution, singularity_measures)

AUBO = load_model("aubo_i5")


def generating_distance(res, q):
    """Per pose: smallest wrapped max-abs joint difference between q and a valid solution."""
    d = np.abs(wrap_angle(res.q - q[:, None, :])).max(axis=-1)
    return np.where(res.valid, d, np.inf).min(axis=1)


def assert_solutions_reproduce(model, res, T, tol=1e-9):
    """Recompute FK of every returned solution (not trusting res.pos_err)."""
    idx = np.nonzero(res.valid)
    pos, rot = pose_errors(fk(model, res.q[idx]), T[idx[0]])
    assert pos.max() <= tol and rot.max() <= tol
    assert model.within_limits(res.q[idx]).all()


def test_10000_random_poses_all_solutions_exact_and_generator_found():
    q = AUBO.random_configurations(10_000, rng=7)
    T = fk(AUBO, q)
    t0 = time.perf_counter()
    res = ik(AUBO, T, tol=1e-6)          # accept loosely, then demand 1e-9 below
    elapsed = time.perf_counter() - t0
    assert_solutions_reproduce(AUBO, res, T, tol=1e-9)
    assert generating_distance(res, q).max() < 1e-7
    assert res.n_solutions.max() == 8 and res.n_solutions.min() >= 1
    assert elapsed < 3.0, f"IK of 10 000 poses took {elapsed:.2f} s"


def test_default_tolerance_keeps_the_generator():
    q = AUBO.random_configurations(2000, rng=8)
    res = ik(AUBO, fk(AUBO, q))
    assert generating_distance(res, q).max() < 1e-7


def test_thesis_eq_1_10_gives_q1_as_written():
    """[1.10–1.11] with A1 = d6·a_y − p_y, B1 = d6·a_x − p_x holds for this table."""
    q = AUBO.random_configurations(500, rng=3)
    T = fk(AUBO, q)
    p, a = T[:, :3, 3], T[:, :3, 2]
    d2, d6 = AUBO.d[1], AUBO.d[5]
    A1, B1 = d6 * a[:, 1] - p[:, 1], d6 * a[:, 0] - p[:, 0]
    R1 = np.sqrt(A1 ** 2 + B1 ** 2 - d2 ** 2)
    cand = np.stack([np.arctan2(A1, B1) - np.arctan2(d2, s * R1) for s in (1, -1)], axis=1)
    assert np.abs(wrap_angle(cand - q[:, :1])).min(axis=1).max() < 1e-9


def aubo_variant(seed):
    """AUBO-type chain with perturbed lengths / offsets, a base pose and a tool."""
    rng = np.random.default_rng(seed)
    d = AUBO.d * rng.uniform(0.7, 1.3, 6)
    a = AUBO.a * rng.uniform(0.7, 1.3, 6)
    theta = AUBO.theta + rng.uniform(-0.3, 0.3, 6)
    base = make_transform(Rotation.random(random_state=seed).as_matrix(), rng.uniform(-1, 1, 3))
    tool = make_transform(Rotation.random(random_state=seed + 1).as_matrix(), rng.uniform(-0.1, 0.1, 3))
    return AUBO.replace(a=a, d=d, theta=theta, T_world_base=base, T_last_tool=tool)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2 ** 31 - 1))
@example(560533)        # pose 14 is wrist-singular (|sin θ5| = 1e-7): q4, q6 not recoverable alone
def test_property_variants_with_base_and_tool(seed):
    model = aubo_variant(seed)
    q = model.random_configurations(50, rng=seed)
    T = fk(model, q)
    res = ik(model, T)
    assert_solutions_reproduce(model, res, T)
    # a degenerate draw: in the reported wrist-singular zone only q4 + q6 is defined and q6 is
    # the given q6_singular (default 0), so the generator is found only when given its q6
    singular = res.wrist_singular.any(axis=1)
    assert generating_distance(res, q)[~singular].max() < 1e-7
    if singular.any():
        again = ik(model, T[singular], q6_singular=q[singular, 5])
        assert_solutions_reproduce(model, again, T[singular])
        assert generating_distance(again, q[singular]).max() < 1e-7


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-3.05, 3.05), min_size=6, max_size=6))
def test_property_any_configuration_is_recovered(qs):
    q = np.array(qs)[None]
    T = fk(AUBO, q)
    res = ik(AUBO, T, q6_singular=q[0, 5])
    assert_solutions_reproduce(AUBO, res, T)
    # near the wrist singularity (sin q5 -> 0) q4 and q6 are ill-conditioned: the joint error
    # of an exact pose grows like eps / sin(q5)^2 (seen: 2e-6 rad at q5 = 6e-5), so the strict
    # joint-space check applies away from it; the pose check above applies everywhere
    if res.wrist_singular[0].any():
        return   # in the reported singular zone only q4 + q6 is defined: the pose check above is the test
    # close to it q4 and q6 are ill-conditioned: the joint error of an exact pose grows like
    # eps / sin(q5)^2, so the tolerance does too
    assert generating_distance(res, q)[0] < max(1e-6, 1e-13 / np.sin(q[0, 4]) ** 2)


def test_wrist_singularity_reported_and_q6_chosen():
    q = np.array([[0.3, -0.4, 1.2, 0.5, 0.0, 0.7]])     # θ5 = q5 = 0: z6 ∥ z4
    T = fk(AUBO, q)
    res = ik(AUBO, T, q6_singular=0.7)
    assert res.wrist_singular[0][res.valid[0]].all()
    assert generating_distance(res, q)[0] < 1e-9
    other = ik(AUBO, T, q6_singular=-1.0)                 # any q6 works; joint 4 compensates
    assert other.reachable[0]
    assert_solutions_reproduce(AUBO, other, T)
    assert np.allclose(other.q[0][other.valid[0]][:, 5], -1.0)


def test_elbow_full_stretch_reported():
    q = np.array([[0.2, 0.3, 0.0, 0.4, 1.0, 0.5]])       # θ3 = 0: arm straight
    res = ik(AUBO, fk(AUBO, q))
    assert res.elbow_singular[0][res.valid[0]].any()
    assert generating_distance(res, q)[0] < 1e-6
    assert singularity_measures(AUBO, q)["sin3"][0] < 1e-12


def test_shoulder_singularity_reported():
    d2, d6 = AUBO.d[1], AUBO.d[5]
    T = make_transform(np.diag([1.0, -1.0, -1.0]), [-d2, 0.0, 0.45 - d6])   # wrist centre at radius d2
    res = ik(AUBO, T)
    assert res.shoulder_singular[0] and res.reachable[0]
    assert_solutions_reproduce(AUBO, res, T[None])


def test_unreachable_pose_gives_no_solution_without_warnings():
    T = make_transform(np.eye(3), [2.0, 0.0, 0.3])
    with np.errstate(all="raise"):
        res = ik(AUBO, T)
    assert not res.reachable[0] and res.n_solutions[0] == 0


def test_structure_check_rejects_other_chains():
    with pytest.raises(ValueError, match="6R modified-DH"):
        check_structure(load_model("panda"))
    with pytest.raises(ValueError, match="not an AUBO"):
        check_structure(AUBO.replace(alpha=AUBO.alpha + 0.1))


def test_into_limits_at_half_turns():
    """The caller of wrap_angle in the IK: every angle goes to its representative inside the
    limits (the lowest one), and where none is inside the wrapped value — in [−π, π), so ±π
    both give −π — is outside, hence rejected."""
    wide = AUBO.replace(q_min=np.full(6, -np.pi), q_max=np.full(6, np.pi))
    q = np.array([[np.pi, -np.pi, 3 * np.pi, -3 * np.pi, np.nextafter(-np.pi, -4.0), 7.0]])
    out = _into_limits(q, wide)
    assert wide.within_limits(out).all()
    np.testing.assert_allclose(np.exp(1j * out), np.exp(1j * q), atol=1e-14)   # same angles mod 2π
    assert (out[0, :4] == -np.pi).all()                   # the lowest representative of a half turn
    narrow = _into_limits(q, AUBO)                          # ±175°: a half turn has no representative
    assert (narrow[0, :5] == -np.pi).all() and not AUBO.within_limits(narrow).any()
    # a configuration with half turns in wide limits is found by the IK, at −π
    qs = np.array([-np.pi, -0.4, 1.2, 0.5, 1.0, -np.pi])
    res = ik(wide, fk(wide, qs))
    assert generating_distance(res, qs[None]).max() < 1e-7


def test_equivalent_near_wraps_within_limits():
    lo, hi = np.full(1, -2 * np.pi), np.full(1, 2 * np.pi)
    assert np.isclose(equivalent_near(np.array([3.0]), np.array([-3.0]), lo, hi)[0], 3.0 - 2 * np.pi)
    narrow = np.full(1, np.radians(175))
    assert np.isclose(equivalent_near(np.array([3.0]), np.array([-3.0]), -narrow, narrow)[0], 3.0)
    assert np.isnan(equivalent_near(np.array([3.1]), np.array([0.0]), -narrow, narrow)[0])


def test_nearest_solution_and_continuous_following():
    q0 = np.array([0.3, -0.4, 1.2, 0.5, 1.0, 0.7])
    path = q0 + np.linspace(0, 0.2, 30)[:, None] * np.array([1, -1, 0.5, 0.3, -0.2, 0.4])
    res = ik(AUBO, fk(AUBO, path))
    k, q, dist = nearest_solution(res.q[0], res.valid[0], q0 + 0.01, AUBO)
    assert np.allclose(q, q0, atol=1e-9) and dist == pytest.approx(np.sqrt(6) * 0.01, rel=1e-6)
    followed, branch, fail = follow_path(res, q0, AUBO)
    assert fail == -1 and len(set(branch)) == 1
    assert np.allclose(followed, path, atol=1e-9)
    weights = np.array([1, 1, 1, 0, 0, 0.0])
    _, qw, _ = nearest_solution(res.q[0], res.valid[0], q0, AUBO, weights)
    assert np.allclose(qw[:3], q0[:3], atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2 ** 31 - 1), st.floats(-11.0, -3.0))
@example(0, -7.0)          # |sin θ5| = 1e-7: inside the reported singular zone, not exactly singular
def test_near_wrist_singular_poses_keep_a_valid_branch(seed, log_s5):
    """Poses with |sin θ5| between 1e-11 and 1e-3 (reported wrist-singular below 1e-6) still have
    a valid branch that reproduces them: q_6 comes from the closed form unless sin θ5 vanishes to
    round-off (before, 5–9 % of the poses with |sin θ5| in 1e-10…1e-6 had none)."""
    rng = np.random.default_rng(seed)
    q = AUBO.random_configurations(20, rng=seed)
    q[:, 4] = rng.choice([-1.0, 1.0], 20) * 10.0 ** log_s5 - AUBO.theta[4]
    q = np.clip(q, AUBO.q_min, AUBO.q_max)
    T = fk(AUBO, q)
    res = ik(AUBO, T)
    assert res.valid.any(axis=1).all(), np.flatnonzero(~res.valid.any(axis=1))
    assert_solutions_reproduce(AUBO, res, T)
    if 10.0 ** log_s5 < 0.9e-6:                      # still reported as wrist singular
        assert res.wrist_singular.any(axis=1).all()
