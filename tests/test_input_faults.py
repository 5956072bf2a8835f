"""Input-side reliability (issue 14, items 9–14 and 16): every bad input stops at ingest (or in
``pipeline check``) with an error that names the file, the row / column / key and what was
expected — declared length units that do not fit the robot's size, joint values beyond the
robot's limits, circle sessions whose sweeps are too small, malformed tool points, stray
carriage returns, corrupt stage outputs, missing sessions, files outside the session folder —
and no message ever quotes a file's content. Fixtures are the simulator's small preset
(single sessions, written here) and hand-written tiny files."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from conftest import ROOT, assert_input_error
from cobot_calib.catalog import Catalog, packaged
from cobot_calib.config import PipelineFile, SessionFile, load_yaml, parse
from cobot_calib.errors import CorruptOutputError, InputError, MissingOutputError
from cobot_calib.io import units as U
from cobot_calib.io.joint_logs import read_joint_log
from cobot_calib.io.models import load_model
from cobot_calib.io.motive import read_motive
from cobot_calib.io.parquet import read_parquet, write_parquet
from cobot_calib.io.static_table import read_static_table
from cobot_calib.kinematics import RobotModel, tool_points
from cobot_calib.simulate.config import load_simulation_config
from cobot_calib.simulate.sessions import pipeline_config_text, session_specs, simulate_all
from cobot_calib.tasks import mocap as M
from cobot_calib.tasks import sessions as S

SIM_CONFIG = packaged("simulation.yaml")
FIXTURES = ROOT / "tests" / "fixtures" / "io"
PANDA = load_model("panda")
JOINTS = list(PANDA.joint_names)


# --------------------------------------------------------------------------- helpers
def simulated(root: Path, keep: tuple[str, ...] = ("grid",), **sections) -> Catalog:
    """Only the ``keep`` sessions of the small preset, with config ``sections`` updated
    (``mocap={"length_units": "Meters"}``), written to ``root/raw``."""
    cfg = load_simulation_config(SIM_CONFIG, ["small"])
    upd = {"circles": {"enabled": "circles" in keep}, "random": {"enabled": "rsa" in keep},
           "grid": {"enabled": "grid" in keep}, "sphere": {"enabled": False}}
    for sec, kw in sections.items():
        upd.setdefault(sec, {}).update(kw)
    cfg = cfg.model_copy(update={sec: getattr(cfg, sec).model_copy(update=kw) for sec, kw in upd.items()})
    simulate_all(cfg, root / "raw")
    return catalog(root)


def catalog(root: Path) -> Catalog:
    return Catalog(root / "raw", root / "processed", root / "reports", root / "pipeline.yaml")


def ingest(cat: Catalog, session: str) -> dict:
    return S.ingest(SimpleNamespace(catalog=cat), SimpleNamespace(params={"session": session}))


def stages(cat: Catalog, session: str, *names: str) -> dict:
    """ingest, then the named mocap stages in order (the tasks themselves)."""
    ctx, task = SimpleNamespace(catalog=cat), SimpleNamespace(params={"session": session})
    info = S.ingest(ctx, task)
    for name in names:
        info = getattr(M, name)(ctx, task, info)
    return info


def declare(path: Path, old: str, new: str) -> None:
    """Change line 1 of a Motive export (its metadata) only."""
    data = path.read_bytes()
    end = data.index(b"\n")
    assert old.encode() in data[:end]
    path.write_bytes(data[:end].replace(old.encode(), new.encode()) + data[end:])


def sphere_session(raw: Path, name: str, q: np.ndarray, **extra) -> Path:
    """A sphere session with a ``time,joint1…`` joint log at 100 Hz."""
    d = raw / name
    d.mkdir(parents=True, exist_ok=True)
    t = 5.0 + 0.01 * np.arange(len(q))
    np.savetxt(d / "joints.csv", np.column_stack([t, q]), delimiter=",", comments="",
               header="time," + ",".join(JOINTS), fmt="%.9f")
    spec = {"robot": "panda", "kind": "sphere", "point": "P1", "tool": [0.0, 0.0, 0.105],
            "joints": {"file": "joints.csv", "format": "csv"}, **extra}
    (d / "session.yaml").write_text(yaml.safe_dump(spec, sort_keys=False))
    return d


def pipeline_cli(*args, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cobot_calib", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd)


def check(*args):
    """``pipeline check …`` in this process: (exit code, output)."""
    from click.testing import CliRunner
    from cobot_calib.cli import cli
    res = CliRunner().invoke(cli, ["check", *map(str, args)])
    if res.exception is not None and not isinstance(res.exception, SystemExit):
        raise res.exception
    return res.exit_code, res.output


# --------------------------------------------------------------------------- 9. length units
def planar(lengths, tool=(0.0, 0.0, 0.0), prismatic_last: float | None = None) -> RobotModel:
    n = len(lengths)
    types = ["revolute"] * n
    q_min, q_max = [-np.pi] * n, [np.pi] * n
    if prismatic_last is not None:
        types[-1], q_min[-1], q_max[-1] = "prismatic", 0.0, prismatic_last
    return RobotModel("planar", "standard_dh", tuple(f"j{i}" for i in range(n)), tuple(types),
                      np.array(lengths, float), np.zeros(n), np.zeros(n), np.zeros(n),
                      np.array(q_min), np.array(q_max), tool_points=np.array([tool]))


def test_reach_is_the_sum_of_the_links_and_the_tool():
    assert U.reach(planar([0.3, 0.2], tool=(0.1, 0.0, 0.0))) == pytest.approx(0.6)
    assert U.reach(planar([0.3, 0.0], prismatic_last=0.25)) == pytest.approx(0.55)
    # the Panda: an upper bound of what FK reaches from the base origin over its joint space
    q = PANDA.random_configurations(20000, rng=1)
    far = np.linalg.norm(tool_points(PANDA, q), axis=1).max()
    assert far < U.reach(PANDA) < 1.5 * far


def plate_and_tool(rng) -> tuple[list[np.ndarray], np.ndarray]:
    """A base plate M1–M6 (some decimetres) and a tool within 0.3–0.9 m of it, in metres."""
    plate = np.array([[0.26, 0.21, 0], [0.24, -0.19, 0], [-0.10, -0.15, 0], [-0.10, 0.15, 0],
                      [-0.31, -0.23, 0], [-0.28, 0.25, 0]]) + [1.6, -0.9, 0.42]
    n = 500
    base = [np.tile(p, (n, 1)) + rng.normal(0, 1e-4, (n, 3)) for p in plate]
    d = rng.uniform(0.3, 0.9, n)
    u = rng.normal(size=(n, 3))
    u[:, 2] = np.abs(u[:, 2])
    tool = plate.mean(axis=0) + d[:, None] * u / np.linalg.norm(u, axis=1, keepdims=True)
    return base, tool


@pytest.mark.parametrize("true", list(U.MOTIVE_UNITS))
@pytest.mark.parametrize("declared", list(U.MOTIVE_UNITS))
def test_every_wrong_declared_unit_is_named_with_the_unit_the_values_look_like(true, declared):
    """Numbers written in ``true`` units and read as ``declared``: only the right declaration
    passes, and a wrong one names the declared unit and the true one."""
    base_m, tool_m = plate_and_tool(np.random.default_rng(4))
    read = U.MOTIVE_UNITS[declared] / U.MOTIVE_UNITS[true]        # file numbers → "metres"
    R = U.reach(PANDA)
    sizes = U.mocap_sizes(tool_m * read, [b * read for b in base_m], robot_reach=R)
    call = lambda: U.check_units(sizes, declared, U.MOTIVE_UNITS, file="take.csv",
                                 key="Length Units", robot="panda", robot_reach=R)
    if true == declared:
        call()
        return
    assert_input_error(call, "take.csv", ["key 'Length Units'", f"read as {declared}",
                                          f"values look like {U.UNIT_WORDS[true]}",
                                          f"not {U.UNIT_WORDS[declared]}"])


def test_a_base_rigid_body_alone_also_gives_the_tool_distance():
    base_m, tool_m = plate_and_tool(np.random.default_rng(6))
    body = np.mean(base_m, axis=0)
    R = U.reach(PANDA)
    for factor, ok in ((1.0, True), (0.1, False), (10.0, False)):
        sizes = U.mocap_sizes(tool_m * factor, base_body=body * factor, robot_reach=R)
        assert [s.what for s in sizes] == ["the tool's 95th-percentile distance from the base"]
        assert sizes[0].fits() == ok


def test_without_base_markers_only_an_impossible_travel_is_flagged():
    _, tool_m = plate_and_tool(np.random.default_rng(5))
    R = U.reach(PANDA)
    for factor, bad in ((1.0, False), (0.001, False), (10.0, True)):   # too small: no evidence
        sizes = U.mocap_sizes(tool_m * factor, robot_reach=R)
        assert [s.what for s in sizes] == ["the tool's travel"]
        assert (not all(s.fits() for s in sizes)) == bad


@pytest.fixture(scope="module")
def metre_take(tmp_path_factory):
    """The small preset's grid session with its Motive export written in Meters."""
    return simulated(tmp_path_factory.mktemp("metres"), mocap={"length_units": "Meters"})


@pytest.fixture(scope="module")
def centimetre_take(tmp_path_factory):
    return simulated(tmp_path_factory.mktemp("centimetres"), mocap={"length_units": "Centimeters"})


def test_correctly_declared_takes_ingest(metre_take, centimetre_take):
    for cat in (metre_take, centimetre_take):
        info = ingest(cat, "grid")
        assert info["mocap_frames"] > 1000


@pytest.mark.parametrize("fixture, written, declared, looks", [
    ("metre_take", "Meters", "Millimeters", "metres"),           # fails at sync ("no motion")
    ("centimetre_take", "Centimeters", "Millimeters", "centimetres"),   # ran to an untrusted model
    ("centimetre_take", "Centimeters", "Meters", "centimetres"),
])
def test_a_take_in_other_units_than_declared_stops_at_ingest(request, tmp_path, fixture, written,
                                                              declared, looks):
    src = request.getfixturevalue(fixture)
    shutil.copytree(src.raw / "grid", tmp_path / "raw" / "grid")
    cat = catalog(tmp_path)
    take = tmp_path / "raw/grid/mocap.csv"
    declare(take, f"Length Units,{written}", f"Length Units,{declared}")
    err = assert_input_error(lambda: ingest(cat, "grid"), take,
                             ["key 'Length Units'", f"read as {declared}", f"values look like {looks}",
                              "base markers", "'panda'"])
    assert err.key == "Length Units"


def static_table(path: Path, q: np.ndarray, points: np.ndarray) -> Path:
    cols = {n: q[:, j] for j, n in enumerate(JOINTS)}
    for k in range(points.shape[1]):
        for i, c in enumerate("xyz"):
            cols[f"{c}{k + 1}"] = points[:, k, i]
    pd.DataFrame(cols).to_csv(path, index=False, float_format="%.9f")
    return path


@pytest.mark.parametrize("frame", ["base", "world"])
def test_a_static_table_in_metres_declared_mm_is_named(tmp_path, frame):
    q = PANDA.random_configurations(60, rng=2, margin=0.1)
    tool = [[0.0, 0.0, 0.1], [0.05, 0.0, 0.12]]
    model = PANDA.with_tool_points(tool)
    pts = tool_points(model, q)
    if frame == "world":                       # an unknown rigid transform: only distances count
        c, s = np.cos(0.7), np.sin(0.7)
        pts = pts @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T + [2.0, -1.0, 0.4]
    d = tmp_path / "raw" / "poses"
    d.mkdir(parents=True)
    static_table(d / "poses.csv", q, pts)
    spec = {"robot": "panda", "kind": "static", "tool": tool,
            "table": {"file": "poses.csv", "frame": frame, "units": "m"}}
    (d / "session.yaml").write_text(yaml.safe_dump(spec))
    cat = catalog(tmp_path)
    assert ingest(cat, "poses")["n_samples"] == 60
    spec["table"]["units"] = "mm"
    (d / "session.yaml").write_text(yaml.safe_dump(spec))
    assert_input_error(lambda: ingest(cat, "poses"), d / "poses.csv",
                       ["key 'table.units'", "read as mm", "values look like metres"])


# --------------------------------------------------------------------------- 10. joint limits
def test_a_scaled_joint_log_stops_at_ingest_naming_row_joint_value_and_limits(tmp_path):
    q = PANDA.random_configurations(40, rng=3, margin=0.3)
    q[:7] = 0.1 * q[:7]                                        # the first rows stay inside ×3
    d = sphere_session(tmp_path / "raw", "scaled", 3 * q)
    bad = (3 * q < PANDA.q_min - np.radians(2)) | (3 * q > PANDA.q_max + np.radians(2))
    i, k = np.argwhere(bad)[0]
    err = assert_input_error(lambda: ingest(catalog(tmp_path), "scaled"), d / "joints.csv",
                             [f"row {i + 2}", f"column '{JOINTS[k]}'", f"{JOINTS[k]} = {3 * q[i, k]:.4g} rad",
                              f"limits [{PANDA.q_min[k]:.4g}, {PANDA.q_max[k]:.4g}] rad", "± 2°"])
    assert err.row == i + 2 and err.column == JOINTS[k]


def test_check_warns_about_values_beyond_the_limits(tmp_path):
    q = PANDA.random_configurations(40, rng=3, margin=0.3)
    sphere_session(tmp_path / "raw", "scaled", 3 * q)
    sphere_session(tmp_path / "raw", "fine", q)
    code, _ = check("scaled", "fine", "--raw", tmp_path / "raw", "--reports", tmp_path / "check")
    assert code == 1
    scaled, fine = (tmp_path / "check" / f"{s}.md" for s in ("scaled", "fine"))
    warnings = scaled.read_text().split("## Warnings")[1]
    assert "outside the joint limits" in warnings and "Warnings: none" not in warnings
    assert "outside the joint limits" not in fine.read_text()


def test_the_limit_margin_is_two_degrees_and_five_millimetres(tmp_path):
    lo, hi = np.array([-1.0, 0.0]), np.array([1.0, 0.35])
    prismatic = np.array([False, True])
    for value, ok in (([1.0 + np.radians(1.9), 0.0], True), ([1.0 + np.radians(2.1), 0.0], False),
                      ([0.0, 0.354], True), ([0.0, 0.356], False), ([-1.0 - np.radians(2.1), 0.1], False)):
        path = tmp_path / "j.csv"
        path.write_text("time,a,b\n0,0,0.1\n" + f"0.01,{float(value[0])!r},{float(value[1])!r}\n")
        call = lambda: read_joint_log(path, joints=["a", "b"], limits=(lo, hi, prismatic))
        if ok:
            call()
        else:
            assert_input_error(call, path, ["row 3", "outside the robot's joint limits"])
    # static tables take the same limits
    path = static_table(tmp_path / "t.csv", np.array([[0, 0, 0, -1.5, 0, 1.5, 3.0]]), np.zeros((1, 1, 3)))
    assert_input_error(lambda: read_static_table(path, JOINTS, limits=(PANDA.q_min, PANDA.q_max,
                                                                         PANDA.prismatic)),
                       path, ["row 2", "column 'joint7'", "joint7 = 3 rad"])


# --------------------------------------------------------------------------- 11. circle sweeps
def test_shortfall_says_what_each_joint_did():
    from cobot_calib.stages.segment import SegmentParams, shortfall
    t = np.arange(0.0, 4.0, 0.005)
    q = np.zeros((len(t), 3))
    ramp = np.clip((t - 1.0) / 2.0, 0.0, 1.0)
    q[:, 0] = np.radians(3.0) * (1 - np.cos(np.pi * ramp)) / 2       # a 3° sweep over 2 s
    msg = shortfall(t, q, [0, 1], ["j1", "j2", "j3"], SegmentParams())
    assert "at least 5.7° (0.1 rad) for at least 1 s" in msg
    assert "j2 never moves alone" in msg and "j3" not in msg
    arc = float(msg.split("j1 ")[-1].split("°")[0])
    assert 2.5 <= arc <= 3.0 and "(arc too small)" in msg


def test_a_circle_session_with_tiny_arcs_names_the_minimum_and_what_was_found(tmp_path):
    cat = simulated(tmp_path, ("circles",), circles={"range_fraction": 0.008})   # 1.5–3° sweeps
    err = assert_input_error(lambda: stages(cat, "circles", "sync", "clean", "base", "segment"),
                             cat.session_yaml("circles"),
                             ["no single-joint segment for joint1, joint2", "at least 5.7°", "closest found"])
    for name in JOINTS:
        assert f"{name} " in str(err).split("closest found:")[1]


# --------------------------------------------------------------------------- 12. clear errors
@pytest.mark.parametrize("tool, part", [([0.0, 0.105], "the tool point has 2 coordinate(s)"),
                                        ([[0, 0, 0.1], [0.0, 0.105]], "tool point 2 of 2 has 2"),
                                        ([], "has 0 coordinate(s)")])
def test_a_malformed_tool_point_names_the_key(tool, part):
    data = {"kind": "sphere", "point": "P1", "tool": tool, "joints": {"file": "j.csv"}}
    assert_input_error(lambda: parse(SessionFile, data, "raw/s/session.yaml"), "raw/s/session.yaml",
                       ["key 'tool'", part, "[x, y, z]"])


def test_a_malformed_tool_point_exits_2(tmp_path):
    sphere_session(tmp_path / "raw", "s", PANDA.random_configurations(5, rng=1), tool=[0.0, 0.105])
    out = pipeline_cli("check", "s", "--raw", tmp_path / "raw", "--reports", tmp_path / "check")
    assert out.returncode == 2 and "key 'tool'" in out.stderr, out.stderr


@pytest.mark.parametrize("line", [3, 4, 6])
def test_a_carriage_return_inside_a_motive_header_row_is_named(tmp_path, line):
    lines = FIXTURES.joinpath("motive_v121_meters.csv").read_text().split("\n")
    cells = lines[line - 1].split(",")
    cells[4] = cells[4][:2] + "\r" + cells[4][2:]
    lines[line - 1] = ",".join(cells)
    path = tmp_path / "cr.csv"
    path.write_bytes("\n".join(lines).encode())
    assert_input_error(lambda: read_motive(path), path, [f"row {line}", "carriage return (CR) inside the line"])


def test_a_carriage_return_inside_a_data_row_is_named(tmp_path):
    lines = FIXTURES.joinpath("joints_time.csv").read_text().split("\n")
    lines[2] = lines[2].replace(",", ",\r", 1)
    path = tmp_path / "cr.csv"
    path.write_bytes("\n".join(lines).encode())
    err = assert_input_error(lambda: read_joint_log(path), path, ["row 3"])
    assert "fields" in str(err) or "carriage return" in str(err)


def test_a_corrupt_or_missing_stage_output_is_named_and_recognisable(tmp_path):
    path = write_parquet(pd.DataFrame({"x": np.arange(2000.0)}), tmp_path / "sync.parquet", units={"x": "m"})
    df, meta = read_parquet(path)
    assert len(df) == 2000 and meta["units"] == {"x": "m"}
    with open(path, "r+b") as fh:
        fh.truncate(1000)                                       # the issue's `truncate -s 1000`
    err = assert_input_error(lambda: read_parquet(path), path, ["not a readable Parquet file", "truncated",
                                                                "1000 bytes", "rerun"])
    assert isinstance(err, CorruptOutputError)
    path.write_bytes(b"PAR1" + b"\0" * 64 + b"PAR1")
    assert isinstance(assert_input_error(lambda: read_parquet(path), path, ["corrupt"]), CorruptOutputError)
    path.unlink()
    err = assert_input_error(lambda: read_parquet(path), path, ["missing"])
    assert isinstance(err, MissingOutputError) and isinstance(err, FileNotFoundError)


def test_a_missing_session_is_named_by_the_config_key_that_asks_for_it(tmp_path):
    sphere_session(tmp_path / "raw", "sph_a", PANDA.random_configurations(5, rng=1))
    cfg = {"datasets": {"A": {"method": "closed_chain", "sessions": ["sph_a", "sph_b"]}},
           "validation": ["sph_b"]}
    (tmp_path / "pipeline.yaml").write_text(yaml.safe_dump(cfg))
    cat = catalog(tmp_path)
    err = assert_input_error(lambda: S.load_session(cat, "sph_b"), tmp_path / "pipeline.yaml",
                             ["key 'datasets.A.sessions[1]'", "(also validation[0])",
                              f"no {cat.session_yaml('sph_b')}", "sph_a"])
    assert err.key == "datasets.A.sessions[1]"
    assert PipelineFile.model_validate(cfg).keys_naming("sph_a") == ["datasets.A.sessions[0]"]
    # asked for by nobody (pipeline check sph_b): named by its session.yaml
    assert_input_error(lambda: S.load_session(Catalog(cat.raw, cat.processed, cat.reports, tmp_path / "none.yaml"),
                                              "sph_b"), cat.session_yaml("sph_b"), ["not found"])


# --------------------------------------------------------------------------- 13. check: markers, clock
def unlabel(path: Path, renames: dict[str, str]) -> None:
    """Rename the labelled (type ``Marker``) columns of a Motive export in its Name row."""
    data = path.read_bytes()
    eol = b"\r\n" if b"\r\n" in data else b"\n"
    lines = data.split(eol)
    types = lines[2].decode().split(",")
    names = lines[3].decode().split(",")
    for j, (t, n) in enumerate(zip(types, names)):
        if t == "Marker" and n in renames:
            names[j] = renames[n]
    lines[3] = ",".join(names).encode()
    path.write_bytes(eol.join(lines))


def test_check_shows_the_markers_a_session_uses_and_syncs_on_them(tmp_path):
    cat = simulated(tmp_path)
    take = cat.raw / "grid" / "mocap.csv"
    renames = {f"Tool:Marker{i}": f"Unlabeled {2000 + i}" for i in range(1, 5)}
    renames.update({f"Base:Marker{i}": f"Unlabeled {3000 + i}" for i in range(1, 7)})
    unlabel(take, renames)
    spec = yaml.safe_load((cat.session_yaml("grid")).read_text())
    spec["mocap"] = {"file": "mocap.csv", "up_axis": "y",
                     "tool_markers": [f"Unlabeled {2000 + i}" for i in range(1, 5)],
                     "base_markers": {f"M{i}": f"Unlabeled {3000 + i}" for i in range(1, 7)}}
    cat.session_yaml("grid").write_text(yaml.safe_dump(spec))
    code, out = check("grid", "--raw", cat.raw, "--reports", tmp_path / "check")
    assert code in (0, 1)
    assert "| unlabeled marker Unlabeled 3001 | M1 |" in out
    assert "| unlabeled marker Unlabeled 2004 | tool |" in out
    line = next(ln for ln in out.splitlines() if ln.startswith("- clock sync"))
    truth = yaml.safe_load((cat.truth_dir() / "sessions" / "grid.yaml").read_text())["clock"]
    offset = float(line.split("): offset ")[1].split(" s")[0])
    assert abs(offset - truth["offset"]) < 5e-3


def test_an_implausible_clock_estimate_is_a_warning():
    from cobot_calib.report.check import clock_doubts
    t_m = np.linspace(0.0, 20.0, 100)
    t_r = np.linspace(1.0, 30.0, 100)
    good = SimpleNamespace(offset=3.0, drift=30e-6)
    assert clock_doubts(good, t_m, t_r) == []
    wild = SimpleNamespace(offset=3.0, drift=-1.908034)                 # the issue's −1,908,034 ppm
    assert any("-1,908,034 ppm is implausible" in w for w in clock_doubts(wild, t_m, t_r))
    away = SimpleNamespace(offset=100.0, drift=0.0)
    assert any("outside the joint log" in w for w in clock_doubts(away, t_m, t_r))


# --------------------------------------------------------------------------- 14. paths, no echo
@pytest.mark.parametrize("file", ["../elsewhere/joints.csv", "/etc/hostname", "a/../../joints.csv"])
def test_files_outside_the_session_folder_need_external_true(tmp_path, file):
    data = {"kind": "sphere", "point": "P1", "joints": {"file": file}}
    assert_input_error(lambda: parse(SessionFile, data, "raw/s/session.yaml"), "raw/s/session.yaml",
                       ["key 'joints'", "outside the session folder", "external: true"])
    assert parse(SessionFile, {**data, "external": True}, "raw/s/session.yaml").external
    inside = {"kind": "static", "table": {"file": "sub/../poses.csv"}}
    assert parse(SessionFile, inside, "raw/s/session.yaml").table.file == "sub/../poses.csv"


@given(st.lists(st.sampled_from(["a", "bb", "..", ".", ""]), min_size=1, max_size=8))
def test_leaving_the_folder_is_decided_like_a_normalised_path(parts):
    """Independent truth: ``os.path.normpath`` climbs out (starts with ``..``) exactly when the
    session file needs ``external: true``."""
    file = "/".join(parts) + "/joints.csv"
    leaves = os.path.normpath(file).split(os.sep)[0] == ".." or file.startswith("/")
    data = {"kind": "sphere", "point": "P1", "joints": {"file": file}}
    if leaves:
        with pytest.raises(InputError, match="outside the session folder"):
            parse(SessionFile, data, "session.yaml")
    else:
        assert parse(SessionFile, data, "session.yaml").joints.file == file


@given(st.lists(st.floats(-4.0, 4.0), min_size=3, max_size=3), st.floats(0.0, 0.01))
def test_limit_violations_match_a_sample_by_sample_count(row, margin):
    from cobot_calib.io.tables import limit_violations
    lo, hi = np.array([-1.0, -2.0, 0.0]), np.array([1.0, 2.0, 0.5])
    q = np.array([row, [0.0, 0.0, 0.1], row])
    found = {k: (n, i, w) for k, n, i, w in limit_violations(q, lo, hi, margin)}
    for k in range(3):
        out = [i for i in range(3) if not lo[k] - margin <= q[i, k] <= hi[k] + margin]
        assert (k in found) == bool(out)
        if out:
            assert found[k][:2] == (len(out), out[0]) and found[k][2] == q[out[0], k]


def test_an_external_session_ingests(tmp_path):
    q = PANDA.random_configurations(20, rng=1)
    d = sphere_session(tmp_path / "elsewhere", "data", q)
    spec = {"robot": "panda", "kind": "sphere", "point": "P1", "tool": [0.0, 0.0, 0.105],
            "joints": {"file": "../../elsewhere/data/joints.csv"}}
    s = tmp_path / "raw" / "ext"
    s.mkdir(parents=True)
    (s / "session.yaml").write_text(yaml.safe_dump(spec))
    cat = catalog(tmp_path)
    assert_input_error(lambda: ingest(cat, "ext"), s / "session.yaml", ["external: true"])
    (s / "session.yaml").write_text(yaml.safe_dump({**spec, "external": True}))
    assert ingest(cat, "ext")["n_samples"] == 20 and (d / "joints.csv").exists()


SECRET = "hunter2-top-secret"


@pytest.mark.parametrize("content", [
    f"{SECRET}\n{SECRET}\n",                                               # not a table at all
    f"time,{SECRET}\n0,1\n",                                               # a header, wrong names
    "time," + ",".join(JOINTS) + f"\n0,{SECRET},0,0,0,0,0,0\n",            # a bad cell
    "Format Version,1.23," + SECRET + "\n",                                # a Motive-like line 1
    f"Format Version,{SECRET}\n",
])
@pytest.mark.parametrize("reader", ["csv", "configs", "libfranka_csv", "motive", "static"])
def test_no_error_message_quotes_the_file(tmp_path, content, reader):
    path = tmp_path / "secret.csv"
    path.write_text(content)
    calls = {"motive": lambda: read_motive(path), "static": lambda: read_static_table(path, JOINTS)}
    call = calls.get(reader, lambda: read_joint_log(path, reader, joints=JOINTS))
    with pytest.raises(InputError) as info:
        call()
    assert str(path) in str(info.value)
    assert SECRET not in str(info.value)


def test_make_sessions_marks_its_sessions_external(tmp_path, external):
    out = subprocess.run([sys.executable, str(ROOT / "configs/examples/real/make_sessions.py"), "--external",
                          str(external), "--raw", str(tmp_path / "raw"), "--configs", str(tmp_path / "configs")],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    files = sorted((tmp_path / "raw").glob("*/session.yaml"))
    assert files
    for f in files:
        assert load_yaml(SessionFile, f).external


# --------------------------------------------------------------------------- 16. simulate --small
def config_sessions(cfg: PipelineFile) -> set[str]:
    names = {s for d in cfg.datasets.values() for s in d.sessions}
    return names | {v for v in cfg.validation if v not in cfg.datasets}


def test_the_small_preset_writes_every_session_the_default_config_names():
    default = load_yaml(PipelineFile, ROOT / "configs" / "pipeline.yaml")
    small = load_simulation_config(SIM_CONFIG, ["small"])
    assert config_sessions(default) <= {s.name for s in session_specs(small)}
    # and its own pipeline config is the default one
    assert yaml.safe_load(pipeline_config_text(small)) == yaml.safe_load((ROOT / "configs/pipeline.yaml").read_text())


@pytest.mark.slow
def test_pipeline_run_after_simulate_small_in_a_fresh_project(tmp_path):
    """The README's first steps on a fresh checkout: ``pipeline simulate --small`` then
    ``pipeline run`` with the default config; nothing is missing, nothing fails."""
    shutil.copytree(ROOT / "configs", tmp_path / "configs")
    out = pipeline_cli("simulate", "--small", "--raw", "raw", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    out = pipeline_cli("run", "--allow-untrusted", cwd=tmp_path)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert "failed" not in out.stdout.split("tasks:")[-1] and "skipped" not in out.stdout.split("tasks:")[-1]
    assert (tmp_path / "reports" / "summary.md").exists()
    for ds in load_yaml(PipelineFile, tmp_path / "configs" / "pipeline.yaml").datasets:
        assert (tmp_path / "reports" / ds / "model.yaml").exists(), ds
