"""Robot configs and calibrated models on disk: ``configs/robots/*.yaml`` and ``model.yaml``
(DESIGN.md §6, one schema: :class:`cobot_calib.config.ModelFile`), and ``model.urdf``."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from cobot_calib.catalog import Catalog
from cobot_calib.config import ModelFile, load_yaml
from cobot_calib.errors import InputError
from cobot_calib.io.files import atomic_write_text
from cobot_calib.kinematics.dh import convert
from cobot_calib.kinematics.model import BASE_KEYS, DH_KEYS, RobotModel
from cobot_calib.io.urdf import model_from_urdf, to_urdf
from cobot_calib.kinematics.gravity import G
from cobot_calib.kinematics.serial_chain import dh_to_joint_frames, joint_frames, transform_inertials


def model_from_spec(spec: ModelFile, path: str | Path) -> RobotModel:
    """Build a :class:`RobotModel` from a validated config (``path`` for messages and for
    resolving a relative URDF path)."""
    path = Path(path)
    if spec.urdf is not None:
        urdf = Path(spec.urdf.file)
        if not urdf.is_absolute():
            urdf = (path.parent / urdf).resolve()
        model = model_from_urdf(urdf, spec.urdf.base_link, spec.urdf.tip_link, name=spec.robot)
        model = convert(model, spec.convention)
    else:
        joints = spec.joints
        missing = [j.name for j in joints if j.limits is None]
        if missing:
            raise InputError(f"joints {missing} have no 'limits'", file=path, key="joints.*.limits",
                             expected="[min, max] in rad (revolute) or m (prismatic)")
        vmax = [j.max_velocity for j in joints]
        effort = [j.effort for j in joints]
        model = RobotModel(
            name=spec.robot, convention=spec.convention,
            joint_names=[j.name for j in joints], joint_types=[j.type for j in joints],
            a=[j.a for j in joints], alpha=[j.alpha for j in joints],
            d=[j.d for j in joints], theta=[j.theta for j in joints],
            q_min=[j.limits[0] for j in joints], q_max=[j.limits[1] for j in joints],
            v_max=None if any(v is None for v in vmax) else vmax,
            effort=None if any(v is None for v in effort) else effort)
        model = _with_inertials(model, joints)
        if spec.tool_frame is not None:
            model = model.replace(T_last_tool=np.array(spec.tool_frame, float))
        if spec.tool_points is None:
            model = model.replace(tool_points=model.T_last_tool[:3, 3][None])
    if spec.tool_points is not None:
        model = model.with_tool_points(spec.tool_points)
    if spec.T_world_base is not None:
        model = model.replace(T_world_base=np.array(spec.T_world_base, float))
    R = model.T_world_base[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
        raise InputError("T_world_base rotation block is not orthonormal", file=path, key="T_world_base")
    return _with_compliance_inputs(model, spec, path)


def _with_compliance_inputs(model: RobotModel, spec: ModelFile, path: Path) -> RobotModel:
    """``inertials:`` (world frame at q = 0 → joint frames F_i, overriding the URDF's / the
    joints'), ``payload:``, ``gravity:`` (base frame; default −z of the file's world frame when
    the model has inertials) and ``compliance:`` of a robot config / model.yaml."""
    n = model.n_joints
    if spec.inertials:
        unknown = sorted(set(spec.inertials) - set(model.joint_names))
        if unknown:
            raise InputError(f"inertials for unknown joints {unknown}", file=path, key="inertials",
                             expected=f"joint names among {list(model.joint_names)}")
        X = np.full((n, 10), np.nan) if model.inertials is None else np.array(model.inertials, float)
        F, _ = joint_frames(model)
        for i, nm in enumerate(model.joint_names):
            b = spec.inertials.get(nm)
            if b is not None:
                Fi = np.linalg.inv(F[i])
                X[i] = np.nan
                X[i, 0], X[i, 1:4] = b.mass, Fi[:3, :3] @ np.array(b.com) + Fi[:3, 3]
        model = model.replace(inertials=X)
    if spec.payload is not None:
        model = model.replace(payload=[spec.payload.mass, *spec.payload.com])
    if spec.gravity is not None:
        model = model.replace(gravity=np.array(spec.gravity, float))
    elif model.inertials is not None or model.payload is not None:
        model = model.replace(gravity=model.T_world_base[:3, :3].T @ np.array([0.0, 0.0, -G]))
    if spec.compliance is not None:
        c = np.array(spec.compliance, float)
        if c.shape != (n,) or not (np.isfinite(c).all() and (c >= 0).all()):
            raise InputError(f"compliance: {c.size} values {c.tolist()}", file=path, key="compliance",
                             expected=f"{n} joint compliances ≥ 0 (rad/N·m)")
        model = model.replace(compliance=c)
        if model.inertials is None and model.payload is None:
            raise InputError("compliance without inertials: the gravity torques are unknown", file=path,
                             key="inertials", expected="URDF <inertial>s, joints' inertial: or inertials:")
    return model


def _with_inertials(model: RobotModel, joints) -> RobotModel:
    """``inertial:`` of the joints (DH frame i of the file) → ``RobotModel.inertials`` (joint
    frames F_i)."""
    if all(j.inertial is None for j in joints):
        return model
    X = np.full((model.n_joints, 10), np.nan)
    for i, j in enumerate(joints):
        if j.inertial is not None:
            X[i] = [j.inertial.mass, *j.inertial.com, *j.inertial.inertia]
    # DH frame i in F_i is O_i⁻¹ (F_i = DH_i · O_i)
    T = np.linalg.inv(dh_to_joint_frames(model))
    return model.replace(inertials=transform_inertials(X, T))


def load_model(name_or_path: str | Path, catalog: Catalog | None = None) -> RobotModel:
    """A robot by name (the project's ``configs/robots/<name>.yaml``, else the packaged one,
    :meth:`Catalog.robot_config`) or any robot YAML / model.yaml path."""
    path = (catalog or Catalog.default()).robot_config(name_or_path)
    return model_from_spec(load_yaml(ModelFile, path), path)


def robot_files(name_or_path: str | Path, catalog: Catalog | None = None) -> list[Path]:
    """The files a robot's model is read from: its YAML and the URDF it names (for
    fingerprints: an edited robot config reruns everything that used it)."""
    path = (catalog or Catalog.default()).robot_config(name_or_path)
    files = [path]
    try:
        spec = load_yaml(ModelFile, path)
    except InputError:
        return files            # the reader reports it where the model is needed
    if spec.urdf is not None:
        urdf = Path(spec.urdf.file)
        files.append(urdf if urdf.is_absolute() else (path.parent / urdf).resolve())
    return files


def _num(v: float) -> float:
    return float(np.round(float(v), 15)) if abs(v) > 0 else 0.0


def model_to_dict(model: RobotModel, std: dict[str, float | None] | None = None,
                  source: dict | None = None) -> dict:
    """The model.yaml contract as a plain dict (SI units). ``std``: 1σ per parameter name
    (:meth:`RobotModel.parameter_names`), ``None`` where fixed."""
    joints = []
    inertials = None if model.inertials is None else \
        transform_inertials(model.inertials, dh_to_joint_frames(model))   # F_i -> DH frame i
    for i in range(model.n_joints):
        j = {"name": model.joint_names[i], "type": model.joint_types[i]}
        j.update({k: float(getattr(model, k)[i]) for k in DH_KEYS})
        j["limits"] = [float(model.q_min[i]), float(model.q_max[i])]
        if model.v_max is not None:
            j["max_velocity"] = float(model.v_max[i])
        if model.effort is not None:
            j["effort"] = float(model.effort[i])
        if inertials is not None and np.isfinite(inertials[i]).all():
            x = [_num(v) for v in inertials[i]]
            j["inertial"] = {"mass": x[0], "com": x[1:4], "inertia": x[4:]}
        joints.append(j)
    out = {"robot": model.name, "convention": model.convention, "joints": joints,
           "tool_points": [[float(v) for v in p] for p in model.tool_points],
           "tool_frame": [[float(v) for v in r] for r in model.T_last_tool],
           "T_world_base": [[float(v) for v in r] for r in model.T_world_base]}
    out.update(_compliance_dict(model))
    if std is not None:
        g = std.get
        out["std"] = {
            "joints": [{k: g(f"{k}{i + 1}") for k in DH_KEYS} for i in range(model.n_joints)],
            "tool_points": [[g(f"tool{j + 1}_{c}") for c in "xyz"] for j in range(model.n_tool_points)],
            "T_world_base": {k: g(f"base_{k}") for k in BASE_KEYS}}
        if model.compliance is not None:
            cs = [g(f"c{i + 1}") for i in range(model.n_joints)]
            out["std"]["compliance"] = [float(v) if v is not None and np.isfinite(v) else None for v in cs]
    if source is not None:
        out["source"] = source
    return out


def _compliance_dict(model: RobotModel) -> dict:
    """``compliance`` (rad/N·m), ``gravity`` (m/s², base frame), ``payload`` and the bodies
    whose inertia tensor is unknown (``inertials:``, mass and centre in the world frame at
    q = 0) — what FK needs to recompute the gravity torques of a compliant model."""
    out = {}
    if model.inertials is not None:
        X = np.asarray(model.inertials, float)
        partial = np.isfinite(X[:, :4]).all(axis=1) & ~np.isfinite(X).all(axis=1)
        if partial.any():
            F, _ = joint_frames(model)
            out["inertials"] = {
                model.joint_names[i]: {"mass": _num(X[i, 0]),
                                       "com": [_num(v) for v in F[i, :3, :3] @ X[i, 1:4] + F[i, :3, 3]]}
                for i in np.flatnonzero(partial)}
    if model.payload is not None:
        out["payload"] = {"mass": _num(model.payload[0]), "com": [_num(v) for v in model.payload[1:]]}
    if model.gravity is not None and (model.inertials is not None or model.payload is not None):
        out["gravity"] = [_num(v) for v in model.gravity]
    if model.compliance is not None:
        out["compliance"] = [_num(v) for v in model.compliance]
    return out


def dump_model_yaml(model: RobotModel, std=None, source=None) -> str:
    header = ("# Kinematic model (pipeline model.yaml contract): SI units (m, rad).\n"
              f"# convention: {model.convention}; tool_points in the last joint frame.\n")
    return header + yaml.safe_dump(model_to_dict(model, std, source), sort_keys=False,
                                   default_flow_style=None, width=120)


def write_model_yaml(model: RobotModel, path: str | Path, std=None, source=None) -> Path:
    """Write ``model.yaml`` atomically."""
    return atomic_write_text(path, dump_model_yaml(model, std, source))


def write_model_urdf(model: RobotModel, path: str | Path) -> Path:
    """Write ``model.urdf`` atomically."""
    return atomic_write_text(path, to_urdf(model))


def export_model(model: RobotModel, folder: str | Path, std=None, source=None) -> tuple[Path, Path]:
    """``folder/model.yaml`` and ``folder/model.urdf``."""
    folder = Path(folder)
    return (write_model_yaml(model, folder / "model.yaml", std, source),
            write_model_urdf(model, folder / "model.urdf"))
