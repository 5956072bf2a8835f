"""model.yaml / robot YAML: schema validation and exact round trips."""
import numpy as np
import pytest
import yaml

from cobot_calib.errors import InputError
from cobot_calib.kinematics import fk, tool_points
from cobot_calib.io.models import export_model, load_model, model_to_dict, write_model_yaml
from cobot_calib.io.models import dump_model_yaml


@pytest.mark.parametrize("robot", ["panda", "panda_craig", "aubo_i5"])
def test_model_yaml_round_trip(tmp_path, robot):
    m = load_model(robot).with_tool_points([[0.01, 0.02, 0.1], [0.0, -0.03, 0.12]])
    m = m.with_parameters({"d2": 1e-4, "base_tx": 0.5, "base_rz": 0.3})
    path = write_model_yaml(m, tmp_path / "model.yaml", std={"d2": 1e-5, "a1": None})
    back = load_model(path)
    q = m.random_configurations(200, rng=0)
    assert np.abs(fk(back, q) - fk(m, q)).max() < 1e-9
    assert np.abs(tool_points(back, q) - tool_points(m, q)).max() < 1e-9
    data = yaml.safe_load(path.read_text())
    assert set(data) >= {"robot", "convention", "joints", "tool_points", "T_world_base", "std"}
    assert data["joints"][0].keys() >= {"name", "type", "a", "alpha", "d", "theta"}
    assert data["std"]["joints"][1]["d"] == 1e-5 and data["std"]["joints"][0]["a"] is None
    assert back.joint_names == m.joint_names and np.array_equal(back.q_min, m.q_min)


def test_export_writes_yaml_and_urdf(tmp_path):
    y, u = export_model(load_model("panda"), tmp_path / "P1")
    assert y.name == "model.yaml" and u.name == "model.urdf" and u.read_text().startswith("<?xml")


def write(tmp_path, text):
    p = tmp_path / "robot.yaml"
    p.write_text(text)
    return p


GOOD = ("robot: r\nconvention: standard_dh\njoints:\n"
        "  - {name: j1, type: revolute, a: 0.1, alpha: 0.0, d: 0.2, theta: 0.0, limits: [-1, 1]}\n")


def test_unknown_key_is_an_error_naming_file_and_key(tmp_path):
    p = write(tmp_path, GOOD.replace("theta: 0.0", "theta: 0.0, alpah: 1"))
    with pytest.raises(InputError) as e:
        load_model(p)
    assert str(p) in str(e.value) and "joints.0.alpah" in str(e.value) and "unknown key" in str(e.value)


def test_wrong_type_is_an_error_naming_the_key(tmp_path):
    p = write(tmp_path, GOOD.replace("a: 0.1", "a: ten"))
    with pytest.raises(InputError, match=r"key 'joints\.0\.a'"):
        load_model(p)


def test_bad_yaml_and_missing_pieces(tmp_path):
    with pytest.raises(InputError, match="row 2"):
        load_model(write(tmp_path, "robot: r\n  joints: [\n"))
    with pytest.raises(InputError, match="exactly one of 'joints'"):
        load_model(write(tmp_path, "robot: r\n"))
    with pytest.raises(InputError, match="limits"):
        load_model(write(tmp_path, GOOD.replace(", limits: [-1, 1]", "")))
    with pytest.raises(InputError, match="limits must be"):
        load_model(write(tmp_path, GOOD.replace("[-1, 1]", "[1, -1]")))
    with pytest.raises(InputError, match="unknown robot 'nope'"):
        load_model("nope")
    with pytest.raises(InputError, match="4×4"):
        load_model(write(tmp_path, GOOD + "T_world_base: [[1, 0, 0]]\n"))


def test_robot_yaml_can_reference_a_urdf(tmp_path):
    import shutil
    shutil.copy("tests/fixtures/small_arm.urdf", tmp_path / "arm.urdf")
    p = write(tmp_path, "robot: arm\nurdf: {file: arm.urdf, base_link: root, tip_link: tip}\n")
    m = load_model(p)
    assert m.name == "arm" and m.n_joints == 6


def test_dump_is_plain_yaml():
    d = model_to_dict(load_model("panda"))
    assert yaml.safe_load(dump_model_yaml(load_model("panda"))) == d
