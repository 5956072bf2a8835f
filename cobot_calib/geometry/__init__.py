"""Geometry core: vectors, planes, circles, lines, rotations, transforms and rigid fits.

Pure numpy/scipy functions (arrays in, arrays out, SI units). Equation numbers refer to
``METHOD.md`` (the thesis's numbering). Every public name of the submodules is re-exported here:
``from cobot_calib.geometry import fit_circle, wrap_angle, …``.

- :mod:`~cobot_calib.geometry.vectors` — ``unit``, ``skew``, ``orthonormal_basis``, ``lstsq``
- :mod:`~cobot_calib.geometry.planes` — ``Plane``, ``fit_plane``, batched ``fit_planes`` [2.6–2.12]
- :mod:`~cobot_calib.geometry.circles` — ``Circle``, ``fit_circle`` (METHOD.md §4)
- :mod:`~cobot_calib.geometry.lines` — ``closest_points_of_lines``, ``common_normal``
- :mod:`~cobot_calib.geometry.rotations` — ``rodrigues`` / ``rotate_about_axis``, ``rotation_aligning`` [3.5], quaternions,
  ``rotation_log`` / ``rotation_angle``, ZYX Euler angles [4.8–4.10], ``wrap_angle`` ([−π, π))
- :mod:`~cobot_calib.geometry.transforms` — ``make_transform``, ``invert_transform``, ``transform_points``
- :mod:`~cobot_calib.geometry.rigid` — ``fit_rigid_transform``, ``fit_rigid_transforms`` (Kabsch / Umeyama)
"""
from cobot_calib.geometry.circles import Circle, fit_circle
from cobot_calib.geometry.lines import PARALLEL_TOL, closest_points_of_lines, common_normal
from cobot_calib.geometry.planes import Plane, fit_plane, fit_planes
from cobot_calib.geometry.rigid import fit_rigid_transform, fit_rigid_transforms
from cobot_calib.geometry.rotations import (TWO_PI, euler_zyx, matrix_to_quat, quat_to_matrix, rodrigues,
                                         rotate_about_axis, rotation_aligning, rotation_angle, rotation_log,
                                         rotation_zyx, wrap_angle)
from cobot_calib.geometry.transforms import invert_transform, make_transform, transform_points
from cobot_calib.geometry.vectors import lstsq, orthonormal_basis, skew, unit

__all__ = [
    "Plane", "Circle", "fit_plane", "fit_circle", "closest_points_of_lines",
    "common_normal", "rotation_aligning", "skew", "rodrigues", "fit_rigid_transform",
    "quat_to_matrix", "matrix_to_quat", "make_transform", "invert_transform",
    "transform_points", "unit", "orthonormal_basis", "lstsq", "fit_rigid_transforms",
    "rotation_log", "rotation_angle", "rotation_zyx", "euler_zyx", "wrap_angle", "fit_planes",
    "rotate_about_axis",
    "PARALLEL_TOL", "TWO_PI",
]
