"""``dualbase.yaml``, the configuration of the dual-robot base calibration (docs/dualbase.md):
strict pydantic models (a typo names the key) and :func:`load_config`. Millimetres in the
file, metres from :meth:`FitConfig.settings` on."""
from __future__ import annotations

import math
import typing
from pathlib import Path

import numpy as np

from pydantic import Field, field_validator, model_validator

from cobot_calib.apps.dualbase.calibration import ALL
from cobot_calib.apps.dualbase.multilateration import MM, FitSettings
from cobot_calib.config import Strict, load_yaml


class RobotConfig(Strict):
    """One robot. ``near_mm``: a rough position (e.g. from CAD) of some calibration points in
    this robot's base, millimetres; it picks the side of coplanar or mirror-ambiguous teach
    points (pendant teach points often share one coordinate), see docs/dualbase.md."""

    name: str = Field(min_length=1)
    description: str = ""
    near_mm: dict[typing.Literal["p1", "p2", "p3"],
                  typing.Annotated[list[float], Field(min_length=3, max_length=3)]] = {}

    @field_validator("near_mm")
    @classmethod
    def _finite(cls, near):
        for point, xyz in near.items():
            if not all(math.isfinite(v) for v in xyz):
                raise ValueError(f"near_mm.{point} must be three finite numbers (mm)")
        return near

    def near(self) -> dict[str, np.ndarray]:
        """``near_mm`` in metres: point → (3,)."""
        return {point: np.asarray(xyz, float) * MM for point, xyz in self.near_mm.items()}


class GeometryConfig(Strict):
    """Calibration points in {G} [3.15], millimetres."""

    z1_mm: float
    z2_mm: float
    x3_mm: float

    @model_validator(mode="after")
    def _spans_a_frame(self):
        if self.z1_mm == self.z2_mm:
            raise ValueError("z1_mm and z2_mm must differ (p1 and p2 define the Z axis)")
        if self.x3_mm == 0:
            raise ValueError("x3_mm must not be 0 (p3 must lie off the line p1p2)")
        return self


class FitConfig(Strict):
    noise_mm: float = Field(0.1, gt=0)
    loss: typing.Literal["soft_l1", "huber", "cauchy", "arctan", "linear"] = "soft_l1"
    f_scale: float = Field(3.0, gt=0)
    gross_k: float = Field(5.0, gt=0)
    gross_floor_mm: float = Field(0.5, ge=0)
    coplanar_tol: float = Field(1e-3, gt=0, lt=1)

    def settings(self) -> FitSettings:
        return FitSettings(self.noise_mm * MM, self.loss, self.f_scale, self.gross_k,
                           self.gross_floor_mm * MM, self.coplanar_tol)


class DualbaseConfig(Strict):
    """``dualbase.yaml``: see docs/dualbase.md."""

    table: str | None = None
    robots: list[RobotConfig] = Field(min_length=1)
    geometry: GeometryConfig
    groups: list[str] | None = None
    fit: FitConfig = FitConfig()

    @field_validator("robots")
    @classmethod
    def _unique_names(cls, robots):
        names = [r.name for r in robots]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"robot names must be unique, repeated: {', '.join(dup)}")
        return robots

    @field_validator("groups")
    @classmethod
    def _groups(cls, groups):
        if groups is not None and (len(groups) < 2 or len(set(groups)) != len(groups)):
            raise ValueError("list at least two distinct groups")
        if groups and ALL in groups:
            raise ValueError(f"'{ALL}' is the built-in group of every teach point; do not list it")
        return groups


def load_config(path: str | Path) -> DualbaseConfig:
    """Read and validate ``dualbase.yaml`` (strict pydantic models)."""
    return load_yaml(DualbaseConfig, path, expected="keys robots, geometry (and optionally table, groups, fit)")
