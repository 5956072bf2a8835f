"""URDF files: read a serial chain (revolute, continuous, prismatic and fixed joints) into a
DH model, write a model as URDF, and write the drop-in calibrated copy of a source URDF.

The XML is read with the standard library on purpose: the reader needs only the joint
elements, must report the exact line of malformed XML, and must not depend on meshes being
resolvable; the calibrated copy is an edit of the source *text* (expat gives the byte offset
of every element), so everything but the changed joint origins stays byte-for-byte — comments,
formatting, meshes, inertials, limits, transmissions, Gazebo tags. URDF clients (yourdfpy,
Pinocchio) load the written files back in the tests.
The maths (chain → DH, calibrated DH → chain) is in :mod:`cobot_calib.kinematics.serial_chain`.
"""
from __future__ import annotations

import os
import re
import warnings
import xml.etree.ElementTree as ET
import xml.parsers.expat as expat
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import escape, unescape

import numpy as np
from scipy.spatial.transform import Rotation

from cobot_calib.errors import InputError
from cobot_calib.geometry import make_transform
from cobot_calib.io.files import atomic_write_text
from cobot_calib.kinematics.dh import rot_z, trans
from cobot_calib.kinematics.model import RobotModel
from cobot_calib.kinematics.serial_chain import (CONTINUOUS_LIMIT, ChainJoint, calibrate_chain, chain,
                                              fixed_parts, model_from_chain)


def _floats(text: str | None, n: int, default, where: str, file) -> np.ndarray:
    if text is None:
        return np.array(default, dtype=float)
    try:
        vals = np.array([float(v) for v in text.split()], dtype=float)
    except ValueError:
        raise InputError(f"{where}: not a list of numbers", file=file) from None
    if vals.shape != (n,):
        raise InputError(f"{where}: {vals.size} numbers", file=file, expected=f"{n} numbers")
    return vals


def _attr_float(el, key: str, default, where: str, file):
    text = el.get(key)
    if text is None:
        return default
    try:
        return float(text)
    except ValueError:
        raise InputError(f"{where} {key}: not a number", file=file) from None


def origin_transform(xyz, rpy) -> np.ndarray:
    """URDF origin: translation ``xyz`` and fixed-axis roll-pitch-yaw ``R = Rz(y) Ry(p) Rx(r)``."""
    return make_transform(Rotation.from_euler("xyz", rpy).as_matrix(), xyz)


def _root(path: Path):
    try:
        root = ET.parse(path).getroot()
    except FileNotFoundError:
        raise InputError("URDF file not found", file=path) from None
    except ET.ParseError as exc:
        raise InputError(f"malformed URDF XML: {exc}", file=path, row=exc.position[0]) from None
    if root.tag != "robot":
        raise InputError(f"root element is <{root.tag}>", file=path, expected="<robot>")
    return root


def parse_urdf(path: str | Path) -> dict[str, ChainJoint]:
    """Joints of a URDF file keyed by child link."""
    path = Path(path)
    root = _root(path)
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
        lower, upper, vel, effort = -CONTINUOUS_LIMIT, CONTINUOUS_LIMIT, None, None
        where = f"joint '{name}' limit"
        if lim is not None and jtype != "continuous":
            lower = _attr_float(lim, "lower", 0.0, where, path)
            upper = _attr_float(lim, "upper", 0.0, where, path)
        if lim is not None:
            vel = _attr_float(lim, "velocity", None, where, path)
            effort = _attr_float(lim, "effort", None, where, path)
            effort = effort if effort is not None and effort > 0 else None
        joints[child.get("link")] = ChainJoint(name, jtype, parent.get("link"), child.get("link"),
                                              origin_transform(xyz, rpy), axis, lower, upper, vel,
                                              effort)
    return joints


def model_from_urdf(path: str | Path, base_link: str, tip_link: str, name: str | None = None,
                    convention: str = "standard_dh") -> RobotModel:
    """DH model of the URDF chain ``base_link → tip_link`` with FK equal to the URDF's."""
    joints = parse_urdf(path)
    ch = chain(joints, base_link, tip_link, file=path)
    if all(j.type == "fixed" for j in ch):
        raise InputError(f"chain '{base_link}' → '{tip_link}' has no moving joint", file=path)
    model = model_from_chain(ch, name or Path(path).stem, convention)
    inertials = chain_inertials(path, joints, base_link, model)
    if inertials is None:
        return model
    # gravity −z of the URDF's root link, in the base frame (DH frame 0)
    from cobot_calib.kinematics.gravity import G
    return model.replace(inertials=inertials, gravity=model.T_world_base[:3, :3].T @ np.array([0.0, 0.0, -G]))


def link_inertials(path: str | Path) -> dict[str, np.ndarray]:
    """Every link's ``<inertial>`` as ``(mass, com xyz, ixx ixy ixz iyy iyz izz)`` in the link
    frame (the inertial origin's rotation applied to the tensor); massless links left out."""
    path = Path(path)
    out = {}
    for link in _root(path).findall("link"):
        el = link.find("inertial")
        if el is None:
            continue
        name = link.get("name", "?")
        where = f"link '{name}' inertial"
        m = el.find("mass")
        mass = 0.0 if m is None else _attr_float(m, "value", 0.0, f"{where} mass", path)
        if not mass > 0:
            continue
        o = el.find("origin")
        T = origin_transform(_floats(o.get("xyz") if o is not None else None, 3, [0, 0, 0], f"{where} origin xyz", path),
                             _floats(o.get("rpy") if o is not None else None, 3, [0, 0, 0], f"{where} origin rpy", path))
        it = el.find("inertia")
        keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
        i6 = np.array([_attr_float(it, k, 0.0, f"{where} inertia", path) if it is not None else np.nan for k in keys])
        I = np.array([[i6[0], i6[1], i6[2]], [i6[1], i6[3], i6[4]], [i6[2], i6[4], i6[5]]])
        I = T[:3, :3] @ I @ T[:3, :3].T
        out[name] = np.array([mass, *T[:3, 3], I[0, 0], I[0, 1], I[0, 2], I[1, 1], I[1, 2], I[2, 2]])
    return out


def chain_inertials(path, joints: dict[str, ChainJoint], base_link: str, model: RobotModel) -> np.ndarray | None:
    """``RobotModel.inertials`` (joint frames F_i) of the URDF chain: each link's
    ``<inertial>`` goes, at q = 0, to the nearest moving joint of the chain above it (links fixed
    to it, grippers, tools and other branches it carries included: :func:`lump_inertials`);
    links the chain does not move are left out. ``None`` when no link has one."""
    from cobot_calib.kinematics.gravity import lump_inertials
    from cobot_calib.kinematics.serial_chain import joint_frames, transform_inertials

    links = link_inertials(path)
    names = list(model.joint_names)
    rows, owner = [], []
    for link, x in links.items():
        T, own, name = np.eye(4), None, link
        while name != base_link and name in joints:
            j = joints[name]
            if own is None and j.name in names:
                own = names.index(j.name)
            T = j.origin @ T
            name = j.parent
        if name != base_link or own is None:
            continue
        rows.append(transform_inertials(x[None], T[None])[0])
        owner.append(own)
    if not rows:
        return None
    X = lump_inertials(np.array(rows), owner, model.n_joints)      # base link frame, q = 0
    F, _ = joint_frames(model)                                      # F_i in the base link (world)
    return transform_inertials(X, np.linalg.inv(F))


# --------------------------------------------------------------------------- export
def _attr(text: str) -> str:
    """An XML attribute value, quoted and escaped (``R&D <arm>`` → ``"R&amp;D &lt;arm&gt;"``)."""
    return '"' + escape(str(text), {'"': "&quot;"}) + '"'


def _rpy(R: np.ndarray) -> np.ndarray:
    with warnings.catch_warnings():  # gimbal lock: scipy zeroes one angle, the rotation stays exact
        warnings.simplefilter("ignore", UserWarning)
        return Rotation.from_matrix(R).as_euler("xyz")


def _origin_xml(T: np.ndarray, close: str = "/>") -> str:
    f = " ".join
    return (f'<origin xyz="{f(repr(float(v)) for v in T[:3, 3])}" '
            f'rpy="{f(repr(float(v)) for v in _rpy(T[:3, :3]))}"{close}')


def _inertial_xml(x: np.ndarray, T_link_frame: np.ndarray) -> str:
    """``<inertial>`` of one row of :attr:`RobotModel.inertials` (given in the frame that
    ``T_link_frame`` places in the link frame)."""
    T = T_link_frame @ trans(*x[1:4])
    names = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    inertia = " ".join(f'{k}="{float(v)!r}"' for k, v in zip(names, x[4:]))
    return (f"<inertial>{_origin_xml(T)}<mass value=\"{float(x[0])!r}\"/>"
            f"<inertia {inertia}/></inertial>")


def to_urdf(model: RobotModel) -> str:
    """URDF text of the model: ``world → base_link → link1 … linkN → dh_frame_n → tool``,
    plus one fixed child link ``tool_point_k`` per tool point.

    Limits: position limits and, where the model has them (``max_velocity`` / ``effort`` of the
    robot config, or a URDF source's ``<limit>``), velocity and effort limits; URDF requires
    both attributes, so an unknown one is written as ``0`` and said so in a comment (never a
    made-up value). Inertials (``inertial:`` per joint of the robot config) go to the link the
    joint moves. Names are XML-escaped.
    """
    C = fixed_parts(model)
    n = model.n_joints
    lines = ['<?xml version="1.0"?>', f'<robot name={_attr(model.name)}>']
    unknown = [k for k, v in (("velocity", model.v_max), ("effort", model.effort)) if v is None]
    if unknown:
        lines.append(f"  <!-- {' and '.join(unknown)} limits: not in the robot config, written as 0 (unknown) -->")
    lines += ['  <link name="world"/>', '  <link name="base_link"/>',
              '  <joint name="world_to_base" type="fixed"><parent link="world"/>'
              f'<child link="base_link"/>{_origin_xml(model.T_world_base)}</joint>']
    parent = "base_link"
    for i in range(n):
        if model.convention == "standard_dh":
            origin = np.eye(4) if i == 0 else C[i - 1]
            # link i+1 = ^0T_i · M(q); the joint frame F = link · Rz(θ) Tz(d)
            link_F = rot_z(model.theta[i]) @ trans(z=model.d[i])
        else:
            origin = C[i]
            link_F = np.eye(4)  # link = DH frame i = F_i
        link = f"link{i + 1}"
        jtype = "prismatic" if model.joint_types[i] == "prismatic" else "revolute"
        vel = 0.0 if model.v_max is None else float(model.v_max[i])
        eff = 0.0 if model.effort is None else float(model.effort[i])
        row = None if model.inertials is None else model.inertials[i]
        if row is not None and np.isfinite(row).all():
            lines.append(f'  <link name="{link}">{_inertial_xml(row, link_F)}</link>')
        else:
            lines.append(f'  <link name="{link}"/>')
        lines.append(f'  <joint name={_attr(model.joint_names[i])} type="{jtype}"><parent link="{parent}"/>'
                     f'<child link="{link}"/>{_origin_xml(origin)}<axis xyz="0 0 1"/>'
                     f'<limit lower="{float(model.q_min[i])!r}" upper="{float(model.q_max[i])!r}" '
                     f'effort="{eff!r}" velocity="{vel!r}"/></joint>')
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


# --------------------------------------------------------------------------- calibrated copy
@dataclass
class _Element:
    start: int                   # byte offset of '<'
    tag_end: int = -1            # byte offset after the start tag's '>'
    self_closing: bool = False
    attrs: dict = field(default_factory=dict)
    origin: "_Element | None" = None


def _tag_end(data: bytes, start: int) -> int:
    """Offset after the '>' closing the start tag at ``start`` (quotes honoured)."""
    quote = None
    for i in range(start + 1, len(data)):
        c = data[i]
        if quote is not None:
            if c == quote:
                quote = None
        elif c in (0x22, 0x27):
            quote = c
        elif c == 0x3E:
            return i + 1
    raise ValueError("unterminated tag")


def _scan(data: bytes, path: Path):
    """Joints (by name, each with its ``<origin>``), link names, mesh elements and the offset of
    ``</robot>``, with byte positions in ``data``."""
    p = expat.ParserCreate()
    stack: list[str] = []
    joints: dict[str, _Element] = {}
    links: set[str] = set()
    meshes: list[_Element] = []
    end_robot = [-1]
    current: list[_Element | None] = [None]

    def element(attrs):
        el = _Element(p.CurrentByteIndex, attrs=dict(attrs))
        el.tag_end = _tag_end(data, el.start)
        el.self_closing = data[el.tag_end - 2:el.tag_end] == b"/>"
        return el

    def start(name, attrs):
        depth = len(stack)
        stack.append(name)
        if depth == 1 and name == "joint":
            current[0] = joints[attrs.get("name", "?")] = element(attrs)
        elif depth == 1 and name == "link":
            links.add(attrs.get("name", "?"))
        elif depth == 2 and name == "origin" and stack[1] == "joint" and current[0] is not None:
            current[0].origin = element(attrs)
        elif name == "mesh" and "filename" in attrs:
            meshes.append(element(attrs))

    def end(name):
        stack.pop()
        if name == "robot" and not stack:
            end_robot[0] = p.CurrentByteIndex

    p.StartElementHandler, p.EndElementHandler = start, end
    try:
        p.Parse(data, True)
    except expat.ExpatError as exc:
        raise InputError(f"malformed URDF XML: {exc}", file=path, row=exc.lineno) from None
    return joints, links, meshes, end_robot[0]


_FILENAME = re.compile(rb"""(\bfilename\s*=\s*)(["'])(.*?)\2""", re.S)


def _relocated(value: str, source_dir: Path, out_dir: Path) -> str:
    if "://" in value or os.path.isabs(value):
        return value                     # package://, file://, absolute: valid anywhere
    return os.path.relpath(source_dir / value, out_dir)


def calibrated_urdf(source_urdf_path: str | Path, base_link: str, tip_link: str,
                    nominal_model: RobotModel, calibrated_model: RobotModel, *,
                    keep_base: bool = False, out_dir: str | Path | None = None) -> str:
    """The source URDF with the calibration in it, as text: a drop-in replacement.

    Only the ``<origin>`` of each moving joint of the chain ``base_link → tip_link`` changes
    (:func:`cobot_calib.kinematics.serial_chain.calibrate_chain`: every link keeps its place on
    its body, the axes stay as written), and one fixed link ``tool_point_<k>`` per calibrated
    tool point is added under ``tip_link`` (position: the tool point; orientation: the model's
    tool frame). Everything else — links, meshes, inertials, limits, effort, other joints,
    comments, formatting — is the source's, byte for byte; with ``out_dir`` (where the copy will
    be written), relative mesh file names are rewritten to stay valid from there. The URDF FK
    from ``base_link`` equals the calibrated model's FK (``W⁻¹ ·`` it when the robot config
    placed the chain elsewhere with ``T_world_base``; ``keep_base`` keeps the nominal base).
    ``nominal_model`` must be the model of this chain (as :func:`model_from_urdf` reads it).
    """
    path = Path(source_urdf_path)
    _root(path)                                       # clear errors for a missing / bad file
    ch = chain(parse_urdf(path), base_link, tip_link, file=path)
    result = calibrate_chain(ch, nominal_model, calibrated_model, keep_base=keep_base, file=path)
    data = path.read_bytes()
    joints, links, meshes, end_robot = _scan(data, path)
    for k in range(calibrated_model.n_tool_points):
        for nm, kind, names in ((f"tool_point_{k + 1}", "link", links),
                                (f"tool_point_{k + 1}_fixed", "joint", joints)):
            if nm in names:
                raise InputError(f"the source URDF already has a {kind} named '{nm}'", file=path,
                                 expected="no tool_point_<k> links: they are added by the calibration")
    edits: list[tuple[int, int, bytes]] = []         # (start, end, replacement)
    for name, T in result.origins.items():
        el = joints[name]
        if el.origin is None:                         # no <origin>: insert one after <joint …>
            edits.append((el.tag_end, el.tag_end, _origin_xml(T).encode()))
        else:
            close = "/>" if el.origin.self_closing else ">"
            edits.append((el.origin.start, el.origin.tag_end, _origin_xml(T, close).encode()))
    if out_dir is not None:
        src_dir, dst = path.resolve().parent, Path(out_dir).resolve()
        for el in meshes:
            tag = data[el.start:el.tag_end]
            m = _FILENAME.search(tag)
            value = unescape(m.group(3).decode("utf-8"), {"&quot;": '"', "&apos;": "'"})
            new = _relocated(value, src_dir, dst)
            if new != value:
                a, b = el.start + m.start(3), el.start + m.end(3)
                edits.append((a, b, escape(new, {'"': "&quot;", "'": "&apos;"}).encode()))
    changed = ", ".join(result.origins)
    added = [f"<!-- calibrated copy (pipeline): the origins of joints {escape(changed)} carry the "
             "calibrated model; tool points added below -->"]
    for k, T in enumerate(result.tool_frames):
        nm = f"tool_point_{k + 1}"
        added.append(f'<link name="{nm}"/>')
        added.append(f'<joint name="{nm}_fixed" type="fixed"><parent link={_attr(tip_link)}/>'
                     f'<child link="{nm}"/>{_origin_xml(T)}</joint>')
    edits.append((end_robot, end_robot, ("  " + "\n  ".join(added) + "\n").encode()))
    out = bytearray(data)
    for a, b, text in sorted(edits, key=lambda e: e[0], reverse=True):
        out[a:b] = text
    try:
        return out.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text (byte {exc.start})", file=path,
                         expected="a UTF-8 URDF file") from None


def write_calibrated_urdf(path: str | Path, source_urdf_path: str | Path, base_link: str,
                          tip_link: str, nominal_model: RobotModel, calibrated_model: RobotModel, *,
                          keep_base: bool = False) -> Path:
    """Write :func:`calibrated_urdf` to ``path`` atomically (relative mesh paths rewritten for
    ``path``'s folder), e.g. ``reports/<dataset>/calibrated.urdf``."""
    path = Path(path)
    text = calibrated_urdf(source_urdf_path, base_link, tip_link, nominal_model, calibrated_model,
                           keep_base=keep_base, out_dir=path.parent)
    return atomic_write_text(path, text)


def export_calibrated_urdf(robot: str | Path, calibrated_model: RobotModel, path: str | Path, *,
                           catalog=None, keep_base: bool = False) -> Path | None:
    """``calibrated.urdf`` for a robot whose config names a URDF chain (``urdf: {file,
    base_link, tip_link}``): the nominal model and the source URDF come from the robot config
    (a name in ``configs/robots/`` or a YAML path; ``catalog`` for the project). Returns the
    path written, or ``None`` for a DH-only robot (nothing to write: its ``model.urdf`` is the
    URDF). The one call a DAG task needs after ``export_model``."""
    from cobot_calib.catalog import Catalog
    from cobot_calib.config import ModelFile, load_yaml
    from cobot_calib.io.models import model_from_spec

    cfg = (catalog or Catalog.default()).robot_config(robot)
    spec = load_yaml(ModelFile, cfg)
    if spec.urdf is None:
        return None
    source = Path(spec.urdf.file)
    if not source.is_absolute():
        source = (Path(cfg).parent / source).resolve()
    nominal = model_from_spec(spec, cfg)
    return write_calibrated_urdf(path, source, spec.urdf.base_link, spec.urdf.tip_link, nominal,
                                 calibrated_model, keep_base=keep_base)
