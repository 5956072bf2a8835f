"""The simulated world: true robot, tools, base plate, base pose in the mocap world, sway.

Pure functions of the configuration and a seeded ``numpy.random.Generator``; no I/O.

Frames (DESIGN.md §3): ``base`` = DH frame 0 of the robot (Z up), ``flange`` = DH frame n,
``world`` = the OptiTrack world (Y up by default), ``body`` = a Motive rigid body.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import bilinear, lfilter, lfilter_zi
from scipy.spatial.transform import Rotation

from cobot_calib.geometry import invert_transform, make_transform, transform_points
from cobot_calib.kinematics import RobotModel, frames, fk_last
from cobot_calib.simulate.config import SimulationConfig, Sway

GRAVITY = 9.81
#: base frame (Z up) → world frame with Y up: x → x, y → −z, z → y
R_YUP_FROM_ZUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
BASE_MARKERS = ("M1", "M2", "M3", "M4", "M5", "M6")


@dataclass(frozen=True)
class RigidBody:
    """A Motive rigid body: ``layout`` (k, 3) marker positions in its own frame, and the
    constant pose ``T_parent_body`` of that frame on the link it is fixed to."""

    name: str
    marker_names: tuple[str, ...]
    layout: np.ndarray
    T_parent_body: np.ndarray


@dataclass(frozen=True)
class World:
    """Everything that is true and constant across the sessions of one simulation."""

    nominal: RobotModel                 # the robot's published model (tool point = flange)
    true: RobotModel                    # nominal + seeded DH errors
    tool_markers_nominal: np.ndarray    # (k, 3) flange frame
    tool_markers_true: np.ndarray       # (k, 3) flange frame
    pivot_nominal: np.ndarray           # (3,) nominal rigid-body origin (marker centroid), flange
    pivot_true: np.ndarray              # (3,)
    ball_nominal: np.ndarray            # (3,) flange frame
    ball_true: np.ndarray               # (3,)
    base_markers: np.ndarray            # (6, 3) M1..M6 in the base frame
    b: float                            # base-origin offset from the holes along x0 [3.3]
    sockets: dict[str, np.ndarray]      # socket centres, base frame
    tool_body: RigidBody
    base_body: RigidBody
    T_world_base_nominal: np.ndarray    # (4, 4) the robot's static place in the world

    @property
    def socket_distances(self) -> dict[tuple[str, str], float]:
        names = sorted(self.sockets)
        return {(a, c): float(np.linalg.norm(self.sockets[a] - self.sockets[c]))
                for i, a in enumerate(names) for c in names[i + 1:]}


def true_robot(nominal: RobotModel, cfg: SimulationConfig, rng: np.random.Generator) -> RobotModel:
    """Nominal DH table plus Gaussian errors: a, d (m), α, θ (joint offsets)."""
    n = nominal.n_joints
    e = cfg.true_robot
    da, dd = rng.normal(0.0, e.length_sigma, (2, n))
    dalpha = np.deg2rad(rng.normal(0.0, e.angle_sigma_deg, n))
    dtheta = np.deg2rad(rng.normal(0.0, e.offset_sigma_deg, n))
    true = nominal.replace(a=nominal.a + da, d=nominal.d + dd, alpha=nominal.alpha + dalpha,
                           theta=nominal.theta + dtheta)
    if e.compliance is not None:            # a compliant truth: the logs read commanded_joints
        true = true.replace(compliance=np.asarray(e.compliance, float))
    return true


def base_marker_layout(cfg: SimulationConfig) -> np.ndarray:
    """M1..M6 in the base frame [3.1–3.3]: M1, M2, M5, M6 in the base plane z = 0; M3, M4 in
    the precision holes on a line parallel to y0, their midpoint at −b·x0 (so that
    ``p0 = mid + b·x0`` is the base origin)."""
    pm = cfg.base.plate_markers
    half = 0.5 * cfg.base.hole_spacing
    pts = {k: (x, y, 0.0) for k, (x, y) in pm.items()}
    pts["M3"] = (-cfg.base.b, -half, 0.0)
    pts["M4"] = (-cfg.base.b, half, 0.0)
    return np.array([pts[k] for k in BASE_MARKERS], dtype=float)


def world_rotation(up_axis: str) -> np.ndarray:
    """Rotation taking the robot's Z-up axes into the mocap world's axes."""
    return R_YUP_FROM_ZUP if up_axis == "y" else np.eye(3)


def static_base_pose(cfg: SimulationConfig, rng: np.random.Generator | None = None) -> np.ndarray:
    """``T_world_base`` on the floor: up-axis permutation, yaw about the up axis, a small
    floor tilt; with ``rng`` also a random relocation (the platform moved between takes)."""
    w = cfg.base.world
    yaw = np.deg2rad(w.yaw_deg)
    shift = np.zeros(3)
    if rng is not None:
        yaw += np.deg2rad(rng.normal(0.0, w.relocate_yaw_sigma_deg))
        shift[:2] = rng.normal(0.0, w.relocate_position_sigma, 2)   # base-frame horizontal
    R_up = world_rotation(cfg.mocap.up_axis)
    R_tilt = Rotation.from_rotvec(np.deg2rad(w.tilt_deg)).as_matrix()
    R = R_up @ R_tilt @ Rotation.from_euler("z", yaw).as_matrix()
    return make_transform(R, np.asarray(w.position, float) + R_up @ shift)


def _rigid_body(name: str, marker_names, points_parent: np.ndarray, R_world_parent: np.ndarray) -> RigidBody:
    """Motive's default rigid body: origin at the marker centroid, axes aligned with the world
    at the moment of creation."""
    pivot = points_parent.mean(axis=0)
    T_parent_body = make_transform(R_world_parent.T, pivot)
    layout = transform_points(invert_transform(T_parent_body), points_parent)
    return RigidBody(name, tuple(marker_names), layout, T_parent_body)


def build_world(nominal: RobotModel, cfg: SimulationConfig, rng: np.random.Generator) -> World:
    """Draw the true robot, tool and ball errors; lay out the base plate and the sockets."""
    true = true_robot(nominal, cfg, rng)
    t_nom = np.asarray(cfg.tool.markers, float)
    t_true = t_nom + rng.normal(0.0, cfg.tool.marker_sigma, t_nom.shape)
    ball_nom = np.asarray(cfg.tool.ball, float)
    ball_true = ball_nom + rng.normal(0.0, cfg.tool.ball_sigma, 3)
    base_pts = base_marker_layout(cfg)
    T0 = static_base_pose(cfg)
    T_flange = T0 @ fk_last(true, np.asarray(cfg.tool.create_configuration))[0]
    k = len(t_nom)
    tool_body = _rigid_body(cfg.tool.body_name, [f"{cfg.tool.body_name}:Marker{i + 1}" for i in range(k)],
                            t_true, T_flange[:3, :3])
    base_body = _rigid_body(cfg.base.body_name, [f"{cfg.base.body_name}:Marker{i + 1}" for i in range(6)],
                            base_pts, T0[:3, :3])
    sockets = {name: np.asarray(p, float) for name, p in cfg.sphere.points.items()}
    return World(nominal=nominal, true=true, tool_markers_nominal=t_nom, tool_markers_true=t_true,
                 pivot_nominal=t_nom.mean(axis=0), pivot_true=t_true.mean(axis=0),
                 ball_nominal=ball_nom, ball_true=ball_true, base_markers=base_pts, b=cfg.base.b,
                 sockets=sockets, tool_body=tool_body, base_body=base_body, T_world_base_nominal=T0)


# --------------------------------------------------------------------------- sway
def gravity_moment(model: RobotModel, q: np.ndarray, masses, tool_mass: float) -> np.ndarray:
    """``(N, 3)`` moment of the arm's weight about the base origin, base frame (N·m).

    Link masses are lumped at the DH frame origins 1..n, the tool at the flange:
    ``M = Σ m_i · o_i × g`` with ``g = (0, 0, −9.81)``.
    """
    fr = frames(model.replace(T_world_base=np.eye(4)), q)
    m = np.array(masses, float)
    m[-1] += tool_mass
    weighted = np.einsum("k,knj->nj", m, fr.o[1:])          # Σ m_i o_i, (N, 3)
    return np.cross(weighted, np.array([0.0, 0.0, -GRAVITY]))


def smooth_noise(rng: np.random.Generator, n: int, dim: int, rate: float, tau: float) -> np.ndarray:
    """``(n, dim)`` stationary Gauss–Markov noise, unit variance, correlation time ``tau``:
    ``y_k = a y_{k-1} + sqrt(1 − a²) e_k`` with ``a = exp(−1 / (rate · tau))``."""
    a = np.exp(-1.0 / (rate * tau))
    e = rng.normal(0.0, 1.0, (n, dim))
    y0 = rng.normal(0.0, 1.0, (1, dim))
    return lfilter([np.sqrt(1 - a * a)], [1.0, -a], e, axis=0, zi=a * y0)[0]


def _resonance(x: np.ndarray, rate: float, f_n: float, zeta: float) -> np.ndarray:
    """Unit-gain second-order response ``ω² / (s² + 2ζωs + ω²)`` along axis 0 (bilinear)."""
    w = 2 * np.pi * f_n
    b, a = bilinear([w * w], [1.0, 2 * zeta * w, w * w], fs=rate)
    zi = lfilter_zi(b, a)
    return lfilter(b, a, x, axis=0, zi=zi[:, None] * x[:1])[0]


def sway_motion(model: RobotModel, q: np.ndarray, rate: float, cfg: Sway,
                rng: np.random.Generator) -> np.ndarray:
    """``(N, 4, 4)`` sway ``T_base0_base(t)`` of the platform, sampled at ``rate``.

    Tilt (rotation vector) = compliance · gravity moment [METHOD §2], passed through the
    suspension resonance (so fast moves of the heavy lower links make it ring), about a pivot
    ``pivot_depth`` below the base origin, plus a slow random drift of position and angle.
    """
    N = len(q)
    if not cfg.enabled:
        return np.broadcast_to(np.eye(4), (N, 4, 4)).copy()
    M = gravity_moment(model, q, cfg.link_masses, cfg.tool_mass)
    M[:, 2] = 0.0
    phi = np.deg2rad(cfg.compliance_deg_per_Nm) * M
    phi = _resonance(phi, rate, cfg.natural_frequency_hz, cfg.damping_ratio)
    drift_a = smooth_noise(rng, N, 3, rate, cfg.drift_time_constant_s)
    drift_p = smooth_noise(rng, N, 3, rate, cfg.drift_time_constant_s)
    phi = phi + np.deg2rad(cfg.drift_angle_sigma_deg) * drift_a
    R = Rotation.from_rotvec(phi).as_matrix()
    pivot = np.array([0.0, 0.0, -cfg.pivot_depth])
    t = pivot - np.einsum("nij,j->ni", R, pivot) + cfg.drift_position_sigma * drift_p
    return make_transform(R, t)
