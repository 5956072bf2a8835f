"""Outputs that third-party tools read well (issue 17, items 6 and 8): units as Arrow field
metadata with keys resolved to the real columns, JSON provenance (no Python reprs), ``sources``
from what a task read, column names that need no quoting in SQL (checked by duckdb itself),
and a Rerun recording read back as a dataframe the way the README shows."""
import json
import threading

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from cobot_calib.io.parquet import (field_units, file_hash, hash_sources, is_sql_name, read_parquet,
                                 recording_reads, resolve_units, sql_name, write_parquet)
from cobot_calib.tasks import columns as C

duckdb = pytest.importorskip("duckdb")   # in the test extra; skip only in a bare install


def reserved_sql_words() -> set[str]:
    return {r[0] for r in duckdb.sql("SELECT keyword_name FROM duckdb_keywords() "
                                     "WHERE keyword_category = 'reserved'").fetchall()}


def stage_like_frame(n: int = 5) -> pd.DataFrame:
    rng = np.random.default_rng(3)
    cols = {"time": np.arange(n) / 240.0}
    cols.update(zip(C.joint_columns_for(["joint1", "joint2"]), rng.normal(size=(2, n))))
    cols.update(zip(C.point_columns_for(1), rng.normal(size=(3, n))))
    cols.update(zip(C.TRANSFORM_COLUMNS, rng.normal(size=(16, n))))
    cols.update(zip(C.xyz_columns("tool"), rng.normal(size=(3, n))))
    cols["base_ok"] = np.ones(n, bool)
    return pd.DataFrame(cols)


# -- units -----------------------------------------------------------------------------------
def test_units_go_into_field_metadata_with_patterns_resolved(tmp_path):
    df = stage_like_frame()
    units = {"time": "s (mocap clock)", "q_*": "rad", "p*_[xyz]": "m", "T_*": "1", "T_03": "m", "*_x": "m"}
    path = write_parquet(df, tmp_path / "base.parquet", units=units)
    got = field_units(path)
    assert got["time"] == "s (mocap clock)" and got["q_joint1"] == got["q_joint2"] == "rad"
    assert got["p1_x"] == got["p1_z"] == "m" and got["tool_x"] == "m"
    assert got["T_03"] == "m" and got["T_00"] == got["T_33"] == "1"     # exact name beats the pattern
    assert "base_ok" not in got and "tool_y" not in got                   # no key names them
    # the field metadata is what any Arrow reader sees; the schema JSON holds the same map
    schema = pq.read_schema(path)
    assert schema.field("p1_y").metadata[b"unit"] == b"m"
    assert json.loads(schema.metadata[b"pipeline"])["units"] == got
    _, meta = read_parquet(path)
    assert set(meta["units"]) <= set(df.columns)


def test_a_longer_pattern_wins_over_a_shorter_one():
    cols = ["p1_x", "p1_std_x", "time"]
    assert resolve_units(cols, {"*": "m", "p*_std_*": "m (1σ)", "time": "s"}) == \
        {"p1_x": "m", "p1_std_x": "m (1σ)", "time": "s"}


@pytest.mark.parametrize("key", ["joints", "q.*", "p.*", "x"])
def test_a_units_key_that_matches_no_column_is_rejected(tmp_path, key):
    path = tmp_path / "joints.parquet"
    with pytest.raises(ValueError, match=f"units key '{key}' matches no column"):
        write_parquet(pd.DataFrame({"time": [0.0], "joint1": [0.1]}), path, units={key: "rad"})
    assert not path.exists()


# -- provenance as JSON ----------------------------------------------------------------------
def test_metadata_is_json_never_a_python_repr(tmp_path):
    method = np.array(["plate"] * 1500 + ["rigid"] * 500)          # numpy would print "['plate' ... ]"
    counts = {"M1": {"missing": np.int64(3), "velocity": 0}, "tool": {"missing": 1}}
    path = write_parquet(pd.DataFrame({"a": [1.0]}), tmp_path / "m.parquet", units={"a": "m"},
                         method=method, rejections=counts, rms=np.float64(np.nan), shape=(2, 3))
    meta = json.loads(pq.read_schema(path).metadata[b"pipeline"])   # plain JSON: no NaN tokens
    assert meta["method"] == method.tolist() and len(meta["method"]) == 2000
    assert meta["rejections"] == {"M1": {"missing": 3, "velocity": 0}, "tool": {"missing": 1}}
    assert meta["rms"] is None and meta["shape"] == [2, 3]
    with pytest.raises(TypeError, match="'thing'"):
        write_parquet(pd.DataFrame({"a": [1.0]}), tmp_path / "x.parquet", thing=object())


def test_sources_are_the_parquet_files_the_task_read(tmp_path):
    a = write_parquet(pd.DataFrame({"x": [1.0]}), tmp_path / "s" / "clean.parquet")
    b = write_parquet(pd.DataFrame({"x": [2.0]}), tmp_path / "s" / "sync.parquet")
    assert read_parquet(a)[1]["sources"] == {}                      # outside a task: nothing read
    with recording_reads(tmp_path):
        read_parquet(a)
        read_parquet(b)
        out = write_parquet(pd.DataFrame({"y": [3.0]}), tmp_path / "s" / "base.parquet")
        explicit = write_parquet(pd.DataFrame({"y": [3.0]}), tmp_path / "e.parquet", sources={"raw.csv": "ab"})
    assert read_parquet(out)[1]["sources"] == {"s/clean.parquet": file_hash(a), "s/sync.parquet": file_hash(b)}
    assert read_parquet(explicit)[1]["sources"] == {"raw.csv": "ab"}
    assert hash_sources([a, tmp_path / "absent.parquet"], tmp_path) == {"s/clean.parquet": file_hash(a)}


def test_sources_of_parallel_tasks_do_not_mix(tmp_path):
    inputs = [write_parquet(pd.DataFrame({"x": [float(i)]}), tmp_path / f"in{i}.parquet") for i in range(4)]
    barrier = threading.Barrier(len(inputs))

    def task(i):
        with recording_reads(tmp_path):
            read_parquet(inputs[i])
            barrier.wait()              # every task has read before any writes
            write_parquet(pd.DataFrame({"y": [0.0]}), tmp_path / f"out{i}.parquet")

    threads = [threading.Thread(target=task, args=(i,)) for i in range(len(inputs))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for i, src in enumerate(inputs):
        assert read_parquet(tmp_path / f"out{i}.parquet")[1]["sources"] == {src.name: file_hash(src)}


# -- SQL-friendly names ----------------------------------------------------------------------
def test_sql_name_makes_identifiers():
    assert sql_name("q", "joint1") == "q_joint1" and sql_name("Tool:Marker 1", "x") == "Tool_Marker_1_x"
    assert sql_name("1st") == "_1st" and is_sql_name(sql_name("a-b.c", "z"))
    assert not is_sql_name("q.joint1") and not is_sql_name("p.1.x") and is_sql_name("T_00")


def test_column_helpers_parse_what_they_build():
    cols = ["time", *C.joint_columns_for(["j1", "j2"]), "q_start", "q_end", "p1_x", "p1_std_x", "p1_y",
            "p1_std_y", "p1_z", "p1_std_z", *C.point_columns_for(2)]
    assert C.joint_columns(cols) == ["q_j1", "q_j2"]
    assert C.point_columns(cols) == ["p1_x", "p1_y", "p1_z", "p2_x", "p2_y", "p2_z"]
    assert C.point_std_column("p2_y") == "p2_std_y"


def test_stage_columns_need_no_quoting_in_duckdb(tmp_path):
    df = stage_like_frame()
    df["window_index"] = np.arange(len(df))
    path = write_parquet(df, tmp_path / "base.parquet", units={"q_*": "rad"})
    assert not {c.lower() for c in df.columns} & reserved_sql_words()
    got = duckdb.sql(f"SELECT {', '.join(df.columns)} FROM read_parquet('{path}')").df()  # no quotes
    pd.testing.assert_frame_equal(got, df, check_dtype=False)
    with pytest.raises(duckdb.Error):       # the old names did need quoting
        duckdb.sql(f"SELECT q.joint1, T.00 FROM read_parquet('{path}')").fetchall()


def assert_outputs_read_well(processed):
    """Every Parquet file of a run under ``processed/``: SQL-identifier column names (duckdb
    selects each unquoted; ``mocap.parquet`` excepted, documented), units in field metadata equal
    to the JSON ``units`` and naming real columns, JSON metadata, and ``sources`` in every file
    a later task derived, each naming a file of the run."""
    reserved = reserved_sql_words()
    files = sorted(processed.rglob("*.parquet"))
    assert files
    for f in files:
        schema = pq.read_schema(f)
        meta = json.loads(schema.metadata[b"pipeline"])
        units = field_units(f)
        assert units and meta["units"] == units and set(units) <= set(schema.names), f
        if f.name != "mocap.parquet":
            bad = [c for c in schema.names if not is_sql_name(c) or c.lower() in reserved]
            assert not bad, (f, bad)
            duckdb.sql(f"SELECT {', '.join(schema.names)} FROM read_parquet('{f}') LIMIT 1").fetchall()
        if f.parent.name == "results" or f.stem in ("sync", "clean", "base", "segment"):
            assert meta["sources"], f
            assert all((processed / name).is_file() and len(h) == 64 for name, h in meta["sources"].items()), f
    for f in processed.glob("*/clean.parquet"):
        rej = read_parquet(f)[1]["rejections"]
        assert rej and all(isinstance(n, int) for c in rej.values() for n in c.values())
    for f in processed.glob("*/base.parquet"):
        meta = read_parquet(f)[1]
        assert sum(meta["methods"].values()) == len(read_parquet(f)[0])


def read_recording_as_dataframe(path) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The README's example ("Output conventions"), verbatim but for the path."""
    import rerun as rr

    store = rr.chunk.RrdReader(path).store().stream().collect()
    joints = store.reader(index="time", contents="/joints/**").to_pandas()
    errors = store.reader(index="sample", contents="/errors/**").to_pandas()
    return joints, errors


def test_a_recording_reads_back_as_a_dataframe(tmp_path):
    pytest.importorskip("datafusion")       # rerun-sdk[catalog], in the test extra
    import rerun as rr

    from cobot_calib.report.rerun_writer import recording

    t = np.arange(6) / 240.0
    q = np.random.default_rng(1).normal(size=(6, 2))
    e = np.abs(np.random.default_rng(2).normal(size=4)) * 1e-3
    path = tmp_path / "Pall.rrd"
    with recording(path, "pipeline", "outputs-test") as rec:
        rec.send_columns("/joints/s1", indexes=[rr.TimeColumn("time", duration=t)],
                         columns=rr.Scalars.columns(scalars=q))
        rec.send_columns("/errors/Pall/pooled", indexes=[rr.TimeColumn("sample", sequence=np.arange(4))],
                         columns=rr.Scalars.columns(scalars=e))
    joints, errors = read_recording_as_dataframe(path)
    assert len(joints) == len(t)
    np.testing.assert_allclose(joints["time"].dt.total_seconds(), t, atol=1e-9)
    np.testing.assert_allclose(np.stack(joints["/joints/s1:Scalars:scalars"]), q)
    np.testing.assert_allclose(np.concatenate(errors["/errors/Pall/pooled:Scalars:scalars"]), e)
