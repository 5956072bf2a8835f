"""The only place that knows where things live: configs/, raw/, processed/, reports/.

Paths are relative to the working directory when it holds a ``configs/`` folder (a checkout),
else to the repository the package was installed from.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pipeline.errors import InputError

PACKAGE_ROOT = Path(__file__).resolve().parent.parent


def project_root() -> Path:
    """The project folder: the working directory when it holds a ``configs/`` folder (a
    checkout or a lab's project), else the folder the package was installed from."""
    cwd = Path.cwd()
    return cwd if (cwd / "configs").is_dir() else PACKAGE_ROOT


@dataclass(frozen=True)
class Catalog:
    """Where a run reads and writes. Stages never build paths themselves (DESIGN.md §2)."""

    raw: Path
    processed: Path
    reports: Path
    config: Path
    root: Path = PACKAGE_ROOT        # the project folder: configs/ (robots, simulation) live there

    @classmethod
    def default(cls, raw=None, processed=None, reports=None, config=None) -> "Catalog":
        root = project_root()
        return cls(Path(raw or root / "raw"), Path(processed or root / "processed"),
                   Path(reports or root / "reports"), Path(config or root / "configs" / "pipeline.yaml"), root)

    # configs -------------------------------------------------------------------------
    def configs_dir(self) -> Path:
        return self.root / "configs"

    def robots_dir(self) -> Path:
        return self.configs_dir() / "robots"

    def robot_configs(self) -> list[Path]:
        return sorted(self.robots_dir().glob("*.yaml"))

    def robot_config(self, name_or_path: str | Path) -> Path:
        """A robot name in ``configs/robots/`` or a path to a robot YAML / model.yaml."""
        p = Path(name_or_path)
        if p.suffix in (".yaml", ".yml") or p.exists():
            if not p.exists():
                raise InputError("robot file not found", file=p)
            return p
        cand = self.robots_dir() / f"{name_or_path}.yaml"
        if not cand.exists():
            known = ", ".join(x.stem for x in self.robot_configs()) or "none"
            raise InputError(f"unknown robot '{name_or_path}'", file=self.robots_dir(),
                             expected=f"one of: {known}, or a path to a robot YAML")
        return cand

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

    def summary_file(self) -> Path:
        return self.reports / "summary.md"

    def rerun_file(self, name: str) -> Path:
        return self.reports / "rerun" / f"{name}.rrd"
