"""Collision model of the planning scene (METHOD.md §8): axis-aligned boxes, and the arm as
capsules between consecutive joint origins plus the tool, sampled as points and tested against
the boxes inflated by the capsule radius. Vectorised over configurations; metres."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cobot_calib.apps.aubo.plan_file import CollisionSpec, SceneSpec
from cobot_calib.kinematics import frames
from cobot_calib.kinematics.fk import fk
from cobot_calib.kinematics.model import RobotModel


@dataclass(frozen=True)
class Scene:
    """Axis-aligned boxes ``lo``, ``hi`` ``(B, 3)`` with ``names``."""

    names: tuple[str, ...]
    lo: np.ndarray
    hi: np.ndarray

    @classmethod
    def from_spec(cls, spec: SceneSpec) -> "Scene":
        boxes = {"table": spec.table, "part": spec.part, **spec.obstacles}
        return cls(tuple(boxes), np.array([b.min for b in boxes.values()], float),
                   np.array([b.max for b in boxes.values()], float))


@dataclass(frozen=True)
class LinkSamples:
    """Points sampled on the link segments: segment ``k`` joins chain point ``k`` and ``k+1``
    (chain points: joint origins o_1 … o_6 and the tool tip), at fractions ``frac``."""

    seg: np.ndarray
    frac: np.ndarray
    radius: np.ndarray


def link_samples(model: RobotModel, spec: CollisionSpec) -> LinkSamples:
    """Sample fractions along each link; link lengths are configuration-independent."""
    chain = chain_points(model, np.zeros((1, model.n_joints)))[0]
    seg, frac, rad = [], [], []
    for k in range(len(chain) - 1):
        length = float(np.linalg.norm(chain[k + 1] - chain[k]))
        m = max(2, int(math.ceil(length / spec.spacing)) + 1)
        r = spec.tool_radius if k == len(chain) - 2 else spec.link_radius
        seg += [k] * m
        frac += list(np.linspace(0.0, 1.0, m))
        rad += [r] * m
    return LinkSamples(np.array(seg), np.array(frac), np.array(rad))


def chain_points(model: RobotModel, q) -> np.ndarray:
    """``(N, 7, 3)``: joint origins o_1 … o_6 and the tool tip (the robot skeleton; the fixed
    base column o_0 → o_1 is left out)."""
    fr = frames(model, q)
    tip = fk(model, q)[:, :3, 3]
    return np.concatenate([np.swapaxes(fr.o[1:], 0, 1), tip[:, None]], axis=1)


def robot_points(model: RobotModel, q, samples: LinkSamples) -> np.ndarray:
    """``(N, P, 3)`` points sampled on the link segments."""
    c = chain_points(model, q)
    a, b = c[:, samples.seg], c[:, samples.seg + 1]
    return a + samples.frac[None, :, None] * (b - a)


def in_collision(model: RobotModel, q, scene: Scene, samples: LinkSamples) -> np.ndarray:
    """``(N,)``: any link capsule touches a scene box. Each sampled point is tested against
    the box inflated by the capsule radius (conservative at box edges; spacing ≤ radius keeps
    the samples dense enough). Self-collisions are not modelled."""
    p = robot_points(model, q, samples)[:, :, None, :]                    # (N, P, 1, 3)
    r = samples.radius[None, :, None, None]
    inside = (p >= scene.lo - r) & (p <= scene.hi + r)                    # (N, P, B, 3)
    return inside.all(axis=-1).any(axis=(1, 2))
