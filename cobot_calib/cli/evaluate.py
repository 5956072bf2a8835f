"""``pipeline evaluate --model M --on X``: score any model on any recording and print the
error table (:func:`cobot_calib.tasks.evaluate.evaluate`)."""
from __future__ import annotations

from pathlib import Path

import click


@click.command(name="evaluate")
@click.option("--model", "model_path", required=True, help="A model.yaml, robot YAML or robot name.")
@click.option("--on", "on", required=True, help="A session name or a dataset of the pipeline config.")
@click.option("--config", type=click.Path(path_type=Path), default=None)
@click.option("--raw", type=click.Path(path_type=Path), default=None)
@click.option("--processed", type=click.Path(path_type=Path), default=None)
def evaluate_command(model_path, on, config, raw, processed):
    """Score MODEL on a recording: position error per session (mm)."""
    from cobot_calib.tasks.evaluate import evaluate

    rows = evaluate(model_path, on, config, raw, processed)
    click.echo(f"model {model_path} on {on} — position error (mm)")
    ranged = any("outside_share" in r for r in rows)
    own = any("sigma_rms" in r for r in rows)
    click.echo(f"{'session':<24} {'samples':>8} {'mean':>8} {'std':>8} {'max':>8}"
               + (f" {'own 1σ':>8}" if own else "")
               + ("  beyond training range (RMS inside / outside)" if ranged else ""))
    for r in rows:
        extra = f" {r.get('sigma_rms', float('nan')) * 1e3:8.3f}".replace("nan", "  —") if own else ""
        if ranged and r["n"]:
            extra += (f"  {r['outside_share'] * 100:5.0f} %  ({r['rms_inside'] * 1e3:.3f} / "
                      f"{r['rms_outside'] * 1e3:.3f})").replace("nan", "—")
        click.echo(f"{r['session']:<24} {r['n']:>8} {r['mean'] * 1e3:8.3f} {r['std'] * 1e3:8.3f} {r['max'] * 1e3:8.3f}"
                   + extra)
    allv = [r for r in rows if r["n"]]
    if len(allv) > 1:
        n = sum(r["n"] for r in allv)
        mean = sum(r["mean"] * r["n"] for r in allv) / n
        click.echo(f"{'all':<24} {n:>8} {mean * 1e3:8.3f} {'':>8} {max(r['max'] for r in allv) * 1e3:8.3f}")
