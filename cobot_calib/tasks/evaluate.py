"""Score any model on any recording (a session or a dataset's sessions): what
``pipeline evaluate --model M --on X`` prints. The recording's session stages run first
(cached like any other run); the scoring is the validate task's (:func:`validation_points`)."""
from __future__ import annotations

from cobot_calib.catalog import Catalog
from cobot_calib.config import PipelineFile, load_yaml
from cobot_calib.errors import InputError
from cobot_calib.io.models import load_model
from cobot_calib.tasks.records import ModelRecord
from cobot_calib.tasks.validate import evaluate_on_session


def evaluate(model_path, on: str, config=None, raw=None, processed=None, verbose=False) -> list[dict]:
    """Per-session error statistics (m) of the model at ``model_path`` on ``on`` (with
    ``outside_share``, ``rms_inside``, ``rms_outside`` for a model that records its training
    range: an identified ``model.yaml``)."""
    from cobot_calib.dag import graph
    from cobot_calib.dag.runner import Context, run_graph

    cat = Catalog.default(raw=raw, processed=processed, config=config)
    cfg = load_yaml(PipelineFile, cat.config) if cat.config.exists() else PipelineFile()
    if on not in cfg.datasets and on not in cat.sessions():
        raise InputError(f"'{on}' is neither a dataset of {cat.config} nor a session in {cat.raw}",
                         expected=f"datasets {list(cfg.datasets)} or sessions {cat.sessions()}")
    sessions = list(cfg.datasets[on].sessions) if on in cfg.datasets else [on]
    ctx = Context(cat, verbose=verbose)
    tasks = {}
    for s in sessions:
        tasks.update(graph.session_tasks(ctx, s)[0])
    results = run_graph(ctx, tasks, scheduler="threads")
    failed = [r for r in results.values() if r["status"] == "failed"]
    if failed:
        raise InputError(f"could not prepare the recording: {failed[0]['key']}: {failed[0]['error']}")
    model = load_model(model_path)
    record = ModelRecord.from_model_file(cat.robot_config(model_path))
    return [{"session": s, **evaluate_on_session(cat, model, s, record)} for s in sessions]
