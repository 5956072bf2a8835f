"""OptiTrack Motive CSV reader (export format versions 1.21–1.25).

Layout of an export (``docs/readers.md`` has the full description)::

    Format Version,1.23,Take Name,…,Export Frame Rate,240.000000,…,Length Units,Millimeters,…
    <blank line>
    ,Type,Rigid Body,…,Rigid Body Marker,…,Marker,…
    ,Name,Tool,…,Tool:Marker1,…,Base:Marker1,…
    ,ID,1,…
    ,Parent,…                                   (1.25 only; any of these rows may be missing)
    ,,Rotation,…,Position,…,Mean Marker Error,Position,…,Marker Quality,…
    Frame,Time (Seconds),X,Y,Z,W,X,Y,Z,,X,Y,Z,,X,Y,Z,…
    0,0.000000,…

The reader does not count lines: it finds the ``Frame,`` row, labels the rows above it by
their second cell (``Type``, ``Name``, ``ID``, ``Parent``, and the unlabelled
Rotation/Position row), groups the columns by (type, name), and parses the numeric block with
pyarrow (:mod:`cobot_calib.io.tables`). Blank cells are NaN (an occluded marker, an untracked
body). Lengths come out in metres and in a robot-style Z-up world:

``up_axis: y`` (Motive's default): ``p_world = R_world_file · p_file`` with
``R_world_file = Rx(+90°) = [[1, 0, 0], [0, 0, −1], [0, 1, 0]]``, i.e.
``(x, y, z)_file → (x, −z, y)_world`` — a proper rotation (det = +1), so handedness is kept;
Motive's up (+y) becomes +z. Rigid-body orientations follow as
``q_world_body = q_world_file ⊗ q_file_body`` with ``q_world_file = (sin 45°, 0, 0, cos 45°)``
(x, y, z, w), so a body's marker offsets in its own frame are unchanged.
``up_axis: z``: the file is already Z-up; ``R_world_file = I``.
"""
from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import NamedTuple

import numpy as np

from cobot_calib.errors import InputError
from cobot_calib.io.tables import (TextFile, check_increasing, check_position_range, read_numeric,
                                shown, split_fields)

SUPPORTED_VERSIONS = ("1.21", "1.22", "1.23", "1.24", "1.25")
LENGTH_UNITS = {"meters": 1.0, "centimeters": 0.01, "millimeters": 0.001}
HEADER_LABELS = ("Type", "Name", "ID", "Parent", "")
MAX_HEADER_LINES = 64
MAX_TRAVEL_M = 10.0            # nothing in a calibration session moves farther than this
TIME_TOLERANCE_S = 1.05e-3     # Motive rounds "Time (Seconds)" to the millisecond

_S = math.sqrt(0.5)
R_WORLD_FILE = {"z": np.eye(3), "y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])}
Q_WORLD_FILE = {"z": np.array([0.0, 0.0, 0.0, 1.0]), "y": np.array([_S, 0.0, 0.0, _S])}

_METADATA_KEYS = {          # line 1 key → (metadata key, parser)
    "Format Version": ("format_version", str),
    "Take Name": ("take_name", str),
    "Take Notes": ("take_notes", str),
    "Capture Frame Rate": ("capture_frame_rate", float),
    "Export Frame Rate": ("export_frame_rate", float),
    "Capture Start Time": ("capture_start_time", str),
    "Capture Start Frame": ("capture_start_frame", int),
    "Total Frames in Take": ("total_frames", int),
    "Total Exported Frames": ("total_exported_frames", int),
    "Rotation Type": ("rotation_type", str),
    "Length Units": ("length_units", str),
    "Coordinate Space": ("coordinate_space", str),
}


class RigidBody(NamedTuple):
    """One rigid body's pose per frame, in the Z-up world (metres); NaN where untracked."""

    quat: np.ndarray        # (N, 4) x, y, z, w — orientation of the body in the world
    position: np.ndarray    # (N, 3) m
    error: np.ndarray       # (N,) m, Motive's mean marker error (all NaN if not exported)


@dataclass(frozen=True)
class MotiveTake:
    """A Motive take: metadata, per-frame time, and every asset, in metres and Z-up.

    ``markers`` holds labelled markers (type ``Marker``) and ``rigid_body_markers`` the solved
    positions of rigid-body markers (type ``Rigid Body Marker``), both under their names exactly
    as Motive writes them (``Base:Marker1``); the two may share a name. ``unlabeled`` holds the
    ``Unlabeled …`` markers; ``marker_quality`` the Marker Quality columns (0–1) by marker name.
    """

    path: Path
    metadata: dict
    time: np.ndarray                       # (N,) s
    frame: np.ndarray                      # (N,) int64
    rigid_bodies: dict[str, RigidBody]
    markers: dict[str, np.ndarray]
    rigid_body_markers: dict[str, np.ndarray]
    unlabeled: dict[str, np.ndarray]
    marker_quality: dict[str, np.ndarray] = field(default_factory=dict)
    R_world_file: np.ndarray = field(default_factory=lambda: np.eye(3))
    ignored: tuple[str, ...] = ()          # assets of types this reader does not use (bones…)
    warnings: tuple[str, ...] = ()

    @property
    def n_frames(self) -> int:
        return int(self.time.shape[0])

    def rigid_body(self, name: str, *, key: str | None = None) -> RigidBody:
        """The named rigid body; an error names the file, the asking config key and the bodies
        the take has, or says that the body is never tracked."""
        if name not in self.rigid_bodies:
            raise InputError(f"rigid body '{name}' is not in the take", file=self.path,
                             key=key or name, expected=_one_of(self.rigid_bodies))
        body = self.rigid_bodies[name]
        _require_visible(self.path, f"rigid body '{name}'", body.position, key or name)
        return body

    def marker(self, name: str, *, kind: str = "auto", key: str | None = None) -> np.ndarray:
        """(N, 3) positions of the named marker. ``kind``: ``marker`` (labelled), ``rigid_body``
        (solved rigid-body marker), ``unlabeled``, or ``auto`` (that order)."""
        pools = {"marker": self.markers, "rigid_body": self.rigid_body_markers,
                 "unlabeled": self.unlabeled}
        if kind != "auto" and kind not in pools:
            raise ValueError(f"kind must be auto, {', '.join(pools)}; got {kind!r}")
        for pool_kind, pool in pools.items():
            if kind in ("auto", pool_kind) and name in pool:
                _require_visible(self.path, f"marker '{name}'", pool[name], key or name)
                return pool[name]
        known = {**self.unlabeled, **self.rigid_body_markers, **self.markers}
        raise InputError(f"marker '{name}' is not in the take", file=self.path, key=key or name,
                         expected=_one_of(known))


def _one_of(names: Iterable[str], most: int = 20) -> str:
    names = list(names)
    if not names:
        return "an asset of that name, but the take has none of that kind"
    shown = ", ".join(f"'{n}'" for n in names[:most])
    return f"one of {shown}" + (f" … ({len(names)} in all)" if len(names) > most else "")


def _require_visible(path, what: str, xyz: np.ndarray, key: str) -> None:
    if xyz.shape[0] and not np.isfinite(xyz).all(axis=1).any():
        raise InputError(f"{what} is never visible (blank in all {xyz.shape[0]} frames)",
                         file=path, key=key, expected="at least one frame with a position")


# --------------------------------------------------------------------------- metadata
_AM_WORDS = {"am", "a.m.", "de", "de.", "vorm", "vorm.", "sa", "ص"}
_PM_WORDS = {"pm", "p.m.", "du", "du.", "nachm", "nachm.", "ch", "م"}
_AM_CJK = ("上午", "午前", "오전")
_PM_CJK = ("下午", "午後", "오후")
_STAMP = re.compile(r"(\d{4})[-/.](\d{1,2})[-/.](\d{1,2})\D+?(\d{1,2})[.:](\d{2})[.:](\d{2})"
                    r"(?:[.:,](\d{1,6}))?")


def parse_capture_start(text: str) -> datetime | None:
    """Motive's localised ``Capture Start Time`` (``2023-03-29 06.23.40.520 下午``,
    ``2023-11-28 10.27.58.765 DU.``, ``2019-02-11 03.52.41.548 PM``) → a naive local datetime.
    A 12-hour clock is resolved with the AM/PM word in English, Chinese, Japanese, Korean,
    Hungarian, German; an unparseable text gives ``None`` (never an error)."""
    m = _STAMP.search(text or "")
    if m is None:
        return None
    rest = (text[:m.start()] + " " + text[m.end():]).lower()
    words = set(rest.replace(",", " ").split())
    pm = bool(words & _PM_WORDS) or any(w in rest for w in _PM_CJK)
    am = bool(words & _AM_WORDS) or any(w in rest for w in _AM_CJK)
    year, month, day, hour, minute, second = (int(g) for g in m.groups()[:6])
    if pm and hour < 12:
        hour += 12
    elif am and hour == 12:
        hour = 0
    micro = int((m.group(7) or "0").ljust(6, "0")[:6])
    try:
        return datetime(year, month, day, hour, minute, second, micro)
    except ValueError:
        return None


def _parse_metadata(path: Path, cells: list[str]) -> dict:
    raw = {cells[i]: cells[i + 1] if i + 1 < len(cells) else "" for i in range(0, len(cells), 2)
           if cells[i]}
    meta: dict = {"raw": raw}
    for name, (key, conv) in _METADATA_KEYS.items():
        if name not in raw:
            continue
        value = raw[name]
        try:
            meta[key] = conv(float(value)) if conv is int else conv(value)
        except ValueError:
            raise InputError(f"'{name}' is not a number", file=path, row=1, key=name,
                             expected="a number") from None
    meta["capture_start"] = parse_capture_start(meta.get("capture_start_time", ""))
    return meta


# --------------------------------------------------------------------------- header
@dataclass
class _Header:
    meta: dict
    rows: dict[str, list[str]]       # label → cells, padded to the width
    frame_line: int
    offset: int                       # byte offset of the first data row
    data_width: int                   # fields in the first data row


def _read_header(file: TextFile) -> _Header:
    path = file.path
    lines = file.lines()
    line_no, text, offset = next(lines)
    first = split_fields(text)
    if not first or first[0] != "Format Version":
        raise InputError("line 1 is not a Motive header", file=path, row=1,
                         expected="a Motive CSV export starting 'Format Version,1.2x,…' (export "
                                  "with 'Header information' enabled)")
    meta = _parse_metadata(path, first)
    version = meta.get("format_version", "")
    if version not in SUPPORTED_VERSIONS:
        said = shown(version) if re.fullmatch(r"[\d.]{0,12}", version) else "(not a version number)"
        raise InputError(f"unsupported Motive CSV format version {said}", file=path, row=1,
                         key="Format Version", expected=f"one of {', '.join(SUPPORTED_VERSIONS)}")
    rows: dict[str, list[str]] = {}
    label_lines: dict[str, int] = {}
    for line_no, text, offset in lines:
        if line_no > MAX_HEADER_LINES:
            break
        if not text.strip():
            continue
        cells = split_fields(text)
        if cells[0] == "Frame":
            break
        label = cells[1] if len(cells) > 1 else ""
        if cells[0] or label not in HEADER_LABELS:
            what = f"first cell {shown(cells[0])}" if cells[0] else f"label {shown(label)}"
            raise InputError(f"unknown header row ({what})", file=path, row=line_no,
                             expected="rows labelled ',Type', ',Name', ',ID', ',Parent' or the "
                                      "',,Rotation/Position' row, then the 'Frame,' row")
        if label in rows:
            raise InputError(f"second header row labelled '{label}' (first on line "
                             f"{label_lines[label]})", file=path, row=line_no,
                             expected="each header row once")
        rows[label], label_lines[label] = cells, line_no
    else:
        cells = [""]
    if line_no > MAX_HEADER_LINES or cells[0] != "Frame":
        raise InputError(f"no 'Frame,' row in the first {MAX_HEADER_LINES} lines", file=path,
                         expected="the Motive column header 'Frame,Time (Seconds),X,Y,Z,…'")
    frame_line = line_no
    if len(cells) < 2 or not cells[1].startswith("Time"):
        raise InputError(f"second column is {shown(cells[1] if len(cells) > 1 else '')}", file=path,
                         row=frame_line, column="Time (Seconds)",
                         expected="'Frame,Time (Seconds),…'")
    for need in ("Type", "Name"):
        if need not in rows:
            raise InputError(f"no ',{need},…' header row", file=path, row=frame_line,
                             expected="the Type and Name rows above the 'Frame,' row")
    rows.setdefault("", [])
    rows["axis"] = cells
    data_width = 0
    for _, text, _ in lines:
        if text.strip():
            data_width = len(split_fields(text))
            break
    if data_width == 0:
        raise InputError("the take has no data rows", file=path, row=frame_line + 1,
                         expected="at least one frame after the 'Frame,' row")
    width = max(len(c) for c in rows.values())
    for label, cells in rows.items():
        rows[label] = cells + [""] * (width - len(cells))
    return _Header(meta, rows, frame_line, offset, data_width)


class _Group(NamedTuple):
    type: str
    name: str
    fields: dict        # (sub-header lower-case, axis upper-case) → field index


def _groups(path: Path, header: _Header) -> list[_Group]:
    rows = header.rows
    types, names = rows["Type"], rows["Name"]
    ids = rows.get("ID", [""] * len(types))
    groups: list[_Group] = []
    seen: set[tuple[str, str]] = set()
    prev = None
    for j in range(2, len(types)):
        if not types[j]:
            prev = None                     # TimeCode and other per-frame text columns
            continue
        key = (types[j], names[j], ids[j])
        if key != prev:
            if (types[j], names[j]) in seen:
                raise InputError(f"{types[j]} '{names[j]}' appears twice", file=path,
                                 row=header.frame_line - 1, column=f"field {j + 1}",
                                 expected="unique asset names")
            seen.add((types[j], names[j]))
            groups.append(_Group(types[j], names[j], {}))
            prev = key
        groups[-1].fields[(rows[""][j].lower(), rows["axis"][j].upper())] = j
    return groups


def _xyz(path, group: _Group, sub: str, axes: str = "XYZ", line: int | None = None) -> list[int]:
    idx = [group.fields.get((sub, a)) for a in axes]
    if None in idx:
        have = ", ".join(f"{s or '-'} {a or '-'}" for s, a in group.fields) or "none"
        raise InputError(f"{group.type} '{group.name}' has no {sub.title()} "
                         f"{'/'.join(axes)} columns (it has: {have})", file=path, row=line,
                         column=group.name, expected=f"{sub.title()} {', '.join(axes)}")
    return idx


def _extra(group: _Group, sub: str) -> int | None:
    return next((j for (s, _), j in group.fields.items() if s == sub), None)


# --------------------------------------------------------------------------- reader
def read_motive(path: str | Path, *, up_axis: str = "y",
                rigid_bodies: Iterable[str] | Mapping[str, str] = (),
                markers: Iterable[str] | Mapping[str, str] = (),
                check_range: bool = True) -> MotiveTake:
    """Read a Motive CSV export into a :class:`MotiveTake` (metres, Z-up world, see module doc).

    ``rigid_bodies`` / ``markers``: names that must be present and visible in at least one frame
    (a mapping name → config key makes the error name the key, e.g. ``mocap.tool_body``).
    ``check_range=False`` skips the unit plausibility check (positions within 50 m, travel
    within 10 m).
    """
    if up_axis not in R_WORLD_FILE:
        raise InputError(f"up_axis '{up_axis}'", file=path, key="mocap.up_axis",
                         expected="'y' or 'z'")
    file = TextFile.read(path)
    path = file.path
    header = _read_header(file)
    meta = header.meta
    groups = _groups(path, header)
    scale = _length_scale(path, meta)
    bodies, points, ignored = _plan(path, header, groups, meta)

    header_width = max((j + 1 for j, c in enumerate(header.rows["Type"]) if c), default=2)
    n_fields = header.data_width
    if n_fields < header_width:
        raise InputError(f"row has {n_fields} fields", file=path, row=header.frame_line + 1,
                         expected=f"at least {header_width} fields, as in the header")
    extra = list(range(header_width, n_fields))
    columns = [0, 1] + sorted({j for b in bodies for j in b[1] + b[2] + b[3]}
                              | {j for p in points for j in p[2] + p[3]}) + extra
    labels = _labels(header, columns)
    block = read_numeric(file, header.offset, header.frame_line + 1, n_fields, columns, labels)
    col = {j: k for k, j in enumerate(columns)}
    values = block.values
    if extra:
        used = ~np.isnan(values[:, [col[j] for j in extra]])
        if used.any():
            i, k = np.argwhere(used)[0]
            raise InputError("data beyond the last header column", file=path, row=block.line(i),
                             column=f"field {extra[k] + 1}",
                             expected=f"{header_width} columns, as named in the header")

    frame_f = values[:, 0]
    check_increasing(path, frame_f, "Frame", block.locate, unit="")
    if np.any(frame_f != np.round(frame_f)):
        i = int(np.flatnonzero(frame_f != np.round(frame_f))[0])
        raise InputError(f"frame number {frame_f[i]:g}", file=path, row=block.line(i),
                         column="Frame", expected="an integer")
    time_col = values[:, 1]
    check_increasing(path, time_col, "Time (Seconds)", block.locate)
    frame = frame_f.astype(np.int64)
    time, meta["time_source"] = _time(frame, time_col, meta)

    R = R_WORLD_FILE[up_axis]
    q_wf = Q_WORLD_FILE[up_axis]

    def position(idx):
        p = values[:, [col[j] for j in idx]] * scale
        return p if up_axis == "z" else p @ R.T

    rb_out: dict[str, RigidBody] = {}
    for name, rot, pos, err in bodies:
        q = values[:, [col[j] for j in rot]]
        error = values[:, col[err[0]]] * scale if err else np.full(len(block), np.nan)
        rb_out[name] = RigidBody(_quat_multiply(q_wf, q) if up_axis == "y" else q,
                                 position(pos), error)
    pools: dict[str, dict[str, np.ndarray]] = {"marker": {}, "rigid_body": {}, "unlabeled": {}}
    quality: dict[str, np.ndarray] = {}
    for kind, name, pos, qual in points:
        pools[kind][name] = position(pos)
        if qual:
            quality[name] = values[:, col[qual[0]]]

    if check_range:
        _check_units(path, block, meta, [(f"rigid body '{n}'", b.position) for n, b in rb_out.items()]
                     + [(f"marker '{n}'", p) for pool in pools.values() for n, p in pool.items()])

    warnings = []
    expected_rows = meta.get("total_exported_frames")
    if expected_rows is not None and expected_rows != len(block):
        warnings.append(f"{len(block)} data rows, but the header says {expected_rows} exported "
                        f"frames (an excerpt, or a truncated file)")
    meta.update(up_axis=up_axis, unit_scale=scale, n_frames=len(block))
    take = MotiveTake(path, meta, time, frame, rb_out, pools["marker"], pools["rigid_body"],
                      pools["unlabeled"], quality, R.copy(), tuple(ignored), tuple(warnings))
    for name, key in _keyed(rigid_bodies):
        take.rigid_body(name, key=key)
    for name, key in _keyed(markers):
        take.marker(name, key=key)
    return take


def read_mocap(source, session_dir: str | Path = ".", *, model=None) -> MotiveTake:
    """Read the Motive export of a session's ``mocap:`` entry (a
    :class:`cobot_calib.config.MocapSource`), requiring every body and marker it names. With the
    session's nominal robot ``model``, the declared ``Length Units`` are checked against the
    size of the setup (:func:`cobot_calib.io.units.check_take_units`: base-marker spacing and the
    tool's distance from the base against the robot's reach)."""
    bodies = {n: f"mocap.{k}" for k, n in (("tool_body", source.tool_body),
                                            ("base_body", source.base_body)) if n}
    markers = {n: "mocap.tool_markers" for n in source.tool_markers or []}
    markers.update({n: f"mocap.base_markers.{k}" for k, n in (source.base_markers or {}).items()})
    path = Path(session_dir) / source.file
    if model is None:
        return read_motive(path, up_axis=source.up_axis, rigid_bodies=bodies, markers=markers)
    from cobot_calib.io.units import check_take_units
    try:
        take = read_motive(path, up_axis=source.up_axis, rigid_bodies=bodies, markers=markers)
    except InputError as exc:
        if exc.key != "Length Units":
            raise
        # far too large for any mocap volume: the robot's size says which unit it is, if any
        take = read_motive(path, up_axis=source.up_axis, rigid_bodies=bodies, markers=markers,
                           check_range=False)
        check_take_units(take, source, model)
        raise
    check_take_units(take, source, model)
    return take


def tool_track(take: MotiveTake, source) -> np.ndarray | None:
    """(N, 3) world track of the session's tool (metres): ``mocap.tool_body``'s position, else the
    centroid of the visible ``mocap.tool_markers`` (NaN where none is seen); ``None`` without
    either."""
    if source.tool_body:
        return take.rigid_body(source.tool_body, key="mocap.tool_body").position
    if source.tool_markers:
        xyz = np.stack([take.marker(n, key="mocap.tool_markers") for n in source.tool_markers])
        seen = np.isfinite(xyz).all(axis=2)
        total = np.where(seen[..., None], xyz, 0.0).sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            return total / seen.sum(axis=0)[:, None]
    return None


def session_assets(take: MotiveTake, source) -> dict[str, tuple[str, np.ndarray]]:
    """The assets a session's ``mocap:`` entry uses: label (``body Tool``, ``marker
    Base:Marker1``, ``unlabeled marker Unlabeled 1003``) → (what for: ``tool``, ``base``, ``M1``…,
    (N, 3) positions); the marker pools are searched as :meth:`MotiveTake.marker` does."""
    out: dict[str, tuple[str, np.ndarray]] = {}
    for role, name in (("tool", source.tool_body), ("base", source.base_body)):
        if name and name in take.rigid_bodies:
            out[f"body {name}"] = (role, take.rigid_bodies[name].position)
    named = [(n, "tool") for n in source.tool_markers or []] + \
        [(n, k) for k, n in (source.base_markers or {}).items()]
    kinds = (("marker", take.markers), ("rigid-body marker", take.rigid_body_markers),
             ("unlabeled marker", take.unlabeled))
    for name, role in named:
        kind, pool = next(((k, p) for k, p in kinds if name in p), (None, None))
        if pool is not None:
            out[f"{kind} {name}"] = (role, pool[name])
    return out


def _keyed(names) -> list[tuple[str, str | None]]:
    if isinstance(names, Mapping):
        return list(names.items())
    return [(n, None) for n in names]


def _length_scale(path: Path, meta: dict) -> float:
    units = meta.get("length_units")
    if units is None:
        meta["length_units"] = "Meters"
        return 1.0
    if units.lower() not in LENGTH_UNITS:
        raise InputError(f"Length Units {shown(units)}", file=path, row=1, key="Length Units",
                         expected="Meters, Centimeters or Millimeters")
    space = meta.get("coordinate_space", "Global")
    if space.lower() != "global":
        raise InputError(f"Coordinate Space {shown(space)}", file=path, row=1, key="Coordinate Space",
                         expected="Global (re-export the take with global coordinates)")
    return LENGTH_UNITS[units.lower()]


def _plan(path: Path, header: _Header, groups: list[_Group], meta: dict):
    """Which fields make which asset: ``bodies`` = (name, rot, pos, err) field lists and
    ``points`` = (kind, name, pos, quality)."""
    line = header.frame_line
    bodies, points, ignored = [], [], []
    rotation = meta.get("rotation_type", "Quaternion")
    for g in groups:
        if g.type == "Rigid Body":
            if rotation.lower() != "quaternion":
                raise InputError(f"Rotation Type {shown(rotation)} with rigid body {shown(g.name)}",
                                 file=path, row=1, key="Rotation Type",
                                 expected="Quaternion (re-export the take with quaternions; "
                                          "Euler angles are ambiguous)")
            err = _extra(g, "mean marker error")
            bodies.append((g.name, _xyz(path, g, "rotation", "XYZW", line),
                           _xyz(path, g, "position", "XYZ", line), [err] if err else []))
        elif g.type in ("Marker", "Rigid Body Marker", "Unlabeled Marker"):
            unlabeled = g.type == "Unlabeled Marker" or g.name.lower().startswith("unlabeled")
            kind = "rigid_body" if g.type == "Rigid Body Marker" else \
                "unlabeled" if unlabeled else "marker"
            qual = _extra(g, "marker quality")
            points.append((kind, g.name, _xyz(path, g, "position", "XYZ", line),
                           [qual] if qual else []))
        else:
            ignored.append(f"{g.type} '{g.name}'")
    return bodies, points, ignored


def _labels(header: _Header, columns: list[int]) -> list[str]:
    rows = header.rows
    out = []
    for j in columns:
        if j < 2:
            out.append(rows["axis"][j])
        elif j >= len(rows["Type"]):
            out.append(f"field {j + 1}")
        else:
            out.append(" ".join(x for x in (rows["Name"][j], rows[""][j], rows["axis"][j]) if x)
                       or f"field {j + 1}")
    return out


def _time(frame: np.ndarray, time_col: np.ndarray, meta: dict) -> tuple[np.ndarray, str]:
    """``frame / rate`` when it agrees with the file's millisecond-rounded time column (it is
    exact, the column is not); else the column itself."""
    for key in ("export_frame_rate", "capture_frame_rate"):
        rate = meta.get(key)
        if not rate or rate <= 0:
            continue
        name = key.replace("_", " ")
        for t, how in ((frame / rate, f"Frame / {name}"),
                       ((frame - frame[0]) / rate + time_col[0],
                        f"first time + (Frame - first Frame) / {name}")):
            if np.max(np.abs(t - time_col)) <= TIME_TOLERANCE_S:
                return t, how
    return time_col.copy(), "Time (Seconds) column"


def _check_units(path: Path, block, meta: dict, positions: list[tuple[str, np.ndarray]]) -> None:
    """Positions beyond any mocap volume, or assets travelling farther than any robot cell,
    mean the Length Units line is wrong."""
    units = meta.get("length_units")
    for what, p in positions:
        check_position_range(path, p, what, block.locate, units=units, key="Length Units")
        finite = np.isfinite(p).all(axis=1)
        if finite.any():
            travel = p[finite].max(axis=0) - p[finite].min(axis=0)
            if travel.max() > MAX_TRAVEL_M:
                raise InputError(f"{what} moves {travel.max():.4g} m during the take — plausible "
                                 f"only if the numbers are in smaller units than '{units}'",
                                 file=path, column=what, key="Length Units",
                                 expected=f"a travel below {MAX_TRAVEL_M:g} m")


def _quat_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``p ⊗ q`` for one (x, y, z, w) quaternion ``p`` and rows ``q`` ``(N, 4)``: the rotation
    ``p`` after ``q`` (scipy ``Rotation`` composition, unit quaternions, the Hamilton product's
    sign); rows of ``q`` that are NaN or zero (untracked frames) give NaN."""
    from scipy.spatial.transform import Rotation

    q = np.asarray(q, dtype=float)
    out = np.full(q.shape, np.nan)
    ok = np.isfinite(q).all(axis=-1) & (np.linalg.norm(np.nan_to_num(q), axis=-1) > 0)
    if ok.any():
        out[ok] = (Rotation.from_quat(p) * Rotation.from_quat(q[ok])).as_quat()
    return out
