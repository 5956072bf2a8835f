"""The real recordings of ../shared/external through `pipeline run` (docs/real_data.md):
MUKCa Panda sockets (closed chain, robot unit panda_3 with panda_3_bis) and the FIGAROH TIAGo
mocap postures (static tables in a world frame). Sessions are written by
configs/examples/real/make_sessions.py into tmp_path; nothing is copied. ~15 s."""
import importlib.util
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
EXTERNAL = ROOT.parent / "shared" / "external"
SCRIPT = ROOT / "configs" / "examples" / "real" / "make_sessions.py"


def load_script():
    spec = importlib.util.spec_from_file_location("make_sessions", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# the real recordings take ~50 s end to end (MUKCa units with compliance, TIAGo with CV): they
# run in CI and with RUN_SLOW=1 (`make test-all`), not in a local `make test`
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    if not (EXTERNAL / "mukca_sockets").is_dir() or not (EXTERNAL / "figaroh_tiago_mocap").is_dir():
        pytest.skip(f"real recordings not found at {EXTERNAL} (mukca_sockets/, figaroh_tiago_mocap/)")
    ms = load_script()
    root = tmp_path_factory.mktemp("real")
    code = ms.main(["--external", str(EXTERNAL), "--raw", str(root / "raw"), "--configs", str(root / "configs"),
                    "--units", "panda_3", "--run", "--processed", str(root / "processed"),
                    "--reports", str(root / "reports"), "--scheduler", "sync"])
    out = json.loads((root / "reports" / "real_data.json").read_text())
    return {"ms": ms, "root": root, "code": code, "out": out}


def summary(real, config):
    return pd.read_parquet(real["root"] / "processed" / config / "results" / "summary.parquet")


def cell(df, dataset, validation, col="mean"):
    return float(df[(df.dataset == dataset) & (df.validation == validation)][col].iloc[0])


# --------------------------------------------------------------------------- both
def test_runs_end_to_end_and_exports_every_model(real):
    assert real["code"] == 0
    assert real["out"]["exit_codes"] == {"mukca_panda_3": 0, "tiago": 0}
    for name in ("mukca_panda_3", "tiago"):
        cfg = yaml.safe_load((real["root"] / "configs" / f"{name}.yaml").read_text())
        for ds in cfg["datasets"]:
            d = real["root"] / "reports" / name / ds
            assert (d / "model.yaml").exists() and (d / "model.urdf").exists() and (d / "report.md").exists(), ds
        assert (real["root"] / "reports" / name / "summary.md").exists()
    # a single-placement MUKCa model (compliance: true, prior: evidence): the evidence chose a 1σ
    # for the joint compliances too, and the report and model.yaml say so
    src = yaml.safe_load((real["root"] / "reports/mukca_panda_3/panda_3__backcenter/model.yaml").read_text())["source"]
    assert src["prior"]["from"] == "evidence" and 0 < src["prior"]["compliance"] < 1.0
    report = (real["root"] / "reports/mukca_panda_3/panda_3__backcenter/report.md").read_text()
    assert f"{src['prior']['compliance'] * 1e3:.3g} mrad/N·m on the joint compliances" in report


def test_sessions_point_at_the_external_files_without_copies(real):
    raw = real["root"] / "raw"
    sessions = sorted(p for p in raw.iterdir() if p.is_dir())
    assert len(sessions) == 2 * 9 + 4          # panda_3 (6) + panda_3_bis (3) placements × 2 holes; 4 TIAGo files
    for s in sessions:
        assert [p.name for p in s.iterdir()] == ["session.yaml"]          # nothing copied
        spec = yaml.safe_load((s / "session.yaml").read_text())
        src = (spec.get("joints") or spec.get("table"))["file"]
        target = (s / src).resolve()
        assert target.is_file() and EXTERNAL.resolve() in target.parents, src


# --------------------------------------------------------------------------- MUKCa
def test_mukca_one_placement_makes_fk_consistent_on_the_others(real):
    """The issue's check: a model identified on one socket-board placement makes the predicted
    ball positions coincide on every other placement of the same robot."""
    df = summary(real, "mukca_panda_3")
    cfg = yaml.safe_load((real["root"] / "configs" / "mukca_panda_3.yaml").read_text())
    own = [v for v in cfg["validation"] if v.startswith("panda_3__")]
    assert len(own) == 6
    for train in own:
        for val in own:
            nominal, model = cell(df, "nominal", val), cell(df, train, val)
            assert nominal > 2.5e-3                                   # nominal: 2.8–3.6 mm spread
            if val == train:
                assert model < 0.2e-3                                  # in-sample 0.15–0.19 mm
            else:
                assert model < 0.3e-3 and model < nominal / 10, (train, val)   # held out: 0.18–0.27 mm
    # the pipeline's distance table against FK computed here from the raw joints and model.yaml
    from cobot_calib.config import SessionFile, load_yaml
    from cobot_calib.io.joint_logs import read_joints
    from cobot_calib.kinematics import tool_points
    from cobot_calib.kinematics.gravity import effective_joints
    from cobot_calib.io.models import load_model
    rows = {(r["model"], r["validation"]): r for r in real["out"]["extras"]["mukca_panda_3"]}
    checked = 0
    for (model, val), r in rows.items():
        assert r["spread_mean_mm"] == pytest.approx(cell(df, model, val) * 1e3, abs=1e-9)
        if model == "nominal" or not model.startswith("panda_3__") or checked >= 4:
            continue
        m = load_model(real["root"] / "reports" / "mukca_panda_3" / model / "model.yaml")
        centres = []
        for sname in cfg["datasets"][val]["sessions"]:
            spec = load_yaml(SessionFile, real["root"] / "raw" / sname / "session.yaml")
            q = read_joints(spec.joints, real["root"] / "raw" / sname, m.joint_names).q
            q = effective_joints(m, q)          # the single-placement models carry a joint compliance
            centres.append(tool_points(m, q).reshape(len(q), -1, 3)[:, 0].mean(axis=0))
        assert r["distance_mm"] == pytest.approx(np.linalg.norm(centres[0] - centres[1]) * 1e3, abs=1e-9)
        checked += 1
    assert checked == 4


def test_mukca_hole_to_hole_distance_is_50_mm_on_held_out_placements(real):
    rows = real["out"]["extras"]["mukca_panda_3"]
    nominal = [abs(r["distance_mm"] - 50) for r in rows if r["model"] == "nominal"]
    assert max(nominal) > 1.5                                          # nominal: up to 1.77 mm off
    for r in rows:
        if r["model"] != "nominal" and r["model"].startswith("panda_3__") and r["validation"].startswith("panda_3__"):
            assert abs(r["distance_mm"] - 50) < 0.3, r                 # measured: ≤ 0.14 mm
            if r["model"] == r["validation"]:
                # the fit's socket centres are 50 mm apart; with the evidence prior the mean
                # predictions may sit within their own 1σ (~0.02 mm per socket) of them
                assert abs(r["distance_mm"] - 50) < 0.1


def test_mukca_model_transfers_to_another_recording_of_the_same_robot(real):
    """panda_3_bis is the same robot (Panda 172.16.0.3) recorded on another occasion."""
    summ = {r["model"]: r for r in real["out"]["mukca_summary"]["mukca_panda_3"]}
    for m in ("panda_3__all", "panda_3__frontcenter", "panda_3_bis__all"):
        assert summ[m]["other_folder_mm"] < 0.5 and summ[m]["nominal_other_folder_mm"] > 2.5, summ[m]


def test_mukca_identifiability_is_chosen_by_the_pipeline(real):
    """Plain configs (no `fix:`): every model has rank 23 and a condition number below ~100,
    is trusted, and its fixed parameters carry their reasons — the joint-1 gauge, the
    dependencies on the tool point and two near-null directions about axes 6/7 (gap rule)."""
    cfg = yaml.safe_load((real["root"] / "configs" / "mukca_panda_3.yaml").read_text())
    assert all("fix" not in ds for ds in cfg["datasets"].values())
    for ds in cfg["datasets"]:
        model = yaml.safe_load((real["root"] / f"reports/mukca_panda_3/{ds}/model.yaml").read_text())
        n_c = len((model["source"].get("compliance") or {}).get("joints", []))   # `compliance: true` datasets
        assert model["source"]["rank"] - n_c == 23 and model["source"]["condition_number"] < 110, ds
        assert model["source"]["trusted"] and not model["source"]["warnings"], ds
    p = pd.read_parquet(real["root"] / "processed/mukca_panda_3/results/panda_3__frontcenter_parameters.parquet")
    why = p[p.status == "fixed"].set_index("parameter")["reason"]
    assert set(why.index) >= {"theta1", "d1", "a7", "alpha7", "d7", "theta7"} | {f"base_{k}" for k in ("tx", "ty", "tz", "rx", "ry", "rz")}
    assert "joint-1 axis" in why["theta1"] and "joint-1 axis" in why["d1"]
    near = [nm for nm, r in why.items() if r.startswith("near-null direction")]
    assert len(near) == 2 and set(near) <= {"alpha6", "theta6", "d6"}, dict(why)
    assert len(why) == 14


def test_mukca_plain_gauge_predicts_as_the_hand_written_one(real):
    """The hand-written gauge used before (PANDA_FIX_BEFORE) and the automatic one give the
    same predictions on a held-out placement (rigid motions aside)."""
    from cobot_calib.geometry import fit_rigid_transform, transform_points
    from cobot_calib.identify.least_squares import Measurements, identify
    from cobot_calib.io.models import load_model
    from cobot_calib.kinematics import tool_points

    nominal = load_model(real["root"] / "configs/panda_mukca.yaml")
    plain = load_model(real["root"] / "reports/mukca_panda_3/panda_3__backleft/model.yaml")
    q = [np.loadtxt(EXTERNAL / f"mukca_sockets/panda_3/backleft/hole_{h}.csv", delimiter=",") for h in (0, 1)]
    meas = Measurements(np.vstack(q), socket=np.repeat([0, 1], [len(q[0]), len(q[1])]), distances=((0, 1, 0.05),))
    from cobot_calib.kinematics.gravity import effective_joints, inertials_of
    # the config's single-placement datasets carry `compliance: true` and `prior: evidence`: the
    # hand-written gauge too
    hand = identify(nominal, meas, fix=real["ms"].PANDA_FIX_BEFORE, compliance=inertials_of(nominal),
                    prior="evidence").model
    held = np.vstack([np.loadtxt(EXTERNAL / f"mukca_sockets/panda_3/frontright/hole_{h}.csv", delimiter=",") for h in (0, 1)])
    a, b = tool_points(plain, effective_joints(plain, held)), tool_points(hand, effective_joints(hand, held))
    T, _ = fit_rigid_transform(a, b)
    assert np.abs(transform_points(T, a) - b).max() < 0.02e-3


def test_mukca_own_sigma_survives_the_model_file(real):
    """A single-placement model's own 1σ on a held-out placement, as validation gives it
    (posterior covariance propagated, socket centres removed), is what `pipeline evaluate`
    computes from the exported model.yaml alone (source.covariance), and it is of the size of
    the held-out error (its forecast, docs/real_data.md §3), not zero."""
    from cobot_calib.tasks.evaluate import evaluate
    root = real["root"]
    rows = evaluate(root / "reports/mukca_panda_3/panda_3__backleft/model.yaml", "panda_3__frontright",
                    config=root / "configs/mukca_panda_3.yaml", raw=root / "raw",
                    processed=root / "processed/mukca_panda_3")
    n = np.array([r["n"] for r in rows])
    from_file = np.sqrt(np.sum(n * np.array([r["sigma_rms"] for r in rows]) ** 2) / n.sum())
    stats = summary(real, "mukca_panda_3")
    s = stats[(stats.dataset == "panda_3__backleft") & (stats.validation == "panda_3__frontright")].iloc[0]
    assert from_file == pytest.approx(s.sigma_rms, rel=1e-6)
    assert 0.03e-3 < s.sigma_rms < s.rms


def test_mukca_calibration_is_robot_specific(real):
    """Negative control: the panda_3 model on another robot's data (panda_2) stays millimetres
    off (it removes only the error these Panda setups share), >10× worse than on panda_3 itself."""
    from cobot_calib.kinematics import tool_points
    from cobot_calib.io.models import load_model

    m = load_model(real["root"] / "reports/mukca_panda_3/panda_3__all/model.yaml")
    nominal = load_model(real["root"] / "configs/panda_mukca.yaml")

    def spread(model, folder, placement):
        e = []
        for h in (0, 1):
            q = np.loadtxt(EXTERNAL / f"mukca_sockets/{folder}/{placement}/hole_{h}.csv", delimiter=",")
            p = tool_points(model, q)
            e.append(np.linalg.norm(p - p.mean(axis=0), axis=1))
        return np.concatenate(e).mean()

    own = spread(m, "panda_3_bis", "front")                          # 0.37 mm
    other = spread(m, "panda_2", "front_center")                     # 5.3 mm (nominal 8.3 mm)
    assert own < 0.5e-3 and other > 3e-3 and other > 10 * own and spread(nominal, "panda_2", "front_center") > other


# --------------------------------------------------------------------------- TIAGo
HELD_OUT = ("tiago__val_2021-11-26-1105", "tiago__conf_2021-11-30-1403", "tiago__conf_2021-11-30-1504")


def test_tiago_identified_model_beats_registration_only_on_held_out_files(real):
    df = summary(real, "tiago")
    train = "tiago__train_2021-11-30-1544"
    assert cell(df, "tiago_full", train, "rms") < 2.4e-3 < cell(df, "tiago_registration", train, "rms")   # 2.20 vs 3.96 mm
    for s in HELD_OUT:
        nom, full, off = (cell(df, d, s) for d in ("tiago_registration", "tiago_full", "tiago_offsets"))
        assert full < 0.7 * nom and full < off < nom, (s, nom, off, full)


def test_tiago_full_model_with_a_prior_is_trusted_and_in_between(real):
    """41 parameters from 37 postures: the unconstrained fit steps d6 by +15 mm (flagged
    untrusted, though it predicts the held-out files best); with a 1 mm / 0.1° prior the steps
    stay plausible, the model is trusted, and its mean error lies between the offsets and the
    full model (its RMS does not: docs/real_data.md)."""
    df = summary(real, "tiago")
    src = yaml.safe_load((real["root"] / "reports/tiago/tiago_full_prior/model.yaml").read_text())["source"]
    assert src["trusted"] and src["prior"]["length"] == 1e-3
    assert not yaml.safe_load((real["root"] / "reports/tiago/tiago_full/model.yaml").read_text())["source"]["trusted"]
    for s in HELD_OUT:
        full, prior, off = (cell(df, d, s) for d in ("tiago_full", "tiago_full_prior", "tiago_offsets"))
        assert full < prior < off, (s, full, prior, off)


def test_tiago_without_reregistration(real):
    """The four files share the Qualisys base_frame body: with the world→base transform
    identified on training (no re-fit on the held-out file) the identified models still win,
    and re-registering on the held-out file (what the pipeline does) flatters every model."""
    rows = real["out"]["extras"]["tiago"]
    r = {(x["model"], x["validation"], x["realigned"]): x for x in rows}
    for s in HELD_OUT:
        nom = r[("tiago_registration", s, False)]
        full, off = r[("tiago_full", s, False)], r[("tiago_offsets", s, False)]
        assert full["rms_mm"] < off["rms_mm"] < nom["rms_mm"]
        assert full["bl_rms_mm"] < 4.0 and nom["bl_rms_mm"] > 3.9
        for m in ("tiago_registration", "tiago_full", "tiago_offsets"):
            assert r[(m, s, True)]["rms_mm"] <= r[(m, s, False)]["rms_mm"] + 1e-9


def test_tiago_plain_config_finds_its_start_from_the_data(real):
    """The robot YAML is the URDF only (no T_world_base, no tool points): the identification
    registers the nominal model to the training file itself and reaches the optimum the
    hand-made start of make_sessions.py used to give (registration RMS 3.956 mm; full model
    2.20 mm over the four points)."""
    robot = yaml.safe_load((real["root"] / "configs/tiago_mocap.yaml").read_text())
    assert "T_world_base" not in robot and "tool_points" not in robot
    for ds, rms in (("tiago_registration", 3.956), ("tiago_full", 2.202), ("tiago_offsets", 3.319)):
        src = yaml.safe_load((real["root"] / f"reports/tiago/{ds}/model.yaml").read_text())["source"]
        assert src["rms_mm"] == pytest.approx(rms, abs=0.002), ds


def test_tiago_joint_offsets_find_the_arm_5_offset(real):
    """figaroh's reference fit (joint_offset level) finds arm_5 at −49.8 ± 10.1 mrad; arm_5 is
    DH joint 6 here (joint 1 is the torso)."""
    p = pd.read_parquet(real["root"] / "processed/tiago/results/tiago_offsets_parameters.parquet").set_index("parameter")
    assert -0.060 < p.loc["theta6", "delta"] < -0.040
    assert p.loc["theta6", "std"] < 0.01
    ident = set(p[p.status == "identified"].index)
    assert ident >= {"theta6", "base_rx", "base_ry"}
    # the torso offset d1 and the base height are one direction: the base is preferred
    assert len({"d1", "base_tz"} & ident) == 1


def test_tiago_protocol_hashes_are_checked(real, tmp_path):
    files = real["ms"].tiago_files(EXTERNAL)
    assert [r for r, _, _ in files].count("training") == 1 and len(files) == 4
    fake = tmp_path / "figaroh_tiago_mocap"
    fake.mkdir()
    proto = yaml.safe_load((EXTERNAL / "figaroh_tiago_mocap/protocol.yaml").read_text())
    fname = next(iter(proto["sessions"][0]["files"]))
    (fake / "protocol.yaml").write_text(yaml.safe_dump(proto))
    (fake / fname).write_text("x1,y1,z1\n0,0,0\n")
    with pytest.raises(SystemExit, match="sha256"):
        real["ms"].tiago_files(tmp_path)


def test_tiago_cv_model_is_trusted_and_below_figaroh(real):
    """The scored TIAGo model (select: cv, compliance: true): the 5-fold CV on the training file
    picks the full geometry with compliance and the evidence's prior; the model is trusted (its
    large arm_5 zero is a note, not a slide) and its BL RMSE without re-registration is below
    FIGAROH full_params. 3.07 / 2.83 / 2.44 mm (measured 2.91 / 2.68 / 2.36)."""
    src = yaml.safe_load((real["root"] / "reports/tiago/tiago_cv/model.yaml").read_text())["source"]
    assert src["selection"]["best"] == "full geometry + compliance, prior from the evidence"
    assert src["prior"]["from"] == "evidence" and src["trusted"], src["warnings"]
    assert any(w.startswith("large joint offsets, well determined (theta6") for w in src["warnings"])
    r = {(x["model"], x["validation"]): x for x in real["out"]["extras"]["tiago"] if not x["realigned"]}
    for s, ref in zip(HELD_OUT, (3.07, 2.83, 2.44)):
        assert r[("tiago_cv", s)]["bl_rms_mm"] < ref, (s, r[("tiago_cv", s)]["bl_rms_mm"])
