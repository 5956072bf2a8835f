"""Motive CSV 1.23 writer: structure identical to real exports, values round-trip, readable
by pandas. The real exports in ../shared/external/optitrack/ are read, never copied."""
from __future__ import annotations

from datetime import datetime

import numpy as np
import pandas as pd
import pytest

from cobot_calib.io.motive_writer import (MarkerTrack, RigidBodyTrack, TakeInfo, frame_times,
                                       motive_time_text, write_motive_csv)

META_KEYS = ["Format Version", "Take Name", "Take Notes", "Capture Frame Rate", "Export Frame Rate",
             "Capture Start Time", "Capture Start Frame", "Total Frames in Take",
             "Total Exported Frames", "Rotation Type", "Length Units", "Coordinate Space"]
#: (type, quantity row, component row) of every column group Motive 1.23 writes
GROUPS = {
    "Rigid Body": [("Rotation", "X"), ("Rotation", "Y"), ("Rotation", "Z"), ("Rotation", "W"),
                   ("Position", "X"), ("Position", "Y"), ("Position", "Z")],
    "Rigid Body Marker": [("Position", "X"), ("Position", "Y"), ("Position", "Z")],
    "Marker": [("Position", "X"), ("Position", "Y"), ("Position", "Z")],
}
QUALITY = {"Rigid Body": ("Mean Marker Error", ""), "Rigid Body Marker": ("Marker Quality", "")}


def read_rows(path):
    """The file's lines (any line ending) split into cells, plus the line ending used."""
    raw = open(path, "rb").read().decode("utf-8")
    eol = "\r\n" if "\r\n" in raw else "\n"
    lines = raw.split(eol)
    assert lines[-1] == "", "file must end with a line ending"
    return [ln.split(",") for ln in lines[:-1]], eol


def grammar(path, excerpt: bool = False) -> dict:
    """Structural description of a Motive export, asserting the rules every export obeys
    (``excerpt``: the data rows may be a cut of the take)."""
    rows, eol = read_rows(path)
    meta = rows[0]
    assert len(meta) == 2 * len(META_KEYS)
    assert meta[0::2] == META_KEYS
    values = dict(zip(meta[0::2], meta[1::2]))
    assert values["Format Version"] == "1.23" and values["Rotation Type"] == "Quaternion"
    assert values["Length Units"] in ("Meters", "Millimeters") and values["Coordinate Space"] == "Global"
    assert rows[1] == [""]
    types, names, ids, quantities, comps = rows[2:7]
    assert types[:2] == ["", "Type"] and names[:2] == ["", "Name"] and ids[:2] == ["", "ID"]
    assert quantities[:2] == ["", ""] and comps[:2] == ["Frame", "Time (Seconds)"]
    width = len(comps)
    assert {len(r) for r in rows[2:]} == {width}, "every header and data row has the same cells"
    groups, j = [], 2
    while j < width:
        kind, name, ident = types[j], names[j], ids[j]
        pattern = GROUPS[kind]
        got = list(zip(quantities[j:j + len(pattern)], comps[j:j + len(pattern)]))
        assert got == pattern, f"column {j}: {got}"
        n = len(pattern)
        if kind in QUALITY and j + n < width and quantities[j + n] == QUALITY[kind][0]:
            assert comps[j + n] == ""
            n += 1
        assert set(types[j:j + n]) == {kind} and set(names[j:j + n]) == {name} and set(ids[j:j + n]) == {ident}
        quoted = ident.startswith('"') and ident.endswith('"')
        assert quoted == (kind == "Marker"), f"{kind} {name}: ID quoting {ident}"
        groups.append((kind, n))
        j += n
    frames = [int(r[0]) for r in rows[7:]]
    assert frames == list(range(len(frames)))
    total = int(values["Total Exported Frames"])
    assert total == int(values["Total Frames in Take"])
    assert (len(frames) <= total) if excerpt else (len(frames) == total)
    for r in rows[7:12]:
        assert all(c == "" or len(c.split(".")[1]) >= 6 for c in r[1:]), r
    return {"eol": eol, "groups": groups, "meta": values, "rows": rows}


def _take(F=500, seed=0, nan_every=7):
    rng = np.random.default_rng(seed)
    quat = rng.normal(size=(F, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    pos = rng.uniform(-2, 2, (F, 3))
    mk = rng.uniform(-2, 2, (F, 3, 3))
    lab = rng.uniform(-2, 2, (F, 3))
    lab[::nan_every] = np.nan
    rb = RigidBodyTrack("Tool", "CE0DDAE9F6052D1255B248E5616CA368", quat, pos, rng.uniform(0, 1e-4, F),
                        ("Tool:Marker1", "Tool:Marker2", "Tool:Marker3"), mk, rng.uniform(0.9, 1, (F, 3)))
    markers = [MarkerTrack("Tool:Marker1", '"B11E29DA33CD583C0188061F825E092B"', lab),
               MarkerTrack("Unlabeled 1004", '"1D8FABE53E8861195"', np.where(lab > 1, lab, np.nan))]
    info = TakeInfo("Take 2024-05-14 02.31.07 PM", datetime(2024, 5, 14, 14, 31, 7, 250000), 4242, 240.0)
    return info, [rb], markers


@pytest.mark.parametrize("units,quality", [("Millimeters", True), ("Meters", False)])
def test_round_trip_and_pandas(tmp_path, units, quality):
    info, rbs, markers = _take()
    path = write_motive_csv(tmp_path / "take.csv", info, rbs, markers, length_units=units,
                            decimals=9, float32=False, quality_statistics=quality)
    g = grammar(path)
    assert g["eol"] == "\r\n"
    assert g["meta"]["Length Units"] == units
    assert g["groups"][0] == ("Rigid Body", 8 if quality else 7)
    df = pd.read_csv(path, skiprows=2, header=[0, 1, 2, 3, 4], index_col=[0, 1])
    assert df.shape == (500, (8 + 3 * 4 if quality else 7 + 9) + 6)
    scale = 1000.0 if units == "Millimeters" else 1.0
    tool = df["Rigid Body"]["Tool"]["CE0DDAE9F6052D1255B248E5616CA368"]
    np.testing.assert_allclose(tool["Rotation"][["X", "Y", "Z", "W"]].to_numpy(), rbs[0].quaternion, atol=1e-9)
    np.testing.assert_allclose(tool["Position"].to_numpy() / scale, rbs[0].position, atol=1e-9)
    lab = df["Marker"]["Tool:Marker1"].to_numpy() / scale          # pandas drops the ID quotes
    np.testing.assert_array_equal(np.isnan(lab), np.isnan(markers[0].position))
    np.testing.assert_allclose(lab, markers[0].position, atol=1e-9)
    times = df.index.get_level_values(1).to_numpy()
    np.testing.assert_allclose(times, frame_times(500, 240.0), atol=1e-12)


def test_float32_and_six_decimals(tmp_path):
    info, rbs, markers = _take(F=20)
    path = write_motive_csv(tmp_path / "take.csv", info, rbs, markers)
    rows, _ = read_rows(path)
    cell = rows[7][6]                                      # Tool Position X, mm
    assert len(cell.split(".")[1]) == 6
    assert float(cell) == pytest.approx(float(np.float32(rbs[0].position[0, 0] * 1000)), abs=1e-6)


def test_time_column_is_whole_milliseconds():
    # real 120 Hz exports floor to ms, 360 Hz ones round: both are a phase of the same rule
    np.testing.assert_allclose(frame_times(4, 120.0), [0.0, 0.008, 0.016, 0.025])
    np.testing.assert_allclose(frame_times(4, 360.0, 0.5), [0.0, 0.003, 0.006, 0.008])
    assert motive_time_text(datetime(2023, 3, 29, 18, 23, 40, 520000)) == "2023-03-29 06.23.40.520 PM"


def test_same_structure_as_real_exports(tmp_path, external):
    files = sorted((external / "optitrack").glob("*.csv"))
    assert files, "no real Motive exports found"
    real = [grammar(f, excerpt="excerpt" in f.name) for f in files]   # the rules hold for them
    info, rbs, markers = _take(F=50)
    ours = grammar(write_motive_csv(tmp_path / "take.csv", info, rbs, markers, quality_statistics=False))
    kinds_real = {k for g in real for k, _ in g["groups"]}
    assert {k for k, _ in ours["groups"]} <= kinds_real
    rofunc = next(g for g, f in zip(real, files) if "rofunc" in f.name)
    # identical group sequence pattern: rigid body, its markers, …, then markers
    assert [k for k, _ in rofunc["groups"]][:5] == [k for k, _ in ours["groups"]][:4] + ["Rigid Body Marker"]
    assert [n for _, n in rofunc["groups"] if _ == "Rigid Body"][0] == 7
    for g, f in zip(real, files):
        assert list(g["meta"]) == list(ours["meta"])
        assert g["rows"][1:7] and [r[:2] for r in g["rows"][1:7]] == [r[:2] for r in ours["rows"][1:7]]
        a = pd.read_csv(f, skiprows=6)                     # pandas reads both alike
        assert list(a.columns[:2]) == ["Frame", "Time (Seconds)"]
    b = pd.read_csv(tmp_path / "take.csv", skiprows=6)
    assert list(b.columns[:2]) == ["Frame", "Time (Seconds)"] and len(b) == 50


def test_speed_100k_rows(tmp_path):
    import time
    info, rbs, markers = _take(F=100_000, nan_every=3)
    t = time.perf_counter()
    write_motive_csv(tmp_path / "big.csv", info, rbs, markers)
    assert time.perf_counter() - t < 10.0
