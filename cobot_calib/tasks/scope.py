"""The config slice a dataset-level task sees: which datasets exist (method, sessions, known
distances) and which validation sets score them. The graph builds it from ``pipeline.yaml``
and puts it in the task's ``params`` (so it is hashed into the fingerprint); tasks never read
the whole config."""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class DatasetView:
    method: str
    sessions: tuple[str, ...]
    distances: tuple[dict, ...] = ()     # [{points: [a, b], value: m}, …]


@dataclass(frozen=True)
class Scope:
    datasets: dict[str, DatasetView] = field(default_factory=dict)
    validation: tuple[str, ...] = ()

    @classmethod
    def from_config(cls, cfg, datasets: list[str] | None = None) -> "Scope":
        """The slice of ``cfg`` that ``datasets`` (all by default) and every validation set
        need; the validation entries that are datasets come along."""
        names = list(cfg.datasets) if datasets is None else list(datasets)
        names += [e for e in cfg.validation if e in cfg.datasets and e not in names]
        views = {n: DatasetView(cfg.datasets[n].method, tuple(cfg.datasets[n].sessions),
                                tuple(d.model_dump() for d in cfg.datasets[n].distances)) for n in names}
        return cls(views, tuple(cfg.validation))

    @classmethod
    def from_params(cls, p: dict) -> "Scope":
        return cls({n: DatasetView(v["method"], tuple(v["sessions"]), tuple(v.get("distances") or ()))
                    for n, v in p["datasets"].items()}, tuple(p["validation"]))

    def to_params(self) -> dict:
        return {"datasets": {n: {"method": v.method, "sessions": list(v.sessions), "distances": list(v.distances)}
                             for n, v in self.datasets.items()},
                "validation": list(self.validation)}

    def validation_sessions(self, entry: str) -> list[str]:
        """The sessions of a validation entry: a dataset's sessions, or the session itself."""
        return list(self.datasets[entry].sessions) if entry in self.datasets else [entry]

    def validation_scope(self) -> "Scope":
        """Only what a validate task needs: the validation sets (the entries that are datasets,
        with their sessions and known distances); the same for every dataset's validation."""
        keep = {e: self.datasets[e] for e in self.validation if e in self.datasets}
        return Scope(keep, self.validation)


@dataclass(frozen=True)
class ReportEnv:
    """What a report function gets: the catalog and the scope of the run."""

    catalog: object
    scope: Scope
