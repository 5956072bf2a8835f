"""``design.yaml``, the configuration of ``pipeline design`` (docs/design.md): strict pydantic
models (a typo names the key) and :func:`load_config`. Metres and radians, base frame."""
from __future__ import annotations

import typing
from pathlib import Path

from pydantic import Field, model_validator

from cobot_calib.config import Box, Strict, load_yaml

Vec3 = tuple[float, float, float]


class Volume(Box):
    """The camera volume: an axis-aligned box in the robot's base frame (m)."""


class Coverage(Strict):
    threshold: float | None = Field(None, gt=0, le=1)   # None: pipeline check's COVERAGE_THRESHOLD
    enforce: bool = False                               # exchange configurations until it is met


class TrajectoryConfig(Strict):
    speed_fraction: float = Field(0.2, gt=0, le=1)      # of the robot's max joint velocities
    stop_s: float = Field(1.0, ge=0)                    # hold at each configuration
    rate_hz: float = Field(100.0, gt=0)                 # sample rate of trajectory.csv
    start: list[float] | None = None                    # start configuration (rad); socket: nearest design point


class DesignConfig(Strict):
    """``design.yaml``: see docs/design.md."""

    robot: str = "panda"
    kind: typing.Literal["mocap", "socket"]
    n: int = Field(gt=0)                                # configurations to measure
    candidates: int = Field(2000, gt=0)                 # random candidates to choose from
    seed: int = 0
    tool: list[Vec3] | None = None                      # tool points (m, last joint frame); default the robot's
    socket: Vec3 | None = None                          # kind socket: the ball centre P (m, base frame)
    camera_volume: Volume | None = None                 # kind mocap
    floor_z: float | None = 0.0                         # kind mocap: links and tool above this (m)
    margin_fraction: float = Field(0.02, ge=0, lt=0.5)  # candidates keep this share of each range from the limits
    max_passes: int = Field(10, ge=0)
    coverage: Coverage = Coverage()
    trajectory: TrajectoryConfig = TrajectoryConfig()

    @model_validator(mode="after")
    def _kind(self):
        if self.kind == "socket" and self.socket is None:
            raise ValueError("kind socket needs 'socket: [x, y, z]' (m, base frame)")
        if self.kind == "mocap" and self.camera_volume is None:
            raise ValueError("kind mocap needs 'camera_volume: {min: [x, y, z], max: [x, y, z]}' (m, base frame)")
        if self.kind == "socket" and self.tool is not None and len(self.tool) != 1:
            raise ValueError("kind socket: give exactly one tool point (the ball centre)")
        if self.candidates < self.n:
            raise ValueError(f"candidates ({self.candidates}) must be at least n ({self.n})")
        return self


def load_config(path: str | Path) -> DesignConfig:
    """Read and validate ``design.yaml`` (strict pydantic models)."""
    return load_yaml(DesignConfig, path, expected="keys robot, kind, n (and socket or camera_volume)")
