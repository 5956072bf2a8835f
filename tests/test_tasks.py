"""The tasks layer and the declared graph (issue 13): one method registry, one model record, and
config slices — a task's fingerprint covers only the part of pipeline.yaml it uses."""
from __future__ import annotations

import typing

import pytest
import yaml

from cobot_calib.catalog import Catalog
from cobot_calib.config import DatasetSpec, PipelineFile, load_yaml
from cobot_calib.dag import graph, runner
from cobot_calib.tasks import methods
from cobot_calib.tasks.records import ModelRecord

SESSION = """robot: panda
kind: sphere
point: {point}
repetition: 1
joints: {{file: joints.csv, format: csv}}
"""


def project(tmp_path, cfg: dict) -> tuple[runner.Context, PipelineFile]:
    for s, point in (("a", "P1"), ("b", "P2"), ("c", "P3")):
        d = tmp_path / "raw" / s
        d.mkdir(parents=True, exist_ok=True)
        (d / "session.yaml").write_text(SESSION.format(point=point))
        (d / "joints.csv").write_text("time,joint1\n")
    (tmp_path / "pipeline.yaml").write_text(cfg if isinstance(cfg, str) else yaml.safe_dump(cfg))
    cat = Catalog.default(tmp_path / "raw", tmp_path / "processed", tmp_path / "reports", tmp_path / "pipeline.yaml")
    return runner.Context(cat, verbose=False), load_yaml(PipelineFile, cat.config)


CFG = {"robot": "panda",
       "datasets": {"A": {"method": "closed_chain", "sessions": ["a"]},
                    "B": {"method": "closed_chain", "sessions": ["b"]},
                    "AB": {"method": "closed_chain", "sessions": ["a", "b"],
                           "distances": [{"points": ["P1", "P2"], "value": 0.5}]}},
       "validation": ["c", "AB"]}


def fingerprints(ctx, cfg) -> dict[str, str]:
    """Every task's fingerprint, upstream fingerprints chained as the runner chains them."""
    tasks = graph.build(ctx, cfg)
    out: dict[str, str] = {}

    def fp(key):
        if key not in out:
            t = tasks[key]
            out[key] = runner.fingerprint(t, [{"fingerprint": fp(d)} for d in t.deps])
        return out[key]

    for k in tasks:
        fp(k)
    return out


def test_registry_is_the_config_schema():
    allowed = set(typing.get_args(DatasetSpec.model_fields["method"].annotation))
    assert allowed == set(methods.METHODS)
    with pytest.raises(Exception, match="unknown method"):
        methods.get("kalman")


def test_a_comment_or_another_entry_changes_no_other_fingerprint(tmp_path):
    ctx, cfg = project(tmp_path, CFG)
    ref = fingerprints(ctx, cfg)
    # a comment: nothing changes
    ctx2, cfg2 = project(tmp_path, yaml.safe_dump(CFG) + "\n# tuned on Monday\n")
    assert fingerprints(ctx2, cfg2) == ref
    # another dataset's entry: only that dataset's tasks and the reports change
    edited = yaml.safe_load(yaml.safe_dump(CFG))
    edited["datasets"]["B"]["max_samples"] = 700
    ctx3, cfg3 = project(tmp_path, edited)
    new = fingerprints(ctx3, cfg3)
    changed = {k for k in ref if new[k] != ref[k]}
    assert changed == {"dataset/B/identify", "dataset/B/validate", "report/summary", "report/rerun"}


def test_a_validation_dataset_entry_reaches_every_validation(tmp_path):
    """The known distances of a validation set are scored: they are in every validate slice."""
    ctx, cfg = project(tmp_path, CFG)
    ref = fingerprints(ctx, cfg)
    edited = yaml.safe_load(yaml.safe_dump(CFG))
    edited["datasets"]["AB"]["distances"][0]["value"] = 0.501
    ctx2, cfg2 = project(tmp_path, edited)
    new = fingerprints(ctx2, cfg2)
    changed = {k for k in ref if new[k] != ref[k]}
    assert {"dataset/A/validate", "dataset/B/validate", "dataset/nominal/validate", "dataset/AB/identify"} <= changed
    assert "dataset/A/identify" not in changed and "dataset/B/identify" not in changed


def test_no_task_sees_the_whole_config(tmp_path):
    ctx, cfg = project(tmp_path, CFG)
    for key, t in graph.build(ctx, cfg).items():
        text = repr(t.params)
        if key.startswith("dataset/A/identify"):
            assert "'b'" not in text and "max_samples" in text       # A's entry only
        if key.startswith("session/"):
            assert set(t.params) == {"session"}


def test_the_robot_config_is_an_input_of_every_session(tmp_path):
    ctx, cfg = project(tmp_path, CFG)
    robot = ctx.catalog.robot_config("panda")
    for key, t in graph.build(ctx, cfg).items():
        if key.endswith("/ingest"):
            assert robot in t.inputs


def test_a_broken_session_yaml_is_a_failing_task_not_a_broken_graph(tmp_path):
    ctx, cfg = project(tmp_path, CFG)
    (tmp_path / "raw/b/session.yaml").write_text(SESSION.format(point="P2") + "repitition: 2\n")
    tasks = graph.build(ctx, cfg)                     # no exception: the graph is built
    res = runner.run_graph(ctx, {k: tasks[k] for k in ("session/b/ingest",)}, scheduler="sync")
    assert res["session/b/ingest"]["status"] == "failed"
    assert "repitition" in res["session/b/ingest"]["error"] and "raw/b/session.yaml" in res["session/b/ingest"]["error"]


def test_model_record_round_trip_and_unknown_fields(tmp_path):
    rec = ModelRecord(label="pooled", model_yaml="m.yaml", frame="socket", rank=22, fixed={"d1": "gauge"},
                      free=("a2", "d3"), correlation=((1.0, 0.1), (0.1, 1.0)), sockets=((0, 0, 1.0),),
                      tool_nominal=((0, 0, 0.1),), warnings=("doubtful",))
    assert ModelRecord.from_dict(rec.to_dict()) == rec
    assert rec["rank"] == 22 and rec.get("nope", 3) == 3
    with pytest.raises(ValueError, match="unknown fields"):
        ModelRecord.from_dict({"label": "x", "rnak": 3})
    y = tmp_path / "model.yaml"
    y.write_text(yaml.safe_dump({"robot": "panda", "source": {"model": "rep2", "frame": "world", "trusted": False,
                                                              "tool_nominal": [[0, 0, 0.2]]}}))
    back = ModelRecord.from_model_file(y)
    assert (back.label, back.frame, back.trusted, back.tool_nominal) == ("rep2", "world", False, ((0, 0, 0.2),))
