"""The only place that knows where things live: configs/, raw/, processed/, reports/.

Paths are relative to the working directory when it holds a ``configs/`` folder (a checkout),
else to the repository the package was installed from.
"""
from __future__ import annotations

from pathlib import Path

from pipeline.errors import InputError

PACKAGE_ROOT = Path(__file__).resolve().parent.parent


def project_root() -> Path:
    cwd = Path.cwd()
    return cwd if (cwd / "configs").is_dir() else PACKAGE_ROOT


def configs_dir() -> Path:
    return project_root() / "configs"


def robots_dir() -> Path:
    return configs_dir() / "robots"


def reports_dir() -> Path:
    return project_root() / "reports"


def benchmarks_dir() -> Path:
    return reports_dir() / "benchmarks"


def robot_config(name_or_path: str | Path) -> Path:
    """A robot name in ``configs/robots/`` or a path to a robot YAML / model.yaml."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        if not p.exists():
            raise InputError("robot file not found", file=p)
        return p
    cand = robots_dir() / f"{name_or_path}.yaml"
    if not cand.exists():
        known = ", ".join(sorted(x.stem for x in robots_dir().glob("*.yaml"))) or "none"
        raise InputError(f"unknown robot '{name_or_path}'", file=robots_dir(),
                         expected=f"one of: {known}, or a path to a robot YAML")
    return cand


def robot_configs() -> list[Path]:
    return sorted(robots_dir().glob("*.yaml"))
