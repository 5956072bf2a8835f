"""The only place that knows where things live: the project folder (``configs/``, ``raw/``,
``processed/``, ``reports/``) and the defaults shipped with the package.

**The project folder** is, in this order: the folder given by ``pipeline --project DIR`` (which
sets the environment variable ``PIPELINE_PROJECT``, so worker processes see it too); else the
nearest of the working directory and its parents that holds a ``configs/`` folder or a
``pipeline.yaml`` file (a checkout, or a lab's project made by ``pipeline init``); else the
working directory itself.

**Package data** (``cobot_calib/data/``, read through :mod:`importlib.resources`, the single copy
of each default): the robot configs (``robots/*.yaml``), the simulator config
(``simulation.yaml``), the plan files (``plans/*.yaml``) and the skeleton of a new project
(``project/``). A robot name, the simulation config and a plan name resolve in the project's
``configs/`` first, then in the package data, so a project can shadow any default by a file of
the same name.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from cobot_calib.errors import InputError

PROJECT_ENV = "PIPELINE_PROJECT"     # set by ``pipeline --project DIR``


def package_data() -> Path:
    """The folder of the shipped defaults (``cobot_calib/data/`` of the installed package)."""
    root = resources.files("cobot_calib") / "data"
    if not isinstance(root, Path):      # a zipped install: the defaults need real files
        raise InputError("the package data is not on the file system",
                         file=str(root), expected="pipeline installed as files (pip install), not zipped")
    return root


def packaged(*parts: str) -> Path:
    """A path inside the package data, e.g. ``packaged("robots", "panda.yaml")``."""
    return package_data().joinpath(*parts)


def is_project(folder: str | Path) -> bool:
    """Whether ``folder`` is a project folder: it holds ``configs/`` or a ``pipeline.yaml``."""
    folder = Path(folder)
    return (folder / "configs").is_dir() or (folder / "pipeline.yaml").is_file()


def find_project(start: str | Path | None = None) -> Path | None:
    """The nearest of ``start`` (default: the working directory) and its parents that is a
    project folder (:func:`is_project`), or ``None``."""
    here = Path(start if start is not None else Path.cwd()).resolve()
    for folder in (here, *here.parents):
        if is_project(folder):
            return folder
    return None


def use_project(folder: str | Path) -> Path:
    """Make ``folder`` the project of this process and of the processes it starts (what
    ``pipeline --project DIR`` does). Returns its absolute path."""
    folder = Path(folder).expanduser().resolve()
    if not folder.is_dir():
        raise InputError("project folder not found", file=folder,
                         expected="an existing folder (make one with `pipeline init DIR`)")
    os.environ[PROJECT_ENV] = str(folder)
    return folder


def project_root() -> Path:
    """The project folder (module docstring): ``--project`` / ``$PIPELINE_PROJECT``, else the
    nearest project folder at or above the working directory, else the working directory."""
    given = os.environ.get(PROJECT_ENV)
    if given:
        folder = Path(given).expanduser()
        if not folder.is_dir():
            raise InputError("project folder not found", file=folder,
                             key=f"${PROJECT_ENV}", expected="an existing folder")
        return folder.resolve()
    return find_project() or Path.cwd()


def _stem_paths(folders: list[Path], pattern: str = "*.yaml") -> dict[str, Path]:
    """``{stem: path}`` of the files in ``folders``; an earlier folder shadows a later one."""
    out: dict[str, Path] = {}
    for folder in reversed(folders):
        out.update({p.stem: p for p in sorted(folder.glob(pattern))})
    return dict(sorted(out.items()))


@dataclass(frozen=True)
class Catalog:
    """Where a run reads and writes. Stages never build paths themselves (DESIGN.md §2)."""

    raw: Path
    processed: Path
    reports: Path
    config: Path
    root: Path = field(default_factory=project_root)   # the project folder (its configs/)

    @classmethod
    def default(cls, raw=None, processed=None, reports=None, config=None) -> "Catalog":
        """The project's folders (``project_root()``), each overridable."""
        root = project_root()
        return cls(Path(raw or root / "raw"), Path(processed or root / "processed"),
                   Path(reports or root / "reports"), Path(config or default_pipeline_config(root)), root)

    # configs -------------------------------------------------------------------------
    def configs_dir(self) -> Path:
        return self.root / "configs"

    def robots_dir(self) -> Path:
        """The project's own robot configs (they shadow the packaged ones of the same name)."""
        return self.configs_dir() / "robots"

    def robot_dirs(self) -> list[Path]:
        """Where robot names resolve, in order: the project's ``configs/robots/``, the package's."""
        dirs = [self.robots_dir(), packaged("robots")]
        return dirs if dirs[0].resolve() != dirs[1].resolve() else dirs[1:]

    def robot_configs(self) -> list[Path]:
        """Every robot config by name: the project's and the packaged ones it does not shadow."""
        return list(_stem_paths(self.robot_dirs()).values())

    def robot_config(self, name_or_path: str | Path) -> Path:
        """A robot name (the project's ``configs/robots/<name>.yaml``, else the packaged one)
        or a path to a robot YAML / model.yaml."""
        p = Path(name_or_path)
        if p.suffix in (".yaml", ".yml") or p.exists():
            if not p.exists():
                raise InputError("robot file not found", file=p)
            return p
        for folder in self.robot_dirs():
            cand = folder / f"{name_or_path}.yaml"
            if cand.exists():
                return cand
        known = ", ".join(x.stem for x in self.robot_configs()) or "none"
        raise InputError(f"unknown robot '{name_or_path}'", file=self.robots_dir(),
                         expected=f"one of: {known} (the project's configs/robots/ or the packaged "
                                  "robots), or a path to a robot YAML")

    def simulation_config(self) -> Path:
        """The simulator config: the project's ``configs/simulation.yaml``, else the packaged one."""
        own = self.configs_dir() / "simulation.yaml"
        return own if own.is_file() else packaged("simulation.yaml")

    def plan_file(self, name_or_path: str | Path) -> Path:
        """A plan file: an existing path, else a name (``screws`` or ``screws.yaml``) in the
        project's ``configs/plans/``, else in the packaged plans."""
        p = Path(name_or_path)
        if p.is_file():
            return p
        if not p.is_absolute():
            fname = p.name if p.suffix in (".yaml", ".yml") else f"{p.name}.yaml"
            for cand in (self.root / p, self.configs_dir() / "plans" / fname, packaged("plans", fname)):
                if cand.is_file():
                    return cand
        known = ", ".join(sorted(_stem_paths([self.configs_dir() / "plans", packaged("plans")]))) or "none"
        raise InputError("plan file not found", file=p,
                         expected=f"a path, or a plan name: {known} (configs/plans/ or the packaged plans)")

    # raw -----------------------------------------------------------------------------
    def session_dir(self, session: str) -> Path:
        return self.raw / session

    def session_yaml(self, session: str) -> Path:
        return self.raw / session / "session.yaml"

    def sessions(self) -> list[str]:
        """Every session folder in raw/ (``_truth`` and hidden folders excluded)."""
        if not self.raw.is_dir():
            return []
        return sorted(p.parent.name for p in self.raw.glob("*/session.yaml")
                      if not p.parent.name.startswith(("_", ".")))

    def truth_dir(self) -> Path:
        """Simulator ground truth — for benchmarks and tests only, never read by the pipeline."""
        return self.raw / "_truth"

    # processed -------------------------------------------------------------------------
    def stage_file(self, session: str, stage: str) -> Path:
        return self.processed / session / f"{stage}.parquet"

    def dataset_file(self, dataset: str, name: str) -> Path:
        return self.processed / "datasets" / dataset / name

    def results_file(self, name: str) -> Path:
        return self.processed / "results" / f"{name}.parquet"

    def manifest_dir(self) -> Path:
        return self.processed / "_manifest"

    # reports ---------------------------------------------------------------------------
    def report_dir(self, dataset: str, repetition: int | None = None) -> Path:
        d = self.reports / dataset
        return d / f"rep{repetition}" if repetition is not None else d

    def robot_reports_dir(self) -> Path:
        return self.reports / "robots"

    def plan_reports_dir(self) -> Path:
        return self.reports / "plan"

    def summary_file(self) -> Path:
        return self.reports / "summary.md"

    def rerun_file(self, name: str) -> Path:
        return self.reports / "rerun" / f"{name}.rrd"


def default_pipeline_config(root: str | Path) -> Path:
    """A project's pipeline config: ``configs/pipeline.yaml``, or ``pipeline.yaml`` at its top
    when only that one exists."""
    root = Path(root)
    top = root / "pipeline.yaml"
    nested = root / "configs" / "pipeline.yaml"
    return top if top.is_file() and not nested.is_file() else nested
