"""The shared report helpers: Markdown tables, figure set-up, the Rerun writer
(cobot_calib/report/markdown.py, figures.py, rerun_writer.py)."""
from __future__ import annotations

import re
import uuid

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings, strategies as st

from cobot_calib.report.figures import new_figure, save_figure
from cobot_calib.report.markdown import frame_table, table
from cobot_calib.report.rerun_writer import recording, recording_id


def parse_row(line: str) -> list[str]:
    """Cells of one Markdown table row: split on the pipes that are not escaped."""
    assert line.startswith("| ") and line.endswith(" |"), line
    return [c.replace("\\|", "|") for c in re.split(r" (?<!\\)\| ", line[2:-2])]


# ------------------------------------------------------------------ Markdown tables
# cells without white space or backslashes (Markdown renderers trim the one and read the other
# as an escape), with pipes in them often
text = st.text(st.one_of(st.characters(blacklist_categories=("Cs", "Cc", "Z"), blacklist_characters="\\"),
                         st.just("|")), min_size=1, max_size=8)


@settings(max_examples=50, deadline=None)
@given(st.integers(1, 5).flatmap(lambda n: st.tuples(
    st.lists(text, min_size=n, max_size=n), st.lists(st.lists(text, min_size=n, max_size=n), max_size=4))))
def test_table_round_trips_any_cells(case):
    header, rows = case
    lines = table(header, rows)
    assert len(lines) == 2 + len(rows)
    assert lines[1] == "|" + "---|" * len(header)
    assert parse_row(lines[0]) == header
    assert [parse_row(line) for line in lines[2:]] == rows


def test_table_formats_floats_only_when_asked():
    rows = [["a|b", 1, 2.5, float("nan"), np.float64(1 / 3), True]]
    plain = table(["x", "n", "f", "nan", "third", "flag"], rows)
    assert plain[2] == "| a\\|b | 1 | 2.5 | nan | 0.3333333333333333 | True |"
    fmt = table(["x", "n", "f", "nan", "third", "flag"], rows, floatfmt=".2f")
    assert fmt[2] == "| a\\|b | 1 | 2.50 | – | 0.33 | True |"


def test_frame_table_is_the_table_of_the_columns():
    df = pd.DataFrame({"robot": ["abb", "kuka"], "x_mm": [1.23456, np.nan], "n": [3, 4]})
    assert frame_table(df) == ["| robot | x_mm | n |", "|---|---|---|",
                               "| abb | 1.235 | 3 |", "| kuka | – | 4 |"]
    assert frame_table(df.iloc[:0]) == ["| robot | x_mm | n |", "|---|---|---|"]


# ------------------------------------------------------------------ figures
def test_new_figure_axes_grid_and_size():
    fig, axes = new_figure(4.0, 3.0, nrows=2, ncols=3, sharey=True)
    assert axes.shape == (2, 3) and tuple(fig.get_size_inches()) == (4.0, 3.0)
    fig, axes = new_figure(2.0, 2.0, subplot_kw={"projection": "3d"})
    assert axes.shape == (1, 1) and axes[0, 0].name == "3d"


def test_save_figure_writes_a_deterministic_png_atomically(tmp_path):
    from PIL import Image

    fig, axes = new_figure(2.0, 1.5)
    axes[0, 0].plot([0, 1], [1, 0])
    a = save_figure(fig, tmp_path / "sub" / "a.png", dpi=50, tight=True)
    b = save_figure(fig, tmp_path / "b.png", dpi=50)
    with Image.open(a) as im:
        assert im.format == "PNG" and im.size == (100, 75)
        assert "Software" not in im.info
    assert a.read_bytes() == b.read_bytes()                  # same drawing, same bytes
    assert sorted(p.name for p in tmp_path.rglob("*") if p.is_file()) == ["a.png", "b.png"]


def test_save_figure_failure_leaves_nothing(tmp_path, monkeypatch):
    fig, _ = new_figure(1.0, 1.0)

    def broken(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(fig, "savefig", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        save_figure(fig, tmp_path / "x.png", dpi=50)
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ Rerun writer
def test_recording_id_is_uuid5_of_the_name():
    assert recording_id("abc") == uuid.uuid5(uuid.NAMESPACE_URL, "abc")
    assert recording_id("abc") != recording_id("abd")


def test_recording_writes_the_logged_data_with_the_deterministic_id(tmp_path):
    import rerun as rr
    from rerun.chunk import RrdReader

    path = tmp_path / "r" / "x.rrd"
    with recording(path, "test-app", "inputs:123") as rec:
        rec.log("world/points", rr.Points3D([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]]), static=True)
    assert [p.name for p in path.parent.iterdir()] == ["x.rrd"]
    reader = RrdReader(path)
    (store,) = reader.recordings()
    assert store.application_id == "test-app"
    assert store.recording_id == str(uuid.uuid5(uuid.NAMESPACE_URL, "inputs:123"))
    chunks = list(reader.stream())
    # no recording properties (start time): nothing depends on when the file was written
    assert {c.entity_path for c in chunks} == {"/world/points"}
    batch = chunks[0].to_record_batch()
    positions = batch.column("Points3D:positions").to_pylist()[0]
    np.testing.assert_array_equal(positions, [[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])


def test_recording_error_leaves_no_file(tmp_path):
    import rerun as rr

    with pytest.raises(ValueError, match="boom"):
        with recording(tmp_path / "x.rrd", "test-app", "n") as rec:
            rec.log("a", rr.Points3D([[0.0, 0.0, 0.0]]), static=True)
            raise ValueError("boom")
    assert list(tmp_path.iterdir()) == []
