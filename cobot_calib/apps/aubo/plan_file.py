"""The plan file ``configs/plans/*.yaml`` (format in docs/plan.md): the scene, the screws and
their order, the tool, the collision model, the RRT and speed settings, as strict pydantic
models (a typo names the key); and the tool it defines (:func:`tool_rotation`,
:func:`with_tool`). Metres and radians."""
from __future__ import annotations

import math

import numpy as np
from pydantic import Field, field_validator, model_validator
from scipy.spatial.transform import Rotation

from cobot_calib.config import Box, Strict
from cobot_calib.geometry import make_transform
from cobot_calib.kinematics.model import RobotModel

Vec3 = tuple[float, float, float]


class BoxSpec(Box):
    """Axis-aligned box in the robot base frame (m)."""


class SceneSpec(Strict):
    table: BoxSpec
    part: BoxSpec
    obstacles: dict[str, BoxSpec] = Field(default_factory=dict)   # e.g. the mobile platform


class ToolSpec(Strict):
    offset: Vec3 = (0.0, 0.0, 0.0)            # tool tip in the flange frame (m)
    rpy: Vec3 = (math.pi, 0.0, 0.0)           # fixed tool orientation in the base frame (rad, xyz)
    approach_height: float = Field(0.05, ge=0.0)   # tip height above the screw plane while moving


class CollisionSpec(Strict):
    link_radius: float = Field(0.05, gt=0)    # capsule radius of the arm links (m)
    tool_radius: float = Field(0.02, gt=0)    # capsule radius of the tool (m)
    spacing: float = Field(0.02, gt=0)        # sample spacing along each link (m)
    check_step: float = Field(0.01, gt=0)     # joint-space step of path / edge checks (rad)


class RRTSpec(Strict):
    timeout: float = Field(2.0, gt=0)         # s per segment
    range: float | None = Field(None, gt=0)   # RRTConnect step (rad); OMPL default when null


class SpeedSpec(Strict):
    cartesian: float = Field(0.1, gt=0)       # m/s tool speed cap
    joint_fraction: float = Field(0.25, gt=0, le=1)   # fraction of each joint's max velocity
    sample_dt: float = Field(0.01, gt=0)      # s, resampling for the smoothness metrics
    render_dt: float = Field(0.05, gt=0)      # s, frame interval of the .rrd animation


class PlanFile(Strict):
    """``configs/plans/*.yaml`` (docs/plan.md)."""

    description: str | None = None
    scene: SceneSpec
    screws: dict[int, Vec3]
    order: list[int] = Field(min_length=2)
    tool: ToolSpec = Field(default_factory=ToolSpec)
    step: float = Field(0.01, gt=0)
    home: list[float]
    weights: list[float] | None = None
    collision: CollisionSpec = Field(default_factory=CollisionSpec)
    rrt: RRTSpec = Field(default_factory=RRTSpec)
    speed: SpeedSpec = Field(default_factory=SpeedSpec)

    @field_validator("screws")
    @classmethod
    def _one_plane(cls, v):
        z = [p[2] for p in v.values()]
        if not z:
            raise ValueError("at least two screws are needed")
        if max(z) - min(z) > 1e-9:
            raise ValueError(f"screws must lie on one horizontal plane (z from {min(z)} to {max(z)} m)")
        return v

    @model_validator(mode="after")
    def _order_known(self):
        unknown = [k for k in self.order if k not in self.screws]
        if unknown:
            raise ValueError(f"order names unknown screws {unknown}; known: {sorted(self.screws)}")
        if len(set(self.order)) != len(self.order):
            raise ValueError(f"order visits a screw twice: {self.order}")
        if self.weights is not None and any(w <= 0 for w in self.weights):
            raise ValueError("weights must be positive")
        return self


def tool_rotation(spec: ToolSpec) -> np.ndarray:
    """Fixed tool orientation (tool perpendicular to the work surface for rpy = (π, 0, 0))."""
    return Rotation.from_euler("xyz", spec.rpy).as_matrix()


def with_tool(model: RobotModel, spec: ToolSpec) -> RobotModel:
    """The model with the tool tip as tool frame (``T_last_tool`` = translation ``offset``)."""
    T = model.T_last_tool @ make_transform(np.eye(3), np.asarray(spec.offset, float))
    return model.replace(T_last_tool=T, tool_points=T[:3, 3][None])
