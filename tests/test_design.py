"""Experiment design (cobot_calib.identify.design, pipeline design): D-optimality against brute
force, better than random, executable trajectories (limits, velocities, the ball at the socket,
the camera volume) that read back through the pipeline's joint-log reader."""
from __future__ import annotations

import itertools

import numpy as np
import pytest
from click.testing import CliRunner

from cobot_calib.errors import InputError
from cobot_calib.identify import design as D
from cobot_calib.identify.least_squares import Measurements
from cobot_calib.io.joint_logs import read_joint_log
from cobot_calib.io.models import load_model
from cobot_calib.kinematics import tool_points

BALL = np.array([[0.0, 0.0, 0.105]])
P3 = np.array([0.35, -0.35, -0.05])


@pytest.fixture(scope="module")
def panda():
    return load_model("panda").with_tool_points(BALL)


@pytest.fixture(scope="module")
def socket_candidates(panda):
    return D.socket_candidates(panda, P3, 300, np.random.default_rng(3))


def _brute(info, n):
    return max(D.log_det(info, c) for c in itertools.combinations(range(len(info.blocks)), n))


@pytest.mark.parametrize("seed", range(8))
def test_d_optimal_equals_brute_force_on_tiny_random_problems(seed):
    rng = np.random.default_rng(seed)
    Nc, r, p, n = 11, 3, 5, 3
    A = rng.normal(size=(Nc, r, p)) * rng.uniform(0.2, 3.0, size=(Nc, 1, 1))
    info = D.Information(A, np.zeros((p, p)), [f"x{i}" for i in range(p)], np.ones(p))
    des = D.d_optimal(info, n)
    assert len(set(des.index.tolist())) == n
    assert des.log_det == pytest.approx(D.log_det(info, des.index))
    assert des.log_det >= _brute(info, n) - 1e-9
    assert des.log_det >= des.log_det_greedy - 1e-12


def test_d_optimal_equals_brute_force_on_the_panda_socket_jacobian(panda, socket_candidates):
    q = socket_candidates[:12]
    info = D.information(panda, Measurements(q, socket=np.zeros(len(q), int)))
    p = len(info.names)
    n = -(-p // 3) + 1                      # the fewest configurations that determine every unknown, + 1
    des = D.d_optimal(info, n)
    assert np.isfinite(des.log_det)
    assert des.log_det >= _brute(info, n) - 1e-7


def test_information_matches_the_scaled_fisher_matrix_of_prepare(panda, socket_candidates):
    from cobot_calib.identify.least_squares import prepare
    q = socket_candidates[:40]
    meas = Measurements(q, socket=np.zeros(len(q), int))
    info = D.information(panda, meas)
    prob, full0, ident = prepare(panda, meas)
    _, J = prob.evaluate(full0)
    cols = [prob.names.index(nm) for nm in ident.kept] + list(range(prob.P, J.shape[1]))
    Js = J[:, cols] / np.linalg.norm(J[:, cols], axis=0)
    assert info.names[: len(ident.kept)] == ident.kept and len(info.names) == len(cols)
    sign, ref = np.linalg.slogdet(Js.T @ Js)
    assert sign > 0 and D.log_det(info, np.arange(len(q))) == pytest.approx(ref, abs=1e-8)


def test_design_beats_random_selections(panda, socket_candidates):
    q = socket_candidates
    info = D.information(panda, Measurements(q, socket=np.zeros(len(q), int)))
    n = 40
    des = D.d_optimal(info, n)
    rng = np.random.default_rng(0)
    rand = [D.log_det(info, rng.choice(len(q), n, replace=False)) for _ in range(30)]
    assert des.log_det > max(rand)
    assert des.log_det >= des.log_det_greedy - 1e-9


def test_enforce_coverage_reaches_the_threshold_when_candidates_allow(panda):
    rng = np.random.default_rng(5)
    q = D.volume_candidates(panda, 400, rng, (-1.5, -1.5, -0.5), (1.5, 1.5, 1.5), floor_z=None)
    meas = Measurements(q, points=tool_points(panda, q)[:, None])
    info = D.information(panda, meas)
    des = D.d_optimal(info, 40)
    threshold = 0.9
    idx, notes = D.enforce_coverage(info, des.index, q, panda.q_min, panda.q_max, threshold)
    before, after = D.coverage(q[des.index], panda), D.coverage(q[idx], panda)
    cand = D.coverage(q, panda)
    assert len(idx) == 40 and len(set(idx.tolist())) == 40
    for j in range(7):
        assert after[j] >= min(threshold, before[j]) - 1e-12
        assert after[j] >= threshold - 1e-12 or notes or cand[j] < threshold
    assert D.log_det(info, idx) <= des.log_det + 1e-9     # the constraint costs information, never adds


def test_path_order_is_a_permutation_and_not_longer_than_nearest_neighbour():
    rng = np.random.default_rng(2)
    q = rng.uniform(-2, 2, (60, 7))
    v = np.full(7, 2.0)
    order = D.path_order(q[0], q, v)
    assert sorted(order.tolist()) == list(range(60))

    def length(o):
        pts = np.vstack([q[:1], q[o]])
        return float(np.max(np.abs(np.diff(pts, axis=0)) / v, axis=1).sum())
    left, cur, nn = set(range(60)), q[0], []
    while left:
        k = min(left, key=lambda i: np.max(np.abs(q[i] - cur) / v))
        left.remove(k)
        nn.append(k)
        cur = q[k]
    assert length(order) <= length(np.array(nn)) + 1e-9
    assert length(order) < length(np.arange(60))


def test_blocked_moves_are_avoided_when_possible():
    q = np.array([[0.0], [1.0], [2.0], [3.0]])
    v = np.ones(1)
    blocked = np.zeros((5, 5), bool)
    blocked[1, 2] = blocked[2, 1] = True          # the move q0 → q1 is forbidden
    order = D.path_order(q[0], q, v, blocked=blocked)
    seq = [0] + (order + 1).tolist()
    assert all(not blocked[a, b] for a, b in zip(seq[:-1], seq[1:]))


def test_socket_trajectory_keeps_the_ball_at_the_socket(panda, socket_candidates):
    q = socket_candidates[:12]
    q = q[D.path_order(q[0], q, panda.v_max)]
    tr = D.trajectory(panda, q[0], q, speed_fraction=0.3, stop_s=0.2, rate=200.0, socket=P3)
    c = D.trajectory_checks(panda, tr, socket=P3)
    assert c["within_limits"] and c["peak_speed_fraction"] <= 0.3 * 1.02
    ball = tool_points(panda, tr.q)
    on = tr.on_manifold
    assert np.linalg.norm(ball[on] - P3, axis=1).max() < 1e-8          # FK: the ball stays at P
    np.testing.assert_allclose(tr.q[tr.stop_index], q, atol=1e-12)      # it stops at every design point
    assert tr.free_moves().shape[0] == (~tr.move_ok).sum() or not (~on).any()
    for a, b in tr.free_moves():                                        # reported moves are the only ones off P
        assert not on[(tr.t >= a) & (tr.t <= b)].any()


def test_mocap_trajectory_respects_limits_and_velocities(panda):
    rng = np.random.default_rng(1)
    box = ((-0.2, -0.8, 0.1), (1.0, 0.8, 1.3))
    q = D.volume_candidates(panda, 20, rng, *box, floor_z=0.0)
    assert D.in_volume(panda, q, *box, floor_z=0.0).all()
    tr = D.trajectory(panda, q[0], q, speed_fraction=0.5, stop_s=0.5, rate=100.0)
    c = D.trajectory_checks(panda, tr, box=box, floor_z=0.0)
    assert c["within_limits"] and c["within_velocity"] and c["peak_speed_fraction"] <= 0.5 + 1e-6
    np.testing.assert_allclose(tr.q[tr.stop_index], q, atol=1e-12)
    assert np.all(np.diff(tr.t) > 0)


def _write(tmp_path, text):
    p = tmp_path / "design.yaml"
    p.write_text(text)
    return p


def test_pipeline_design_socket_exports_a_readable_executable_trajectory(tmp_path, panda):
    from cobot_calib.cli import cli
    cfg = _write(tmp_path, "robot: panda\nkind: socket\nn: 15\ncandidates: 120\nseed: 2\n"
                           "tool: [[0.0, 0.0, 0.105]]\nsocket: [0.35, -0.35, -0.05]\n"
                           "trajectory: {speed_fraction: 0.3, stop_s: 0.2, rate_hz: 200}\n")
    res = CliRunner().invoke(cli, ["design", "--config", str(cfg), "--out", str(tmp_path / "out")])
    assert res.exit_code in (0, 1), res.output
    log = read_joint_log(tmp_path / "out" / "trajectory.csv", "csv", joints=panda.joint_names,
                         limits=(panda.q_min, panda.q_max, panda.prismatic))
    confs = read_joint_log(tmp_path / "out" / "configs.csv", "configs", joints=panda.joint_names)
    assert len(confs.q) == 15 and log.time is not None
    assert panda.within_limits(log.q).all()
    speed = np.abs(np.diff(log.q, axis=0)) / np.diff(log.time)[:, None]
    assert (speed / panda.v_max).max() <= 0.3 * 1.05
    d = np.linalg.norm(tool_points(panda, confs.q) - P3, axis=1)
    assert d.max() < 1e-7                                  # every designed configuration has the ball at P
    import json
    sm = json.loads((tmp_path / "out" / "design.json").read_text())
    assert sm["log_det"] > sm["log_det_random_mean"] and sm["read_back_max_error"] < 1e-8


def test_pipeline_design_mocap_stays_in_the_camera_volume(tmp_path, panda):
    from cobot_calib.apps.design.run import run
    cfg = _write(tmp_path, "robot: panda\nkind: mocap\nn: 30\ncandidates: 300\nseed: 4\n"
                           "tool: [[0.0, 0.0, 0.06]]\ncamera_volume: {min: [-0.2, -0.8, 0.1], max: [1.0, 0.8, 1.3]}\n"
                           "coverage: {enforce: true}\n")
    sm = run(cfg, tmp_path / "out")
    model = panda.with_tool_points(np.array([[0.0, 0.0, 0.06]]))
    confs = read_joint_log(tmp_path / "out" / "configs.csv", "configs", joints=panda.joint_names)
    assert D.in_volume(model, confs.q, (-0.2, -0.8, 0.1), (1.0, 0.8, 1.3), 0.0).all()
    assert sm["trajectory"]["within_velocity"] and sm["trajectory"]["within_limits"]
    assert ("samples_outside_volume" in sm["trajectory"])
    assert bool(sm["warnings"]) == (sm["trajectory"]["samples_outside_volume"] > 0
                                    or min(sm["coverage"].values()) < sm["coverage_threshold"])


@pytest.mark.parametrize("text, key", [
    ("kind: socket\nn: 5\n", "socket"),
    ("kind: mocap\nn: 5\n", "camera_volume"),
    ("kind: socket\nn: 5\nsocket: [0.3, 0.0, 0.5]\ncandidats: 10\n", "candidats"),
])
def test_bad_configs_name_the_key(tmp_path, text, key):
    from cobot_calib.apps.design.run import run
    with pytest.raises(InputError) as exc:
        run(_write(tmp_path, text), tmp_path / "out")
    assert key in str(exc.value) and "design.yaml" in str(exc.value)


def test_unreachable_socket_is_an_input_error(tmp_path):
    from cobot_calib.apps.design.run import run
    with pytest.raises(InputError, match="socket"):
        run(_write(tmp_path, "kind: socket\nn: 5\ncandidates: 10\nsocket: [3.0, 0.0, 0.5]\n"
                             "tool: [[0, 0, 0.1]]\n"), tmp_path / "out")
