"""Joint compliance under gravity through the whole pipeline (issue 15 item 4): the robot's
inertials (URDF ``<inertial>`` lumped per joint, or the robot config's ``inertials:``), the
model.yaml contract (``compliance`` + what FK needs to recompute τ), every consumer applying
:func:`effective_joints`, and a compliant simulated truth identified through ``pipeline run``."""
import subprocess
import sys

import numpy as np
import pytest
import yaml

from cobot_calib import api
from cobot_calib.config import ModelFile
from cobot_calib.errors import InputError
from cobot_calib.geometry import fit_rigid_transform, transform_points
from cobot_calib.io.models import dump_model_yaml, load_model, model_from_spec
from cobot_calib.io.urdf import model_from_urdf, origin_transform
from cobot_calib.kinematics import tool_points
from cobot_calib.kinematics.gravity import (G, commanded_joints, effective_joints, gravity_torques, inertials_of,
                                         lump_inertials)

C_TRUE = np.array([0.0, 3e-4, 2e-4, 3e-4, 5e-4, 5e-4, 0.0])


def _panda():
    return load_model("panda")


def test_packaged_panda_has_inertials_and_gravity_down():
    m = _panda()
    inert = inertials_of(m)
    assert inert.mass.sum() == pytest.approx(16.8, abs=0.1)        # example-robot-data link1..hand
    assert np.allclose(inert.gravity, [0, 0, -G])
    # with the arm straight up (q = 0 but joint 4), the shoulder torque is a sum of moments
    tau = gravity_torques(m, np.zeros((1, 7)), inert)
    assert np.isfinite(tau).all() and abs(tau[0, 0]) < 1e-9       # joint 1 vertical: no torque


@pytest.mark.parametrize("seed", range(3))
def test_commanded_joints_invert_effective_joints(seed):
    m = _panda().replace(compliance=C_TRUE * 10)                    # 10× stiffer errors: still a contraction
    q = m.random_configurations(50, rng=seed)
    assert np.abs(effective_joints(m, commanded_joints(m, q)) - q).max() < 1e-9
    assert np.abs(effective_joints(m, q) - q).max() > 1e-3          # the deflection is not nothing
    assert np.array_equal(effective_joints(m.replace(compliance=None), q), q)


def test_model_yaml_round_trip_keeps_what_fk_needs(tmp_path):
    m = _panda().replace(compliance=C_TRUE, payload=[0.5, 0.0, 0.0, 0.05], gravity=[0.1, 0.0, -9.8])
    std = {f"c{i + 1}": (1e-6 if c else None) for i, c in enumerate(C_TRUE)}
    text = dump_model_yaml(m, std)
    d = yaml.safe_load(text)
    assert d["compliance"] == pytest.approx(C_TRUE.tolist())
    assert d["std"]["compliance"][0] is None and d["std"]["compliance"][1] == pytest.approx(1e-6)
    assert d["gravity"] == pytest.approx([0.1, 0.0, -9.8]) and d["payload"]["mass"] == 0.5
    back = model_from_spec(ModelFile(**d), tmp_path / "model.yaml")
    q = m.random_configurations(100, rng=1)
    assert np.abs(effective_joints(back, q) - effective_joints(m, q)).max() < 1e-12
    # and a wrong-length compliance is a clear input error naming the key
    d["compliance"] = [0.0] * 3
    with pytest.raises(InputError, match="compliance"):
        model_from_spec(ModelFile(**d), tmp_path / "model.yaml")


URDF = """<?xml version="1.0"?>
<robot name="two">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="0.1 0 0.2" rpy="0 0 0"/><mass value="2.0"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.03"/></inertial></link>
  <link name="l2"><inertial><origin xyz="0.3 0.05 0" rpy="0.3 0 0"/><mass value="1.0"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="tool"><inertial><origin xyz="0 0 0.1"/><mass value="0.5"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.4 0 0" rpy="0 0.2 0"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="fix" type="fixed"><parent link="l2"/><child link="tool"/><origin xyz="0.5 0 0"/></joint>
</robot>
"""


def _rot_y(a):
    c, s = np.cos(a), np.sin(a)
    T = np.eye(4)
    T[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    return T


def _urdf_potential(q):
    """Potential energy of the URDF's bodies by its own chain (independent of the DH model)."""
    T1 = origin_transform([0, 0, 0.3], [0, 0, 0]) @ _rot_y(q[0])
    T2 = T1 @ origin_transform([0.4, 0, 0], [0, 0.2, 0]) @ _rot_y(q[1])
    T3 = T2 @ origin_transform([0.5, 0, 0], [0, 0, 0])
    V = 0.0
    for T, c, m in ((T1, [0.1, 0, 0.2], 2.0), (T2, [0.3, 0.05, 0], 1.0), (T3, [0, 0, 0.1], 0.5)):
        V += m * G * (T[:3, :3] @ c + T[:3, 3])[2]
    return V


def test_urdf_inertials_give_the_urdf_gravity_torques(tmp_path):
    """τ_i = −∂V/∂q_i of the URDF's own bodies (the fixed tool link lumped on joint 2)."""
    path = tmp_path / "two.urdf"
    path.write_text(URDF)
    m = model_from_urdf(path, "base", "tool")
    assert m.inertials is not None and m.inertials[:, 0] == pytest.approx([2.0, 1.5])
    rng = np.random.default_rng(0)
    for q in rng.uniform(-1.5, 1.5, (5, 2)):
        h = 1e-6
        grad = [(_urdf_potential(q + h * e) - _urdf_potential(q - h * e)) / (2 * h) for e in np.eye(2)]
        tau = gravity_torques(m, q[None], inertials_of(m))[0]
        assert tau == pytest.approx(-np.array(grad), abs=1e-6)


def test_lump_inertials_parallel_axes():
    """Two point-like halves of a rod lump into the rod's inertia about its centre."""
    X = np.array([[1.0, -0.5, 0, 0, 0, 0, 0, 0, 0, 0], [1.0, 0.5, 0, 0, 0, 0, 0, 0, 0, 0]])
    out = lump_inertials(X, [0, 0], 1)[0]
    assert out[0] == 2.0 and out[1:4] == pytest.approx([0, 0, 0])
    assert out[[4, 7, 9]] == pytest.approx([0.0, 0.5, 0.5])         # Σ m d² about y and z


def _compliant_data(noise=5e-5, n=300, seed=0):
    m = _panda().with_tool_points([[0, 0, 0.15], [0.05, 0, 0.1], [0, 0.05, 0.1]])
    truth = m.replace(compliance=C_TRUE).with_parameters({"a3": 0.0830, "theta2": 0.001})
    q = m.random_configurations(n, rng=seed)
    p = tool_points(truth, effective_joints(truth, q)).reshape(n, -1, 3)
    return m, truth, q, p + np.random.default_rng(seed + 1).normal(0, noise, p.shape)


def test_api_identifies_compliance_within_its_sigma():
    m, truth, q, p = _compliant_data()
    res = api.identify_mocap(m, q, p, compliance=True)
    est = ~np.isnan(res.compliance_std)
    z = (res.compliance[est] - C_TRUE[est]) / res.compliance_std[est]
    assert est[1:6].all() and np.abs(z).max() < 3.5
    assert np.array_equal(res.model.compliance, res.compliance)    # the model carries it
    rms = api.evaluate_mocap(res.model, q, p)["rms"]                 # the API applies the compliance
    rms_rigid = api.evaluate_mocap(res.model.replace(compliance=None), q, p)["rms"]
    assert rms < 1.5 * 5e-5 * np.sqrt(3) < rms_rigid


def test_fit_uses_the_torques_its_consumers_compute():
    """The identified model's consumers compute τ with its own (identified) geometry; the fit
    re-solves with those torques, so its residuals are the consumers' (noise-free data: before,
    τ of the start geometry left 5.6 µm between the two and 8 µm RMS)."""
    from cobot_calib.identify.validation import mocap_errors

    m, truth, q, p = _compliant_data(noise=0.0)
    res = api.identify_mocap(m, q, p, compliance=True)
    e = mocap_errors(res.model, q, p, align=False)
    assert np.nanmax(np.abs(res.residuals - e)) < 1e-9
    assert np.sqrt(np.nanmean(e ** 2)) < 2e-6


def test_a_compliant_start_is_held_not_counted_twice():
    """Identifying the geometry from a compliant start (no compliance asked): the start's
    compliance is applied to the joints once and kept on the result (a rigid start cannot fit)."""
    m, truth, q, p = _compliant_data(noise=0.0)
    start = m.replace(compliance=C_TRUE)
    res = api.identify_mocap(start, q, p)
    assert np.array_equal(res.model.compliance, C_TRUE)
    # τ comes from the start's geometry (a3 off by 0.5 mm): a few µm of the 0.1-1 mm deflection
    assert res.rms < 1e-5 < 1e-4 < api.identify_mocap(m, q, p).rms
    assert res.model.a[2] == pytest.approx(0.0830, abs=2e-5)


def test_compensate_reaches_targets_with_the_compliant_model():
    from cobot_calib.apps.compensate.run import compensate
    from cobot_calib.apps.compensate.targets import Targets

    m = _panda().replace(compliance=C_TRUE * 3).with_tool_points([[0, 0, 0.1]])
    q_true = m.random_configurations(5, rng=3, margin=0.3)
    target = tool_points(m, effective_joints(m, q_true)).reshape(-1, 3)
    targets = Targets(position=target, rotation=None, joints=q_true + 0.01, lines=np.arange(5) + 2, path="t.csv")
    res = compensate(m, targets)
    assert res.solved.all()
    reached = tool_points(m, effective_joints(m, res.q)).reshape(-1, 3)
    assert np.abs(reached - target).max() < 1e-5


def test_dataset_compliance_needs_inertials():
    from cobot_calib.config import DatasetSpec
    from cobot_calib.tasks.methods import _compliance

    spec = DatasetSpec(method="mocap", sessions=["s"], compliance=["joint2", "joint9"])
    with pytest.raises(InputError, match="joint9"):
        _compliance(_panda(), spec)
    with pytest.raises(InputError, match="inertials"):
        _compliance(load_model("aubo_i5"), DatasetSpec(method="mocap", sessions=["s"], compliance=True))
    with pytest.raises(ValueError, match="compliance"):
        DatasetSpec(method="geometric", sessions=["s"], compliance=True)


def _truth_error(model, truth, k):
    t = truth.with_tool_points([truth.tool_points[k]])
    q = t.random_configurations(2000, rng=5, margin=0.2)
    mm = model.with_tool_points(model.tool_points[:1])
    a, b = tool_points(mm, effective_joints(mm, q)), tool_points(t, effective_joints(t, q))
    T, _ = fit_rigid_transform(a, b)
    return float(np.linalg.norm(transform_points(T, a) - b, axis=1).mean())


def _simulate_and_run(root, presets):
    from cobot_calib.dag.run import run_pipeline

    raw = root / "raw"
    for extra in ([], ["--pipeline-config", str(root / "full.yaml")]):
        out = subprocess.run([sys.executable, "-m", "cobot_calib", "simulate", "--small", *presets, "--raw", str(raw),
                              *extra], capture_output=True, text=True)
        assert out.returncode == 0, out.stderr
    cfg = yaml.safe_load((root / "full.yaml").read_text())
    pall = {k: v for k, v in cfg["datasets"]["Pall"].items() if k != "repeat_by"}
    cfg["datasets"] = {"Pall": pall, "PallC": {**pall, "compliance": True}}
    cfg["validation"] = ["grid"]
    (root / "pipeline.yaml").write_text(yaml.safe_dump(cfg))
    code = run_pipeline(config=root / "pipeline.yaml", raw=raw, processed=root / "processed",
                        reports=root / "reports", scheduler="sync", verbose=False, allow_untrusted=True)
    assert code == 0
    truth = load_model(raw / "_truth/model.yaml")
    return {ds: load_model(root / f"reports/{ds}/model.yaml") for ds in ("Pall", "PallC")}, truth


@pytest.mark.slow
def test_pipeline_run_identifies_a_compliant_truth(tmp_path):
    """``pipeline simulate --preset compliant`` → ``pipeline run`` with ``compliance: true``:
    every estimated c_i within 2σ of the truth, the workspace error back at the rigid level
    (that of a rigid model on rigid-truth data of the same preset), which the rigid model on
    the compliant data misses by far; the report shows the compliances, validation uses them."""
    models, truth = _simulate_and_run(tmp_path / "c", ["--preset", "compliant"])
    assert np.allclose(truth.compliance, C_TRUE)
    m = models["PallC"]
    src = yaml.safe_load((tmp_path / "c/reports/PallC/model.yaml").read_text())
    sd = np.array([np.nan if v is None else v for v in src["std"]["compliance"]])
    est = np.isfinite(sd)
    assert est[1:6].all()
    assert np.all(np.abs(m.compliance[est] - C_TRUE[est]) < 2 * sd[est]), (m.compliance, sd)
    rigid_models, rigid_truth = _simulate_and_run(tmp_path / "r", [])
    rigid_level = _truth_error(rigid_models["Pall"], rigid_truth, 1)
    e_comp = _truth_error(m, truth, 1)
    assert e_comp < 1.5 * rigid_level, (e_comp, rigid_level)
    assert _truth_error(models["Pall"], truth, 1) > 5 * rigid_level
    assert "## Joint compliance" in (tmp_path / "c/reports/PallC/report.md").read_text()
