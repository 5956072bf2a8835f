"""``pipeline simulate``: write the default raw recordings and their ground truth."""
from __future__ import annotations

import time
from pathlib import Path

import click

from cobot_calib.io.files import atomic_write_text
from cobot_calib.simulate.config import load_simulation_config


@click.command(name="simulate")
@click.option("--config", "config_path", default=None, type=click.Path(dir_okay=False),
              help="Simulation config (every knob documented there; default: the project's "
                   "configs/simulation.yaml, else the packaged one).")
@click.option("--raw", "raw_dir", default=None, type=click.Path(file_okay=False),
              help="Folder to write the sessions into (default: the project's raw/; truth goes to <raw>/_truth/).")
@click.option("--small", is_flag=True, help="Apply the 'small' preset (a few seconds; for tests).")
@click.option("--preset", "presets", multiple=True,
              help="Apply a named preset of the config (repeatable, e.g. --preset exact).")
@click.option("--seed", type=int, default=None, help="Override the config's seed.")
@click.option("--workers", type=int, default=None, help="Override the number of worker processes.")
@click.option("--pipeline-config", "pipeline_config", type=click.Path(dir_okay=False), default=None,
              help="Only write the default pipeline config for these sessions (datasets, known "
                   "socket distances) to this path, and exit.")
def command(config_path, raw_dir, small, presets, seed, workers, pipeline_config):
    """Generate realistic raw recordings (Motive CSV + joint logs) with ground truth.

    Sessions: circles (C), rsa (R), grid (G) with an OptiTrack take and a robot log, and the
    sphere sessions sph_<P>_r<k> (robot log only). Deterministic for a given seed.
    """
    from cobot_calib.catalog import Catalog
    from cobot_calib.simulate.sessions import pipeline_config_text

    cat = Catalog.default(raw=raw_dir)
    config_path = config_path or cat.simulation_config()
    raw_dir = cat.raw
    names = (["small"] if small else []) + list(presets)
    cfg = load_simulation_config(config_path, names, seed)
    if workers is not None:
        cfg = cfg.model_copy(update={"workers": max(1, workers)})
    if pipeline_config:
        atomic_write_text(pipeline_config, pipeline_config_text(cfg, str(config_path)))
        click.echo(f"wrote {pipeline_config}")
        return
    _simulate(cfg, Path(raw_dir), names)


def _simulate(cfg, raw: Path, names=()) -> None:
    from cobot_calib.simulate.sessions import session_specs, simulate_all

    specs = session_specs(cfg)
    from cobot_calib.dag.progress import Progress

    label = f" (presets: {', '.join(names)})" if names else ""
    started = time.perf_counter()
    done = []
    with Progress([s.name for s in specs], title="pipeline simulate", workers=cfg.workers,
                  track_running=False) as prog:
        prog.echo(f"simulating {len(specs)} sessions into {raw}/ (seed {cfg.seed}){label}")

        def progress(res):
            done.append(res)
            prog.finished({"key": res.name, "status": "ran", "seconds": res.seconds},
                          f"  [{len(done):2d}/{len(specs)}] {res.name:<12} {res.kind:<7} "
                          f"{res.duration_s:7.1f} s recorded  {res.bytes / 1e6:7.1f} MB  {res.seconds:5.1f} s")

        results = simulate_all(cfg, raw, progress)
        total = sum(r.bytes for r in results)
        prog.echo(f"done: {len(results)} sessions, {total / 1e6:.1f} MB in {time.perf_counter() - started:.1f} s; "
                  f"ground truth in {raw / '_truth'}/")


def simulate_default(raw: str | Path | None = None, config: str | Path | None = None) -> bool:
    """What `make all` runs first: write the default recordings into ``raw/`` when it holds
    no session yet (a folder with a session.yaml); returns whether it simulated."""
    from cobot_calib.catalog import Catalog

    cat = Catalog.default(raw=raw)
    raw = cat.raw
    existing = sorted(p.parent.name for p in raw.glob("*/session.yaml"))
    if existing:
        click.echo(f"    {raw}/ holds {len(existing)} sessions - kept (make raw regenerates them)")
        return False
    _simulate(load_simulation_config(Path(config) if config else cat.simulation_config()), raw)
    return True
