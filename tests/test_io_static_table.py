"""Static pose tables (kind: static): a hand-written fixture, the real TIAGo Qualisys tables in
../shared/external/figaroh_tiago_mocap, and bad input."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cobot_calib.config import StaticTable
from cobot_calib.errors import InputError
from cobot_calib.io.static_table import read_static, read_static_table
from conftest import assert_input_error

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = ROOT / "tests" / "fixtures" / "io" / "static_tiago_mm.csv"
TIAGO = ROOT.parent / "shared" / "external" / "figaroh_tiago_mocap"
needs_real = pytest.mark.skipif(not TIAGO.is_dir(), reason=f"real TIAGo tables not present ({TIAGO})")
JOINTS = ["torso_lift_joint"] + [f"arm_{i}_joint" for i in range(1, 8)]
ROWS = {"qualisys_2021-11-30_static_postures.csv": 37,        # training
        "qualisys_2021-11-26_static_postures.csv": 62,        # validation
        "qualisys_2021-11-30-1403_static_postures.csv": 63,   # confirmation
        "qualisys_2021-11-30-1504_static_postures.csv": 59}   # confirmation


def expect_error(path, match: list[str], joints=JOINTS, **kw) -> InputError:
    return assert_input_error(lambda: read_static_table(path, joints, **kw), path, match)


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "table.csv"
    path.write_text(text)
    return path


def test_fixture_millimetres_extra_columns_and_a_missing_point():
    poses = read_static_table(FIXTURE, JOINTS, units="mm")
    assert poses.q.shape == (2, 8) and poses.points.shape == (2, 2, 3)
    assert poses.joint_names == tuple(JOINTS)
    np.testing.assert_allclose(poses.points[0, 0], [0.7524, 0.2363, 0.7646])
    np.testing.assert_allclose(poses.q[1, :2], [0.164, 0.312])
    assert np.isnan(poses.points[1, 1]).all()                  # point 2 not measured in pose b


def test_read_static_from_session_entry():
    entry = StaticTable(file=FIXTURE.name, units="mm")
    poses = read_static(entry, FIXTURE.parent, JOINTS)
    assert poses.points.shape == (2, 2, 3)


@needs_real
@pytest.mark.parametrize("name, rows", ROWS.items())
def test_real_tiago_tables(name, rows):
    poses = read_static_table(TIAGO / name, JOINTS)
    assert poses.q.shape == (rows, 8) and poses.points.shape == (rows, 4, 3)
    assert np.isfinite(poses.points).all()
    # the four points are virtual points of one body: fixed distances (README_upstream.md)
    d12 = np.linalg.norm(poses.points[:, 0] - poses.points[:, 1], axis=1)
    assert np.ptp(d12) < 5e-6 and d12.mean() == pytest.approx(0.158238, abs=2e-6)
    assert 0.0 < poses.q[:, 0].min() and poses.q[:, 0].max() < 0.36        # torso lift, m


@needs_real
def test_real_tiago_known_values():
    poses = read_static_table(TIAGO / "qualisys_2021-11-26_static_postures.csv", JOINTS)
    np.testing.assert_array_equal(poses.points[0, 0], [0.7524115924540428, 0.23626637064512895,
                                                       0.7645798159636333])
    assert poses.q[0, 0] == 0.29591836734693666 and poses.q[0, 7] == -1.576955325456393


@needs_real
def test_real_tiago_declared_mm_is_not_flagged_small_values_are_plausible():
    poses = read_static_table(TIAGO / "qualisys_2021-11-30_static_postures.csv", JOINTS, units="mm")
    assert np.abs(poses.points).max() < 0.002                   # tiny, but not an error


def test_missing_joint_column(tmp_path):
    expect_error(FIXTURE, ["row 1", "'arm_8_joint' not in the header", "key 'table.joint_columns'",
                           "table.joint_columns"], joints=JOINTS + ["arm_8_joint"])


def test_point_without_all_three_coordinates(tmp_path):
    path = write(tmp_path, "a,x1,y1,z1,x2,z2\n0,1,2,3,4,5\n")
    expect_error(path, ["row 1", "column 'y2'", "point 2 lacks column(s) y2"], joints=["a"])


def test_no_point_columns(tmp_path):
    expect_error(write(tmp_path, "a,b\n0,1\n"), ["no point columns", "x1,y1,z1"], joints=["a"])


def test_blank_joint_cell(tmp_path):
    path = write(tmp_path, "a,x1,y1,z1\n0,1,2,3\n,1,2,3\n")
    expect_error(path, ["row 3", "column 'a'", "blank or NaN"], joints=["a"])


def test_point_never_measured(tmp_path):
    path = write(tmp_path, "a,x1,y1,z1,x2,y2,z2\n0,1,2,3,,,\n0.1,1,2,3,,,\n")
    expect_error(path, ["point 2 is blank in every row", "column 'x2'"], joints=["a"])


def test_row_without_any_point(tmp_path):
    path = write(tmp_path, "a,x1,y1,z1\n0,1,2,3\n0.1,,,\n")
    expect_error(path, ["row 3", "row has no measured point"], joints=["a"])


def test_unit_mismatch_millimetres_declared_metres():
    expect_error(FIXTURE, ["row 2", "x1,y1,z1 is 1098 m from the origin",
                           "smaller units than 'm'", "key 'table.units'"])


def test_degrees_in_joint_column(tmp_path):
    path = write(tmp_path, "a,x1,y1,z1\n45,0.1,0.2,0.3\n")
    expect_error(path, ["row 2", "column 'a'", "beyond ±4π"], joints=["a"])


def test_truncated_and_empty(tmp_path):
    text = FIXTURE.read_text()
    expect_error(write(tmp_path, text[: text.rindex("0.418")]), ["row 3", "truncated"],
                 units="mm")
    expect_error(write(tmp_path, ""), ["file is empty"])
    expect_error(write(tmp_path, "a,x1,y1,z1\n"), ["table has no rows"], joints=["a"])


def test_unknown_units():
    expect_error(FIXTURE, ["units 'inch'", "key 'table.units'"], units="inch")
