"""Recording simulator (issue 3): session contract, Motive structure, exactness with the noise
off, sphere sessions, clocks, determinism, pipeline.yaml distances.

Runs the ``small`` preset (seconds); ``exact`` = small + every noise source off, with the
Motive export in mm with 9 decimals (1e-12 m) and joint angles with 12 decimals, so the files
reproduce the truth far below 1e-9 m.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from scipy.interpolate import CubicSpline

from cobot_calib.catalog import packaged
from cobot_calib.config import PipelineFile, SessionFile, load_yaml
from cobot_calib.geometry import transform_points
from cobot_calib.kinematics import tool_points
from cobot_calib.simulate.cli import command
from cobot_calib.simulate.config import load_simulation_config
from cobot_calib.simulate.sessions import default_pipeline_config, pipeline_config_text, simulate_all
from cobot_calib.simulate.truth import load_truth
from test_motive_writer import grammar

ROOT = Path(__file__).resolve().parent.parent
CONFIG = packaged("simulation.yaml")           # cobot_calib/data/simulation.yaml
MOCAP_SESSIONS = ("circles", "rsa", "grid")


@pytest.fixture(scope="module")
def small_raw(tmp_path_factory):
    """The small preset with all artefacts on, written through the CLI."""
    raw = tmp_path_factory.mktemp("small")
    res = CliRunner().invoke(command, ["--config", str(CONFIG), "--raw", str(raw), "--small"])
    assert res.exit_code == 0, res.output
    assert "[18/18]" in res.output and "done: 18 sessions" in res.output
    return raw


@pytest.fixture(scope="module")
def exact_raw(tmp_path_factory):
    raw = tmp_path_factory.mktemp("exact")
    simulate_all(load_simulation_config(CONFIG, ["small", "exact"]), raw)
    return raw


def read_motive(path) -> pd.DataFrame:
    return pd.read_csv(path, skiprows=2, header=[0, 1, 2, 3, 4], index_col=[0, 1])


def marker_positions(df: pd.DataFrame, kind: str, name: str, scale: float = 1e-3) -> np.ndarray:
    block = df[kind][name].droplevel(0, axis=1)             # drop the ID level
    return block["Position"][["X", "Y", "Z"]].to_numpy() * scale


def sessions(raw: Path) -> list[str]:
    return sorted(p.parent.name for p in raw.glob("*/session.yaml"))


# --------------------------------------------------------------------------- contract
def test_session_folders_follow_the_contract(small_raw):
    # the default set's names (configs/pipeline.yaml runs on it), with shorter recordings
    assert sessions(small_raw) == ["circles", "grid", "rsa"] + [f"sph_P{p}_r{r}" for p in (1, 2, 3)
                                                                for r in range(1, 6)]
    for name in sessions(small_raw):
        spec = load_yaml(SessionFile, small_raw / name / "session.yaml")
        joints = pd.read_csv(small_raw / name / spec.joints.file)
        assert list(joints.columns) == ["time"] + [f"joint{i}" for i in range(1, 8)]
        assert np.all(np.diff(joints["time"]) > 0)
        if spec.kind == "sphere":
            assert spec.mocap is None and spec.point == name.split("_")[1]
            assert spec.repetition == int(name.split("_r")[1])
            assert len(spec.tool) == 3
        else:
            assert spec.mocap.up_axis == "y" and spec.mocap.tool_body == "Tool"
            assert spec.mocap.base_markers == {f"M{i}": f"Base:Marker{i}" for i in range(1, 7)}
            names = set(read_motive(small_raw / name / spec.mocap.file).columns.get_level_values(1))
            assert set(spec.mocap.base_markers.values()) | {"Tool"} <= names


def test_motive_structure_matches_real_exports(small_raw, external):
    real = grammar(external / "optitrack" / "rofunc_take_2023-03-29_excerpt.csv", excerpt=True)
    for name in MOCAP_SESSIONS:
        g = grammar(small_raw / name / "mocap.csv")
        assert g["eol"] == "\r\n" and list(g["meta"]) == list(real["meta"])
        assert g["meta"]["Capture Frame Rate"] == "240.000000"
        kinds = [k for k, _ in g["groups"]]
        assert kinds[:8] == ["Rigid Body"] + ["Rigid Body Marker"] * 6 + ["Rigid Body"]
        assert set(kinds[12:]) == {"Marker"} and "Unlabeled" in " ".join(r for r in g["rows"][3])
        df = read_motive(small_raw / name / "mocap.csv")
        assert df.isna().any().any(), "occlusion gaps must leave blank cells"


def test_artefacts_are_present_and_recorded(small_raw):
    truth = load_truth(small_raw)
    kinds = set()
    for name in MOCAP_SESSIONS:
        ev = truth.events(name)
        kinds |= set(ev["kind"])
        df = read_motive(small_raw / name / "mocap.csv")
        mme = df["Rigid Body"]["Tool"].xs("Mean Marker Error", axis=1, level=1).to_numpy()
        assert 0.02 < np.nanmedian(mme) < 0.3              # mm, σ = 0.1 mm marker noise
    assert {"gap", "spike", "unlabeled", "stray"} <= kinds
    joints = pd.read_csv(small_raw / "rsa" / "joints.csv")
    info = truth.sessions["rsa"]
    assert info["robot_samples_written"] == len(joints) <= info["robot_samples"]


# --------------------------------------------------------------------------- exactness
@pytest.mark.parametrize("name", MOCAP_SESSIONS)
def test_noise_free_markers_equal_fk_of_the_truth(exact_raw, name):
    truth = load_truth(exact_raw)
    model = truth.model.replace(T_world_base=np.eye(4))
    pivot, _ball, *markers = model.tool_points
    pose = truth.base_pose(name)
    T = truth.T_world_base(name)
    q_true = pose[[f"joint{i}" for i in range(1, 8)]].to_numpy()
    df = read_motive(exact_raw / name / "mocap.csv")
    meas = np.stack([marker_positions(df, "Marker", f"Tool:Marker{i + 1}") for i in range(len(markers))], 1)
    base = np.stack([marker_positions(df, "Marker", f"Base:Marker{i}") for i in range(1, 7)], 1)
    rb = marker_positions(df, "Rigid Body", "Tool")

    def world(q, pts):                                      # (F, k, 3) world positions
        p = tool_points(model, q, np.atleast_2d(pts))
        return transform_points(T[:, None], p[:, None] if p.ndim == 2 else p)

    assert np.abs(world(q_true, markers) - meas).max() < 1e-9
    assert np.abs(world(q_true, [pivot])[:, 0] - rb).max() < 1e-9
    layout = np.array(list(truth.world["base_markers"].values()))
    assert np.abs(transform_points(T[:, None], layout[None]) - base).max() < 1e-9
    # the logged joint angles (robot clock) mapped through the true clock give the same markers
    clock = truth.sessions[name]["clock"]
    log = pd.read_csv(exact_raw / name / "joints.csv").to_numpy()
    spline = CubicSpline(log[:, 0], log[:, 1:], axis=0)
    t_mocap = pose["frame"].to_numpy() / truth.sessions[name]["mocap_rate"]
    q_log = spline(clock["offset"] + (1 + clock["drift"]) * t_mocap)
    assert np.abs(world(q_log, markers) - meas).max() < 1e-9
    # … and only through the true clock: 1 ms or 1 ppm off is visible
    off = np.abs(world(spline(clock["offset"] + 1e-3 + (1 + clock["drift"]) * t_mocap), markers) - meas).max()
    assert off > 1e-5


def test_clock_truth_matches_the_files(exact_raw, small_raw):
    for raw in (exact_raw, small_raw):
        truth = load_truth(raw)
        for name in sessions(raw):
            info = truth.sessions[name]
            t = pd.read_csv(raw / name / "joints.csv")["time"].to_numpy()
            assert t[0] == info["robot_first_time"] and t[-1] == info["robot_last_time"]
            ticks = t * info["robot_rate"]
            np.testing.assert_allclose(ticks, np.round(ticks), atol=1e-6)   # whole robot-clock ticks
            c = info["clock"]
            assert 2.0 <= c["offset"] <= 8.0 and 10e-6 <= abs(c["drift"]) <= 50e-6
            if name in MOCAP_SESSIONS:               # the log brackets the take on the robot clock
                end = (info["mocap_frames"] - 1) / info["mocap_rate"]
                assert t[0] < c["offset"] < c["offset"] + (1 + c["drift"]) * end < t[-1]


def test_sphere_sessions_hold_the_ball_and_cover_the_joints(exact_raw):
    truth = load_truth(exact_raw)
    model = truth.model
    span = model.q_max - model.q_min
    pooled: dict[str, list[np.ndarray]] = {}
    for name in (s for s in sessions(exact_raw) if s.startswith("sph_")):
        q = pd.read_csv(exact_raw / name / "joints.csv").to_numpy()[:, 1:]
        point = truth.sessions[name]["point"]
        err = np.linalg.norm(tool_points(model, q, model.tool_points[1]) - truth.sockets[point], axis=1)
        assert err.max() < 1e-6
        assert np.all(q >= model.q_min) and np.all(q <= model.q_max)
        pooled.setdefault(point, []).append(q)
    coverage = {p: (np.vstack(qs).max(0) - np.vstack(qs).min(0)) / span for p, qs in pooled.items()}
    for point in ("P1", "P2"):                    # the repetitions of a socket pooled, as P1…P3 are
        assert (coverage[point] >= 0.5).sum() >= 5, (point, coverage[point])
    # P3 (low, beside the platform) covers q2 worse than the other sockets (thesis Fig. 4.7)
    assert coverage["P3"][1] < min(coverage["P1"][1], coverage["P2"][1])


def test_sway_is_small_and_follows_the_arm(exact_raw):
    from scipy.spatial.transform import Rotation

    from cobot_calib.geometry import invert_transform
    truth = load_truth(exact_raw)
    for name in MOCAP_SESSIONS:
        T0 = np.array(truth.sessions[name]["T_world_base_static"])
        D = invert_transform(T0) @ truth.T_world_base(name)
        ang = np.rad2deg(np.linalg.norm(Rotation.from_matrix(D[:, :3, :3]).as_rotvec(), axis=1))
        assert 0.003 < ang.max() < 0.1 and np.linalg.norm(D[:, :3, 3], axis=1).max() < 1e-3
        assert np.ptp(ang) > 0.002                           # it changes with the motion


# --------------------------------------------------------------------------- determinism, configs
def _digest(raw: Path) -> dict[str, str]:
    return {str(p.relative_to(raw)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(raw.rglob("*")) if p.is_file()}


def test_deterministic_for_a_seed(exact_raw, tmp_path):
    cfg = load_simulation_config(CONFIG, ["small", "exact"]).model_copy(update={"workers": 2})
    simulate_all(cfg, tmp_path / "again")
    assert _digest(tmp_path / "again") == _digest(exact_raw)
    other = load_simulation_config(CONFIG, ["small", "exact"], seed=7)
    other = other.model_copy(update={"sphere": other.sphere.model_copy(update={"enabled": False}),
                                     "circles": other.circles.model_copy(update={"enabled": False}),
                                     "random": other.random.model_copy(update={"enabled": False})})
    simulate_all(other, tmp_path / "seed7")
    assert _digest(tmp_path / "seed7")["grid/mocap.csv"] != _digest(exact_raw)["grid/mocap.csv"]


def test_pipeline_yaml_has_the_true_socket_distances(exact_raw):
    cfg = load_simulation_config(CONFIG)
    path = ROOT / "configs" / "pipeline.yaml"
    spec = load_yaml(PipelineFile, path)
    assert path.read_text() == pipeline_config_text(cfg)
    assert spec.model_dump(exclude_defaults=True) == PipelineFile.model_validate(
        default_pipeline_config(cfg)).model_dump(exclude_defaults=True)
    truth = load_truth(exact_raw)                           # same sockets in the small preset
    true = {tuple(d["points"]): d["value"] for d in truth.world["socket_distances"]}
    pall = spec.datasets["Pall"]
    assert {d.points: d.value for d in pall.distances}.keys() == true.keys()
    for d in pall.distances:
        assert abs(d.value - true[d.points]) < 1e-9
    assert spec.validation == ["RSA", "grid", "Pall"] and spec.datasets["GEO"].sessions == ["circles"]
    assert [spec.datasets[p].method for p in ("P1", "P2", "P3", "Pall")] == ["closed_chain"] * 4
    assert len(pall.sessions) == 15 and spec.datasets["RSA"].method == "mocap"


def test_config_errors_name_the_key(tmp_path):
    from cobot_calib.errors import InputError
    bad = tmp_path / "sim.yaml"
    bad.write_text(CONFIG.read_text().replace("  noise_sigma: 1.0e-4", "  noise_sigmaa: 1.0e-4"))
    with pytest.raises(InputError, match="mocap.noise_sigmaa"):
        load_simulation_config(bad)
    with pytest.raises(InputError, match="unknown preset"):
        load_simulation_config(CONFIG, ["tiny"])


def test_rosbag_joint_log_round_trip(tmp_path):
    from rosbags.highlevel import AnyReader

    from cobot_calib.io.joint_log_writer import write_joint_rosbag
    t = 3.0 + np.arange(50) / 1000
    q = np.random.default_rng(0).normal(size=(50, 7))
    names = [f"joint{i}" for i in range(1, 8)]
    path = write_joint_rosbag(tmp_path / "joints_bag", t, q, names)
    with AnyReader([path]) as reader:
        msgs = [(ts, reader.deserialize(raw, c.msgtype)) for c, ts, raw in reader.messages()]
    assert len(msgs) == 50 and list(msgs[0][1].name) == names
    np.testing.assert_array_equal(np.array([m.position for _, m in msgs]), q)
    assert msgs[3][0] == 3_003_000_000 and msgs[3][1].header.stamp.nanosec == 3_000_000


def test_rerun_replaces_only_simulated_sessions(tmp_path):
    cfg = load_simulation_config(CONFIG, ["small", "exact"])
    only_grid = cfg.model_copy(update={k: getattr(cfg, k).model_copy(update={"enabled": False})
                                       for k in ("sphere", "circles", "random")})
    lab = tmp_path / "lab_take"
    lab.mkdir(parents=True)
    (lab / "session.yaml").write_text("robot: panda\nkind: static\ntable: {file: t.csv}\n")
    (tmp_path / "old_sim").mkdir()
    (tmp_path / "old_sim" / "session.yaml").write_text("# Simulated session 'old_sim'\nkind: circle\n")
    simulate_all(only_grid, tmp_path)
    assert sessions(tmp_path) == ["grid", "lab_take"]
    assert sorted(load_truth(tmp_path).sessions) == ["grid"]


def test_make_all_keeps_existing_recordings(tmp_path):
    from cobot_calib.simulate.cli import simulate_default
    (tmp_path / "lab_take").mkdir()
    (tmp_path / "lab_take" / "session.yaml").write_text("robot: panda\nkind: static\ntable: {file: t.csv}\n")
    assert simulate_default(tmp_path) is False
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lab_take"]
