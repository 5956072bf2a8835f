"""General DLS / LM inverse kinematics (cobot_calib.kinematics.ik) against independent truths:
forward kinematics of the solution, configurations known to reach the target, the first-order
condition of the solution nearest to the seed, analytic planar arms at their limits."""
import numpy as np

from synthetic import dh_perturbed, rotation_between
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from cobot_calib.io.models import load_model
from cobot_calib.io.urdf import model_from_urdf
from cobot_calib.kinematics import RobotModel, fk, point_jacobian, tool_points
from cobot_calib.kinematics.ik import (aubo_like, correct_program, pose_residuals, solve_ik,
                                    targets_to_world, tool_pose)
from cobot_calib.kinematics.ik_aubo import check_structure
from strategies import robot_models

TCP = [[0.0, 0.0, 0.1034]]


def perturbed(model, seed, scale=1e-3):
    return dh_perturbed(model, seed, scale)



def pose_jacobian(model, q):
    """(N, 6, n): rows ∂p/∂q of tool point 1 and the angular rows (independent of the point)."""
    from cobot_calib.kinematics import frame_jacobian
    return np.concatenate([point_jacobian(model, q), frame_jacobian(model, q)[:, 3:]], axis=1)


def sigma_min(model, q):
    return np.linalg.svd(pose_jacobian(model, q), compute_uv=False)[:, -1]


@pytest.fixture(scope="module")
def panda_pair():
    nominal = load_model("panda").with_tool_points(TCP)
    return nominal, perturbed(nominal, 0)


def test_panda_full_pose_targets_are_reached_and_seed_nearest(panda_pair):
    _, cal = panda_pair
    rng = np.random.default_rng(1)
    q_true = cal.random_configurations(300, rng=2, margin=0.1)
    T = fk(cal, q_true)
    p = tool_points(cal, q_true)
    seed = q_true + rng.normal(0, 0.03, q_true.shape)
    r = solve_ik(cal, p, T[:, :3, :3], seed)
    assert r.solved.all()
    # independent check: the calibrated FK of the answer is the target
    assert np.abs(tool_points(cal, r.q) - p).max() < 1e-6
    assert rotation_between(fk(cal, r.q)[:, :3, :3], T[:, :3, :3]).max() < 1e-5
    assert cal.within_limits(r.q).all()
    # 7 joints, 6-D task: away from singularities (where the nearest solution is ill-posed:
    # filtered) the answer is no farther from the seed than the truth, which reaches the
    # target too …
    well = sigma_min(cal, q_true) > 0.02
    assert well.mean() > 0.8
    d_sol = np.linalg.norm(r.q - seed, axis=1)
    d_true = np.linalg.norm(q_true - seed, axis=1)
    assert (d_sol[well] <= d_true[well] + 1e-9).all()
    # … and satisfies the first-order condition of the nearest solution: q − seed ⊥ null(J)
    null = np.linalg.svd(pose_jacobian(cal, r.q))[2][:, -1]          # (N, 7)
    proj = np.abs(np.einsum("ni,ni->n", null, r.q - seed))
    assert proj[well].max() < 1e-7


def test_position_only_targets_redundant_stay_nearest(panda_pair):
    _, cal = panda_pair
    q_true = cal.random_configurations(200, rng=5, margin=0.1)
    p = tool_points(cal, q_true)
    seed = q_true + np.random.default_rng(6).normal(0, 0.03, q_true.shape)
    r = solve_ik(cal, p, None, seed)
    assert r.solved.all() and np.isnan(r.rot_residual).all()
    assert np.abs(tool_points(cal, r.q) - p).max() < 1e-6
    assert (np.linalg.norm(r.q - seed, axis=1) <= np.linalg.norm(q_true - seed, axis=1) + 1e-9).all()
    _, _, Vt = np.linalg.svd(point_jacobian(cal, r.q))
    null = Vt[:, 3:]                                      # (N, 4, 7): the 4-D null space
    assert np.abs(np.einsum("nki,ni->nk", null, r.q - seed)).max() < 1e-7


def test_unseeded_targets_and_frames(panda_pair):
    _, cal = panda_pair
    cal = cal.replace(T_world_base=np.array([[0, -1, 0, 0.3], [1, 0, 0, -0.2], [0, 0, 1, 0.5], [0, 0, 0, 1.0]]))
    q_true = cal.random_configurations(100, rng=7, margin=0.2)
    T = fk(cal, q_true)
    p = tool_points(cal, q_true)
    r = solve_ik(cal, p, T[:, :3, :3])                    # no seed: middle of the ranges + restarts
    assert r.solved.all()
    assert np.abs(tool_points(cal, r.q) - p).max() < 1e-6
    # the same targets in the base frame
    Tinv = np.linalg.inv(cal.T_world_base)
    pb, Rb = p @ Tinv[:3, :3].T + Tinv[:3, 3], Tinv[:3, :3] @ T[:, :3, :3]
    pw, Rw = targets_to_world(cal, pb, Rb, "base")
    assert np.abs(pw - p).max() < 1e-12 and np.abs(Rw - T[:, :3, :3]).max() < 1e-12
    rb = solve_ik(cal, pb, Rb, q_true, frame="base")
    assert rb.solved.all() and np.abs(tool_points(cal, rb.q) - p).max() < 1e-6


def test_fixture_chain_with_prismatic_and_continuous_joints():
    m = model_from_urdf("tests/fixtures/small_arm.urdf", "root", "tip")
    cal = perturbed(m, 3, 2e-3)
    q_true = cal.random_configurations(200, rng=8, margin=0.05)
    T = fk(cal, q_true)
    p = tool_points(cal, q_true)
    seed = np.clip(q_true + np.random.default_rng(9).normal(0, 0.02, q_true.shape), cal.q_min, cal.q_max)
    r = solve_ik(cal, p, T[:, :3, :3], seed)
    assert r.solved.mean() > 0.98                   # a few may sit at a singular pose
    ok = r.solved
    assert np.abs(tool_points(cal, r.q[ok]) - p[ok]).max() < 1e-6
    assert rotation_between(fk(cal, r.q[ok])[:, :3, :3], T[ok, :3, :3]).max() < 1e-5
    pe, re = pose_residuals(cal, r.q, p, T[:, :3, :3])
    assert np.allclose(pe, r.pos_residual, atol=1e-12) and np.allclose(re, r.rot_residual, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(model=robot_models(min_joints=3, max_joints=7), seed=st.integers(0, 2**31))
def test_random_chains_reach_reachable_targets(model, seed):
    """Any chain (prismatic joints included), position targets known to be reachable within
    the limits, a seed 0.02 rad/m off: solved, within limits, FK reaches the target."""
    rng = np.random.default_rng(seed)
    q_true = model.random_configurations(1, rng, margin=0.05)
    J = point_jacobian(model, q_true)[0]
    # degenerate draws (singular at the truth: the target sits on a workspace fold) are filtered
    assume(np.linalg.svd(J, compute_uv=False)[-1] > 0.05)
    p = tool_points(model, q_true).reshape(1, -1, 3)[:, 0]
    seed_q = np.clip(q_true + rng.normal(0, 0.02, q_true.shape), model.q_min, model.q_max)
    r = solve_ik(model, p, None, seed_q, restarts=0)
    assert r.solved.all()
    assert model.within_limits(r.q).all()
    got = tool_points(model, r.q).reshape(1, -1, 3)[:, 0]
    assert np.abs(got - p).max() < 1e-6


def planar(limits2=(-3.0, 3.0), n=2):
    lengths = [0.5, 0.4, 0.3][:n]
    return RobotModel(name="planar", convention="standard_dh", joint_names=[f"j{i + 1}" for i in range(n)],
                      joint_types=["revolute"] * n, a=lengths, alpha=[0] * n, d=[0] * n, theta=[0] * n,
                      q_min=[-3.0] + [limits2[0]] * (n - 1), q_max=[3.0] + [limits2[1]] * (n - 1))


def planar_point(q, l1=0.5, l2=0.4):
    return np.array([l1 * np.cos(q[0]) + l2 * np.cos(q[0] + q[1]), l1 * np.sin(q[0]) + l2 * np.sin(q[0] + q[1]), 0.0])


def test_joint_limits_are_respected_analytic_planar_arm():
    m = planar(limits2=(0.1, 1.0))
    # both elbow solutions (q2 = ±1.5) are outside [0.1, 1.0]: not solved, never out of limits
    r = solve_ik(m, planar_point([0.3, 1.5]), None, [0.3, 0.5])
    assert not r.solved[0] and m.within_limits(r.q).all() and r.pos_residual[0] > 1e-3
    # the solution on the limit itself (q2 = 1.0): reached, from a seed on the other side
    r = solve_ik(m, planar_point([0.3, 1.0]), None, [-0.5, 0.2])
    assert r.solved[0]
    assert np.abs(r.q[0] - [0.3, 1.0]).max() < 1e-6
    # a seed outside the limits is clamped; the inside solution q2 = 0.6 is found
    r = solve_ik(m, planar_point([-1.0, 0.6]), None, [-1.0, 2.5])
    assert r.solved[0] and np.abs(r.q[0] - [-1.0, 0.6]).max() < 1e-6


def nearest_3r_brute_force(m, target, ref, n=20001):
    """The solution of a planar 3R position task nearest to ``ref`` within the limits, by
    sweeping q3 over its range and solving the 2R sub-chain in closed form (both elbows)."""
    l1, l2, l3 = m.a
    q3 = np.linspace(m.q_min[2], m.q_max[2], n)
    best, best_d = None, np.inf
    for s in (1.0, -1.0):
        # joint 2's link plus link 3 is one rigid link of length L at angle φ from link 2
        L = np.hypot(l2 + l3 * np.cos(q3), l3 * np.sin(q3))
        phi = np.arctan2(l3 * np.sin(q3), l2 + l3 * np.cos(q3))
        c = (target[0] ** 2 + target[1] ** 2 - l1 ** 2 - L ** 2) / (2 * l1 * L)
        ok = np.abs(c) <= 1
        b = s * np.arccos(np.clip(c, -1, 1))                    # angle of the virtual link
        q1 = np.arctan2(target[1], target[0]) - np.arctan2(L * np.sin(b), l1 + L * np.cos(b))
        q = np.column_stack([q1, b - phi, q3])
        ok &= m.within_limits(q)
        d = np.where(ok, np.linalg.norm(q - ref, axis=1), np.inf)
        k = int(np.argmin(d))
        if d[k] < best_d:
            best, best_d = q[k], d[k]
    return best


@pytest.mark.parametrize("ref", [[0.0, 0.0, 0.6], [-0.4, 1.8, -0.6], [0.2, 1.2, 0.0]])
def test_limits_and_redundancy_against_a_brute_force_planar_3r(ref):
    """3R planar, position task, q3 limited to ±0.05: the answer is the brute-force nearest
    solution within the limits — on the limit (the unconstrained nearest one lies beyond:
    projected steps park q3 there and q1, q2 finish the task) or inside."""
    m = planar(n=3).replace(q_min=[-3, -3, -0.05], q_max=[3, 3, 0.05])
    target = np.array([0.6, 0.5, 0.0])
    r = solve_ik(m, target, None, ref, restarts=0)
    assert r.solved[0] and m.within_limits(r.q).all()
    assert np.abs(tool_points(m, r.q)[0] - target).max() < 1e-6
    truth = nearest_3r_brute_force(m, target, np.array(ref))
    assert np.abs(r.q[0] - truth).max() < 1e-4                  # the sweep's resolution


def test_unreachable_target_is_not_solved(panda_pair):
    _, cal = panda_pair
    r = solve_ik(cal, [[2.0, 0.0, 0.5]], None, restarts=2)
    assert not r.solved[0] and r.pos_residual[0] > 0.5


def test_aubo_calibrated_closed_form_seeds_the_refinement():
    nominal = load_model("aubo_i5")
    cal = perturbed(nominal, 4, 2e-3)                 # a_0, a_1, d_3 … no longer exactly zero
    with pytest.raises(ValueError, match="not an AUBO-i5-type chain"):
        check_structure(cal)
    assert aubo_like(cal) is not None and aubo_like(load_model("panda")) is None
    q_true = cal.random_configurations(200, rng=10, margin=0.1)
    T = fk(cal, q_true)
    p = tool_points(cal, q_true)
    r = solve_ik(cal, p, T[:, :3, :3], restarts=0)      # no seed: the 8 branches
    assert r.solved.all() and (r.start < 8).all()
    assert np.abs(tool_points(cal, r.q) - p).max() < 1e-6
    assert rotation_between(fk(cal, r.q)[:, :3, :3], T[:, :3, :3]).max() < 1e-5
    # with a seed near the truth, the branch of the truth is the one kept
    near = solve_ik(cal, p, T[:, :3, :3], q_true + 0.01, restarts=0)
    assert near.solved.all() and np.abs(near.q - q_true).max() < 1e-6


def test_joint_map_hook_compliance_like():
    """FK through q_eff = q + c·sin(q): the commanded q reaches the target through the map
    (with and without its derivative), and differs from the rigid answer by about c."""
    m = load_model("panda").with_tool_points(TCP)
    c = 2e-3
    jmap = lambda q: q + c * np.sin(q)
    jjac = lambda q: np.eye(q.shape[1])[None] * (1 + c * np.cos(q))[:, None, :]
    q_true = m.random_configurations(50, rng=11, margin=0.2)
    T = fk(m, jmap(q_true))
    p = tool_points(m, jmap(q_true))
    for jac in (None, jjac):
        r = solve_ik(m, p, T[:, :3, :3], q_true + 0.01, joint_map=jmap, joint_map_jacobian=jac)
        assert r.solved.all()
        assert np.abs(tool_points(m, jmap(r.q)) - p).max() < 1e-6
        assert rotation_between(fk(m, jmap(r.q))[:, :3, :3], T[:, :3, :3]).max() < 1e-5
    # the rigid answer misses the targets once the map is applied: the hook matters
    rigid = solve_ik(m, p, T[:, :3, :3], q_true + 0.01)
    assert np.abs(tool_points(m, jmap(rigid.q)) - p).max() > 1e-4


def test_correct_program(panda_pair):
    nominal, cal = panda_pair
    q_prog = nominal.random_configurations(100, rng=12, margin=0.15)
    r = correct_program(nominal, cal, q_prog)
    assert r.solved.all()
    p_nom, R_nom = tool_pose(nominal, q_prog)
    p_cal, R_cal = tool_pose(cal, r.q)
    assert np.abs(p_cal - p_nom).max() < 1e-6
    assert rotation_between(R_cal, R_nom).max() < 1e-5
    # a small correction, not another branch — away from singularities, where a millimetre
    # can take a large joint motion
    well = sigma_min(cal, q_prog) > 0.02
    corr = np.abs(r.q - q_prog).max(axis=1)
    assert well.mean() > 0.8 and corr[well].max() < 0.2 and np.median(corr) < 0.01
    # a perfect robot needs no correction
    same = correct_program(nominal, nominal, q_prog)
    assert np.abs(same.q - q_prog).max() < 1e-9
    with pytest.raises(ValueError, match="joints"):
        correct_program(nominal, load_model("aubo_i5"), q_prog[:, :6])
