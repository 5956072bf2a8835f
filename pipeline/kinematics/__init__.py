"""Kinematics core: :class:`RobotModel` (data) and free functions over it.

>>> from pipeline.kinematics import load_model, fk
>>> panda = load_model("panda")
>>> fk(panda, [0, 0, 0, -1.57, 0, 1.57, 0.785]).shape
(1, 4, 4)
"""
from pipeline.kinematics.dh import convert, dh_from_axes, dh_transform, model_from_axes, to_modified, to_standard
from pipeline.kinematics.fk import fk, fk_last, frames, joint_axes, tool_points
from pipeline.kinematics.jacobian import frame_jacobian, identification_jacobian, point_jacobian
from pipeline.kinematics.model import RobotModel
from pipeline.kinematics.model_io import export_model, load_model, model_to_dict, write_model_yaml
from pipeline.kinematics.urdf import model_from_urdf, to_urdf

__all__ = [
    "RobotModel", "fk", "fk_last", "frames", "joint_axes", "tool_points", "point_jacobian",
    "frame_jacobian", "identification_jacobian", "convert", "to_modified", "to_standard",
    "dh_from_axes", "dh_transform", "model_from_axes", "model_from_urdf", "to_urdf",
    "load_model", "model_to_dict", "write_model_yaml", "export_model",
]
