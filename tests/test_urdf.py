"""URDF import / export against yourdfpy's own forward kinematics."""
import numpy as np
import pytest
import yourdfpy
from hypothesis import given, settings

from pipeline.errors import InputError
from pipeline.kinematics import fk
from pipeline.io.models import load_model
from pipeline.io.urdf import model_from_urdf, to_urdf
from strategies import robot_models

FIXTURE = "tests/fixtures/small_arm.urdf"


def yourdfpy_fk(path, model, q, tip, base):
    urdf = yourdfpy.URDF.load(str(path), load_meshes=False, build_collision_scene_graph=False,
                              load_collision_meshes=False)
    out = []
    for qs in q:
        urdf.update_cfg(dict(zip(model.joint_names, qs)))
        out.append(urdf.get_transform(tip, base))
    return np.array(out)


def test_fixture_urdf_imports_with_identical_fk():
    m = model_from_urdf(FIXTURE, "root", "tip")
    assert m.joint_types == ("prismatic",) + ("revolute",) * 5
    assert m.q_min[0] == 0.0 and m.q_max[0] == 0.35
    assert m.q_max[3] == pytest.approx(np.pi)  # continuous joint
    q = m.random_configurations(300, rng=0)
    assert np.abs(fk(m, q) - yourdfpy_fk(FIXTURE, m, q, "tip", "root")).max() < 1e-9


@pytest.mark.parametrize("rel, base, tip, n", [
    ("mukca_sockets/panda_upstream.urdf", "panda_link0", "ball_link", 7),
    ("figaroh_tiago_mocap/tiago_upstream.urdf", "base_link", "arm_7_link", 8),
])
def test_real_urdfs_import_with_identical_fk(external, rel, base, tip, n):
    path = external / rel
    m = model_from_urdf(path, base, tip)
    assert m.n_joints == n
    q = m.random_configurations(1000, rng=1)
    assert np.abs(fk(m, q) - yourdfpy_fk(path, m, q, tip, base)).max() < 1e-9
    if n == 8:
        assert m.joint_types[0] == "prismatic"


@settings(max_examples=15, deadline=None)
@given(model=robot_models())
def test_export_loads_in_yourdfpy_and_round_trips(tmp_path_factory, model):
    path = tmp_path_factory.mktemp("urdf") / "model.urdf"
    path.write_text(to_urdf(model))
    q = model.random_configurations(20, rng=3)
    assert np.abs(yourdfpy_fk(path, model, q, "tool", "world") - fk(model, q)).max() < 1e-9
    tp = yourdfpy_fk(path, model, q[:3], "tool_point_1", "world")[:, :3, 3]
    from pipeline.kinematics import tool_points
    assert np.abs(tp - tool_points(model, q[:3]).reshape(3, -1, 3)[:, 0]).max() < 1e-9
    back = model_from_urdf(path, "world", "tool")
    assert np.abs(fk(back, q) - fk(model, q)).max() < 1e-9


def test_export_of_panda_keeps_limits():
    text = to_urdf(load_model("panda"))
    assert 'lower="-3.0718" upper="-0.0698"' in text


def test_urdf_errors_name_the_problem(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><joint name='j' type='floating'><parent link='a'/><child link='b'/></joint></robot>")
    with pytest.raises(InputError, match="unsupported type 'floating'"):
        model_from_urdf(bad, "a", "b")
    bad.write_text("<robot name='x'><link name='a'/>")
    with pytest.raises(InputError, match="malformed URDF"):
        model_from_urdf(bad, "a", "b")
    with pytest.raises(InputError, match="no chain from 'root' to 'nowhere'"):
        model_from_urdf(FIXTURE, "root", "nowhere")
