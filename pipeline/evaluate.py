"""``pipeline evaluate --model M --on X``: score any model on any recording (a session or a
dataset's sessions) and print the error table."""
from __future__ import annotations

from pathlib import Path

import click
import yaml

from pipeline import catalog as C
from pipeline import dag
from pipeline.config import PipelineFile, load_yaml
from pipeline.errors import InputError
from pipeline.identify.validation import error_stats
from pipeline.io.models import load_model


def evaluate(model_path, on: str, config=None, raw=None, processed=None, verbose=False) -> list[dict]:
    """Per-session error statistics (m) of the model at ``model_path`` on ``on``."""
    from pipeline import datasets as D
    from pipeline import graph

    cat = C.Catalog.default(raw=raw, processed=processed, config=config)
    cfg = load_yaml(PipelineFile, cat.config) if cat.config.exists() else PipelineFile()
    ctx = dag.Context(cat, cfg, verbose=verbose)
    sessions = list(cfg.datasets[on].sessions) if on in cfg.datasets else [on]
    if on not in cfg.datasets and on not in cat.sessions():
        raise InputError(f"'{on}' is neither a dataset of {cat.config} nor a session in {cat.raw}",
                         expected=f"datasets {list(cfg.datasets)} or sessions {cat.sessions()}")
    tasks = {}
    for s in sessions:
        tasks.update(graph.session_tasks(ctx, s)[0])
    results = dag.run_graph(ctx, tasks, scheduler="threads")
    failed = [r for r in results.values() if r["status"] == "failed"]
    if failed:
        raise InputError(f"could not prepare the recording: {failed[0]['key']}: {failed[0]['error']}")
    model = load_model(model_path)
    meta = yaml.safe_load(Path(model_path).read_text()) if Path(model_path).suffix in (".yaml", ".yml") else {}
    source = (meta or {}).get("source") or {}
    frame = source.get("frame", "base")
    rows = []
    for s in sessions:
        e = D.evaluate_on_session(cat, model, s, frame, source.get("tool_nominal"))
        rows.append({"session": s, **error_stats(e)})
    return rows


@click.command(name="evaluate")
@click.option("--model", "model_path", required=True, help="A model.yaml, robot YAML or robot name.")
@click.option("--on", "on", required=True, help="A session name or a dataset of the pipeline config.")
@click.option("--config", type=click.Path(path_type=Path), default=None)
@click.option("--raw", type=click.Path(path_type=Path), default=None)
@click.option("--processed", type=click.Path(path_type=Path), default=None)
def evaluate_command(model_path, on, config, raw, processed):
    """Score MODEL on a recording: position error per session (mm)."""
    rows = evaluate(model_path, on, config, raw, processed)
    click.echo(f"model {model_path} on {on} — position error (mm)")
    click.echo(f"{'session':<24} {'samples':>8} {'mean':>8} {'std':>8} {'max':>8}")
    for r in rows:
        click.echo(f"{r['session']:<24} {r['n']:>8} {r['mean'] * 1e3:8.3f} {r['std'] * 1e3:8.3f} {r['max'] * 1e3:8.3f}")
    allv = [r for r in rows if r["n"]]
    if len(allv) > 1:
        n = sum(r["n"] for r in allv)
        mean = sum(r["mean"] * r["n"] for r in allv) / n
        click.echo(f"{'all':<24} {n:>8} {mean * 1e3:8.3f} {'':>8} {max(r['max'] for r in allv) * 1e3:8.3f}")
