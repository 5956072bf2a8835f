"""``pipeline init DIR``: lay out a new project folder for a lab's own recordings.

The skeleton is package data (``cobot_calib/data/project/``, :func:`cobot_calib.catalog.packaged`);
``configs/pipeline.yaml`` is its commented template followed by the default datasets of the
simulated recordings (so ``pipeline simulate --small && pipeline run`` works at once).
"""
from __future__ import annotations

from pathlib import Path

import click

from cobot_calib.catalog import is_project, packaged
from cobot_calib.errors import InputError

# file of the new project -> file of the skeleton (cobot_calib/data/project/)
SKELETON = {
    "README.md": "README.md",
    ".gitignore": "gitignore",
    "raw/README.md": "raw_README.md",
    "configs/robots/README.md": "robots_README.md",
}


def pipeline_yaml_text() -> str:
    """``configs/pipeline.yaml`` of a new project: the template's comments, then the default
    datasets for the packaged simulation config (the generator's own header dropped)."""
    from cobot_calib.simulate.config import load_simulation_config
    from cobot_calib.simulate.sessions import pipeline_config_text

    cfg = load_simulation_config(packaged("simulation.yaml"))
    body = pipeline_config_text(cfg).splitlines()
    while body and body[0].startswith("#"):
        body.pop(0)
    head = packaged("project", "pipeline.yaml").read_text(encoding="utf-8").rstrip("\n")
    note = (f"\n#\n# Datasets of the simulated recordings (packaged simulation config, seed {cfg.seed}); "
            "the socket\n# distances are the simulator's true ones (m).\n")
    return head + note + "\n".join(body) + "\n"


def init_project(folder: str | Path) -> list[Path]:
    """Write a new project into ``folder`` (created if needed) and return the files written.
    Refuses (:class:`InputError`, nothing written) when ``folder`` is already a project or
    any file it would write exists."""
    folder = Path(folder).expanduser()
    if folder.exists() and not folder.is_dir():
        raise InputError("not a folder", file=folder, expected="a new or existing folder for the project")
    if is_project(folder):
        raise InputError("already a project (it holds configs/ or a pipeline.yaml); nothing was written",
                         file=folder.resolve(), expected="a new folder, or one without configs/ and pipeline.yaml")
    files = {folder / "configs" / "pipeline.yaml": pipeline_yaml_text()}
    files.update({folder / dst: packaged("project", src).read_text(encoding="utf-8")
                  for dst, src in SKELETON.items()})
    existing = [str(p) for p in files if p.exists() or p.is_symlink()]
    if existing:
        raise InputError(f"would overwrite {', '.join(existing)}; nothing was written", file=folder.resolve(),
                         expected="a folder without these files")
    for path, text in files.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return list(files)


@click.command(name="init")
@click.argument("folder", type=click.Path(file_okay=False, path_type=Path))
def init_command(folder):
    """Lay out a new project in FOLDER: configs/pipeline.yaml (a commented template), configs/robots/
    (your own robot configs), raw/ (your recordings), a README and a .gitignore for processed/ and
    reports/. Refuses to touch an existing project (exit 2)."""
    written = init_project(folder)
    for path in written:
        click.echo(f"wrote {path}")
    click.echo(f"\nnext: cd {folder} && pipeline simulate --small && pipeline run   "
               "(then replace the datasets in configs/pipeline.yaml by your own sessions)")
