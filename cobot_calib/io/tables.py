"""The one fast CSV-to-numpy path shared by every reader (Motive, joint logs, static tables).

A reader finds its header itself (a few lines of Python), then hands the byte offset of the
first data row to :func:`read_numeric`, which parses the numeric block with pyarrow's
multithreaded C++ parser — no per-row Python. Only when pyarrow refuses the block does a slow
diagnostic pass run, to turn the failure into an :class:`~cobot_calib.errors.InputError` that names
the file, the line (1-based, as a text editor shows it), the column and what was expected.

Conventions every reader inherits from here:
- UTF-8 with or without a byte-order mark; CRLF or LF line endings; blank lines are skipped.
- Blank cells (and the usual spellings of NaN) read as NaN.
- A row with a different number of fields than the header is an error, and so is a last line
  cut in the middle of a number (a file without a final newline whose last number is shorter
  than the fixed-format numbers of the line above), and a carriage return inside a header line.
- Error messages name the file, line, column and what was expected; they quote a number that is
  wrong (a time going backwards, a joint beyond its limits) and header names (as :func:`shown`),
  but never the text of a line or a data cell.
"""
from __future__ import annotations

import csv
import difflib
import io
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from cobot_calib.errors import InputError

BOM = b"\xef\xbb\xbf"
NULL_VALUES = ("", "NaN", "nan", "NAN", "-nan", "-NaN", "NA", "N/A", "null", "NULL", "None",
               "nan(ind)", "-nan(ind)", "1.#QNAN", "-1.#QNAN", "1.#IND", "-1.#IND")
_NULLS = frozenset(NULL_VALUES)
MAX_ABS_JOINT = 4 * np.pi          # rad; beyond this a "radian" log is in degrees
MAX_ABS_POSITION_M = 50.0          # m; beyond this no mocap volume exists: the units are wrong
LIMIT_MARGIN_RAD = np.radians(2.0)  # a revolute joint may read this far beyond its limits
LIMIT_MARGIN_M = 0.005             # … a prismatic one this far (encoders at the end stops)
MAX_SHOWN = 40                     # header names longer than this are not quoted
_NON_BLANK = re.compile(rb"\S")
_NUMBER_SHAPE = re.compile(r"^[+-]?\d*(?:\.(\d*))?(?:[eE]([+-]?\d*))?$")


# --------------------------------------------------------------------------- raw text
@dataclass(frozen=True)
class TextFile:
    """A file's bytes (byte-order mark removed) and the helpers to walk its header lines."""

    path: Path
    data: bytes

    @classmethod
    def read(cls, path: str | Path) -> "TextFile":
        path = Path(path)
        if path.is_dir():
            raise InputError("is a folder, not a file", file=path, expected="a CSV file")
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise InputError("file not found", file=path) from None
        if data.startswith(BOM):
            data = data[len(BOM):]
        if not data.strip():
            raise InputError("file is empty", file=path, expected="a header and data rows")
        return cls(path, data)

    def lines(self, start: int = 0, first_line: int = 1):
        """Yield ``(line_number, text, offset_after)`` from byte ``start`` on (lazy, for headers)."""
        pos, line_no, n = start, first_line, len(self.data)
        while pos < n:
            end = self.data.find(b"\n", pos)
            nxt = n if end < 0 else end + 1
            raw = self.data[pos:nxt].rstrip(b"\r\n")
            if b"\r" in raw:
                raise InputError("carriage return (CR) inside the line" + (
                    " (old Mac line endings?)" if raw.count(b"\r") > 2 else ""), file=self.path,
                    row=line_no, expected="lines ending in LF or CRLF, without a CR inside")
            yield line_no, decode(raw), nxt
            pos, line_no = nxt, line_no + 1


    def header(self, delimiter: str = ",") -> tuple[list[str], int, int]:
        """The first non-blank line as cells, its line number and the offset after it."""
        for line_no, text, offset in self.lines():
            if text.strip():
                return split_fields(text, delimiter), line_no, offset
        raise InputError("file is empty", file=self.path, expected="a header and data rows")


def decode(raw: bytes) -> str:
    """UTF-8, leniently: a header in a legacy code page must not stop the read."""
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def shown(text: str) -> str:
    """A header name as an error message may quote it: ``'name'`` when it is short, printable
    text, else only its length (a message never reproduces arbitrary file content)."""
    if len(text) <= MAX_SHOWN and text.isprintable():
        return f"'{text}'"
    return f"<{len(text)} characters>"


def split_fields(text: str, delimiter: str = ",") -> list[str]:
    """One CSV line → stripped cells (quotes honoured, as Motive quotes its IDs)."""
    return [c.strip() for c in next(csv.reader([text], delimiter=delimiter), [])]


# --------------------------------------------------------------------------- numeric block
@dataclass(frozen=True)
class NumericBlock:
    """Parsed data rows: ``values[:, k]`` is column ``names[k]``; :meth:`line` maps a row index
    back to its line number in the file (for error messages)."""

    file: TextFile
    values: np.ndarray
    names: tuple[str, ...]
    offset: int
    first_line: int
    _lines: list = field(default_factory=list, repr=False, compare=False)

    def __len__(self) -> int:
        return self.values.shape[0]

    def column(self, name: str) -> np.ndarray:
        return self.values[:, self.names.index(name)]

    def locate(self, i: int) -> dict:
        """Error location of data row ``i``, for :func:`check_increasing` / :func:`check_finite`."""
        return {"row": self.line(i)}

    def line(self, i: int) -> int:
        """1-based line number of data row ``i`` (blank lines in the block accounted for)."""
        if not self._lines:
            self._lines.append(_data_line_numbers(self.file.data, self.offset, self.first_line))
        return int(self._lines[0][i])


def _data_line_numbers(data: bytes, offset: int, first_line: int) -> np.ndarray:
    arr = np.frombuffer(data, dtype=np.uint8, offset=offset)
    newlines = np.flatnonzero(arr == 10)
    starts = np.concatenate([[0], newlines + 1])
    ends = np.concatenate([newlines, [arr.size]])
    length = ends - starts
    has_cr = np.zeros_like(length, dtype=bool)
    nz = length > 0
    has_cr[nz] = arr[ends[nz] - 1] == 13
    nonblank = (length - has_cr) > 0
    return first_line + np.flatnonzero(nonblank)


def read_numeric(file: TextFile, offset: int, first_line: int, n_fields: int,
                 columns: Sequence[int], names: Sequence[str], *, delimiter: str = ",",
                 what: str = "a number") -> NumericBlock:
    """Parse the data rows from byte ``offset`` (line ``first_line``) on.

    Every row must have ``n_fields`` fields; only the field indices in ``columns`` are converted
    (to float64, blanks → NaN) and returned in that order under ``names``. Other fields may hold
    anything (text, time codes) and are skipped unparsed.
    """
    names = tuple(names)
    if _NON_BLANK.search(file.data, offset) is None:
        return NumericBlock(file, np.empty((0, len(columns))), names, offset, first_line)
    auto = [f"f{i}" for i in range(n_fields)]
    try:
        table = pacsv.read_csv(
            pa.py_buffer(memoryview(file.data)[offset:]),
            read_options=pacsv.ReadOptions(column_names=auto, use_threads=True),
            parse_options=pacsv.ParseOptions(delimiter=delimiter),
            convert_options=pacsv.ConvertOptions(
                include_columns=[auto[c] for c in columns],
                column_types={auto[c]: pa.float64() for c in columns},
                null_values=list(NULL_VALUES), strings_can_be_null=True))
    except (pa.ArrowInvalid, pa.ArrowTypeError) as exc:
        raise _diagnose(file, offset, first_line, n_fields, columns, names, delimiter, what,
                        exc) from None
    values = np.empty((table.num_rows, len(columns)))
    for k, c in enumerate(columns):
        values[:, k] = table.column(auto[c]).to_numpy(zero_copy_only=False)
    block = NumericBlock(file, values, names, offset, first_line)
    if len(block):
        _check_last_line(block, delimiter)
    return block


def _diagnose(file, offset, first_line, n_fields, columns, names, delimiter, what,
              exc) -> InputError:
    """Slow path, only after pyarrow refused the block: the first bad row and why."""
    text = decode(file.data[offset:])
    wanted = dict(zip(columns, names))
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=delimiter)
    last_line = first_line + text.count("\n") - (1 if text.endswith("\n") else 0)
    line_no = first_line
    for row in reader:
        line_no = first_line + reader.line_num - 1
        if not row or (len(row) == 1 and not row[0].strip()):
            continue
        if len(row) != n_fields:
            hint = "; the file looks truncated" if line_no >= last_line and len(row) < n_fields \
                else ""
            return InputError(f"row has {len(row)} fields{hint}", file=file.path, row=line_no,
                              expected=f"{n_fields} fields, as in the header")
        for c, name in wanted.items():
            cell = row[c].strip()
            if cell in _NULLS:
                continue
            try:
                float(cell)
            except ValueError:
                return InputError("cell is not a number", file=file.path,
                                  row=line_no, column=name, expected=what)
    return InputError("could not parse the data rows", file=file.path,
                      row=first_line, expected=f"{n_fields} numeric fields per row")


def _check_last_line(block: NumericBlock, delimiter: str) -> None:
    """A file that ends without a newline and whose last number is shorter than the fixed-format
    numbers of the row above was cut mid-number (the row count alone cannot tell)."""
    data = block.file.data
    if data.endswith(b"\n"):
        return
    tail = data[max(block.offset, len(data) - 65536):].rstrip(b"\r\n").split(b"\n")
    if len(tail) < 2:
        return
    last, prev = (decode(x).rstrip("\r").split(delimiter) for x in (tail[-1], tail[-2]))
    shapes = {_shape(c) for c in prev if c.strip()} - {(0, False)}     # integers (frame) aside
    if len(shapes) != 1 or None in shapes:
        return                                     # not a fixed-format file: cannot tell
    cell = last[-1].strip()
    if cell and _shape(cell) not in shapes:
        raise InputError("last row ends in a number with fewer decimals than the row above, cut "
                         "in the middle of a number; the file looks truncated", file=block.file.path,
                         row=block.line(len(block) - 1),
                         expected="numbers with as many decimals as the row above and a final "
                                  "newline")


def _shape(cell: str):
    m = _NUMBER_SHAPE.match(cell.strip())
    if m is None:
        return None
    return (len(m.group(1) or ""), m.group(2) is not None)


# --------------------------------------------------------------------------- checks
Locate = Callable[[int], dict]      # sample index → InputError location (row=… or key=…)


def check_increasing(path: Path, values: np.ndarray, column: str, locate: Locate, *,
                     unit: str = "s") -> None:
    """Timestamps (or frame numbers) must be finite, strictly increasing and unique."""
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        raise InputError(f"{column} is blank or not finite", file=path, column=column,
                         expected="a value on every row", **locate(int(bad[0])))
    step = np.diff(values)
    bad = np.flatnonzero(step <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        kind = "is duplicated" if step[i - 1] == 0 else "goes backwards"
        u = f" {unit}" if unit else ""
        raise InputError(f"{column} {kind}: {values[i]:.9g}{u} after {values[i - 1]:.9g}{u}",
                         file=path, column=column,
                         expected="strictly increasing, unique values", **locate(i))


def check_finite(path: Path, values: np.ndarray, columns: Sequence[str], locate: Locate, *,
                 expected: str = "a number in every cell") -> None:
    """No NaN / blank cell in ``values`` (N, k); the message names the first one."""
    bad = ~np.isfinite(values)
    if bad.any():
        i, k = np.argwhere(bad)[0]
        raise InputError(f"blank or NaN value ({int(bad.sum())} in total)", file=path,
                         column=columns[int(k)], expected=expected, **locate(int(i)))


def check_joint_range(path: Path, q: np.ndarray, names: Sequence[str], locate: Locate) -> None:
    """Joint values beyond ±4π can only be degrees in a log that claims radians."""
    big = np.abs(q) > MAX_ABS_JOINT
    if big.any():
        i, k = np.argwhere(big)[0]
        raise InputError(f"joint value {q[i, k]:.6g} is beyond ±4π — is the log in degrees?",
                         file=path, column=names[k], expected="radians", **locate(int(i)))


def limit_margins(prismatic) -> np.ndarray:
    """Per joint, how far beyond its limits a reading is still accepted (rad or m)."""
    return np.where(np.asarray(prismatic, bool), LIMIT_MARGIN_M, LIMIT_MARGIN_RAD)


def limit_violations(q: np.ndarray, q_min, q_max, margin) -> list[tuple[int, int, int, float]]:
    """Joints of ``q`` (N, n) outside ``[q_min − margin, q_max + margin]``: per such joint
    ``(joint index, count, first row index, the worst value)``, in joint order."""
    lo = np.asarray(q_min, float) - margin
    hi = np.asarray(q_max, float) + margin
    out = (q < lo) | (q > hi)
    found = []
    for k in np.flatnonzero(out.any(axis=0)):                 # loop over joints, not samples
        rows = np.flatnonzero(out[:, k])
        beyond = np.maximum(lo[k] - q[rows, k], q[rows, k] - hi[k])
        found.append((int(k), int(rows.size), int(rows[0]), float(q[rows[int(np.argmax(beyond))], k])))
    return found


def describe_limits(name: str, value: float, q_min: float, q_max: float, prismatic: bool) -> str:
    """``joint2 = 2.618 rad (150.0°), limits [-1.763, 1.763] rad ([-101.0°, 101.0°])``."""
    if prismatic:
        return f"{name} = {value:.4g} m, limits [{q_min:.4g}, {q_max:.4g}] m"
    d = np.degrees
    return (f"{name} = {value:.4g} rad ({d(value):.1f}°), limits [{q_min:.4g}, {q_max:.4g}] rad "
            f"([{d(q_min):.1f}°, {d(q_max):.1f}°])")


def check_joint_limits(path: Path, q: np.ndarray, names: Sequence[str], locate: Locate,
                       limits: tuple) -> None:
    """Every value within the robot's limits plus :func:`limit_margins`: ``limits`` is
    ``(q_min, q_max, prismatic)``; the error names the first bad row, the joint, its value and
    limits (a log scaled by mistake, or the wrong robot)."""
    q_min, q_max, prismatic = (np.asarray(x) for x in limits)
    margin = limit_margins(prismatic)
    bad = limit_violations(q, q_min, q_max, margin)
    if not bad:
        return
    k, count, i, _ = min(bad, key=lambda b: b[2])             # the first bad row of the file
    total = sum(b[1] for b in bad)
    raise InputError(f"{describe_limits(names[k], q[i, k], q_min[k], q_max[k], prismatic[k])}: "
                     f"outside the robot's joint limits ({total} values of {len(bad)} joint(s) are)",
                     file=path, column=names[k],
                     expected=f"values within the limits ± {np.degrees(LIMIT_MARGIN_RAD):g}° "
                              f"(± {LIMIT_MARGIN_M * 1e3:g} mm for a prismatic joint) — a scaled "
                              f"log, or the wrong robot?", **locate(i))


def limit_warnings(q: np.ndarray, names: Sequence[str], q_min, q_max, prismatic) -> list[str]:
    """One line per joint with values beyond its limits (± :func:`limit_margins`), for
    ``pipeline check``: how many samples, the worst value and the limits."""
    out = []
    for k, count, i, worst in limit_violations(q, q_min, q_max, limit_margins(prismatic)):
        out.append(f"{count} of {len(q)} samples outside the joint limits, the worst "
                   f"{describe_limits(names[k], worst, q_min[k], q_max[k], bool(prismatic[k]))} "
                   f"(first at sample {i + 1}; a scaled log, or the wrong robot?)")
    return out


def check_position_range(path: Path, p: np.ndarray, what: str, locate: Locate, *, units: str,
                         key: str | None = None) -> None:
    """Points (N, 3) farther than any mocap volume from the origin mean wrong length units."""
    mag = np.sqrt(np.nan_to_num(p * p, nan=0.0).sum(axis=-1))
    i = int(np.argmax(mag)) if mag.size else 0
    if mag.size and mag[i] > MAX_ABS_POSITION_M:
        raise InputError(f"{what} is {mag[i]:.4g} m from the origin — plausible only if the "
                         f"numbers are in smaller units than '{units}'", file=path, column=what,
                         key=key, expected=f"positions within {MAX_ABS_POSITION_M:g} m",
                         **locate(i))


def header_index(path: Path, header: Sequence[str], wanted: Sequence[str], *, line: int,
                 key: str | None = None, hint: str = "") -> list[int]:
    """Indices of the ``wanted`` column names in ``header``; a missing one is an error that
    says how many columns the header has and, per missing name, the header names close to it
    (a typo, another prefix) — never the whole header line."""
    where = {name: i for i, name in enumerate(header)}
    missing = [w for w in wanted if w not in where]
    if missing:
        names = [h for h in header if h]
        close = [f"{shown(c)} for '{m}'" for m in missing
                 for c in difflib.get_close_matches(m, names, 1, 0.6)]
        similar = f"; similar: {', '.join(close)}" if close else ""
        raise InputError(f"column(s) {', '.join(repr(m) for m in missing)} not in the header "
                         f"(it has {len(names)} named columns{similar}){hint}", file=path,
                         row=line, key=key, expected=f"columns {', '.join(wanted)}")
    return [where[w] for w in wanted]
