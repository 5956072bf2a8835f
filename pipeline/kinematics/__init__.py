"""Kinematics core: :class:`RobotModel` (data) and free functions over it (pure numpy; the
files that describe robots are read and written by :mod:`pipeline.io.models` / :mod:`pipeline.io.urdf`).

>>> from pipeline.io.models import load_model
>>> from pipeline.kinematics import fk
>>> panda = load_model("panda")
>>> fk(panda, [0, 0, 0, -1.57, 0, 1.57, 0.785]).shape
(1, 4, 4)
"""
from pipeline.kinematics.dh import (convert, dh_from_axes, dh_step, dh_transform, model_from_axes, to_modified,
                                    to_standard)
from pipeline.kinematics.fk import fk, fk_last, frames, joint_axes, tool_points
from pipeline.kinematics.jacobian import frame_jacobian, identification_jacobian, point_jacobian
from pipeline.kinematics.model import RobotModel
from pipeline.kinematics.pose_error import pose_error, pose_errors
from pipeline.kinematics.serial_chain import ChainJoint, model_from_chain

__all__ = [
    "RobotModel", "fk", "fk_last", "frames", "joint_axes", "tool_points", "point_jacobian",
    "frame_jacobian", "identification_jacobian", "convert", "to_modified", "to_standard",
    "dh_from_axes", "dh_step", "dh_transform", "model_from_axes", "ChainJoint", "model_from_chain",
    "pose_error", "pose_errors",
]
