"""URDF files: read a serial chain (revolute, continuous, prismatic and fixed joints) into a
DH model, and write a model as URDF.

The XML is read with the standard library's ElementTree on purpose: the reader needs only the
joint elements, must report the exact line of malformed XML, and must not depend on meshes
being resolvable (yourdfpy, the URDF client the tests use, loads the written files back).
The maths (chain → DH) is :func:`pipeline.kinematics.serial_chain.model_from_chain`.
"""
from __future__ import annotations

import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from pipeline.errors import InputError
from pipeline.geometry import make_transform
from pipeline.kinematics.dh import trans
from pipeline.kinematics.model import RobotModel
from pipeline.kinematics.serial_chain import CONTINUOUS_LIMIT, ChainJoint, chain, fixed_parts, model_from_chain

def _floats(text: str | None, n: int, default, where: str, file) -> np.ndarray:
    if text is None:
        return np.array(default, dtype=float)
    try:
        vals = np.array([float(v) for v in text.split()], dtype=float)
    except ValueError:
        raise InputError(f"{where}: not a list of numbers: {text!r}", file=file) from None
    if vals.shape != (n,):
        raise InputError(f"{where}: expected {n} numbers, got {text!r}", file=file)
    return vals


def origin_transform(xyz, rpy) -> np.ndarray:
    """URDF origin: translation ``xyz`` and fixed-axis roll-pitch-yaw ``R = Rz(y) Ry(p) Rx(r)``."""
    return make_transform(Rotation.from_euler("xyz", rpy).as_matrix(), xyz)


def parse_urdf(path: str | Path) -> dict[str, ChainJoint]:
    """Joints of a URDF file keyed by child link."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except FileNotFoundError:
        raise InputError("URDF file not found", file=path) from None
    except ET.ParseError as exc:
        raise InputError(f"malformed URDF XML: {exc}", file=path, row=exc.position[0]) from None
    if root.tag != "robot":
        raise InputError(f"root element is <{root.tag}>", file=path, expected="<robot>")
    joints = {}
    for j in root.findall("joint"):
        name = j.get("name", "?")
        jtype = j.get("type")
        if jtype not in ("revolute", "continuous", "prismatic", "fixed"):
            raise InputError(f"joint '{name}' has unsupported type '{jtype}'", file=path,
                             expected="revolute, continuous, prismatic or fixed")
        parent, child = j.find("parent"), j.find("child")
        if parent is None or child is None:
            raise InputError(f"joint '{name}' lacks <parent> or <child>", file=path)
        o = j.find("origin")
        xyz = _floats(o.get("xyz") if o is not None else None, 3, [0, 0, 0], f"joint '{name}' origin xyz", path)
        rpy = _floats(o.get("rpy") if o is not None else None, 3, [0, 0, 0], f"joint '{name}' origin rpy", path)
        ax = j.find("axis")
        axis = _floats(ax.get("xyz") if ax is not None else None, 3, [1, 0, 0], f"joint '{name}' axis", path)
        lim = j.find("limit")
        lower, upper, vel = -CONTINUOUS_LIMIT, CONTINUOUS_LIMIT, None
        if lim is not None and jtype != "continuous":
            lower = float(lim.get("lower", 0.0))
            upper = float(lim.get("upper", 0.0))
        if lim is not None and lim.get("velocity") is not None:
            vel = float(lim.get("velocity"))
        joints[child.get("link")] = ChainJoint(name, jtype, parent.get("link"), child.get("link"),
                                              origin_transform(xyz, rpy), axis, lower, upper, vel)
    return joints


def model_from_urdf(path: str | Path, base_link: str, tip_link: str, name: str | None = None,
                    convention: str = "standard_dh") -> RobotModel:
    """DH model of the URDF chain ``base_link → tip_link`` with FK equal to the URDF's."""
    ch = chain(parse_urdf(path), base_link, tip_link, file=path)
    if all(j.type == "fixed" for j in ch):
        raise InputError(f"chain '{base_link}' → '{tip_link}' has no moving joint", file=path)
    return model_from_chain(ch, name or Path(path).stem, convention)


# --------------------------------------------------------------------------- export
def _origin_xml(T: np.ndarray) -> str:
    with warnings.catch_warnings():  # gimbal lock: scipy zeroes one angle, the rotation stays exact
        warnings.simplefilter("ignore", UserWarning)
        rpy = Rotation.from_matrix(T[:3, :3]).as_euler("xyz")
    f = " ".join
    return (f'<origin xyz="{f(repr(float(v)) for v in T[:3, 3])}" '
            f'rpy="{f(repr(float(v)) for v in rpy)}"/>')


def to_urdf(model: RobotModel) -> str:
    """URDF text of the model: ``world → base_link → link1 … linkN → dh_frame_n → tool``,
    plus one fixed child link ``tool_point_k`` per tool point."""
    C = fixed_parts(model)
    n = model.n_joints
    lines = ['<?xml version="1.0"?>', f'<robot name="{model.name}">',
             '  <link name="world"/>', '  <link name="base_link"/>',
             '  <joint name="world_to_base" type="fixed"><parent link="world"/>'
             f'<child link="base_link"/>{_origin_xml(model.T_world_base)}</joint>']
    parent = "base_link"
    for i in range(n):
        if model.convention == "standard_dh":
            origin = np.eye(4) if i == 0 else C[i - 1]
        else:
            origin = C[i]
        link = f"link{i + 1}"
        jtype = "prismatic" if model.joint_types[i] == "prismatic" else "revolute"
        vel = 1.0 if model.v_max is None else float(model.v_max[i])
        lines.append(f'  <link name="{link}"/>')
        lines.append(f'  <joint name="{model.joint_names[i]}" type="{jtype}"><parent link="{parent}"/>'
                     f'<child link="{link}"/>{_origin_xml(origin)}<axis xyz="0 0 1"/>'
                     f'<limit lower="{float(model.q_min[i])!r}" upper="{float(model.q_max[i])!r}" '
                     f'effort="100.0" velocity="{vel!r}"/></joint>')
        parent = link
    last = C[-1] if model.convention == "standard_dh" else np.eye(4)
    lines.append(f'  <link name="dh_frame_{n}"/>')
    lines.append(f'  <joint name="dh_frame_{n}_fixed" type="fixed"><parent link="{parent}"/>'
                 f'<child link="dh_frame_{n}"/>{_origin_xml(last)}</joint>')
    lines.append('  <link name="tool"/>')
    lines.append(f'  <joint name="tool_fixed" type="fixed"><parent link="dh_frame_{n}"/>'
                 f'<child link="tool"/>{_origin_xml(model.T_last_tool)}</joint>')
    for k, p in enumerate(model.tool_points):
        lines.append(f'  <link name="tool_point_{k + 1}"/>')
        lines.append(f'  <joint name="tool_point_{k + 1}_fixed" type="fixed"><parent link="dh_frame_{n}"/>'
                     f'<child link="tool_point_{k + 1}"/>{_origin_xml(trans(*p))}</joint>')
    lines.append("</robot>")
    return "\n".join(lines) + "\n"

