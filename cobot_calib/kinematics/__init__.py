"""Kinematics core: :class:`RobotModel` (data) and free functions over it (pure numpy; the
files that describe robots are read and written by :mod:`cobot_calib.io.models` / :mod:`cobot_calib.io.urdf`).

>>> from cobot_calib.io.models import load_model
>>> from cobot_calib.kinematics import fk
>>> panda = load_model("panda")
>>> fk(panda, [0, 0, 0, -1.57, 0, 1.57, 0.785]).shape
(1, 4, 4)
"""
from cobot_calib.kinematics.dh import (convert, dh_from_axes, dh_step, dh_transform, model_from_axes, to_modified,
                                    to_standard)
from cobot_calib.kinematics.fk import fk, fk_last, frames, joint_axes, tool_points
from cobot_calib.kinematics.jacobian import frame_jacobian, identification_jacobian, point_jacobian
from cobot_calib.kinematics.model import RobotModel
from cobot_calib.kinematics.pose_error import pose_error, pose_errors
from cobot_calib.kinematics.serial_chain import ChainJoint, model_from_chain

__all__ = [
    "RobotModel", "fk", "fk_last", "frames", "joint_axes", "tool_points", "point_jacobian",
    "frame_jacobian", "identification_jacobian", "convert", "to_modified", "to_standard",
    "dh_from_axes", "dh_step", "dh_transform", "model_from_axes", "ChainJoint", "model_from_chain",
    "pose_error", "pose_errors",
]
