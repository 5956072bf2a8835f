"""OptiTrack Motive CSV reader: hand-written fixtures, the real exports in ../shared/external,
every bad input of issue 4 that concerns the reader, and a write → read round trip."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cobot_calib.config import MocapSource
from cobot_calib.errors import InputError
from cobot_calib.geometry import quat_to_matrix
from cobot_calib.io.motive import (Q_WORLD_FILE, R_WORLD_FILE, parse_capture_start, read_mocap,
                                read_motive)

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures" / "io"
REAL = ROOT.parent / "shared" / "external" / "optitrack"
needs_real = pytest.mark.skipif(not REAL.is_dir(), reason=f"real Motive exports not present ({REAL})")
ROFUNC = REAL / "rofunc_take_2023-03-29_excerpt.csv"
HA5_MARKERS = REAL / "ha5dzs_test_markers_enabled.csv"
HA5_EMPTY = REAL / "ha5dzs_test_default.csv"
V121 = FIXTURES / "motive_v121_meters.csv"
V125 = FIXTURES / "motive_v125_parent_timecode_crlf_bom.csv"


# --------------------------------------------------------------------------- a small writer
def write_motive(path: Path, n: int, *, rate: float = 240.0, version: str = "1.23",
                 units: str = "Meters", bodies=None, markers=None, rb_markers=None,
                 unlabeled=None, newline: str = "\n", bom: bool = False,
                 rotation: str = "Quaternion", first_frame: int = 0, extra_meta: str = "") -> Path:
    """Write a Motive export. ``bodies``: name → (quat (n,4), pos (n,3), err (n,) or None);
    ``markers`` / ``rb_markers``: name → (pos (n,3), quality (n,) or None); ``unlabeled``:
    name → pos. Values are in the file's units and axes; NaN is written as a blank cell."""
    cols: list[tuple[str, str, str, str, np.ndarray]] = []    # type, name, sub, axis, values
    for name, (q, p, err) in (bodies or {}).items():
        cols += [("Rigid Body", name, "Rotation", a, q[:, i]) for i, a in enumerate("XYZW")]
        cols += [("Rigid Body", name, "Position", a, p[:, i]) for i, a in enumerate("XYZ")]
        if err is not None:
            cols.append(("Rigid Body", name, "Mean Marker Error", "", err))
    for typ, pool in (("Rigid Body Marker", rb_markers), ("Marker", markers)):
        for name, (p, qual) in (pool or {}).items():
            cols += [(typ, name, "Position", a, p[:, i]) for i, a in enumerate("XYZ")]
            if qual is not None:
                cols.append((typ, name, "Marker Quality", "", qual))
    for name, p in (unlabeled or {}).items():
        cols += [("Marker", name, "Position", a, p[:, i]) for i, a in enumerate("XYZ")]
    meta = (f"Format Version,{version},Take Name,hyp,Take Notes,,Capture Frame Rate,{rate:.6f},"
            f"Export Frame Rate,{rate:.6f},Capture Start Time,2024-01-02 03.04.05.678 PM,"
            f"Total Frames in Take,{n},Total Exported Frames,{n},Rotation Type,{rotation},"
            f"Length Units,{units},Coordinate Space,Global{extra_meta}")
    ids = {name: str(k + 1) for k, name in enumerate(dict.fromkeys(c[1] for c in cols))}
    lines = [meta, "",
             ",Type," + ",".join(c[0] for c in cols),
             ",Name," + ",".join(c[1] for c in cols),
             ",ID," + ",".join(ids[c[1]] for c in cols)]
    if version == "1.25":
        lines.append(",Parent," + ",".join("" for _ in cols))
    lines += [",," + ",".join(c[2] for c in cols),
              "Frame,Time (Seconds)," + ",".join(c[3] for c in cols)]
    for i in range(n):
        f = first_frame + i
        cells = [str(f), f"{f / rate:.6f}"] + ["" if np.isnan(c[4][i]) else repr(float(c[4][i]))
                                               for c in cols]
        lines.append(",".join(cells))
    text = newline.join(lines) + newline
    path.write_bytes((b"\xef\xbb\xbf" if bom else b"") + text.encode("utf-8"))
    return path


def pose_take(n: int = 5, **kw) -> dict:
    """A small take with one body, one labelled marker and its rigid-body marker (metres)."""
    t = np.arange(n)
    q = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    p = np.column_stack([0.1 + 0.001 * t, 1.0 + 0 * t, -0.5 + 0 * t])
    return dict(bodies={"Tool": (q, p, np.full(n, 1e-4))},
                markers={"Base:Marker1": (p + [0.5, 0.0, 0.0], None)},
                rb_markers={"Tool:Marker1": (p + [0.05, 0.0, 0.0], np.full(n, 0.9))}, **kw)


def expect_error(path: Path, match: list[str], **kw) -> InputError:
    with pytest.raises(InputError) as info:
        read_motive(path, **kw)
    msg = str(info.value)
    assert str(path) in msg
    for part in match:
        assert part in msg, f"{part!r} not in {msg!r}"
    return info.value


# --------------------------------------------------------------------------- fixtures
def test_v121_fixture_bodies_markers_quality_and_units():
    take = read_motive(V121, up_axis="z")
    assert take.metadata["format_version"] == "1.21"
    assert take.metadata["capture_start"].isoformat() == "2019-02-11T15:52:41.548000"
    np.testing.assert_array_equal(take.frame, [0, 1, 2, 3])
    np.testing.assert_allclose(take.time, np.arange(4) / 240.0, rtol=0, atol=1e-15)
    tool = take.rigid_bodies["Tool"]
    np.testing.assert_allclose(tool.position[0], [0.1, 1.2, -0.3])
    np.testing.assert_allclose(tool.error, [0.00015, 0.00016, np.nan, 0.00017])
    assert np.isnan(tool.quat[2]).all() and np.isnan(tool.position[2]).all()   # untracked frame
    np.testing.assert_allclose(take.marker_quality["Tool:Marker1"], [0.98, 0.97, np.nan, 0.99])
    assert set(take.markers) == {"Base:Marker1"}
    assert set(take.rigid_body_markers) == {"Tool:Marker1"}
    assert set(take.unlabeled) == {"Unlabeled 2001"}
    assert np.isnan(take.unlabeled["Unlabeled 2001"][0]).all()                 # trailing blanks
    np.testing.assert_allclose(take.unlabeled["Unlabeled 2001"][1], [1.0, 2.0, 3.0])
    # the solved marker sits at a fixed offset in the body frame, also in the rotated frame 1
    R = quat_to_matrix(tool.quat[[0, 1, 3]])
    offset = np.einsum("nji,nj->ni", R, take.rigid_body_markers["Tool:Marker1"][[0, 1, 3]]
                       - tool.position[[0, 1, 3]])
    np.testing.assert_allclose(offset, [[0.05, 0.0, 0.0]] * 3, atol=2e-6)


def test_v125_fixture_parent_row_timecode_column_crlf_bom_centimetres():
    take = read_motive(V125, up_axis="z")
    assert take.metadata["format_version"] == "1.25"
    assert take.metadata["length_units"] == "Centimeters"
    assert take.metadata["capture_start"].hour == 16                         # 04 下午 = 16 h
    np.testing.assert_array_equal(take.frame, [500, 501, 502])
    np.testing.assert_allclose(take.time, take.frame / 100.0)
    np.testing.assert_allclose(take.rigid_bodies["Base"].position[:, 0], [0.1, 0.105, 0.11])
    np.testing.assert_allclose(take.markers["Base:Marker 001"][0], [0.11, 0.2, 0.3])
    assert np.isnan(take.markers["Base:Marker 001"][2]).all()


def test_y_up_is_a_proper_rotation_mapping_x_y_z_to_x_minus_z_y():
    R = R_WORLD_FILE["y"]
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R @ [1.0, 2.0, 3.0], [1.0, -3.0, 2.0])
    np.testing.assert_allclose(quat_to_matrix(Q_WORLD_FILE["y"]), R, atol=1e-15)
    z, y = read_motive(V121, up_axis="z"), read_motive(V121, up_axis="y")
    np.testing.assert_allclose(y.markers["Base:Marker1"], z.markers["Base:Marker1"] @ R.T)
    np.testing.assert_allclose(y.R_world_file, R)
    bz, by = z.rigid_bodies["Tool"], y.rigid_bodies["Tool"]
    ok = np.isfinite(bz.quat).all(axis=1)
    np.testing.assert_allclose(quat_to_matrix(by.quat[ok]), R @ quat_to_matrix(bz.quat[ok]),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(by.quat[ok], axis=1), 1.0, atol=1e-6)
    assert np.isnan(by.quat[~ok]).all()


def test_marker_lookup_order_and_kinds():
    take = read_motive(V121)
    assert take.marker("Tool:Marker1") is take.rigid_body_markers["Tool:Marker1"]
    assert take.marker("Unlabeled 2001", kind="unlabeled").shape == (4, 3)
    with pytest.raises(InputError, match="'Tool:Marker1' is not in the take"):
        take.marker("Tool:Marker1", kind="marker")


def test_read_mocap_uses_session_entry(tmp_path):
    write_motive(tmp_path / "mocap.csv", 4, **pose_take(4))
    src = MocapSource(file="mocap.csv", up_axis="z", tool_body="Tool",
                      base_markers={"M1": "Base:Marker1"})
    take = read_mocap(src, tmp_path)
    np.testing.assert_allclose(take.rigid_bodies["Tool"].position[0], [0.1, 1.0, -0.5])
    bad = MocapSource(file="mocap.csv", tool_body="Tool", base_markers={"M3": "Base:Marker3"})
    with pytest.raises(InputError) as info:
        read_mocap(bad, tmp_path)
    assert "mocap.base_markers.M3" in str(info.value) and "'Base:Marker1'" in str(info.value)


@pytest.mark.parametrize("text, hour, minute", [
    ("2023-03-29 06.23.40.520 下午", 18, 23), ("2023-11-28 10.27.58.765 DU.", 22, 27),
    ("2019-02-11 03.52.41.548 PM", 15, 52), ("2019-02-11 12.05.00.000 AM", 0, 5),
    ("2019-02-11 上午 09.05.00", 9, 5), ("2019-02-11 21.05.00.1", 21, 5)])
def test_capture_start_time_is_parsed_leniently(text, hour, minute):
    stamp = parse_capture_start(text)
    assert (stamp.hour, stamp.minute) == (hour, minute)


def test_capture_start_time_unparseable_is_none_not_an_error():
    assert parse_capture_start("gestern Nachmittag") is None


# --------------------------------------------------------------------------- real exports
@needs_real
def test_real_rofunc_rigid_bodies_markers_millimetres():
    take = read_motive(ROFUNC)              # up_axis y: Motive's default
    meta = take.metadata
    assert (meta["format_version"], meta["export_frame_rate"], meta["length_units"]) == \
        ("1.23", 120.0, "Millimeters")
    assert meta["capture_start"].isoformat() == "2023-03-29T18:23:40.520000"   # 06.23 下午
    assert take.n_frames == 55 and take.frame[-1] == 54
    assert any("906" in w for w in take.warnings)                              # an excerpt
    np.testing.assert_array_equal(take.time, take.frame / 120.0)
    raw_time = np.loadtxt(ROFUNC, delimiter=",", skiprows=7, usecols=1)
    assert np.abs(take.time - raw_time).max() <= 1e-3                         # ms-rounded column
    assert list(take.rigid_bodies) == ["Left", "Right", "Box"]
    assert len(take.markers) == 12 and len(take.rigid_body_markers) == 12
    assert set(take.markers) == set(take.rigid_body_markers)                  # same names, 2 kinds
    # frame 0 of Left: file (x, y, z) = (-79.610710, 823.122498, 212.482422) mm → (x, −z, y) m
    np.testing.assert_allclose(take.rigid_bodies["Left"].position[0],
                               [-0.079610710, -0.212482422, 0.823122498], rtol=0, atol=1e-12)
    assert np.isnan(take.rigid_bodies["Left"].error).all()                    # 7-column bodies


@needs_real
@pytest.mark.parametrize("up_axis", ["y", "z"])
def test_real_rofunc_body_markers_fixed_in_body_frame(up_axis):
    """The quaternions and positions stay consistent after the axis change: each solved marker
    keeps one offset in its body's frame over all frames, the same for either up axis."""
    take = read_motive(ROFUNC, up_axis=up_axis)
    for name, body in take.rigid_bodies.items():
        R = quat_to_matrix(body.quat)
        for k in range(1, 5):
            m = take.rigid_body_markers[f"{name}:Marker{k}"]
            local = np.einsum("nji,nj->ni", R, m - body.position)
            assert np.abs(local - local[0]).max() < 1e-6
    ref = read_motive(ROFUNC, up_axis="z")
    R0 = quat_to_matrix(ref.rigid_bodies["Box"].quat[0])
    R1 = quat_to_matrix(take.rigid_bodies["Box"].quat[0])
    m0 = ref.rigid_body_markers["Box:Marker2"][0] - ref.rigid_bodies["Box"].position[0]
    m1 = take.rigid_body_markers["Box:Marker2"][0] - take.rigid_bodies["Box"].position[0]
    np.testing.assert_allclose(R0.T @ m0, R1.T @ m1, atol=1e-9)


@needs_real
def test_real_ha5dzs_unlabeled_markers_360hz_blank_cells():
    take = read_motive(HA5_MARKERS, up_axis="z")
    assert take.n_frames == 1353 and take.metadata["export_frame_rate"] == 360.0
    assert take.metadata["capture_start"].hour == 22                          # "10.27 DU." = PM
    assert not take.markers and not take.rigid_bodies
    assert len(take.unlabeled) == 18
    assert list(take.unlabeled)[0] == "Unlabeled 1036" and list(take.unlabeled)[-1] == "Unlabeled 1053"
    np.testing.assert_allclose(take.unlabeled["Unlabeled 1036"][0],
                               [2.659741943, -0.830793884, -2.862191650], atol=1e-12)
    # frame 0 ends in nine empty cells: the last three markers are not seen
    for name in ("Unlabeled 1051", "Unlabeled 1052", "Unlabeled 1053"):
        assert np.isnan(take.unlabeled[name][0]).all()
    assert np.isfinite(take.unlabeled["Unlabeled 1053"]).all(axis=1).sum() == 1
    np.testing.assert_allclose(take.time, take.frame / 360.0)
    assert take.time[-1] == pytest.approx(1352 / 360.0)


@needs_real
def test_real_ha5dzs_take_without_assets():
    take = read_motive(HA5_EMPTY)
    assert take.n_frames == 1353
    assert not (take.rigid_bodies or take.markers or take.unlabeled or take.rigid_body_markers)


@needs_real
def test_real_files_requested_missing_and_present():
    take = read_motive(ROFUNC, rigid_bodies=["Left", "Box"], markers=["Left:Marker1"])
    assert take.marker("Left:Marker1") is take.markers["Left:Marker1"]
    expect_error(ROFUNC, ["rigid body 'Tool' is not in the take", "key 'mocap.tool_body'",
                          "'Left', 'Right', 'Box'"], rigid_bodies={"Tool": "mocap.tool_body"})


# --------------------------------------------------------------------------- bad input
def lines_of(path: Path) -> list[str]:
    return path.read_text(encoding="utf-8").split("\n")


def edited(tmp_path: Path, edit, source: Path = V121, name: str = "edited.csv") -> Path:
    """A copy of ``source`` whose list of lines (index 0 = line 1) ``edit`` changed in place."""
    lines = lines_of(source)
    edit(lines)
    path = tmp_path / name
    path.write_text("\n".join(lines))
    return path


def test_empty_file(tmp_path):
    (tmp_path / "empty.csv").write_text("")
    expect_error(tmp_path / "empty.csv", ["file is empty"])
    (tmp_path / "blank.csv").write_text("\n\r\n  \n")
    expect_error(tmp_path / "blank.csv", ["file is empty"])


def test_missing_file(tmp_path):
    expect_error(tmp_path / "nope.csv", ["file not found"])


def test_header_only_no_frames(tmp_path):
    path = tmp_path / "h.csv"
    path.write_text("\n".join(lines_of(V121)[:7]) + "\n")
    expect_error(path, ["row 8", "no data rows"])


def test_truncated_last_row_shorter(tmp_path):
    path = tmp_path / "cut.csv"
    text = V121.read_text()
    path.write_text(text[: text.rindex("0.120000,1.22") + 7])    # cut inside the last row
    expect_error(path, ["row 11", "row has 7 fields", "truncated", "20 fields"])


def test_no_final_newline_is_fine_when_the_last_number_is_whole(tmp_path):
    path = write_motive(tmp_path / "t.csv", 3, **pose_take(3))
    path.write_text(path.read_text().rstrip("\n"))
    assert read_motive(path).n_frames == 3


def test_truncated_mid_number_in_last_cell(tmp_path):
    """Motive writes every number with six decimals: a last cell with fewer, and no final
    newline, is a file cut in the middle of a number."""
    lines = lines_of(V121)[:11]
    lines[10] = lines[10].replace(",,,,,,", ",0.500300,0.010000,0.250000,1.000000,2.000000,3.0")
    path = tmp_path / "cut.csv"
    path.write_text("\n".join(lines))
    err = expect_error(path, ["row 11", "fewer decimals than the row above, cut in the middle of "
                              "a number", "truncated"])
    assert err.row == 11 and "3.0" not in str(err).replace(str(path), "")   # no content quoted
    path.write_text("\n".join(lines).replace(",3.0", ",3.000000"))
    assert read_motive(path).n_frames == 4


def test_cut_mid_row_inside_number(tmp_path):
    path = tmp_path / "cut.csv"
    text = V121.read_text()
    path.write_text(text[: text.rindex("1.220000") + 4])
    expect_error(path, ["row 11", "fields", "truncated"])


def test_non_numeric_cell_names_row_and_column(tmp_path):
    def edit(lines):
        lines[8] = lines[8].replace("0.110000,1.210000", "0.110000,1.2l0000", 1)
    path = edited(tmp_path, edit)
    err = expect_error(path, ["row 9", "column 'Tool Position Y'", "cell is not a number"])
    assert "1.2l0000" not in str(err)                          # a message never quotes a cell


@pytest.mark.parametrize("version", ["1.1", "1.20", "1.26", "2.0", ""])
def test_unknown_format_version(tmp_path, version):
    path = tmp_path / "v.csv"
    path.write_text(V121.read_text().replace("Format Version,1.21", f"Format Version,{version}"))
    expect_error(path, ["row 1", f"unsupported Motive CSV format version '{version}'",
                        "1.21, 1.22, 1.23, 1.24, 1.25"])


def test_not_a_motive_file(tmp_path):
    path = tmp_path / "j.csv"
    path.write_text("time,joint1\n0,0\n")
    expect_error(path, ["row 1", "Format Version"])


def test_unknown_header_row_label(tmp_path):
    def edit(lines):
        lines[4] = lines[4].replace(",ID,", ",Identifier,", 1)
    path = edited(tmp_path, edit)
    err = expect_error(path, ["row 5", "unknown header row (label 'Identifier')", "',Type'"])
    assert ",1,1" not in str(err)                              # the line itself is not quoted


def test_header_row_twice(tmp_path):
    def edit(lines):
        lines.insert(4, lines[3])
    path = edited(tmp_path, edit)
    expect_error(path, ["row 5", "second header row labelled 'Name' (first on line 4)"])


def test_no_frame_row(tmp_path):
    def edit(lines):
        lines[6] = "Frames" + lines[6][5:]
    path = edited(tmp_path, edit)
    expect_error(path, ["unknown header row (first cell 'Frames')"])


def test_missing_type_row(tmp_path):
    def edit(lines):
        del lines[2]
    path = edited(tmp_path, edit)
    expect_error(path, ["row 6", "no ',Type,…' header row"])


def test_rigid_body_without_position_columns(tmp_path):
    def edit(lines):
        lines[5] = lines[5].replace("Rotation,Position,Position,Position", "Rotation,Pos,Pos,Pos", 1)
    path = edited(tmp_path, edit)
    expect_error(path, ["row 7", "Rigid Body 'Tool' has no Position X/Y/Z columns"])


def test_euler_rotation_type_with_rigid_bodies(tmp_path):
    path = write_motive(tmp_path / "e.csv", 3, rotation="XYZ", **pose_take(3))
    expect_error(path, ["Rotation Type 'XYZ'", "Quaternion"])
    markers_only = write_motive(tmp_path / "m.csv", 3, rotation="XYZ",
                                markers={"A": (np.zeros((3, 3)), None)})
    assert read_motive(markers_only).markers["A"].shape == (3, 3)


def test_local_coordinate_space(tmp_path):
    path = tmp_path / "l.csv"
    path.write_text(V121.read_text().replace("Coordinate Space,Global", "Coordinate Space,Local"))
    expect_error(path, ["Coordinate Space 'Local'", "Global"])


def test_unknown_length_units(tmp_path):
    path = write_motive(tmp_path / "u.csv", 3, units="Furlongs", **pose_take(3))
    expect_error(path, ["Length Units 'Furlongs'", "Millimeters"])


def test_missing_rigid_body_or_marker_requested(tmp_path):
    path = write_motive(tmp_path / "m.csv", 3, **pose_take(3))
    expect_error(path, ["rigid body 'Flange' is not in the take", "key 'Flange'", "'Tool'"],
                 rigid_bodies=["Flange"])
    expect_error(path, ["marker 'Base:Marker6' is not in the take", "key 'mocap.base_markers.M6'",
                        "'Base:Marker1'"], markers={"Base:Marker6": "mocap.base_markers.M6"})


def test_all_nan_marker_requested(tmp_path):
    take = pose_take(4)
    take["markers"]["Base:Marker2"] = (np.full((4, 3), np.nan), None)
    path = write_motive(tmp_path / "n.csv", 4, **take)
    read_motive(path)                                           # not asked for: fine
    expect_error(path, ["marker 'Base:Marker2' is never visible", "all 4 frames",
                        "key 'mocap.base_markers.M2'"], markers={"Base:Marker2": "mocap.base_markers.M2"})
    take["bodies"]["Tool"][1][:] = np.nan
    path = write_motive(tmp_path / "b.csv", 4, **take)
    expect_error(path, ["rigid body 'Tool' is never visible"], rigid_bodies=["Tool"])


def test_duplicated_frame_and_time(tmp_path):
    def edit(lines):
        lines[9] = "1,0.004167" + lines[9][len("2,0.008333"):]
    path = edited(tmp_path, edit)
    expect_error(path, ["row 10", "column 'Frame'", "Frame is duplicated: 1 after 1",
                        "strictly increasing"])


def test_non_monotonic_time(tmp_path):
    def edit(lines):
        lines[10] = "3,0.002000" + lines[10][len("3,0.012500"):]
    path = edited(tmp_path, edit)
    expect_error(path, ["row 11", "column 'Time (Seconds)'", "goes backwards: 0.002 s after 0.008333 s"])


def test_non_integer_frame(tmp_path):
    def edit(lines):
        lines[10] = "3.5" + lines[10][1:]
    path = edited(tmp_path, edit)
    expect_error(path, ["row 11", "frame number 3.5", "an integer"])


def test_unit_mismatch_millimetre_values_declared_metres(tmp_path):
    take = pose_take(5)
    q, p, err = take["bodies"]["Tool"]
    take["bodies"]["Tool"] = (q, p * 1000.0, err)                # mm numbers …
    path = write_motive(tmp_path / "mm.csv", 5, units="Meters", **take)   # … declared Meters
    e = expect_error(path, ["rigid body 'Tool' is 1123 m from the origin", "smaller units than 'Meters'",
                            "key 'Length Units'", "row 12"])
    assert e.row == 12


def test_unit_mismatch_body_moving_more_than_10_m(tmp_path):
    n = 5
    q = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    p = np.column_stack([np.linspace(-0.04, 0.04, n) * 1000 / 3, np.zeros(n), np.zeros(n)])
    path = write_motive(tmp_path / "far.csv", n, bodies={"Cart": (q, p, None)})
    expect_error(path, ["rigid body 'Cart' moves 26.67 m", "smaller units than 'Meters'"])


def test_data_beyond_the_header(tmp_path):
    def edit(lines):
        for i in range(7, 11):
            lines[i] += ",7.0" if i == 9 else ","
    path = edited(tmp_path, edit)
    expect_error(path, ["row 10", "data beyond the last header column", "field 21"])


def test_trailing_empty_cells_and_blank_lines_are_fine(tmp_path):
    path = tmp_path / "w.csv"
    lines = lines_of(V121)
    for i in range(7, 11):
        lines[i] += ",,"
    lines.insert(9, "")
    path.write_text("\r\n".join(lines) + "\r\n\r\n")
    take = read_motive(path, up_axis="z")
    assert take.n_frames == 4
    np.testing.assert_allclose(take.markers["Base:Marker1"][2], [0.5002, 0.01, 0.25])


def test_blank_line_shifts_reported_row(tmp_path):
    def edit(lines):
        lines.insert(9, "")                                       # data row 3 is now on line 11
        lines[11] = "1" + lines[11][1:]
    path = edited(tmp_path, edit)
    expect_error(path, ["row 12", "Frame goes backwards"])


# --------------------------------------------------------------------------- round trip
def _unit_quats(draw, n):
    q = np.array(draw(st.lists(st.lists(st.floats(-1, 1), min_size=4, max_size=4),
                               min_size=n, max_size=n)))
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    q = np.where(norm > 1e-3, q / np.maximum(norm, 1e-300), [0.0, 0.0, 0.0, 1.0])
    return q


@st.composite
def takes(draw):
    n = draw(st.integers(1, 12))
    units = draw(st.sampled_from([("Meters", 1.0), ("Centimeters", 0.01), ("Millimeters", 0.001)]))
    coords = st.floats(-3.0, 3.0, allow_nan=False)

    def points(shape):
        p = np.array(draw(st.lists(coords, min_size=int(np.prod(shape)),
                                   max_size=int(np.prod(shape))))).reshape(shape)
        hide = np.array(draw(st.lists(st.booleans(), min_size=shape[0], max_size=shape[0])))
        p[hide] = np.nan
        return p / units[1]                         # file units

    bodies = {}
    for k in range(draw(st.integers(0, 2))):
        pos = points((n, 3))
        q = _unit_quats(draw, n)
        q[np.isnan(pos[:, 0])] = np.nan
        err = np.abs(points((n, 1))[:, 0]) * 1e-4 if draw(st.booleans()) else None
        bodies[f"Body{k}"] = (q, pos, err)
    markers = {f"Base:Marker{k + 1}": (points((n, 3)),
                                       np.full(n, 0.5) if draw(st.booleans()) else None)
               for k in range(draw(st.integers(0, 3)))}
    unlabeled = {f"Unlabeled {1000 + k}": points((n, 3)) for k in range(draw(st.integers(0, 2)))}
    return dict(n=n, units=units, bodies=bodies, markers=markers, unlabeled=unlabeled,
                version=draw(st.sampled_from(["1.21", "1.22", "1.23", "1.24", "1.25"])),
                rate=draw(st.sampled_from([100.0, 120.0, 240.0, 360.0])),
                first_frame=draw(st.integers(0, 10_000)),
                newline=draw(st.sampled_from(["\n", "\r\n"])), bom=draw(st.booleans()),
                up_axis=draw(st.sampled_from(["y", "z"])))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(spec=takes())
def test_round_trip_write_read_same_numbers(tmp_path, spec):
    path = tmp_path / "take.csv"
    name, scale = spec["units"]
    write_motive(path, spec["n"], rate=spec["rate"], version=spec["version"], units=name,
                 bodies=spec["bodies"], markers=spec["markers"], unlabeled=spec["unlabeled"],
                 newline=spec["newline"], bom=spec["bom"], first_frame=spec["first_frame"])
    take = read_motive(path, up_axis=spec["up_axis"])
    R, qf = R_WORLD_FILE[spec["up_axis"]], Q_WORLD_FILE[spec["up_axis"]]
    frames = spec["first_frame"] + np.arange(spec["n"])
    np.testing.assert_array_equal(take.frame, frames)
    np.testing.assert_allclose(take.time, frames / spec["rate"], rtol=1e-15)
    for bname, (q, p, err) in spec["bodies"].items():
        body = take.rigid_bodies[bname]
        np.testing.assert_allclose(body.position, (p * scale) @ R.T, rtol=1e-12, atol=1e-15)
        ok = np.isfinite(q).all(axis=1)
        if ok.any():
            np.testing.assert_allclose(quat_to_matrix(body.quat[ok]), R @ quat_to_matrix(q[ok]),
                                       atol=1e-12)
            np.testing.assert_allclose(body.quat[ok], _hamilton(qf, q[ok]), atol=1e-15)
        assert np.isnan(body.quat[~ok]).all()
        if err is None:
            assert np.isnan(body.error).all()
        else:
            np.testing.assert_allclose(body.error, err * scale, rtol=1e-12)
    for mname, (p, qual) in spec["markers"].items():
        np.testing.assert_allclose(take.markers[mname], (p * scale) @ R.T, rtol=1e-12, atol=1e-15)
        if qual is not None:
            np.testing.assert_array_equal(take.marker_quality[mname], qual)
    for uname, p in spec["unlabeled"].items():
        np.testing.assert_allclose(take.unlabeled[uname], (p * scale) @ R.T, rtol=1e-12, atol=1e-15)
    assert math.isclose(take.metadata["unit_scale"], scale)


def _hamilton(p, q):
    """Reference quaternion product p ⊗ q (x, y, z, w), written out component by component."""
    px, py, pz, pw = p
    qx, qy, qz, qw = q.T
    return np.column_stack([pw * qx + px * qw + py * qz - pz * qy,
                            pw * qy - px * qz + py * qw + pz * qx,
                            pw * qz + px * qy - py * qx + pz * qw,
                            pw * qw - px * qx - py * qy - pz * qz])


def test_asset_named_twice(tmp_path):
    def edit(lines):
        for i in range(2, 7):
            cells = lines[i].split(",")
            lines[i] = ",".join(cells + cells[14:17])             # Base:Marker1 again, at the end
        for i in range(7, 11):
            lines[i] += ",0,0,0"
    path = edited(tmp_path, edit)
    expect_error(path, ["row 6", "Marker 'Base:Marker1' appears twice", "field 21"])


def test_bad_up_axis():
    expect_error(V121, ["up_axis 'x'", "key 'mocap.up_axis'"], up_axis="x")
