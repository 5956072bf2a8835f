"""`pipeline compensate` and its Python API: calibrated models with known errors, targets the
robot reaches by construction, FK of the written joints checked independently, bad input and
unreachable rows named."""
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
import yaml
from scipy.spatial.transform import Rotation

from cobot_calib.apps.compensate.run import compensate, run
from cobot_calib.apps.compensate.targets import Targets, read_targets
from cobot_calib.cli import main
from cobot_calib.errors import InputError
from cobot_calib.io.models import load_model, write_model_yaml
from cobot_calib.io.parquet import read_parquet
from cobot_calib.kinematics import fk, frame_jacobian, point_jacobian, tool_points
from cobot_calib.kinematics.ik import tool_pose
from synthetic import dh_perturbed, rotation_between
from conftest import ROOT, assert_input_error

JOINTS = [f"joint{i}" for i in range(1, 8)]


def perturbed(model, seed, scale=5e-4):
    return dh_perturbed(model, seed, scale)



def write_csv(path, columns, values):
    pd.DataFrame(np.atleast_2d(values), columns=columns).to_csv(path, index=False, float_format="%.17g")
    return path


def cli(*args):
    """The console entry point in-process: (exit code, stdout, stderr)."""
    with pytest.raises(SystemExit) as info:
        main(list(args))
    return info.value.code


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    """A calibrated Panda model.yaml (known DH errors, a ball and a second point, a base)."""
    folder = tmp_path_factory.mktemp("model")
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.0, 0.0, 0.4]).as_matrix()
    T[:3, 3] = [0.2, -0.1, 0.05]
    cal = perturbed(load_model("panda"), 1).replace(T_world_base=T).with_tool_points(
        [[0.0, 0.0, 0.15], [0.03, 0.0, 0.12]])
    path = write_model_yaml(cal, folder / "model.yaml")
    return load_model(path), path


def test_targets_in_base_frame_with_quaternions(tmp_path, calibrated, capsys):
    cal, path = calibrated
    q_true = cal.random_configurations(40, rng=2, margin=0.1)
    base = cal.replace(T_world_base=np.eye(4))
    p, R = tool_pose(base, q_true, point=0)                 # in the base frame
    quat = Rotation.from_matrix(R).as_quat()
    tgt = write_csv(tmp_path / "targets.csv", ["id", "x", "y", "z", "qx", "qy", "qz", "qw"],
                    np.column_stack([np.arange(40), p, quat]))
    assert cli("compensate", "--model", str(path), "--targets", str(tgt), "--out", str(tmp_path / "out" / "c.csv")) == 0
    assert "40/40 solved" in capsys.readouterr().out
    df = pd.read_csv(tmp_path / "out" / "c.csv")
    assert list(df.columns) == JOINTS + ["pos_residual_m", "rot_residual_rad", "solved"]
    q = df[JOINTS].to_numpy()
    assert df["solved"].all()
    # independent check: the calibrated model (read back from the file) at the written joints
    world = tool_points(cal, q)[:, 0]
    assert np.abs(world - (p @ cal.T_world_base[:3, :3].T + cal.T_world_base[:3, 3])).max() < 1e-6
    assert rotation_between(fk(cal, q)[:, :3, :3], cal.T_world_base[:3, :3] @ R).max() < 1e-5
    assert cal.within_limits(q).all()
    pq, meta = read_parquet(tmp_path / "out" / "c.parquet")
    assert np.array_equal(pq[JOINTS].to_numpy(), q)
    assert meta["units"]["joint1"] == "rad" and meta["units"]["pos_residual_m"] == "m"


def test_world_frame_rpy_second_point_and_seeds(tmp_path, calibrated):
    cal, path = calibrated
    q_true = cal.random_configurations(30, rng=3, margin=0.1)
    p, R = tool_pose(cal, q_true, point=1)                  # world frame, tool point 2
    rpy = Rotation.from_matrix(R).as_euler("xyz")
    seeds = q_true + np.random.default_rng(4).normal(0, 0.02, q_true.shape)
    tgt = write_csv(tmp_path / "t.csv", ["x", "y", "z", "roll", "pitch", "yaw"] + JOINTS,
                    np.column_stack([p, rpy, seeds]))
    s = run(path, tgt, tmp_path / "c.csv", point=2, frame="world")
    assert s["solved"] == 30 and s["max_pos_residual_m"] < 1e-6
    q = pd.read_csv(tmp_path / "c.csv")[JOINTS].to_numpy()
    assert np.abs(tool_points(cal, q)[:, 1] - p).max() < 1e-6
    assert rotation_between(fk(cal, q)[:, :3, :3], R).max() < 1e-5
    # redundant robot: no farther from the seeds than the configurations that made the targets
    assert (np.linalg.norm(q - seeds, axis=1) <= np.linalg.norm(q_true - seeds, axis=1) + 1e-6).mean() > 0.9
    # position-only rows: rot_residual is blank (NaN), still solved
    tgt2 = write_csv(tmp_path / "p.csv", ["x", "y", "z"], p[:5])
    s = run(path, tgt2, tmp_path / "p_out.csv", point=2, frame="world")
    df = pd.read_csv(tmp_path / "p_out.csv")
    assert s["solved"] == 5 and df["rot_residual_rad"].isna().all()


def test_joint_program_correction_makes_the_true_robot_accurate(tmp_path):
    """Simulated truth: the real robot is a perturbed Panda, the calibration found it up to
    a tenth of its errors. The program taught with the nominal model, corrected with the
    calibrated one, puts the TRUE robot where the nominal model meant to be."""
    nominal = load_model("panda").with_tool_points([[0.0, 0.0, 0.1034]])
    true = perturbed(nominal, 5, 5e-4)
    x_err = true.parameter_vector() - nominal.parameter_vector()
    cal = nominal.with_parameter_vector(nominal.parameter_vector() + 0.9 * x_err)
    model_path = write_model_yaml(cal, tmp_path / "model.yaml")
    q_prog = nominal.random_configurations(200, rng=6, margin=0.2)
    # taught poses away from singularities (near one, the calibrated robot may not reach the
    # nominal pose within the limits — that is the unreachable-row test's business)
    J = np.concatenate([point_jacobian(nominal, q_prog), frame_jacobian(nominal, q_prog)[:, 3:]], axis=1)
    q_prog = q_prog[np.linalg.svd(J, compute_uv=False)[:, -1] > 0.03][:60]
    prog = write_csv(tmp_path / "program.csv", JOINTS, q_prog)
    s = run(model_path, prog, tmp_path / "corrected.csv")        # nominal: robot 'panda' of the file
    assert s["mode"] == "program" and s["solved"] == 60
    q = pd.read_csv(tmp_path / "corrected.csv")[JOINTS].to_numpy()
    intended, R_int = tool_pose(nominal, q_prog)
    before = np.linalg.norm(tool_points(true, q_prog) - intended, axis=1)
    after = np.linalg.norm(tool_points(true, q) - intended, axis=1)
    assert np.median(before) > 5e-4                    # the uncalibrated robot misses by ~mm
    assert np.median(after) < 0.2 * np.median(before)  # the corrected program: 10 % of the error
    # the calibrated model itself reaches the intended poses exactly
    assert np.abs(tool_points(cal, q) - intended).max() < 1e-6
    assert rotation_between(fk(cal, q)[:, :3, :3], R_int).max() < 1e-5


def test_prismatic_urdf_robot(tmp_path):
    """A robot that came from a URDF (prismatic lift, continuous joint), calibrated."""
    robot = tmp_path / "arm.yaml"
    robot.write_text(yaml.safe_dump({"robot": "small_arm", "urdf": {
        "file": str(ROOT / "tests/fixtures/small_arm.urdf"), "base_link": "root", "tip_link": "tip"}}))
    nominal = load_model(robot)
    assert "prismatic" in nominal.joint_types
    cal = perturbed(nominal, 7, 1e-3)
    path = write_model_yaml(cal, tmp_path / "model.yaml")
    q_true = cal.random_configurations(30, rng=8, margin=0.05)
    T = fk(cal, q_true)
    p = tool_points(cal, q_true)
    seeds = np.clip(q_true + 0.01, cal.q_min, cal.q_max)
    names = list(cal.joint_names)
    tgt = write_csv(tmp_path / "t.csv", ["x", "y", "z", "qx", "qy", "qz", "qw"] + names,
                    np.column_stack([p, Rotation.from_matrix(T[:, :3, :3]).as_quat(), seeds]))
    s = run(path, tgt, tmp_path / "c.csv", frame="world")
    assert s["solved"] == 30
    q = pd.read_csv(tmp_path / "c.csv")[names].to_numpy()
    assert np.abs(tool_points(cal, q) - p).max() < 1e-6
    _, meta = read_parquet(tmp_path / "c.parquet")
    assert meta["units"]["lift_joint"] == "m"


def test_unreachable_rows_are_named_and_nothing_is_written(tmp_path, calibrated, capsys):
    cal, path = calibrated
    q_true = cal.random_configurations(8, rng=9, margin=0.2)
    p = tool_points(cal.replace(T_world_base=np.eye(4)), q_true)[:, 0]
    p[5] += [3.0, 0.0, 0.0]                                   # 3 m away: out of reach
    tgt = write_csv(tmp_path / "t.csv", ["x", "y", "z"], p)
    out = tmp_path / "c.csv"
    assert cli("compensate", "--model", str(path), "--targets", str(tgt), "--out", str(out)) == 2
    err = capsys.readouterr().err
    assert "row 7" in err and "1 of 8 target(s) not reachable" in err and str(tgt) in err
    assert not out.exists() and not out.with_suffix(".parquet").exists()
    # --partial: every row written, the bad one flagged, exit 1
    assert cli("compensate", "--model", str(path), "--targets", str(tgt), "--out", str(out), "--partial") == 1
    df = pd.read_csv(out)
    assert df["solved"].tolist() == [True] * 5 + [False] + [True] * 2
    assert df["pos_residual_m"][5] > 1.0


@pytest.mark.parametrize("columns, values, match", [
    (["x", "y", "qx", "qy", "qz", "qw"], [0.1, 0.2, 0, 0, 0, 1], ["position columns incomplete: z missing"]),
    (["x", "y", "z", "qx", "qy", "qz"], [0.1, 0.2, 0.3, 0, 0, 0], ["quaternion columns incomplete: qw missing"]),
    (["x", "y", "z", "qx", "qy", "qz", "qw"], [0.3, 0.0, 0.5, 0, 0, 0, 2.0], ["row 2", "quaternion norm 2"]),
    (["x", "y", "z", "qx", "qy", "qz", "qw", "roll", "pitch", "yaw"], [0.3, 0, 0.5, 0, 0, 0, 1, 0, 0, 0],
     ["both quaternion and roll/pitch/yaw"]),
    (["a", "b"], [1, 2], ["neither target columns x,y,z nor the joint columns"]),
    (["x", "y", "z"] + JOINTS, [0.3, 0, 0.5] + [0, 0, 0, -1.5, 0, 5.0, 0], ["joint6", "outside the robot's joint limits"]),
])
def test_bad_targets_tables_are_named(tmp_path, columns, values, match):
    path = write_csv(tmp_path / "t.csv", columns, values)
    panda = load_model("panda")
    assert_input_error(lambda: read_targets(path, panda.joint_names, (panda.q_min, panda.q_max, panda.prismatic)),
                       path, match)


def test_blank_cell_and_bad_point(tmp_path, calibrated):
    cal, path = calibrated
    tgt = tmp_path / "t.csv"
    tgt.write_text("x,y,z\n0.3,0.0,0.5\n0.3,,0.5\n")
    assert_input_error(lambda: read_targets(tgt, cal.joint_names), tgt, ["row 3", "column 'y'"])
    tgt.write_text("x,y,z\n0.3,0.0,0.5\n")
    with pytest.raises(InputError, match="point 3: the model has 2 tool point"):
        run(path, tgt, tmp_path / "c.csv", point=3)


def test_python_api(calibrated):
    cal, _ = calibrated
    q_true = cal.random_configurations(20, rng=10, margin=0.1)
    p, R = tool_pose(cal, q_true)
    t = Targets(position=p, rotation=R, joints=None, lines=np.arange(2, 22))
    r = compensate(cal, t, frame="world", nominal=load_model("panda"))   # seeded by the nominal's IK
    assert r.solved.all() and np.abs(tool_points(cal, r.q)[:, 0] - p).max() < 1e-6
    program = Targets(None, None, q_true, np.arange(2, 22))
    with pytest.raises(InputError, match="needs the nominal model"):
        compensate(cal, program)


def test_command_is_registered():
    out = subprocess.run([sys.executable, "-m", "cobot_calib", "compensate", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "--targets" in out.stdout and "--frame" in out.stdout
