"""Writer of OptiTrack Motive CSV exports, format version 1.23, laid out as Motive writes them.

File grammar (checked row by row against real exports):

1. ``Format Version,1.23,Take Name,…,Take Notes,,Capture Frame Rate,240.000000,Export Frame
   Rate,240.000000,Capture Start Time,2024-05-14 02.31.07.250 PM,Capture Start Frame,…,Total
   Frames in Take,…,Total Exported Frames,…,Rotation Type,Quaternion,Length Units,
   Millimeters|Centimeters|Meters,Coordinate Space,Global``
2. a blank line
3. ``,Type,…``  — ``Rigid Body`` | ``Rigid Body Marker`` | ``Marker`` per column
4. ``,Name,…``  — ``Tool``, ``Tool:Marker1``, ``Unlabeled 1003``, …
5. ``,ID,…``    — rigid bodies and their markers: the body's hex ID; markers: a quoted hex ID
6. ``,,…``      — ``Rotation`` / ``Position`` / ``Mean Marker Error`` / ``Marker Quality``
7. ``Frame,Time (Seconds),X,Y,Z,W,X,Y,Z,,…`` (blank under the single-valued columns)
8. data rows: frame number, time with 6 decimals (whole milliseconds, as Motive stamps them),
   values with 6 decimals; blank cells where a marker or body was not tracked.

Column groups: a rigid body is ``Rotation X,Y,Z,W`` (quaternion) + ``Position X,Y,Z``
(+ ``Mean Marker Error`` with quality statistics); each of its markers (expected positions)
``Position X,Y,Z`` (+ ``Marker Quality``); then the labelled markers (measured positions)
sorted by name, then the unlabeled ones. Lines end with CRLF (Motive runs on Windows).
Formatting is vectorised: one ``%`` format call per chunk of rows.
"""
from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Iterator, Literal

import numpy as np

from cobot_calib.io.files import atomic_path

FORMAT_VERSION = "1.23"
CHUNK_ROWS = 4096


@dataclass(frozen=True)
class RigidBodyTrack:
    """One rigid body over ``F`` frames (metres, world frame; NaN where not tracked)."""

    name: str
    id: str
    quaternion: np.ndarray          # (F, 4) x, y, z, w
    position: np.ndarray            # (F, 3)
    mean_marker_error: np.ndarray   # (F,)
    marker_names: tuple[str, ...]
    marker_positions: np.ndarray    # (F, k, 3) expected ("Rigid Body Marker") positions
    marker_quality: np.ndarray      # (F, k) in [0, 1]


@dataclass(frozen=True)
class MarkerTrack:
    """A labelled or unlabeled marker: ``id`` as written (Motive quotes marker IDs)."""

    name: str
    id: str
    position: np.ndarray            # (F, 3)


@dataclass(frozen=True)
class TakeInfo:
    take_name: str
    capture_start: datetime
    capture_start_frame: int
    frame_rate: float
    time_phase_ms: float = 0.0      # sub-millisecond phase of Motive's millisecond time stamps


def motive_time_text(start: datetime) -> str:
    """``2024-05-14 02.31.07.250 PM`` — Motive's (localised) Capture Start Time layout."""
    return f"{start:%Y-%m-%d %I.%M.%S}.{start.microsecond // 1000:03d} {start:%p}"


def frame_times(n_frames: int, rate: float, phase_ms: float = 0.0) -> np.ndarray:
    """Motive's ``Time (Seconds)``: frame time floored to whole milliseconds after a constant
    sub-millisecond phase (real 120 Hz exports floor, 360 Hz ones round: phase 0 / 0.5 ms)."""
    ms = np.floor(np.arange(n_frames) * (1000.0 / rate) + phase_ms + 1e-9)
    return ms / 1000.0


def _columns(rigid_bodies, markers, quality: bool):
    """The four header rows (type, name, id, quantity, component) of the data columns."""
    cols: list[tuple[str, str, str, str, str]] = []
    for rb in rigid_bodies:
        cols += [("Rigid Body", rb.name, rb.id, "Rotation", c) for c in "XYZW"]
        cols += [("Rigid Body", rb.name, rb.id, "Position", c) for c in "XYZ"]
        if quality:
            cols.append(("Rigid Body", rb.name, rb.id, "Mean Marker Error", ""))
        for mname in rb.marker_names:
            cols += [("Rigid Body Marker", mname, rb.id, "Position", c) for c in "XYZ"]
            if quality:
                cols.append(("Rigid Body Marker", mname, rb.id, "Marker Quality", ""))
    for m in markers:
        cols += [("Marker", m.name, m.id, "Position", c) for c in "XYZ"]
    return cols


def _data(rigid_bodies, markers, quality: bool, scale: float) -> np.ndarray:
    """``(F, C)`` values in column order (positions scaled to the length unit)."""
    blocks = []
    for rb in rigid_bodies:
        blocks += [rb.quaternion, rb.position * scale]
        if quality:
            blocks.append(rb.mean_marker_error[:, None] * scale)
        F, k, _ = rb.marker_positions.shape
        per_marker = [rb.marker_positions * scale]
        if quality:
            per_marker.append(rb.marker_quality[..., None])
        blocks.append(np.concatenate(per_marker, axis=2).reshape(F, -1))
    blocks += [m.position * scale for m in markers]
    return np.concatenate(blocks, axis=1) if blocks else np.zeros((0, 0))


def format_rows(values: np.ndarray, formats: list[str], eol: str) -> Iterator[str]:
    """Text of ``values`` (rows × columns) with one printf format per column, NaN → blank
    cell; yields chunks of :data:`CHUNK_ROWS` rows (one ``%`` call each)."""
    row = ",".join(formats) + eol
    for s in range(0, len(values), CHUNK_ROWS):
        block = values[s:s + CHUNK_ROWS]
        yield ((row * len(block)) % tuple(block.ravel().tolist())).replace("nan", "")


def motive_csv_lines(info: TakeInfo, rigid_bodies: list[RigidBodyTrack], markers: list[MarkerTrack], *,
                     length_units: Literal["Meters", "Centimeters", "Millimeters"] = "Millimeters", decimals: int = 6,
                     float32: bool = True, quality_statistics: bool = True, eol: str = "\r\n") -> Iterator[str]:
    """The export as text chunks (header rows first). See the module docstring."""
    n = {len(rb.position) for rb in rigid_bodies} | {len(m.position) for m in markers}
    if len(n) > 1:
        raise ValueError(f"all tracks need the same number of frames, got {sorted(n)}")
    F = n.pop() if n else 0
    rate = f"{info.frame_rate:.6f}"
    meta = ["Format Version", FORMAT_VERSION, "Take Name", info.take_name, "Take Notes", "",
            "Capture Frame Rate", rate, "Export Frame Rate", rate,
            "Capture Start Time", motive_time_text(info.capture_start),
            "Capture Start Frame", str(info.capture_start_frame),
            "Total Frames in Take", str(F), "Total Exported Frames", str(F),
            "Rotation Type", "Quaternion", "Length Units", length_units, "Coordinate Space", "Global"]
    cols = _columns(rigid_bodies, markers, quality_statistics)
    kinds, names, ids, quantities, comps = (list(c) for c in zip(*cols)) if cols else ([],) * 5
    yield eol.join([",".join(meta), "",
                    ",".join(["", "Type"] + kinds), ",".join(["", "Name"] + names),
                    ",".join(["", "ID"] + ids), ",".join(["", ""] + quantities),
                    ",".join(["Frame", "Time (Seconds)"] + comps)]) + eol
    scale = {"Millimeters": 1000.0, "Centimeters": 100.0}.get(length_units, 1.0)
    vals = _data(rigid_bodies, markers, quality_statistics, scale)
    if float32:
        vals = vals.astype(np.float32).astype(np.float64)
    table = np.empty((F, 2 + len(cols)))
    table[:, 0] = np.arange(F)
    table[:, 1] = frame_times(F, info.frame_rate, info.time_phase_ms)
    if cols:
        table[:, 2:] = vals
    yield from format_rows(table, ["%d", "%.6f"] + [f"%.{decimals}f"] * len(cols), eol)


def write_motive_csv(path: str | Path, info: TakeInfo, rigid_bodies: list[RigidBodyTrack],
                     markers: list[MarkerTrack], **options) -> Path:
    """Write the export atomically; ``options`` as :func:`motive_csv_lines`."""
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as fh:
        for chunk in motive_csv_lines(info, rigid_bodies, markers, **options):
            fh.write(chunk)
    return Path(path)
