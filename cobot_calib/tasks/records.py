"""The one record of an identified model that every consumer reads: the identify task builds it,
validation, the summary, the Rerun recording and ``pipeline evaluate`` read it (DESIGN.md §6).

It travels between tasks as a plain dict (the task payload is JSON in the manifest); everything
that reads it goes through :meth:`ModelRecord.from_dict`, so a field is named, typed and
defaulted in exactly one place. Read-only mapping access (``record["rank"]``,
``record.get("fixed")``) is kept for the report code that formats fields generically.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path


@dataclass(frozen=True)
class ModelRecord:
    """One identified (or the nominal) model of a dataset and what was learned about it.

    ``frame``: where the model's predictions live — ``base`` (marker base frame), ``world``
    (a static table's world frame), ``socket`` (closed chain: only relative positions) or
    ``nominal`` (the robot config, registered on each validation set). ``tool_nominal``: the
    nominal tool points it was calibrated with (another tool gets its offset fitted on
    validation). ``align``: the dataset's ``validation_align`` option."""

    label: str
    model_yaml: str | None = None
    model_urdf: str | None = None
    frame: str = "base"
    method: str = ""
    samples: int = 0
    samples_available: int = 0
    rms: float = math.nan
    rms_start: float = math.nan
    trusted: bool = True
    warnings: tuple[str, ...] = ()
    rank: int | None = None
    condition_number: float = math.nan
    fixed: dict = field(default_factory=dict)
    free: tuple[str, ...] = ()
    correlation: tuple = ()
    seconds: float = 0.0
    sockets: tuple | None = None
    socket_names: tuple[str, ...] = ()
    tool_nominal: tuple | None = None
    align: str = "auto"
    prior: dict | None = None
    workspace_sigma: float = math.nan
    workspace_correction: float = math.nan
    axes: tuple = ()
    start_from: str = "given"                   # identify's start: "given" or found from the data
    compliance: list | None = None              # (n,) joint compliances, rad/N·m (compliance: / select: cv)
    compliance_std: list | None = None          # their 1σ (None: not estimated)
    selection: dict | None = None               # select: cv — candidates, CV RMS per fold, the winner and why
    joint_range: tuple | None = None            # (n, 2) per joint the training configurations' min, max (rad | m)
    free_std: tuple = ()                        # 1σ of each free parameter (order of free / correlation)

    # -- conversions ---------------------------------------------------------------------
    @classmethod
    def from_dict(cls, d: dict | "ModelRecord") -> "ModelRecord":
        if isinstance(d, ModelRecord):
            return d
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"model record: unknown fields {sorted(unknown)}")
        kw = {}
        for k, v in d.items():
            if k in ("warnings", "free", "socket_names", "free_std") and v is not None:
                v = tuple(v)
            elif k in ("correlation", "axes") and v is not None:
                v = tuple(map(tuple, v)) if k == "correlation" else tuple(v)
            elif k in ("sockets", "tool_nominal", "joint_range") and v is not None:
                v = tuple(tuple(r) for r in v)
            kw[k] = v
        return cls(**kw)

    def to_dict(self) -> dict:
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, tuple):
                v = [list(r) if isinstance(r, tuple) else r for r in v]
            out[f.name] = v
        return out

    @classmethod
    def from_model_file(cls, path: str | Path, label: str | None = None) -> "ModelRecord":
        """The record of a model on disk: ``model.yaml``'s ``source`` block (written by the
        identify task) or, for a robot config, a nominal record."""
        import yaml

        path = Path(path)
        meta = yaml.safe_load(path.read_text()) if path.suffix in (".yaml", ".yml") and path.exists() else {}
        src = (meta or {}).get("source") or {}
        return cls(label=label or str(src.get("model", path.stem)), model_yaml=str(path),
                   frame=str(src.get("frame", "base")), method=str(src.get("method", "")),
                   tool_nominal=None if src.get("tool_nominal") is None
                   else tuple(tuple(r) for r in src["tool_nominal"]),
                   trusted=bool(src.get("trusted", True)), warnings=tuple(src.get("warnings") or ()),
                   joint_range=None if not src.get("joint_range") else
                   tuple(zip(src["joint_range"]["min"], src["joint_range"]["max"])),
                   **_covariance_fields(src.get("covariance")))

    # -- read-only mapping access for generic formatting ----------------------------------
    def __getitem__(self, key: str):
        try:
            return getattr(self, key)
        except AttributeError:
            raise KeyError(key) from None

    def get(self, key: str, default=None):
        return getattr(self, key, default)

    def replace(self, **kw) -> "ModelRecord":
        return dataclasses.replace(self, **kw)


def _covariance_fields(cov: dict | None) -> dict:
    """``free``, ``free_std``, ``correlation`` of a record from model.yaml's ``source.covariance``."""
    if not cov or not cov.get("parameters"):
        return {}
    return {"free": tuple(cov["parameters"]),
            "free_std": tuple(math.nan if v is None else float(v) for v in cov["std"]),
            "correlation": tuple(tuple(float(x) for x in row) for row in cov["correlation"])}


NOMINAL = ModelRecord(label="nominal", frame="nominal", method="nominal")


def records(models: list) -> list[ModelRecord]:
    """A payload's ``models`` list as records."""
    return [ModelRecord.from_dict(m) for m in models or []]
