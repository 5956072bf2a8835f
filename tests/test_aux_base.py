"""Auxiliary base frame [3.6–3.8] in the base stage (issue 16 deliverable 5): the base rigid
body F_A gives the frame where not all of M1–M6 are seen; the simulator's occlusion knob hides
several base markers at once to test it against the true swaying base."""
import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from cobot_calib.catalog import packaged
from cobot_calib.geometry import invert_transform, make_transform, transform_points
from cobot_calib.io.motive import R_WORLD_FILE
from cobot_calib.io.parquet import read_parquet
from cobot_calib.simulate.config import load_simulation_config
from cobot_calib.simulate.sessions import simulate_all
from cobot_calib.simulate.mocap import block_spans, spans_mask
from cobot_calib.simulate.truth import load_truth
from cobot_calib.stages.base import BASE_MARKERS, base_frames, frame_errors, learn_body_in_base

LAYOUT = np.array([[0.26, 0.21, 0.0], [0.24, -0.19, 0.0], [-0.1, -0.15, 0.0], [-0.1, 0.15, 0.0],
                   [-0.31, -0.23, 0.0], [-0.28, 0.25, 0.0]])


def pose(rotvec, t):
    return make_transform(Rotation.from_rotvec(rotvec).as_matrix(), np.asarray(t, float))


def swaying(n=600, rate=240.0):
    t = np.arange(n) / rate
    phi = np.radians(0.05) * np.column_stack([np.sin(2 * np.pi * 1.3 * t), np.cos(2 * np.pi * 0.7 * t), 0 * t])
    return pose([0.003, -0.002, 0.6], [1.6, -0.9, 0.42]) @ make_transform(Rotation.from_rotvec(phi).as_matrix(),
                                                                             np.zeros((n, 3)))


def markers_of(T_world_base):
    p = transform_points(T_world_base[:, None], LAYOUT[None])
    return {m: p[:, i].copy() for i, m in enumerate(BASE_MARKERS)}


T_BASE_A = pose([0.2, -0.4, 1.1], [0.05, -0.02, 0.03])       # the rigid body's frame in the base


def test_samples_without_enough_markers_get_the_exact_auxiliary_frame():
    T_wb = swaying()
    markers = markers_of(T_wb)
    hidden = slice(200, 260)
    for m in ("M1", "M3", "M4", "M6"):                       # 2 of 6 left: no marker frame at all
        markers[m][hidden] = np.nan
    body = T_wb @ T_BASE_A                                   # T_world_A, tracked throughout
    body[300:310] = np.nan                                   # … except here (markers complete there)
    without = base_frames(markers, b=0.1, smooth_hz=None)
    assert not without.valid[hidden].any()
    fr = base_frames(markers, b=0.1, smooth_hz=None, body=body)
    assert fr.valid.all() and (fr.method[hidden] == "auxiliary").all()
    assert fr.counts["auxiliary"] == 60 and (fr.method[300:310] != "auxiliary").all()
    dp, da = frame_errors(fr.T_base_world, T_wb)
    assert dp.max() < 1e-9 and da.max() < 1e-9


def test_given_body_in_base_is_used_as_is():
    T_wb = swaying(50)
    markers = markers_of(T_wb)
    markers["M3"][10:20] = np.nan
    wrong = T_BASE_A @ pose([0.0, 0.0, 0.01], [0.002, 0.0, 0.0])     # e.g. from the joint axes [3.7–3.8]
    fr = base_frames(markers, b=0.1, smooth_hz=None, body=T_wb @ T_BASE_A, body_in_base=invert_transform(wrong))
    dp, _ = frame_errors(fr.T_base_world, T_wb)
    assert dp[:10].max() < 1e-9 and dp[10:20].min() > 1e-3     # the given T_A_base decides those samples


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.0, 1e-3))
def test_learned_body_in_base_is_the_truth(seed, noise):
    rng = np.random.default_rng(seed)
    T_A_base = pose(rng.uniform(-np.pi, np.pi, 3) / 2, rng.uniform(-0.3, 0.3, 3))
    T_wb = np.stack([pose(rng.normal(0, 0.5, 3), rng.uniform(-2, 2, 3)) for _ in range(200)])
    T_wA = T_wb @ invert_transform(T_A_base)
    jitter = np.stack([pose(rng.normal(0, noise, 3), rng.normal(0, noise, 3)) for _ in range(200)])
    T_wA = T_wA @ jitter
    est = learn_body_in_base(invert_transform(T_wb), T_wA)
    _, ang = frame_errors(invert_transform(est), T_A_base[None])
    assert np.linalg.norm(est[:3, 3] - T_A_base[:3, 3]) < 1e-9 + 8 * noise and ang[0] < 1e-9 + 4 * noise


def test_learned_body_in_base_without_common_samples_is_nan():
    T = np.full((3, 4, 4), np.nan)
    assert np.isnan(learn_body_in_base(T, np.broadcast_to(np.eye(4), (3, 4, 4)))).all()


def test_block_spans_hide_several_markers_together_and_draw_nothing_when_off():
    rng = np.random.default_rng(1)
    state = rng.bit_generator.state
    assert block_spans(1000, 6, 0.0, 2, 0.5, 240.0, rng) == [] and rng.bit_generator.state == state
    spans = block_spans(24000, 6, 0.5, 3, 0.5, 240.0, rng)
    assert spans and len(spans) % 3 == 0
    starts = {}
    for m, s, e in spans:
        starts.setdefault((s, e), set()).add(m)
    assert all(len(v) == 3 for v in starts.values())         # three distinct markers per event
    assert spans_mask(24000, 6, spans).sum(axis=1).max() >= 3


@pytest.fixture(scope="module")
def occluded(tmp_path_factory):
    """Small simulated recordings with the ``occluded`` preset, the grid session's stages run."""
    root = tmp_path_factory.mktemp("occluded")
    raw = root / "raw"
    cfg = load_simulation_config(packaged("simulation.yaml"), ["small", "occluded"])
    off = {"enabled": False}
    simulate_all(cfg.model_copy(update={k: getattr(cfg, k).model_copy(update=off) for k in ("circles", "random", "sphere")}),
                 raw)                                     # the grid session only (a second)
    (root / "pipeline.yaml").write_text("robot: panda\ndatasets:\n  G: {method: mocap, sessions: [grid]}\n"
                                        "validation: [grid]\n")
    from cobot_calib.cli import cli

    res = CliRunner().invoke(cli, ["run", "--config", str(root / "pipeline.yaml"), "--raw", str(raw),
                                    "--processed", str(root / "processed"), "--reports", str(root / "reports"),
                                    "--scheduler", "sync", "--only", "grid", "--quiet"])
    assert res.exit_code == 0, res.output
    return raw, root / "processed"


def test_base_stage_on_occluded_simulation_matches_the_true_base(occluded):
    raw, processed = occluded
    truth = load_truth(raw)
    ev = truth.events("grid")
    assert (ev["kind"] == "occlusion").sum() > 0
    df, meta = read_parquet(processed / "grid" / "base.parquet")
    assert meta["methods"].get("auxiliary", 0) > 0
    T = df[[f"T_{i}{j}" for i in range(4) for j in range(4)]].to_numpy().reshape(-1, 4, 4)
    T_true = make_transform(R_WORLD_FILE[truth.world.get("up_axis", "y")], np.zeros(3)) @ truth.T_world_base("grid")
    # the session configures no offset b: its base origin is the holes' midpoint, (−b, 0, 0) in the true base
    T_true = T_true @ make_transform(np.eye(3), [-float(truth.world["b"]), 0.0, 0.0])
    occ = np.zeros(len(T), bool)
    for _, e in ev[ev["kind"] == "occlusion"].iterrows():
        occ[e.frame_start:e.frame_end] = True
    dp, da = frame_errors(T, T_true)
    assert occ.sum() > 20 and df["base_ok"].all()
    assert dp[occ].max() < 5e-5 and np.degrees(da[occ].max()) < 0.01   # the benchmark's targets
