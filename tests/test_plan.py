"""Straight-line planning [2.18–2.20], collision checks, RRTConnect and the `plan` command."""
import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from cobot_calib.apps.aubo.cli import command
from cobot_calib.apps.aubo.planners import make_setup, plan_straight
from cobot_calib.apps.aubo.rrt import rrt_connect
from cobot_calib.apps.aubo.straight_line import poses, straight_line
from cobot_calib.apps.aubo.trajectory import arclength_resample, densify, segment_deviation, spread, time_law
from cobot_calib.catalog import packaged
from cobot_calib.errors import InputError
from cobot_calib.kinematics import fk
from cobot_calib.kinematics.ik_aubo import ik
from cobot_calib.kinematics.pose_error import pose_errors

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = packaged("plans", "screws.yaml")     # cobot_calib/data/plans/screws.yaml


@pytest.fixture(scope="module")
def setup():
    return make_setup("aubo_i5", SHIPPED)


@pytest.fixture(scope="module")
def straight(setup):
    return plan_straight(setup)


def write_plan(tmp_path, change):
    """The shipped plan with ``change(dict)`` applied, written to tmp_path."""
    data = yaml.safe_load(SHIPPED.read_text())
    change(data)
    path = tmp_path / "plan.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


# ------------------------------------------------------------------ interpolation
vec = st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3)


@settings(max_examples=100, deadline=None)
@given(vec, vec, st.floats(0.001, 0.2))
def test_straight_line_closed_form(a, b, step):
    a, b = np.array(a), np.array(b)
    pts = straight_line(a, b, step)
    L = np.linalg.norm(b - a)
    assert len(pts) - 1 == max(1, int(np.ceil(L / step - 1e-12)))
    assert np.array_equal(pts[0], a) and np.allclose(pts[-1], b, atol=1e-15)
    gaps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert gaps.max() <= step + 1e-12 and np.ptp(gaps) < 1e-12
    assert segment_deviation(pts, a, b).max() < 1e-12


def test_interpolated_paths_stay_on_the_segment_with_fixed_orientation(setup, straight):
    traj, lines, configs = straight
    assert len(lines) == len(setup.plan.order) - 1
    for (a, b), lp in zip(setup.segments(), lines):
        T = fk(setup.model, lp.q)
        assert segment_deviation(T[:, :3, 3], setup.targets[a], setup.targets[b]).max() < 1e-6
        pos, rot = pose_errors(T, poses(lp.points, setup.R))
        assert pos.max() < 1e-9 and rot.max() < 1e-9
        assert np.abs(np.diff(lp.q, axis=0)).max() < np.radians(5)      # continuous: no branch jump
        assert (T[:, :3, 2] @ [0, 0, 1] < -1 + 1e-9).all()              # tool perpendicular to the top
    assert traj.collision_free
    assert np.allclose(fk(setup.model, configs[setup.plan.order[-1]])[0, :3, 3],
                       setup.targets[setup.plan.order[-1]], atol=1e-9)


def test_densify_and_time_law():
    q = np.array([[0.0, 0.0], [0.1, -0.05], [0.1, 0.25]])
    dense, way = densify(q, 0.01)
    assert np.abs(np.diff(dense, axis=0)).max() <= 0.01 + 1e-15
    assert np.allclose(dense[way], q) and way.sum() == 3
    t = time_law(dense, np.zeros((len(dense), 3)), np.array([0.5, 0.5]), 0.1)
    assert np.isclose(t[-1], (0.1 + 0.3) / 0.5)


# ------------------------------------------------------------------ collisions
def test_collision_checker_sees_the_part(setup):
    inside = setup.targets[3] - [0.0, 0.0, setup.plan.tool.approach_height + 0.03]   # tip 30 mm in the part
    res = ik(setup.model, poses(inside[None], setup.R))
    assert res.reachable[0]
    assert setup.collides(res.q[0][res.valid[0]]).all()
    home = np.array(setup.plan.home)
    assert not setup.collides(home[None])[0]


# ------------------------------------------------------------------ plan file errors
def test_unreachable_waypoint_names_the_screw(tmp_path):
    path = write_plan(tmp_path, lambda d: d["screws"].__setitem__(5, [1.6, -0.19, 0.10]))
    with pytest.raises(InputError, match="screw 5") as err:
        plan_straight(make_setup("aubo_i5", path))
    assert err.value.key == "screws.5" and str(path) in str(err.value)


def test_unreachable_waypoint_exit_code_2(tmp_path, capsys):
    from cobot_calib.cli import main
    path = write_plan(tmp_path, lambda d: d["screws"].__setitem__(5, [1.6, -0.19, 0.10]))
    with pytest.raises(SystemExit) as ex:
        main(["plan", "--plan", str(path), "--out", str(tmp_path / "out"), "--seeds", "1"])
    assert ex.value.code == 2
    assert "screw 5" in capsys.readouterr().err
    assert not (tmp_path / "out" / "report.md").exists()


@pytest.mark.parametrize("change, key", [
    (lambda d: d.__setitem__("colour", "red"), "colour"),
    (lambda d: d["scene"]["part"].__setitem__("max", [0.1, 0.25, 0.1]), "scene.part"),
    (lambda d: d["screws"].__setitem__(2, [0.42, 0.19, 0.2]), "screws"),
    (lambda d: d.__setitem__("order", [1, 8, 9]), "order"),
    (lambda d: d["rrt"].__setitem__("timeout", -1), "rrt.timeout"),
])
def test_plan_file_validation_names_the_key(tmp_path, change, key):
    path = write_plan(tmp_path, change)
    with pytest.raises(InputError, match=key.replace(".", r"\.")):
        make_setup("aubo_i5", path)


def test_home_length_checked(tmp_path):
    path = write_plan(tmp_path, lambda d: d.__setitem__("home", [0.0] * 5))
    with pytest.raises(InputError, match="home"):
        make_setup("aubo_i5", path)


# ------------------------------------------------------------------ RRTConnect
def test_rrt_connect_collision_free_and_seeded(setup, straight):
    _, _, configs = straight
    a, b = setup.segments()[0]
    kw = dict(q_min=setup.model.q_min, q_max=setup.model.q_max, timeout=1.0,
              step=setup.plan.collision.check_step)
    r1 = rrt_connect(configs[a], configs[b], setup.collides, seed=11, **kw)
    assert r1.q is not None, r1.status
    assert np.array_equal(r1.q[0], configs[a]) and np.array_equal(r1.q[-1], configs[b])
    dense, _ = densify(r1.q, setup.plan.collision.check_step / 2)
    assert not setup.collides(dense).any()
    assert setup.model.within_limits(dense).all()
    again = rrt_connect(configs[a], configs[b], setup.collides, seed=11, **kw)
    assert np.array_equal(r1.q, again.q)                  # seeding makes OMPL repeatable
    other = rrt_connect(configs[a], configs[b], setup.collides, seed=12, **kw)
    assert other.q is not None and (other.q.shape != r1.q.shape or not np.array_equal(other.q, r1.q))


def test_spread_of_identical_runs_is_zero():
    q = np.random.default_rng(0).normal(size=(20, 6))
    x = arclength_resample(q)
    assert spread([x, x.copy()]) == (0.0, 0.0)
    assert spread([x, x + 0.1])[0] == pytest.approx(0.05 * np.sqrt(6))


# ------------------------------------------------------------------ command end to end
def test_cli_end_to_end_writes_all_outputs(tmp_path):
    out = tmp_path / "plan"
    result = CliRunner().invoke(command, ["--plan", str(SHIPPED), "--out", str(out), "--seeds", "2"])
    assert result.exit_code == 0, result.output
    for name in ("trajectories.parquet", "joints.png", "paths3d.png", "plan.rrd", "metrics.json", "report.md"):
        assert (out / name).stat().st_size > 0, name
    table = pq.read_table(out / "trajectories.parquet")
    meta = table.schema.metadata
    assert json.loads(meta[b"units"])["joint1"] == "rad" and len(meta[b"source_sha256"]) == 64
    df = table.to_pandas()
    assert set(df.planner) == {"line", "rrt"} and set(df[df.planner == "rrt"].seed) == {0, 1}
    assert (df.groupby(["planner", "seed", "segment"]).time.apply(lambda t: t.is_monotonic_increasing)).all()
    m = json.loads((out / "metrics.json").read_text())
    assert m["line"]["max_deviation"]["mean"] < 1e-3 and m["line"]["joint_spread"] == 0.0
    assert m["rrt"]["collision_free_runs"] == 2 and m["rrt"]["same_seed_repeatable"] is True
    assert m["rrt"]["max_deviation"]["mean"] > m["line"]["max_deviation"]["mean"]
    report = (out / "report.md").read_text()
    assert "| metric | straight line + IK | OMPL RRTConnect (2 seeds" in report
    assert "1 → 8 → 4 → 5 → 3 → 6 → 2 → 7" in report
    assert not list(out.glob(".*.tmp"))


def test_non_aubo_robot_is_an_input_error():
    with pytest.raises(InputError, match="panda"):
        make_setup("panda", SHIPPED)
