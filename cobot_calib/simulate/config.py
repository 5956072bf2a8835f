"""Schema of ``configs/simulation.yaml`` (pydantic v2, unknown keys are errors).

Every knob of the simulated world lives here with its unit; the YAML file documents the
values. ``presets`` are partial overrides merged (deeply) onto the base configuration, e.g.
``small`` (a few seconds, for tests) and ``exact`` (every noise source off, more digits).
"""
from __future__ import annotations

import copy
from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator, model_validator

from cobot_calib.config import Strict, parse, read_yaml
from cobot_calib.errors import InputError

Vec3 = tuple[float, float, float]
Range = tuple[float, float]


def _ordered_range(v: Range) -> Range:
    if v[0] > v[1]:
        raise ValueError(f"range must be [min, max], got {list(v)}")
    return v


class TrueRobot(Strict):
    """Seeded errors of the true robot against the nominal DH table (1σ, Gaussian)."""

    length_sigma: float = Field(0.0005, ge=0)       # m, on every a_i and d_i
    angle_sigma_deg: float = Field(0.05, ge=0)      # deg, on every α_i
    offset_sigma_deg: float = Field(0.05, ge=0)     # deg, joint offsets θ_i
    # joint compliance of the true robot (rad/N·m per joint, q_eff = q + c·τ(q) under the robot
    # config's inertials; METHOD.md §5); None: rigid (the default data)
    compliance: list[float] | None = None

    @field_validator("compliance")
    @classmethod
    def _nonnegative(cls, v):
        if v is not None and any(not (c >= 0) for c in v):
            raise ValueError(f"compliance: every c_i must be ≥ 0 (rad/N·m), got {v}")
        return v


class Tool(Strict):
    body_name: str = "Tool"
    markers: list[Vec3] = Field(min_length=3)       # m, nominal marker centres, flange frame
    marker_sigma: float = Field(0.0003, ge=0)       # m, true layout error per coordinate
    ball: Vec3                                      # m, nominal ball centre, flange frame
    ball_sigma: float = Field(0.0003, ge=0)         # m, true ball error per coordinate
    create_configuration: list[float]               # rad, arm pose when the rigid body was made


class WorldPose(Strict):
    """Static pose of the robot base in the mocap world (before sway)."""

    position: Vec3                                  # m, world coordinates (Y-up: y = height)
    yaw_deg: float = 0.0                            # about the world up axis
    tilt_deg: Vec3 = (0.0, 0.0, 0.0)                # small floor tilt, rotation vector in deg
    relocate_position_sigma: float = Field(0.0, ge=0)   # m, per session, horizontal
    relocate_yaw_sigma_deg: float = Field(0.0, ge=0)    # deg, per session


class Base(Strict):
    body_name: str = "Base"
    plate_markers: dict[str, tuple[float, float]]   # M1, M2, M5, M6: (x, y) m in the base plane
    hole_spacing: float = Field(gt=0)               # m, distance M3–M4 (precision holes, along y0)
    b: float                                        # m, true base-origin offset from the holes along x0
    world: WorldPose

    @field_validator("plate_markers")
    @classmethod
    def _four(cls, v):
        if sorted(v) != ["M1", "M2", "M5", "M6"]:
            raise ValueError(f"plate_markers must be exactly M1, M2, M5, M6; got {sorted(v)}")
        return v


class Sway(Strict):
    """Base sway [METHOD §2]: tilt = compliance · gravity moment, through a damped
    suspension resonance, plus a slow random drift."""

    enabled: bool = True
    link_masses: list[float] = Field(min_length=1)  # kg, lumped at the DH frame origins 1..n
    tool_mass: float = Field(0.8, ge=0)             # kg, at the flange
    compliance_deg_per_Nm: float = Field(6e-4, ge=0)
    pivot_depth: float = Field(0.4, ge=0)           # m, tilt pivot below the base origin
    natural_frequency_hz: float = Field(2.5, gt=0)
    damping_ratio: float = Field(0.15, gt=0)
    drift_position_sigma: float = Field(3e-5, ge=0)     # m
    drift_angle_sigma_deg: float = Field(0.003, ge=0)   # deg
    drift_time_constant_s: float = Field(20.0, gt=0)


class Occlusion(Strict):
    tool_rate: float = Field(0.05, ge=0)            # gaps per marker per second
    base_rate: float = Field(0.01, ge=0)
    mean_duration_s: float = Field(0.25, gt=0)      # exponential gap length
    # the arm (or a person) hiding part of the base plate: events per second in which
    # ``base_block_markers`` of M1–M6 (drawn at random) vanish together for an exponential
    # time of mean ``base_block_duration_s`` (0 = off, the default recordings)
    base_block_rate: float = Field(0.0, ge=0)
    base_block_markers: int = Field(2, ge=1, le=6)
    base_block_duration_s: float = Field(0.5, gt=0)


class Mocap(Strict):
    """OptiTrack Motive take and its CSV export (format 1.23)."""

    rate: float = Field(240.0, gt=0)                # Hz
    up_axis: Literal["y", "z"] = "y"
    length_units: Literal["Meters", "Centimeters", "Millimeters"] = "Millimeters"
    decimals: int = Field(6, ge=1, le=12)           # Motive writes 6
    float32: bool = True                            # Motive stores single precision
    quality_statistics: bool = True                 # Mean Marker Error / Marker Quality columns
    line_ending: Literal["crlf", "lf"] = "crlf"
    noise_sigma: float = Field(1e-4, ge=0)          # m, per coordinate per sample
    occlusion: Occlusion = Field(default_factory=Occlusion)
    spike_rate: float = Field(0.005, ge=0)          # per labelled marker per second
    spike_magnitude: Range = (0.002, 0.02)          # m
    swap_rate: float = Field(0.005, ge=0)           # label swaps per rigid body per second
    swap_duration_s: Range = (0.05, 0.5)
    unlabeled_probability: float = Field(0.2, ge=0, le=1)   # a gap shows the marker as Unlabeled
    stray_markers: int = Field(2, ge=0)             # reflections (Unlabeled) per take
    stray_duration_s: Range = (0.5, 5.0)
    pre_roll_s: float = Field(2.0, ge=0)            # static time before / after the motion
    post_roll_s: float = Field(1.0, ge=0)
    capture_start: str = "2024-05-14 14:31:07.250"  # local time of the first take

    _r1 = field_validator("spike_magnitude", "swap_duration_s", "stray_duration_s")(
        classmethod(lambda cls, v: _ordered_range(v)))


class RobotLog(Strict):
    """Robot joint log: robot clock ``t_robot = offset + (1 + drift) · t_mocap``."""

    rate: float = Field(1000.0, gt=0)               # Hz on the robot clock
    encoder_noise_rad: float = Field(5e-6, ge=0)
    dropped_per_minute: float = Field(3.0, ge=0)    # events (bursts of 1–3 samples)
    offset_s: Range = (2.0, 8.0)                    # s, uniform (robot clock ahead)
    drift_ppm: Range = (10.0, 50.0)                 # |drift| uniform, random sign
    start_lead_s: Range = (0.3, 1.5)                # log starts before the mocap take
    decimals: int = Field(8, ge=3, le=17)           # rad digits in the CSV
    formats: list[Literal["csv", "mcap"]] = Field(default_factory=lambda: ["csv"], min_length=1)
    topic: str = "/joint_states"

    _r = field_validator("offset_s", "drift_ppm", "start_lead_s")(
        classmethod(lambda cls, v: _ordered_range(v)))


class Circles(Strict):
    """C-trajectory: one joint at a time at ``speed_fraction`` of its maximum speed."""

    enabled: bool = True
    joints: list[int] = Field(default_factory=lambda: [1, 2, 3, 4, 5, 6, 7])   # 1-based
    home: list[float]                               # rad, the configuration the others hold
    speed_fraction: float = Field(0.1, gt=0, le=1)
    range_fraction: float = Field(0.9, gt=0, le=1)  # of each joint's range, centred
    ramp_s: float = Field(1.0, gt=0)
    transfer_speed_fraction: float = Field(0.8, gt=0, le=1)
    pause_s: float = Field(0.5, ge=0)


class Random(Strict):
    """R-trajectory: random configurations with stops."""

    enabled: bool = True
    count: int = Field(80, ge=1)
    speed_fraction: float = Field(0.6, gt=0, le=1)
    stop_s: float = Field(1.0, ge=0)
    margin_fraction: float = Field(0.08, ge=0, lt=0.5)   # of each range, kept from the limits
    min_height: float = Field(0.10, ge=-1)          # m, tool point above the base plane
    min_radius: float = Field(0.30, ge=0)           # m, tool point from the joint-1 axis


class Grid(Strict):
    """G-trajectory: Cartesian grid of tool points, reached by DLS IK (nominal model)."""

    enabled: bool = True
    x: list[float] = Field(min_length=1)            # m, base frame
    y: list[float] = Field(min_length=1)
    z: list[float] = Field(min_length=1)
    limit: int | None = Field(None, ge=1)           # use only the first points (small runs)
    speed_fraction: float = Field(0.5, gt=0, le=1)
    stop_s: float = Field(1.0, ge=0)


class Sphere(Strict):
    """Sphere sessions: ball in a socket, null-space self-motion [3.18]."""

    enabled: bool = True
    points: dict[str, Vec3] = Field(min_length=1)   # m, true socket centres, base frame
    repetitions: int = Field(5, ge=1)
    duration_s: float = Field(60.0, gt=0)
    redraw_s: float = Field(2.0, gt=0)              # random joint velocity redrawn every …
    blend_s: float = Field(0.5, ge=0)               # smooth change between draws
    speed_rad_s: float = Field(0.7, gt=0)           # largest joint speed of the self-motion
    integration_rate: float = Field(200.0, gt=0)    # Hz; interpolated to the robot rate
    limit_margin_fraction: float = Field(0.08, ge=0, lt=0.5)
    socket_play_sigma: float = Field(3e-4, ge=0)    # m per axis, ball-in-socket play
    socket_play_time_constant_s: float = Field(0.5, gt=0)
    start_spread_rad: float = Field(0.6, ge=0)      # random start around the seed pose
    seed_configuration: list[float]                 # rad, IK start for the socket poses

    @model_validator(mode="after")
    def _blend(self):
        if self.blend_s > self.redraw_s:
            raise ValueError(f"blend_s ({self.blend_s}) must not exceed redraw_s ({self.redraw_s})")
        return self


class SimulationConfig(Strict):
    seed: int = 0
    robot: str = "panda"
    workers: int = Field(2, ge=1)                   # processes writing sessions in parallel
    true_robot: TrueRobot = Field(default_factory=TrueRobot)
    tool: Tool
    base: Base
    sway: Sway
    mocap: Mocap = Field(default_factory=Mocap)
    robot_log: RobotLog = Field(default_factory=RobotLog)
    circles: Circles
    random: Random = Field(default_factory=Random)
    grid: Grid
    sphere: Sphere

    @model_validator(mode="after")
    def _sizes(self):
        n = len(self.sway.link_masses)
        for key, vec in (("tool.create_configuration", self.tool.create_configuration),
                         ("circles.home", self.circles.home),
                         ("sphere.seed_configuration", self.sphere.seed_configuration)):
            if len(vec) != n:
                raise ValueError(f"{key}: expected {n} joint values (one per link mass), got {len(vec)}")
        if self.true_robot.compliance is not None and len(self.true_robot.compliance) != n:
            raise ValueError(f"true_robot.compliance: expected {n} values (one per joint), "
                             f"got {len(self.true_robot.compliance)}")
        bad = [j for j in self.circles.joints if not 1 <= j <= n]
        if bad:
            raise ValueError(f"circles.joints: joint numbers must be 1..{n}, got {bad}")
        return self


class SimulationFile(SimulationConfig):
    presets: dict[str, dict] = Field(default_factory=dict)


def deep_merge(base: dict, override: dict) -> dict:
    """``override`` merged into a copy of ``base`` (nested mappings merged, the rest replaced)."""
    out = copy.deepcopy(base)
    for key, val in override.items():
        if isinstance(val, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], val)
        else:
            out[key] = copy.deepcopy(val)
    return out


def load_simulation_config(path: str | Path, presets: list[str] | tuple[str, ...] = (),
                           seed: int | None = None) -> SimulationConfig:
    """Read and validate the simulation config, apply ``presets`` in order, override ``seed``."""
    path = Path(path)
    data = read_yaml(path)
    spec = parse(SimulationFile, data, path)        # the file itself must be valid
    merged = {k: v for k, v in data.items() if k != "presets"}
    for name, override in spec.presets.items():     # every preset must be valid, used or not
        parse(SimulationConfig, deep_merge(merged, override), f"{path} (preset '{name}')")
    for name in presets:
        if name not in spec.presets:
            raise InputError(f"unknown preset '{name}'", file=path, key="presets",
                             expected=f"one of: {', '.join(sorted(spec.presets)) or 'none defined'}")
        merged = deep_merge(merged, spec.presets[name])
    if seed is not None:
        merged["seed"] = int(seed)
    where = f"{path} (with presets {', '.join(presets)})" if presets else path
    return parse(SimulationConfig, merged, where)
