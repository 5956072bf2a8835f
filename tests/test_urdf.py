"""URDF import / export / drop-in calibrated copy against the forward kinematics of two URDF
clients (yourdfpy and Pinocchio)."""
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio
import pytest
import yourdfpy
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from cobot_calib.errors import InputError
from cobot_calib.geometry import make_transform
from cobot_calib.kinematics import fk, tool_points
from cobot_calib.io.models import load_model
from cobot_calib.io.urdf import (calibrated_urdf, export_calibrated_urdf, model_from_urdf, parse_urdf, to_urdf,
                              write_calibrated_urdf)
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
    from cobot_calib.kinematics import tool_points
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


# --------------------------------------------------------------------------- DH-only export
def test_export_carries_effort_velocity_and_escapes_names(tmp_path):
    panda = load_model("panda")
    text = to_urdf(panda.replace(name="R&D <arm>", joint_names=("j&1",) + panda.joint_names[1:]))
    root = ET.fromstring(text)                        # well-formed XML
    assert root.get("name") == "R&D <arm>"
    joints = {j.get("name"): j for j in root.findall("joint")}
    assert "j&1" in joints
    lim = joints["joint5"].find("limit")
    assert float(lim.get("effort")) == 12.0 and float(lim.get("velocity")) == 2.61
    assert 'effort="100.0"' not in text
    path = tmp_path / "m.urdf"
    path.write_text(text)
    pm = pinocchio.buildModelFromUrdf(str(path))
    assert list(pm.effortLimit) == list(panda.effort)
    # a config without effort: 0 and a comment saying it is unknown, never a made-up value
    text = to_urdf(load_model("aubo_i5"))
    assert "effort limits: not in the robot config" in text
    assert {j.find("limit").get("effort") for j in ET.fromstring(text).iter("joint")
            if j.find("limit") is not None} == {"0.0"}


INERTIAL_ROBOT = """
robot: inertial_arm
convention: {convention}
joints:
  - {{name: j1, a: 0.1, alpha: -1.2, d: 0.3, theta: 0.4, limits: [-3, 3], max_velocity: 2, effort: 50,
     inertial: {{mass: 3.0, com: [0.01, -0.02, 0.05], inertia: [0.02, 0.001, -0.002, 0.03, 0.004, 0.025]}}}}
  - {{name: j2, type: prismatic, a: -0.05, alpha: 0.7, d: 0.2, theta: -0.3, limits: [-0.2, 0.3], max_velocity: 0.5, effort: 200,
     inertial: {{mass: 1.5, com: [0.0, 0.03, -0.01], inertia: [0.01, 0.0, 0.001, 0.012, 0.0, 0.008]}}}}
  - {{name: j3, a: 0.2, alpha: 0.4, d: 0.1, theta: 1.1, limits: [-2, 2], max_velocity: 2, effort: 20}}
tool_points: [[0.0, 0.0, 0.1]]
"""


def _sym(v):
    ixx, ixy, ixz, iyy, iyz, izz = v
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


@pytest.mark.parametrize("convention", ["standard_dh", "modified_dh"])
def test_export_inertials_land_on_the_moving_bodies(tmp_path, convention):
    """The config gives each body's inertial in DH frame i; Pinocchio, loading the URDF,
    must put the centre of mass and the inertia at the same place in the world."""
    import yaml

    from cobot_calib.config import load_yaml, ModelFile
    from cobot_calib.io.models import model_to_dict
    from cobot_calib.kinematics import frames

    cfg = tmp_path / "robot.yaml"
    cfg.write_text(INERTIAL_ROBOT.format(convention=convention))
    model = load_model(cfg)
    spec = load_yaml(ModelFile, cfg)
    path = tmp_path / "m.urdf"
    path.write_text(to_urdf(model))
    pm = pinocchio.buildModelFromUrdf(str(path))
    pd_ = pm.createData()
    q = model.random_configurations(5, rng=0)
    for qs in q:
        pinocchio.forwardKinematics(pm, pd_, qs)
        fr = frames(model, qs)
        for i, js in enumerate(spec.joints):
            if js.inertial is None:
                continue
            jid = pm.getJointId(js.name)
            # truth: DH frame i at q (our FK) applied to the config's numbers
            R = np.stack([fr.x[i + 1, 0], fr.y[i + 1, 0], fr.z[i + 1, 0]], axis=1)
            com = fr.o[i + 1, 0] + R @ np.array(js.inertial.com)
            I_world = R @ _sym(js.inertial.inertia) @ R.T
            M = pd_.oMi[jid]
            inertia = pm.inertias[jid]
            assert inertia.mass == pytest.approx(js.inertial.mass)
            assert np.abs(M.act(inertia.lever) - com).max() < 1e-12
            Ic = inertia.inertia          # about the centre of mass, in the joint frame
            assert np.abs(M.rotation @ Ic @ M.rotation.T - I_world).max() < 1e-12
    # model.yaml round trip keeps effort and inertials (in DH frame i, as written)
    again = tmp_path / "again.yaml"
    again.write_text(yaml.safe_dump(model_to_dict(model), sort_keys=False))
    back = load_model(again)
    assert np.array_equal(back.effort, model.effort)
    assert np.allclose(back.inertials, model.inertials, atol=1e-14, equal_nan=True)
    d = model_to_dict(model)["joints"][0]["inertial"]
    assert np.allclose(d["com"], spec.joints[0].inertial.com, atol=1e-14)


# --------------------------------------------------------------------------- drop-in calibrated URDF
def pin_poses(path, joint_names, q, frame_names):
    """World poses ``(N, 4, 4)`` of ``frame_names`` by Pinocchio (continuous joints: cos, sin)."""
    pm = pinocchio.buildModelFromUrdf(str(path))
    pd_ = pm.createData()
    out = {f: [] for f in frame_names}
    for qs in q:
        qp = pinocchio.neutral(pm)
        for name, v in zip(joint_names, qs):
            j = pm.joints[pm.getJointId(name)]
            if j.nq == 2:
                qp[j.idx_q:j.idx_q + 2] = np.cos(v), np.sin(v)
            else:
                qp[j.idx_q] = v
        pinocchio.framesForwardKinematics(pm, pd_, qp)
        for f in frame_names:
            out[f].append(pd_.oMf[pm.getFrameId(f)].homogeneous)
    return {f: np.array(v) for f, v in out.items()}


def perturbed(model, seed, scale=5e-3, tool_points=2):
    """A 'calibrated' model: every DH, base and tool parameter moved (random, known)."""
    rng = np.random.default_rng(seed)
    m = model.with_tool_points(rng.uniform(-0.1, 0.1, (tool_points, 3)))
    x = m.parameter_vector()
    return m.with_parameter_vector(x + rng.normal(0, scale, x.size))


def check_calibrated_fk(path, base_link, calibrated, q, W_inv=np.eye(4), rtol=1e-9):
    frames_ = [f"tool_point_{k + 1}" for k in range(calibrated.n_tool_points)]
    got = pin_poses(path, calibrated.joint_names, q, frames_)
    tp = tool_points(calibrated, q).reshape(len(q), -1, 3)
    T_tool = fk(calibrated, q)
    for k, f in enumerate(frames_):
        want_p = tp[:, k] @ W_inv[:3, :3].T + W_inv[:3, 3]
        assert np.abs(got[f][:, :3, 3] - want_p).max() < rtol
        assert np.abs(got[f][:, :3, :3] - W_inv[:3, :3] @ T_tool[:, :3, :3]).max() < rtol


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31), convention=st.sampled_from(["standard_dh", "modified_dh"]),
       scale=st.sampled_from([0.0, 1e-4, 5e-3, 3e-2]))
def test_calibrated_urdf_fk_equals_the_calibrated_model_in_pinocchio(tmp_path_factory, seed, convention, scale):
    """Prismatic lift, continuous joint, tilted axes and fixed offsets (the fixture): the
    copy's FK (Pinocchio) equals the calibrated model's to 1e-9 m at random configurations."""
    nominal = model_from_urdf(FIXTURE, "root", "tip", convention=convention)
    cal = perturbed(nominal, seed, scale)
    path = tmp_path_factory.mktemp("cal") / "calibrated.urdf"
    path.write_text(calibrated_urdf(FIXTURE, "root", "tip", nominal, cal))
    q = cal.random_configurations(30, rng=seed)
    check_calibrated_fk(path, "root", cal, q)


RICH = """<?xml version="1.0"?>
<!-- a comment with a <joint name="fake"> inside must not confuse the editor -->
<robot name="rich">
  <link name="base">
    <inertial><origin xyz="0 0 0.05" rpy="0 0 0"/><mass value="4.0"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="meshes/base.stl" scale="0.001 0.001 0.001"/></geometry></visual>
    <collision><geometry><mesh filename='package://rich/meshes/base_c.stl'/></geometry></collision>
  </link>
  <link name="upper">
    <inertial><origin xyz="0.1 0 0" rpy="0 0 0"/><mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial>
    <visual><geometry><mesh filename="meshes/upper.dae"/></geometry><material name="grey"><color rgba="0.5 0.5 0.5 1"/></material></visual>
  </link>
  <link name="fore"/>
  <link name="hand"/>
  <link name="finger"/>
  <joint name="shoulder" type="revolute">
    <parent link="base"/>
    <child link="upper"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="33.5" velocity="1.25"/>
    <dynamics damping="0.7" friction="0.1"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper"/><child link="fore"/>
    <origin xyz="0.3 0.0 0.05" rpy="1.5707963267948966 0 0.2"></origin>
    <axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="20" velocity="1.5"/>
    <safety_controller soft_lower_limit="-1.9" soft_upper_limit="1.9" k_position="10" k_velocity="1"/>
  </joint>
  <joint name="wrist" type="revolute">
    <parent link="fore"/><child link="hand"/>
    <origin xyz="0.25 0.01 -0.02" rpy="0.1 -0.2 0.3"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3" upper="3" effort="5" velocity="2"/>
  </joint>
  <joint name="finger_joint" type="prismatic">
    <parent link="hand"/><child link="finger"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.04" effort="100" velocity="0.2"/>
    <mimic joint="wrist" multiplier="0.01"/>
  </joint>
  <transmission name="t1"><type>transmission_interface/SimpleTransmission</type>
    <joint name="shoulder"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="m1"><mechanicalReduction>100</mechanicalReduction></actuator></transmission>
  <gazebo reference="upper"><material>Gazebo/Grey</material></gazebo>
</robot>
"""


def test_calibrated_urdf_keeps_everything_else_byte_for_byte(tmp_path):
    src = tmp_path / "src" / "rich.urdf"
    src.parent.mkdir()
    src.write_text(RICH)
    nominal = model_from_urdf(src, "base", "hand")
    # the nominal itself: the joint origins come back (to round-off), nothing else changes
    same = calibrated_urdf(src, "base", "hand", nominal, nominal)
    tree = parse_urdf_text(tmp_path, same)
    for name, j in parse_urdf(src).items():
        assert np.abs(tree[name].origin - j.origin).max() < 1e-12
        assert np.array_equal(tree[name].axis, j.axis)
    cal = perturbed(nominal, 7, 1e-2)
    out = tmp_path / "reports" / "D" / "calibrated.urdf"
    write_calibrated_urdf(out, src, "base", "hand", nominal, cal)
    text = out.read_text()
    # only the three chain joints' <origin> tags differ; a missing one was inserted
    src_lines, out_lines = RICH.splitlines(), text.splitlines()
    changed = [(a, b) for a, b in zip(src_lines[:-1], out_lines) if a != b]
    assert len(out_lines) == len(src_lines) + 2 * cal.n_tool_points + 1
    for a, b in changed:
        assert ("<origin" in a and "<origin" in b) or ("<joint name=\"shoulder\"" in a) \
            or "mesh filename=\"meshes/" in a, (a, b)
    assert out_lines[-1] == "</robot>"
    root = ET.fromstring(text)
    assert [e.tag for e in root] == [e.tag for e in ET.fromstring(RICH)] + ["link", "joint"] * cal.n_tool_points
    # inertials, limits, dynamics, mimic, transmission, gazebo, finger joint: as in the source
    for needle in ['effort="33.5" velocity="1.25"', '<dynamics damping="0.7"', "soft_lower_limit",
                   '<mimic joint="wrist"', "SimpleTransmission", "Gazebo/Grey", '<mass value="4.0"/>',
                   "package://rich/meshes/base_c.stl", '<origin xyz="0.05 0 0" rpy="0 0 0"/>']:
        assert needle in text
    # the relative mesh names now resolve from the new folder to the same files
    meshes = [m.get("filename") for m in root.iter("mesh")]
    assert (out.parent / meshes[0]).resolve() == (src.parent / "meshes/base.stl").resolve()
    assert (out.parent / meshes[2]).resolve() == (src.parent / "meshes/upper.dae").resolve()
    # FK in two URDF clients
    q = cal.random_configurations(25, rng=1)
    check_calibrated_fk(out, "base", cal, q)
    tp = yourdfpy_fk(out, cal, q, "tool_point_2", "base")[:, :3, 3]
    assert np.abs(tp - tool_points(cal, q)[:, 1]).max() < 1e-9


def parse_urdf_text(tmp_path, text):
    p = tmp_path / "parsed.urdf"
    p.write_text(text)
    return parse_urdf(p)


def test_calibrated_urdf_base_frames_and_errors(tmp_path):
    import yaml

    src = tmp_path / "rich.urdf"
    src.write_text(RICH)
    cfg = tmp_path / "robot.yaml"
    # a robot config that places the URDF chain in the world with T_world_base
    T = make_transform(Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix(), [0.5, -0.1, 0.2])
    base = model_from_urdf(src, "base", "hand")
    cfg.write_text(yaml.safe_dump({"robot": "rich", "urdf": {"file": "rich.urdf", "base_link": "base",
                                                             "tip_link": "hand"},
                                   "T_world_base": (T @ base.T_world_base).tolist()}))
    nominal = load_model(cfg)
    cal = perturbed(nominal, 3, 5e-3)
    path = tmp_path / "cal.urdf"
    write_calibrated_urdf(path, src, "base", "hand", nominal, cal)
    q = cal.random_configurations(10, rng=2)
    check_calibrated_fk(path, "base", cal, q, W_inv=np.linalg.inv(T))
    # the one-call export the DAG uses: from the robot config; nothing for a DH-only robot
    out = export_calibrated_urdf(cfg, cal, tmp_path / "D" / "calibrated.urdf")
    assert out == tmp_path / "D" / "calibrated.urdf"
    check_calibrated_fk(out, "base", cal, q, W_inv=np.linalg.inv(T))
    assert export_calibrated_urdf("panda", load_model("panda"), tmp_path / "x.urdf") is None
    assert not (tmp_path / "x.urdf").exists()
    # keep_base: the chain moves only by the arm's calibration
    write_calibrated_urdf(path, src, "base", "hand", nominal, cal, keep_base=True)
    cal_nb = cal.replace(T_world_base=nominal.T_world_base)
    check_calibrated_fk(path, "base", cal_nb, q, W_inv=np.linalg.inv(T))
    # the wrong nominal, a name clash
    other = nominal.replace(d=nominal.d + np.r_[0.0, 0.01, 0.0])
    with pytest.raises(InputError, match="nominal model is not this URDF's chain: d2"):
        calibrated_urdf(src, "base", "hand", other, cal)
    clash = tmp_path / "clash.urdf"
    clash.write_text(RICH.replace('<link name="finger"/>', '<link name="finger"/><link name="tool_point_1"/>'))
    with pytest.raises(InputError, match="already has a link named 'tool_point_1'"):
        calibrated_urdf(clash, "base", "hand", nominal, cal)
    with pytest.raises(InputError, match="joints"):
        calibrated_urdf(src, "base", "fore", nominal, cal)


def test_calibrated_urdf_of_the_real_panda(external, tmp_path):
    """The upstream Panda URDF (meshes, inertials): a drop-in copy with FK equal to 1e-9."""
    src = external / "mukca_sockets" / "panda_upstream.urdf"
    nominal = model_from_urdf(src, "panda_link0", "ball_link", convention="modified_dh")
    cal = perturbed(nominal, 11, 1e-3, tool_points=1)
    out = tmp_path / "calibrated.urdf"
    write_calibrated_urdf(out, src, "panda_link0", "ball_link", nominal, cal)
    check_calibrated_fk(out, "panda_link0", cal, cal.random_configurations(50, rng=4))
    a, b = src.read_text(), out.read_text()
    assert a.count("<inertial>") == b.count("<inertial>") and a.count("<mesh") == b.count("<mesh")
