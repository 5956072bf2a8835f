"""Real recordings through ``pipeline run``, without copying them into the project.

    python configs/examples/real/make_sessions.py --external ../shared/external \\
        --raw /tmp/real/raw --configs /tmp/real/configs
    python configs/examples/real/make_sessions.py --external ../shared/external \\
        --raw /tmp/real/raw --configs /tmp/real/configs \\
        --run --processed /tmp/real/processed --reports /tmp/real/reports

Writes raw sessions (``session.yaml`` files that name the external files by a ``../`` path, see
:func:`external_ref`), robot YAMLs and one pipeline config per robot unit for two public data sets
(``../shared/external/README.md``, provenance in ``SOURCES.md``; details in ``docs/real_data.md``):

1. **MUKCa sockets** (``mukca_sockets/panda_*/<placement>/hole_{0,1}.csv``): real Franka Panda
   joint configurations with a ball on the flange seated in one of the two sockets (50 mm apart)
   of a 3D-printed board; ``<placement>`` is where the board was put on the table ("tool position
   on table" in the upstream recorder), ``panda_<k>`` the robot name given to the recorder. One
   sphere session per (folder, placement, hole), socket id ``<folder>/<placement>/h<hole>``; per robot unit one
   pipeline config ``mukca_<unit>.yaml`` with a ``closed_chain`` dataset per placement (its two
   sockets and the 50 mm between them), one pooled over the placements of each folder, and every
   placement as a validation set, so a model identified on one placement is scored on all the
   others of the same robot. Robot: ``panda_upstream.urdf`` ``panda_link0`` → ``ball_link`` (the
   nominal ball is the chain's tip).
   ``panda_2_clean`` / ``panda_4_clean`` are byte-identical subsets of ``panda_2`` / ``panda_4``
   (without the ``high`` / ``left`` placements) and are not duplicated; ``panda_3_bis`` is the same
   robot as ``panda_3`` (another recording; "Panda 172.16.0.3" in the comments) and goes into the
   ``panda_3`` config as extra validation sets.
2. **FIGAROH TIAGo mocap** (``figaroh_tiago_mocap/*.csv``, roles from ``protocol.yaml``, sha256
   checked): static pose tables (``kind: static``, ``frame: world``: the Qualisys ``base_frame``
   body, fixed to the robot base, relation to ``base_link`` unknown) with the four hand-body points
   as four tool points. The robot YAML is the URDF only (no hand-made start: the identification
   registers the nominal model to the data itself); datasets ``tiago_registration`` (nominal
   joints, world→base 6 + four tool points 12: the protocol's "registration only" baseline),
   ``tiago_full`` (every identifiable DH parameter) and ``tiago_offsets`` (joint offsets only, as
   figaroh's ``joint_offset`` level), trained on the training file, validated on all four files.

``--run`` also runs the pipeline on every config (``<processed>/<config>``, ``<reports>/<config>``)
and writes ``<reports>/real_data.md`` with what the pipeline does not compute: the predicted
hole-to-hole distance vs 50 mm per model and placement, per-model held-out summaries, every
folder's pooled model on every folder's data, and the TIAGo errors with the identified world→base
transform (no re-registration on the held-out files).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[3]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

HOLE_DISTANCE = 0.050            # m, between the two sockets of the MUKCa board
# No fix lists: the pipeline chooses the gauge itself (cobot_calib.identify.least_squares._forced and
# identifiability.analyse, each fixed parameter with its reason in the parameters table):
# - theta1, d1: a rotation about / shift along the joint-1 axis moves every socket rigidly, which
#   the free socket centres absorb exactly (closed chain: fixed before any analysis);
# - a7, alpha7, d7, theta7: the ball sits (within 0.1 mm) on the joint-7 axis, so the tool point
#   (x, y, z in frame 7, ranked first) carries the ball and these are linearly dependent on it;
# - two of alpha6, theta6, d6: with the ball on axis 7 the ball is a fixed 3-vector in frame 6;
#   they add near-null directions (relative pivots 0.8–5·10⁻⁴, a ×85–500 gap below the
#   genuine ones), fixed by the gap rule (identifiability.GAP).
# The hand-written list used before (same predictions, same rank 23), for comparison only:
PANDA_FIX_BEFORE = ["theta1", "alpha6", "theta6", "a7", "alpha7", "d7", "theta7"]
SKIP_FOLDERS = {"panda_2_clean": "panda_2", "panda_4_clean": "panda_4"}   # identical subsets
UNIT_OF = {"panda_3_bis": "panda_3"}                                         # same robot unit
TIAGO_JOINTS = ["torso_lift_joint"] + [f"arm_{i}_joint" for i in range(1, 8)]
TIAGO_ROLE_TAG = {"training": "train", "validation": "val", "confirmation": "conf"}
TIAGO_PRIOR = {"length": 1e-3, "angle": 1.75e-3}     # 1σ around the URDF: 1 mm, 0.1°


# --------------------------------------------------------------------------- helpers
def dump(path: Path, data: dict, header: str = "") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(header + yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=110))
    return path


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def external_ref(src: Path, session_dir: Path) -> str:
    """How a session.yaml names an external file: a path relative to the session folder
    (``../../…``). An absolute path is what we would write, but the ingest stage files every input
    under ``raw/`` (``Path.relative_to(raw)`` for the source hashes) and fails on one outside it;
    a ``../`` path is inside ``raw/`` lexically and reads the same file (nothing is copied)."""
    return os.path.relpath(src.resolve(), session_dir.resolve())


def n_columns(path: Path) -> int:
    first = path.read_text().split("\n", 1)[0]
    return len([f for f in first.replace(";", ",").split(",") if f.strip()])


# --------------------------------------------------------------------------- MUKCa
def mukca_placements(ext: Path) -> dict[str, list[str]]:
    """Panda folders (7-column hole files) → their placements with both holes."""
    root = ext / "mukca_sockets"
    out: dict[str, list[str]] = {}
    for folder in sorted(p for p in root.glob("panda*") if p.is_dir()):
        if folder.name in SKIP_FOLDERS:
            continue
        pls = [pl.name for pl in sorted(folder.iterdir())
               if (pl / "hole_0.csv").exists() and (pl / "hole_1.csv").exists()
               and all(n_columns(pl / f"hole_{h}.csv") == 7 for h in (0, 1))]
        if pls:
            out[folder.name] = pls
    return out


def clean_placements(ext: Path, folder: str) -> list[str] | None:
    """Placements kept in the upstream ``<folder>_clean`` copy (None when there is none)."""
    clean = ext / "mukca_sockets" / f"{folder}_clean"
    if not clean.is_dir():
        return None
    return sorted(pl.name for pl in clean.iterdir() if (pl / "hole_0.csv").exists())


def unit_of(folder: str) -> str:
    return UNIT_OF.get(folder, folder)


def session_name(folder: str, placement: str, hole: int) -> str:
    return f"mukca__{folder}__{placement}__h{hole}"


def dataset_name(folder: str, placement: str) -> str:
    return f"{folder}__{placement}"


def _closed_chain(folder: str, pls: list[str], description: str) -> dict:
    return {"method": "closed_chain", "description": description,
            "sessions": [session_name(folder, pl, h) for pl in pls for h in (0, 1)],
            "distances": [{"points": [f"{folder}/{pl}/h0", f"{folder}/{pl}/h1"], "value": HOLE_DISTANCE}
                          for pl in pls]}


def mukca_inertials() -> dict:
    """``inertials:`` of the MUKCa robot config (joint → mass, centre of mass in panda_link0 at
    q = 0) from ``panda_inertials.yaml``."""
    data = yaml.safe_load(PANDA_INERTIALS.read_text())["joints"]
    return {j: {"mass": float(v["mass"]), "com": [float(x) for x in v["com"]]} for j, v in data.items()}


def write_mukca(ext: Path, raw: Path, configs: Path, units: list[str] | None = None) -> list[Path]:
    """Sessions, the robot YAML and one pipeline config per robot unit (``units``: only these)."""
    ext = ext.resolve()
    urdf = ext / "mukca_sockets" / "panda_upstream.urdf"
    robot = dump(configs / "panda_mukca.yaml",
                 {"robot": "panda_mukca",
                  "description": "Franka Panda of the MUKCa data: panda_upstream.urdf, panda_link0 -> ball_link "
                                 "(the nominal ball centre is the chain's tip, so the tool point is (0, 0, 0) "
                                 "in the last DH frame)",
                  "urdf": {"file": str(urdf), "base_link": "panda_link0", "tip_link": "ball_link"},
                  # the MUKCa URDF has no <inertial>s: the bodies of example-robot-data's panda.urdf
                  # (same joint origins), for the gravity torques of `compliance: true`
                  "inertials": mukca_inertials()},
                 "# Generated by configs/examples/real/make_sessions.py (points at the external URDF).\n")
    placements = {f: pls for f, pls in mukca_placements(ext).items() if units is None or unit_of(f) in units}
    if units is not None and not placements:
        raise SystemExit(f"no MUKCa Panda folder for units {units}")
    by_unit: dict[str, list[str]] = {}
    for folder, pls in placements.items():
        by_unit.setdefault(unit_of(folder), []).append(folder)
        for pl in pls:
            for h in (0, 1):
                src = ext / "mukca_sockets" / folder / pl / f"hole_{h}.csv"
                dump(raw / session_name(folder, pl, h) / "session.yaml",
                     {"robot": str(robot.resolve()), "kind": "sphere", "point": f"{folder}/{pl}/h{h}",
                      "description": f"MUKCa {folder}, socket board at '{pl}', ball in hole {h} "
                                     f"(external file, not copied)", "external": True,
                      "joints": {"file": external_ref(src, raw / session_name(folder, pl, h)),
                                 "format": "configs"}})
    written = []
    for unit, folders in by_unit.items():
        datasets, validation = {}, []
        for folder in folders:
            pls = placements[folder]
            for pl in pls:
                ds = dataset_name(folder, pl)
                # what a lab writes for a Panda: its joints are elastic under gravity (issue 15 item 4);
                # one placement cannot be cross-validated (two sockets), so the prior strength comes
                # from the training data's evidence
                datasets[ds] = {**_closed_chain(folder, [pl], f"{folder}: identified on placement '{pl}' only, "
                                                "with joint compliance under gravity and the evidence's prior"),
                                "compliance": True, "prior": "evidence"}
                validation.append(ds)
            if len(pls) > 1:
                datasets[f"{folder}__all"] = _closed_chain(folder, pls, f"{folder}: pooled over its {len(pls)} placements")
            clean = clean_placements(ext, folder)
            if clean and set(clean) != set(pls) and set(clean) <= set(pls):
                datasets[f"{folder}__clean"] = _closed_chain(
                    folder, [pl for pl in pls if pl in clean],
                    f"{folder}: pooled over the placements upstream's {folder}_clean keeps "
                    f"(without {', '.join(sorted(set(pls) - set(clean)))})")
        written.append(dump(configs / f"mukca_{unit}.yaml",
                            {"robot": str(robot.resolve()), "datasets": datasets, "validation": validation},
                            f"# MUKCa robot unit {unit} ({', '.join(folders)}): every model on every placement.\n"
                            "# Generated by configs/examples/real/make_sessions.py.\n"))
    return written


# --------------------------------------------------------------------------- TIAGo
def tiago_files(ext: Path) -> list[tuple[str, str, Path]]:
    """(role, session id, file) from protocol.yaml, each file's sha256 checked."""
    d = ext / "figaroh_tiago_mocap"
    proto = yaml.safe_load((d / "protocol.yaml").read_text())
    out = []
    for s in proto["sessions"]:
        for fname, digest in s["files"].items():
            f = d / fname
            if sha256(f) != digest:
                raise SystemExit(f"{f}: sha256 differs from protocol.yaml ({digest}); not the frozen file")
            out.append((s["role"], s["id"], f))
    return out


def read_tiago(path: Path):
    import pandas as pd
    df = pd.read_csv(path)
    q = df[TIAGO_JOINTS].to_numpy(float)
    pts = df[[f"{a}{i}" for i in range(1, 5) for a in "xyz"]].to_numpy(float).reshape(len(df), 4, 3)
    return q, pts


def write_tiago(ext: Path, raw: Path, configs: Path) -> Path:
    from cobot_calib.io.urdf import model_from_urdf

    ext = ext.resolve()
    urdf = ext / "figaroh_tiago_mocap" / "tiago_upstream.urdf"
    files = tiago_files(ext)
    train = [f for role, _, f in files if role == "training"]
    if len(train) != 1:
        raise SystemExit(f"protocol.yaml names {len(train)} training files, expected 1")
    nominal = model_from_urdf(urdf, "base_link", "arm_7_link")
    # what a lab writes: the URDF only. The Qualisys base_frame body -> DH frame 0 transform and
    # the four hand-body points are unknown; the identification finds its start from the data
    # (cobot_calib.identify.registration, `register="auto"` in identify()).
    robot = dump(configs / "tiago_mocap.yaml",
                 {"robot": "tiago_mocap",
                  "description": "TIAGo arm of the FIGAROH mocap data: tiago_upstream.urdf base_link -> arm_7_link "
                                 "(torso prismatic + 7 revolute); world frame (Qualisys base_frame body) and the four "
                                 "hand-body points BL, BR, TR, TL unknown (found from the data by the identification)",
                  "urdf": {"file": str(urdf), "base_link": "base_link", "tip_link": "arm_7_link"}},
                 "# Generated by configs/examples/real/make_sessions.py (the URDF only; no hand-made start).\n")
    sessions = []
    for role, sid, f in files:
        name = f"tiago__{TIAGO_ROLE_TAG.get(role, role)}_{sid}"
        sessions.append(name)
        dump(raw / name / "session.yaml",
             {"robot": str(robot.resolve()), "kind": "static",
              "description": f"FIGAROH TIAGo Qualisys static postures, session {sid}, protocol role '{role}' "
                             "(external file, not copied)", "external": True,
              "table": {"file": external_ref(f, raw / name), "frame": "world", "joint_columns": TIAGO_JOINTS,
                        "units": "m"}})
    train_session = sessions[[r for r, _, _ in files].index("training")]
    names = nominal.parameter_names()
    # joint offsets only: every a, alpha, d held at nominal except d1 (the torso's offset), and
    # theta1 (the prismatic torso's constant rotation, not an offset)
    offsets_fix = [n for n in names if n.startswith(("a", "d")) and n != "d1"] + ["theta1"]
    registration_fix = [n for n in names if n.rstrip("0123456789") in ("a", "d", "alpha", "theta")]
    cfg = {"robot": str(robot.resolve()),
           "datasets": {
               "tiago_registration": {"method": "mocap", "sessions": [train_session], "fix": registration_fix,
                                      "description": "registration only (the held-out protocol's baseline): nominal "
                                                     "joints, world→base + 4 tool points fitted on the training file"},
               "tiago_full": {"method": "mocap", "sessions": [train_session],
                              "description": "every identifiable DH parameter + world→base + 4 tool points, "
                                             "training file only"},
               "tiago_offsets": {"method": "mocap", "sessions": [train_session], "fix": offsets_fix,
                                 "description": "joint offsets only (theta of the revolute joints, d of the torso) "
                                                "+ world→base + 4 tool points (figaroh joint_offset level)"},
               "tiago_full_prior": {"method": "mocap", "sessions": [train_session], "prior": TIAGO_PRIOR,
                                    "description": "as tiago_full, with a prior of 1 mm / 0.1° around the URDF "
                                                   "(MAP): 41 parameters from 37 postures need one"},
               "tiago_full_compliance": {"method": "mocap", "sessions": [train_session], "compliance": True,
                                         "description": "as tiago_full, with joint compliance under gravity "
                                                        "(the URDF's inertials)"},
               # what a lab writes for 37 postures (`pipeline check` suggests it): let grouped CV on the
               # training file choose among registration / offsets / full / priors / + compliance
               "tiago_cv": {"method": "mocap", "sessions": [train_session], "select": "cv", "compliance": True,
                            "description": "model chosen by 5-fold cross-validation over the postures of the "
                                           "training file (ladder with joint compliance); the scored model"}},
           "validation": sessions}
    return dump(configs / "tiago.yaml", cfg,
                "# FIGAROH TIAGo mocap, held-out protocol v1 roles. Generated by make_sessions.py.\n")


# --------------------------------------------------------------------------- evaluation extras
def hole_distances(processed: Path, config: Path) -> list[dict]:
    """Per model (nominal and each dataset's pooled one) × placement, from the pipeline's
    results: the distance between the two predicted hole centres (``<ds>_distances.parquet``)
    and the spread around the centres (``<ds>_validation.parquet``)."""
    import pandas as pd

    from cobot_calib.config import PipelineFile, load_yaml

    cfg = load_yaml(PipelineFile, config)
    rows = []
    for ds in ["nominal", *cfg.datasets]:
        dist_file, val_file = (processed / "results" / f"{ds}_{k}.parquet" for k in ("distances", "validation"))
        if not (dist_file.exists() and val_file.exists()):
            continue
        dist, val = pd.read_parquet(dist_file), pd.read_parquet(val_file)
        label = "nominal" if ds == "nominal" else "pooled"
        for entry in cfg.validation:
            d = dist[(dist.model == label) & (dist.validation == entry)]
            v = val[(val.model == label) & (val.validation == entry)]
            if len(d) and len(v):
                rows.append({"model": ds, "validation": entry, "distance_mm": float(d.predicted.iloc[0] * 1e3),
                             "spread_mean_mm": float(v["mean"].iloc[0] * 1e3),
                             "spread_rms_mm": float(v["rms"].iloc[0] * 1e3),
                             "spread_max_mm": float(v["max"].iloc[0] * 1e3)})
    return rows


def tiago_no_realign(raw: Path, reports: Path, config: Path) -> list[dict]:
    """TIAGo errors with the model's own world→base transform (all four files share the Qualisys
    base_frame body, so no re-registration is needed or allowed by the held-out protocol)."""
    from cobot_calib.config import PipelineFile, SessionFile, load_yaml
    from cobot_calib.identify.validation import mocap_errors
    from cobot_calib.io.static_table import read_static
    from cobot_calib.io.models import load_model

    cfg = load_yaml(PipelineFile, config)
    models = {}
    for ds in cfg.datasets:
        y = reports / ds / "model.yaml"
        if y.exists():
            models[ds] = load_model(y)
    rows = []
    for s in cfg.validation:
        spec = load_yaml(SessionFile, raw / s / "session.yaml")
        for label, m in models.items():
            poses = read_static(spec.table, raw / s, m.joint_names)
            for align in (False, True):
                e = mocap_errors(m, poses.q, poses.points, align=align)
                rows.append({"model": label, "validation": s, "realigned": align, "n": int(e.size),
                             "mean_mm": float(np.nanmean(e) * 1e3), "rms_mm": float(np.sqrt(np.nanmean(e ** 2)) * 1e3),
                             "max_mm": float(np.nanmax(e) * 1e3),
                             "bl_rms_mm": float(np.sqrt(np.nanmean(e[:, 0] ** 2)) * 1e3)})
    return rows


def _where(session: str) -> tuple[str, str]:
    """(folder, placement) of a MUKCa session name."""
    _, folder, placement, _ = session.split("__")
    return folder, placement


def mukca_summary(rows: list[dict], config: Path) -> list[dict]:
    """Per identified model: consistency (mean spread of the predicted ball positions around each
    socket's centre) and hole-to-hole distance error, in-sample (its training placements),
    held out on the other placements of the same folder, and on the unit's other folder (if any),
    with the nominal model on the same held-out placements."""
    from cobot_calib.config import PipelineFile, load_yaml

    cfg = load_yaml(PipelineFile, config)
    place = {v: _where(cfg.datasets[v].sessions[0]) for v in cfg.validation}
    by = {(r["model"], r["validation"]): r for r in rows}
    out = []
    for ds, spec in cfg.datasets.items():
        if (ds, cfg.validation[0]) not in by:
            continue
        trained = {_where(s) for s in spec.sessions}
        folder = next(iter(trained))[0]
        groups = {"in": [v for v in cfg.validation if place[v] in trained],
                  "held": [v for v in cfg.validation if place[v][0] == folder and place[v] not in trained],
                  "other": [v for v in cfg.validation if place[v][0] != folder]}

        def stat(model, vs, key="spread_mean_mm"):
            vals = [by[(model, v)][key] for v in vs]
            return float(np.mean(vals)) if vals else float("nan"), float(np.max(vals)) if vals else float("nan")

        def ddist(model, vs):
            return max((abs(by[(model, v)]["distance_mm"] - HOLE_DISTANCE * 1e3) for v in vs), default=float("nan"))

        out.append({"model": ds, "placements": len(trained),
                    "in_sample_mm": stat(ds, groups["in"])[0],
                    "held_out_n": len(groups["held"]),
                    "held_out_mm": stat(ds, groups["held"])[0], "held_out_worst_mm": stat(ds, groups["held"])[1],
                    "nominal_held_out_mm": stat("nominal", groups["held"])[0],
                    "held_out_dd_max_mm": ddist(ds, groups["held"]),
                    "nominal_held_out_dd_max_mm": ddist("nominal", groups["held"]),
                    "other_folder_mm": stat(ds, groups["other"])[0],
                    "nominal_other_folder_mm": stat("nominal", groups["other"])[0]})
    return out


def mukca_heldout(rows: list[dict], config: Path, folder: str, other_folders: bool = False) -> dict:
    """Issue 15's MUKCa targets for one folder: every model trained on a single placement,
    scored on the folder's other placements (``other_folders``: on every other placement of the
    unit's config, e.g. panda_3_bis for panda_3). Per model: the median over those held-out
    placements of the RMS spread (mm) and of |predicted hole distance − 50 mm|; then the typical
    training placement (median over the models) and the worst model."""
    from cobot_calib.config import PipelineFile, load_yaml

    cfg = load_yaml(PipelineFile, config)
    place = {v: _where(cfg.datasets[v].sessions[0]) for v in cfg.validation}
    by = {(r["model"], r["validation"]): r for r in rows}
    per = {}
    for ds, spec in cfg.datasets.items():
        trained = {_where(s) for s in spec.sessions}
        if len(trained) != 1 or next(iter(trained))[0] != folder or (ds, cfg.validation[0]) not in by:
            continue
        held = [v for v in cfg.validation if place[v] not in trained and (other_folders or place[v][0] == folder)]
        if not held:
            continue
        per[ds] = {"held_out": held,
                   "spread_rms_mm": float(np.median([by[(ds, v)]["spread_rms_mm"] for v in held])),
                   "dd_mm": float(np.median([abs(by[(ds, v)]["distance_mm"] - HOLE_DISTANCE * 1e3) for v in held])),
                   "worst_held_out_spread_rms_mm": float(max(by[(ds, v)]["spread_rms_mm"] for v in held)),
                   "worst_held_out_dd_mm": float(max(abs(by[(ds, v)]["distance_mm"] - HOLE_DISTANCE * 1e3) for v in held))}
    if not per:
        return {"folder": folder, "models": {}}
    sp = [m["spread_rms_mm"] for m in per.values()]
    dd = [m["dd_mm"] for m in per.values()]
    return {"folder": folder, "models": per, "typical_spread_rms_mm": float(np.median(sp)),
            "typical_dd_mm": float(np.median(dd)), "worst_spread_rms_mm": float(max(sp)),
            "worst_spread_model": max(per, key=lambda k: per[k]["spread_rms_mm"]),
            "worst_dd_mm": float(max(dd)), "worst_dd_model": max(per, key=lambda k: per[k]["dd_mm"])}


def cross_matrix(ext: Path, reports: Path, configs: Path) -> list[dict]:
    """Each folder's pooled model (its only model when it has one placement) on every folder's
    data: mean spread (mm) over all its placements — which folders behave as one robot."""
    from cobot_calib.kinematics import tool_points
    from cobot_calib.io.models import load_model

    placements = mukca_placements(ext.resolve())
    models = {"nominal": load_model(configs / "panda_mukca.yaml")}
    for folder, pls in placements.items():
        d = reports / f"mukca_{unit_of(folder)}" / (f"{folder}__all" if len(pls) > 1 else dataset_name(folder, pls[0]))
        if (d / "model.yaml").exists():
            models[folder] = load_model(d / "model.yaml")
    qs = {f: [np.loadtxt(ext / "mukca_sockets" / f / pl / f"hole_{h}.csv", delimiter=",", ndmin=2)
              for pl in pls for h in (0, 1)] for f, pls in placements.items()}
    rows = []
    for label, m in models.items():
        row = {"model": label}
        for f, q_list in qs.items():
            e = []
            for q in q_list:
                p = tool_points(m, q).reshape(len(q), -1, 3)[:, 0]
                e.append(np.linalg.norm(p - p.mean(axis=0), axis=1))
            row[f] = float(np.concatenate(e).mean() * 1e3)
        rows.append(row)
    return rows


# --------------------------------------------------------------------------- compliance (core API)
# Joint compliance under gravity (issue 15 item 4): `pipeline run` passes it (`compliance: true`,
# `select: cv` in the configs above); these extras call the core API on the same data, for the
# rigid / compliant comparison outside the pipeline.
PANDA_INERTIALS = Path(__file__).resolve().parent / "panda_inertials.yaml"


def _origin(el) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    if el is not None:
        T[:3, :3] = Rotation.from_euler("xyz", [float(v) for v in el.get("rpy", "0 0 0").split()]).as_matrix()
        T[:3, 3] = [float(v) for v in el.get("xyz", "0 0 0").split()]
    return T


def urdf_body_inertials(urdf: Path, base_link: str, joints: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Per joint of ``joints``: the mass (kg) and centre of mass (m, in ``base_link`` with every
    joint at 0) of everything it moves but the next joint of the list moves not — each link's
    ``<inertial>`` goes to the nearest listed joint above it (fixed joints, grippers and other
    branches included); links fixed to the base are left out."""
    import xml.etree.ElementTree as ET

    root = ET.parse(urdf).getroot()
    parent_joint = {j.find("child").get("link"): j for j in root.findall("joint")}
    mass, moment = np.zeros(len(joints)), np.zeros((len(joints), 3))
    for link in root.findall("link"):
        inert = link.find("inertial")
        if inert is None or float(inert.find("mass").get("value")) == 0:
            continue
        T, owner, name = _origin(inert.find("origin")), None, link.get("name")
        while name != base_link and name in parent_joint:
            j = parent_joint[name]
            if owner is None and j.get("name") in joints:
                owner = joints.index(j.get("name"))
            T = _origin(j.find("origin")) @ T
            name = j.find("parent").get("link")
        if name != base_link or owner is None:
            continue
        m = float(inert.find("mass").get("value"))
        mass[owner] += m
        moment[owner] += m * T[:3, 3]
    return mass, moment / np.where(mass > 0, mass, 1.0)[:, None]


def panda_inertials(model):
    """The MUKCa Panda's :class:`Inertials` from ``panda_inertials.yaml`` (example-robot-data)."""
    from cobot_calib.kinematics.gravity import inertials_from_base

    data = yaml.safe_load(PANDA_INERTIALS.read_text())["joints"]
    return inertials_from_base(model, [data[j]["mass"] for j in model.joint_names],
                               [data[j]["com"] for j in model.joint_names], frame="world")


def tiago_inertials(model, urdf: Path):
    """TIAGo :class:`Inertials` from the URDF's own ``<inertial>`` (gravity −z of base_link)."""
    from cobot_calib.kinematics.gravity import inertials_from_base

    mass, com = urdf_body_inertials(urdf, "base_link", list(model.joint_names))
    return inertials_from_base(model, mass, com, frame="world")


def _mukca_q(ext: Path, folder: str, placement: str):
    q = [np.loadtxt(ext / "mukca_sockets" / folder / placement / f"hole_{h}.csv", delimiter=",", ndmin=2) for h in (0, 1)]
    return np.vstack(q), np.repeat([0, 1], [len(q[0]), len(q[1])])


def _mukca_unit(ext: Path, configs: Path, folder: str):
    """(nominal model, its Panda inertials, placements, placement → (q, socket)) of a folder."""
    from cobot_calib.io.models import load_model
    nominal = load_model(configs / "panda_mukca.yaml")
    pls = mukca_placements(ext.resolve())[folder]
    return nominal, panda_inertials(nominal), pls, {pl: _mukca_q(ext, folder, pl) for pl in pls}


def _mukca_score(model, q, s) -> tuple[float, float]:
    """RMS spread about each socket's predicted centre and |predicted hole distance − 50 mm|,
    mm (the model's compliance is applied by the validation functions)."""
    from cobot_calib.identify.validation import closed_chain_errors, predicted_points, socket_centres
    c = socket_centres(predicted_points(model, q)[:, 0], s)
    return (float(np.sqrt(np.mean(closed_chain_errors(model, q, s) ** 2)) * 1e3),
            abs(float(np.linalg.norm(c[0] - c[1])) - HOLE_DISTANCE) * 1e3)


def mukca_compliance(ext: Path, configs: Path, folder: str) -> dict:
    """Per single-placement model of ``folder`` (as the pipeline's datasets, plain gauge), rigid
    and with joint compliance: the median over the folder's other placements of the RMS spread
    and |Δd| (mm), then the typical (median) and the worst model — ``mukca_heldout``'s numbers."""
    from cobot_calib.identify.least_squares import Measurements, identify
    nominal, inert, pls, data = _mukca_unit(ext, configs, folder)
    out = {}
    for variant, kw in (("rigid", {}), ("compliance", {"compliance": inert}),
                        ("compliance + evidence", {"compliance": inert, "prior": "evidence"})):
        per = {}
        for pl, (q, s) in data.items():
            res = identify(nominal, Measurements(q, socket=s, distances=((0, 1, HOLE_DISTANCE),)), **kw)
            held = [_mukca_score(res.model, *data[o]) for o in pls if o != pl]
            per[dataset_name(folder, pl)] = {
                "spread_rms_mm": float(np.median([h[0] for h in held])), "dd_mm": float(np.median([h[1] for h in held])),
                "trusted": res.trusted,
                "compliance_mrad_per_Nm": None if res.compliance is None else (res.compliance * 1e3).round(4).tolist()}
        sp, dd = [m["spread_rms_mm"] for m in per.values()], [m["dd_mm"] for m in per.values()]
        out[variant] = {"models": per, "typical_spread_rms_mm": float(np.median(sp)), "typical_dd_mm": float(np.median(dd)),
                        "worst_spread_rms_mm": float(max(sp)), "worst_dd_mm": float(max(dd))}
    return out


def mukca_reference(ext: Path, configs: Path, folder: str, upstream: Path) -> dict | None:
    """The upstream MUKCa calibration of ``folder`` (``calibrated_urdf/<folder>/panda_calibrated.urdf``
    of a clone ``upstream`` of platonics-delft/kinematics_calibration; ``None`` without one) on
    every placement, as ``_mukca_score`` scores ours: its training placement (the folder of its
    ``config.yaml`` ``data_path``; without one, the placement whose hole distance it reproduces
    best, since it fits the 50 mm), and the median spread / |Δd| over the other placements (mm)."""
    from cobot_calib.io.models import load_model
    urdf = upstream / "calibrated_urdf" / folder / "panda_calibrated.urdf"
    if not urdf.exists():
        return None
    robot = configs / f"panda_reference_{folder}.yaml"
    dump(robot, {"robot": f"reference_{folder}", "description": f"upstream MUKCa calibration of {folder}",
                 "urdf": {"file": str(urdf.resolve()), "base_link": "panda_link0", "tip_link": "ball_link"}},
         "# Generated by configs/examples/real/make_sessions.py (mukca_reference).\n")
    model = load_model(robot)
    _, _, pls, data = _mukca_unit(ext, configs, folder)
    per = {pl: _mukca_score(model, *data[pl]) for pl in pls}
    cfg = urdf.parent / "config.yaml"
    trained = Path(yaml.safe_load(cfg.read_text())["data_path"]).name if cfg.exists() else None
    how = "config.yaml data_path"
    if trained not in per:
        trained, how = min(per, key=lambda pl: per[pl][1]), "smallest |Δd| (it fits the 50 mm)"
    held = [v for pl, v in per.items() if pl != trained]
    return {"trained_on": trained, "trained_on_from": how,
            "spread_rms_mm": float(np.median([h[0] for h in held])), "dd_mm": float(np.median([h[1] for h in held])),
            "per_placement": {pl: {"spread_rms_mm": a, "dd_mm": b} for pl, (a, b) in per.items()}}


def mukca_floor(ext: Path, configs: Path, folder: str) -> dict:
    """What the model class reaches on ``folder`` when nothing is held out: one model fitted on
    all its placements (one 50 mm distance each; compliance and the evidence prior, as the
    configs), scored in-sample on each placement — median and worst RMS spread and |Δd| (mm).
    A held-out target below this floor is out of reach of any model of this class."""
    from cobot_calib.identify.least_squares import Measurements, identify
    nominal, inert, pls, by_pl = _mukca_unit(ext, configs, folder)
    data = [by_pl[pl] for pl in pls]
    q = np.vstack([d[0] for d in data])
    socket = np.concatenate([d[1] + 2 * i for i, d in enumerate(data)])
    dist = tuple((2 * i, 2 * i + 1, HOLE_DISTANCE) for i in range(len(pls)))
    res = identify(nominal, Measurements(q, socket=socket, distances=dist), compliance=inert, prior="evidence")
    sp, dd = (list(v) for v in zip(*(_mukca_score(res.model, qq, s) for qq, s in data)))
    return {"placements": len(pls), "spread_rms_mm": float(np.median(sp)), "dd_mm": float(np.median(dd)),
            "worst_spread_rms_mm": float(max(sp)), "worst_dd_mm": float(max(dd)), "per_placement_spread_mm": sp}


def periodic_share(r: np.ndarray, q: np.ndarray, socket: np.ndarray) -> np.ndarray:
    """Per joint j, the share of the residual variance that a once-per-turn function of q_j,
    ``A sin q_j + B cos q_j + c`` per coordinate and socket (3×2 coefficients plus the socket
    means), explains — ``r`` the ``(N, 3)`` residual vectors. By chance alone about
    2/(samples per socket) is explained."""
    out = np.zeros(q.shape[1])
    for j in range(q.shape[1]):
        res = r.copy()
        for k in np.unique(socket):
            m = socket == k
            X = np.column_stack([np.sin(q[m, j]), np.cos(q[m, j]), np.ones(m.sum())])
            coef, *_ = np.linalg.lstsq(X, r[m], rcond=None)
            res[m] = r[m] - X @ coef
        centred = np.vstack([r[socket == k] - r[socket == k].mean(axis=0) for k in np.unique(socket)])
        out[j] = 1.0 - float(np.sum(res ** 2)) / float(np.sum(centred ** 2))
    return out


def mukca_residuals(ext: Path, configs: Path, folder: str) -> dict:
    """What the single-placement models (compliance + evidence prior, as the configs) leave on the
    folder's other placements; medians over the (model, held-out placement) pairs:

    - per joint, the share of the residual variance a once-per-turn term in that joint explains
      (:func:`periodic_share`), on the held-out residuals and on the models' training residuals
      (what the training data themselves show of such a term);
    - the models' own forecast of their held-out spread (training RMS ⊕ the prediction 1σ of
      their posterior covariance there, :func:`cobot_calib.identify.uncertainty.point_sigmas`)
      against the observed spread (mm), and their ratio;
    - the held-out RMS spread by posture group, as in FIGAROH's protocol: postures inside the
      training placement's joint ranges (± ``validation.RANGE_MARGIN``) and outside
      (extrapolation), mm, and each group's share of the samples."""
    from cobot_calib.identify.least_squares import Measurements, identify
    from cobot_calib.identify.uncertainty import covariance, point_sigmas
    from cobot_calib.identify.validation import joints_outside, predicted_points, socket_centres, training_range
    nominal, inert, pls, data = _mukca_unit(ext, configs, folder)
    shares, groups = [], {}
    chance, forecast, observed, train_shares = [], [], [], []
    for pl, (q, s) in data.items():
        res = identify(nominal, Measurements(q, socket=s, distances=((0, 1, HOLE_DISTANCE),)),
                       compliance=inert, prior="evidence")
        cov, noise = covariance(res.free_std(), np.asarray(res.correlation)), float(np.sqrt(np.mean(res.residuals ** 2)))
        p = predicted_points(res.model, q)[:, 0]
        train_shares.append(periodic_share(p - socket_centres(p, s)[s], q, s))      # in-sample residuals
        for o in pls:
            if o == pl:
                continue
            qq, ss = data[o]
            p = predicted_points(res.model, qq)[:, 0]
            r = p - socket_centres(p, ss)[ss]
            shares.append(periodic_share(r, qq, ss))
            chance.append(2.0 / np.mean(np.bincount(ss)))
            e = np.linalg.norm(r, axis=1)
            # the model's own forecast of this spread: its training RMS ⊕ its prediction 1σ here
            own = float(np.sqrt(np.mean(point_sigmas(res.model, res.free, cov, qq, groups=ss) ** 2)))
            forecast.append(np.hypot(noise, own))
            observed.append(float(np.sqrt(np.mean(e ** 2))))
            inside = joints_outside(qq, training_range(q), res.model.prismatic) == 0
            for name, m in (("in the training range", inside), ("out of range", ~inside)):
                groups.setdefault(name, []).append(float(np.sqrt(np.mean(e[m] ** 2)) * 1e3) if m.any() else np.nan)
                groups.setdefault(f"{name} (share of samples)", []).append(float(m.mean()))
    med = np.median(np.array(shares), axis=0)
    forecast, observed = np.array(forecast), np.array(observed)
    return {"pairs": len(shares), "periodic_share_by_joint": [float(v) for v in med], "chance": float(np.median(chance)),
            "periodic_share_training_by_joint": [float(v) for v in np.median(np.array(train_shares), axis=0)],
            "forecast_mm": float(np.median(forecast) * 1e3), "observed_mm": float(np.median(observed) * 1e3),
            "observed_over_forecast": float(np.median(observed / forecast)),
            "by_group": {k: float(np.nanmedian(v)) if np.isfinite(v).any() else None for k, v in groups.items()}}


def tiago_compliance(ext: Path) -> list[dict]:
    """TIAGo models fitted on the training file by the API (plain start: URDF only), rigid and
    with joint compliance; BL norm RMSE (mm) with the model's own world→base on every file."""
    from cobot_calib.identify.least_squares import Measurements, identify
    from cobot_calib.identify.validation import mocap_errors
    from cobot_calib.io.urdf import model_from_urdf

    urdf = ext.resolve() / "figaroh_tiago_mocap" / "tiago_upstream.urdf"
    nominal = model_from_urdf(urdf, "base_link", "arm_7_link")
    inert = tiago_inertials(nominal, urdf)
    files = tiago_files(ext.resolve())
    data = {f"tiago__{TIAGO_ROLE_TAG.get(r, r)}_{sid}": read_tiago(f) for r, sid, f in files}
    q, pts = next(v for k, v in data.items() if "__train_" in k)
    names = nominal.parameter_names()
    levels = {"registration": [n for n in names if n.rstrip("0123456789") in ("a", "d", "alpha", "theta")],
              "offsets": [n for n in names if n.startswith(("a", "d")) and n != "d1"] + ["theta1"], "full": []}
    start = nominal.with_tool_points(np.zeros((4, 3)))
    rows = []
    for level, fix in levels.items():
        for variant, kw in (("rigid", {}), ("compliance", {"compliance": inert})):
            if level == "registration" and variant == "compliance":
                continue
            res = identify(start, Measurements(q, points=pts), identify_base=True, fix=fix, **kw)
            row = {"model": f"{level}" + (" + compliance" if kw else ""), "trusted": res.trusted,
                   "compliance_mrad_per_Nm": None if res.compliance is None else (res.compliance * 1e3).round(3).tolist()}
            for s, (qq, pp) in data.items():        # the model's compliance is applied by mocap_errors
                e = mocap_errors(res.model, qq, pp, align=False)
                row[s] = float(np.sqrt(np.nanmean(e[:, 0] ** 2)) * 1e3)
            rows.append(row)
    return rows


def tiago_cv(ext: Path, k: int = 5, seed: int = 0) -> dict:
    """Model selection for TIAGo by grouped K-fold CV on the training file only (one posture
    per group; :func:`cobot_calib.identify.selection.cross_validate`) over the ladder registration /
    offsets / full / + compliance / full with a 1 mm, 0.1° prior; the winner refitted on the whole
    training file and scored (BL norm RMSE, mm, no re-registration) on every file."""
    from cobot_calib.identify.least_squares import Measurements, prior_sigmas
    from cobot_calib.identify.selection import cross_validate
    from cobot_calib.identify.validation import mocap_errors
    from cobot_calib.io.urdf import model_from_urdf

    urdf = ext.resolve() / "figaroh_tiago_mocap" / "tiago_upstream.urdf"
    nominal = model_from_urdf(urdf, "base_link", "arm_7_link")
    inert = tiago_inertials(nominal, urdf)
    files = tiago_files(ext.resolve())
    data = {f"tiago__{TIAGO_ROLE_TAG.get(r, r)}_{sid}": read_tiago(f) for r, sid, f in files}
    q, pts = next(v for key, v in data.items() if "__train_" in key)      # the training file only
    names = nominal.parameter_names()
    dh = [n for n in names if n.rstrip("0123456789") in ("a", "d", "alpha", "theta")]
    offsets = [n for n in names if n.startswith(("a", "d")) and n != "d1"] + ["theta1"]
    ladder = {"registration": {"fix": dh}, "offsets": {"fix": offsets}, "full": {},
              "offsets + compliance": {"fix": offsets, "compliance": inert}, "full + compliance": {"compliance": inert},
              "full, prior 1 mm / 0.1°": {"prior": prior_sigmas(nominal, TIAGO_PRIOR["length"], TIAGO_PRIOR["angle"])},
              "full, evidence prior": {"prior": "evidence"},
              "full + compliance, evidence prior": {"compliance": inert, "prior": "evidence"}}
    sel = cross_validate(nominal.with_tool_points(np.zeros((4, 3))), Measurements(q, points=pts), ladder,
                         groups=np.arange(len(q)), k=k, seed=seed, common={"identify_base": True})
    res, scores = sel.model, {}
    for key, (qq, pp) in data.items():              # the model's compliance is applied by mocap_errors
        e = mocap_errors(res.model, qq, pp, align=False)
        scores[key] = float(np.sqrt(np.nanmean(e[:, 0] ** 2)) * 1e3)
    return {"selected": sel.best, "k": k, "seed": seed, "table": sel.table, "lines": sel.summary_lines(),
            "trusted": res.trusted, "warnings": res.warnings, "bl_rmse_mm": scores}


def md(rows: list[dict], cols: list[str]) -> list[str]:
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        out.append("| " + " | ".join(f"{r[c]:.3f}" if isinstance(r[c], float) else str(r[c]) for c in cols) + " |")
    return out


MUKCA_SUMMARY_COLS = ["model", "placements", "in_sample_mm", "held_out_n", "held_out_mm", "held_out_worst_mm",
                      "nominal_held_out_mm", "held_out_dd_max_mm", "nominal_held_out_dd_max_mm",
                      "other_folder_mm", "nominal_other_folder_mm"]


def run_all(raw: Path, configs: list[Path], processed: Path, reports: Path, scheduler: str = "sync",
            external: Path | None = None) -> dict:
    """``pipeline run`` on every config, then the extra tables (``<reports>/real_data.md``)."""
    import importlib
    import inspect

    for where in ("cobot_calib.dag.run", "cobot_calib.cli.run", "pipeline.run"):   # wherever the shell keeps it
        try:
            run_pipeline = importlib.import_module(where).run_pipeline
            break
        except (ImportError, AttributeError):
            continue

    codes, extras, summaries = {}, {}, {}
    lines = ["# Real data: extra tables (make_sessions.py --run)", "",
             "MUKCa: `spread` = mean distance of the predicted ball positions from their socket's centre "
             "(the pipeline's closed-chain validation error); `dd` = |predicted hole-to-hole distance − 50 mm|; "
             "`held_out` = the other placements of the same folder, `other_folder` = the unit's other folder.", ""]
    for c in configs:
        name = c.stem
        # the TIAGo config keeps tiago_full, which the pipeline flags untrusted (d6 steps +15 mm), for
        # comparison: its verdict stays in the reports, the exit code is about failures
        extra = {"allow_untrusted": True} if "allow_untrusted" in inspect.signature(run_pipeline).parameters else {}
        codes[name] = run_pipeline(config=c, raw=raw, processed=processed / name, reports=reports / name,
                                   scheduler=scheduler, verbose=False, **extra)
        if name.startswith("mukca_"):
            rows = hole_distances(processed / name, c)
            extras[name] = rows
            summaries[name] = mukca_summary(rows, c)
            lines += [f"## {name}", "", "Per model (mm):", ""]
            lines += md(summaries[name], MUKCA_SUMMARY_COLS) + ["", "Per model and placement (mm):", ""]
            lines += md(rows, ["model", "validation", "distance_mm", "spread_mean_mm", "spread_max_mm"]) + [""]
        elif name == "tiago":
            rows = tiago_no_realign(raw, reports / name, c)
            extras[name] = rows
            lines += ["## tiago: position errors of the four hand points (mm)", "",
                      "`realigned: False` uses the model's own world→base transform (identified on training); "
                      "`True` re-fits a rigid transform on each validation file first (what `pipeline run` does "
                      "for `frame: world` tables). `bl_rms_mm`: RMS of point 1 (BL) only, figaroh's metric.", ""]
            lines += md(rows, ["model", "validation", "realigned", "n", "mean_mm", "rms_mm", "max_mm", "bl_rms_mm"]) + [""]
    cross = []
    if external is not None and sum(c.stem.startswith("mukca_") for c in configs) > 1:
        cross = cross_matrix(external, reports, configs[0].parent)
        lines += ["## MUKCa: every folder's pooled model on every folder's data (mean spread, mm)", "",
                  "Rows: model (pooled over the folder's placements); columns: data.", ""]
        lines += md(cross, list(cross[0])) + [""]
    reports.mkdir(parents=True, exist_ok=True)
    (reports / "real_data.md").write_text("\n".join(lines) + "\n")
    out = {"exit_codes": codes, "mukca_summary": summaries, "cross_matrix": cross, "extras": extras}
    (reports / "real_data.json").write_text(json.dumps(out, indent=1))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--external", type=Path, default=ROOT.parent / "shared" / "external")
    ap.add_argument("--raw", type=Path, required=True, help="where the session folders go")
    ap.add_argument("--configs", type=Path, required=True, help="where robot YAMLs and pipeline configs go")
    ap.add_argument("--only", choices=["mukca", "tiago"], default=None)
    ap.add_argument("--units", default=None, help="MUKCa robot units to write, comma separated (default: all)")
    ap.add_argument("--run", action="store_true", help="also run the pipeline on every config written")
    ap.add_argument("--processed", type=Path, default=None)
    ap.add_argument("--reports", type=Path, default=None)
    ap.add_argument("--scheduler", default="sync")
    a = ap.parse_args(argv)
    from threadpoolctl import threadpool_limits
    threadpool_limits(1)
    if not (a.external / "mukca_sockets").is_dir() and not (a.external / "figaroh_tiago_mocap").is_dir():
        ap.error(f"no external data under {a.external}")
    raw, configs = a.raw.resolve(), a.configs.resolve()
    written = []
    if a.only in (None, "mukca"):
        written += write_mukca(a.external, raw, configs, a.units.split(",") if a.units else None)
    if a.only in (None, "tiago"):
        written.append(write_tiago(a.external, raw, configs))
    for p in written:
        print(f"wrote {p}")
    print(f"sessions in {raw}")
    if a.run:
        if a.processed is None or a.reports is None:
            ap.error("--run needs --processed and --reports")
        out = run_all(raw, written, a.processed.resolve(), a.reports.resolve(), a.scheduler, a.external)
        print(json.dumps(out["exit_codes"]))
        print(f"extra tables: {a.reports.resolve() / 'real_data.md'}")
        return max(out["exit_codes"].values(), default=0)
    for p in written:
        print(f"  pipeline run --config {p} --raw {raw} --processed <P>/{p.stem} --reports <Q>/{p.stem}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
