"""The pipeline's maths without files: identify a model from arrays and score a model on
arrays. Everything is SI (m, rad); see README "Python API".

>>> import numpy as np
>>> from cobot_calib import api
>>> panda = api.load_model("panda").with_tool_points([[0, 0, 0.15]])
>>> q = panda.random_configurations(300, rng=0)
>>> p = api.tool_points(panda, q)                      # pretend these were measured
>>> res = api.identify_mocap(panda, q, p)
>>> bool(res.rms < 1e-9)
True
"""
from __future__ import annotations

import numpy as np

from cobot_calib.identify.least_squares import Identification, Measurements, fit_nominal_mean, identify
from cobot_calib.identify.pso import identify_pso
from cobot_calib.identify.sampling import spread_samples
from cobot_calib.identify.validation import (closed_chain_errors, distance_errors, error_stats, mocap_errors,
                                          predicted_points, socket_centres)
from cobot_calib.kinematics import RobotModel, fk, tool_points
from cobot_calib.kinematics.gravity import Inertials, effective_joints, inertials_of
from cobot_calib.io.models import load_model, write_model_yaml

__all__ = ["identify_mocap", "identify_closed_chain", "evaluate_mocap", "evaluate_closed_chain",
           "prediction_sigmas", "Identification", "RobotModel", "load_model", "fk", "tool_points",
           "write_model_yaml", "spread_samples", "effective_joints", "predicted_points"]


def _model(robot) -> RobotModel:
    return robot if isinstance(robot, RobotModel) else load_model(robot)


def _compliance_options(model: RobotModel, options: dict) -> dict:
    """``compliance=True`` / joint names → the robot's :class:`Inertials` (and the joints)."""
    c = options.get("compliance")
    if c is None or isinstance(c, Inertials):
        return options
    out = {k: v for k, v in options.items() if k != "compliance"}
    if c is False:
        return out
    out["compliance"] = inertials_of(model)
    if not isinstance(c, bool):
        out["compliance_joints"] = [list(model.joint_names).index(j) if isinstance(j, str) else int(j) for j in c]
    return out


def identify_mocap(robot, q, points, *, identify_base: bool = True, method: str = "least_squares",
                   **options) -> Identification:
    """Identify from measured tool points.

    ``robot``: a :class:`RobotModel` (its tool points: one per measured point, in the last joint
    frame) or a robot name / YAML path. ``q`` ``(N, n)``; ``points`` ``(N, 3)`` or ``(N, k, 3)``
    (NaN = missing) in the frame of ``robot.T_world_base`` (the robot base from markers, or a
    mocap world frame). ``identify_base``: the six base parameters are estimated too (the rank
    analysis drops those joint 1 already explains); ``False`` trusts the given base exactly.
    ``method``: ``least_squares`` or ``pso``.
    ``options``: ``fix`` (names or name → reason), ``loss``, ``f_scale``, ``point_sigma``,
    ``rtol`` … of :func:`cobot_calib.identify.least_squares.identify`; ``compliance=True`` (or
    joint names) identifies the joint compliances under gravity from the robot's own inertials
    (the returned ``res.model`` carries them: :func:`effective_joints`).
    """
    model = _model(robot)
    options = _compliance_options(model, options)
    pts = np.asarray(points, float)
    pts = pts[:, None, :] if pts.ndim == 2 else pts
    meas = Measurements(np.asarray(q, float), points=pts)
    fn = identify_pso if method == "pso" else identify
    return fn(model, meas, identify_base=identify_base, **options)


def identify_closed_chain(robot, q, socket, *, distances=(), socket_names=None,
                          method: str = "closed_chain", **options) -> Identification:
    """Identify from a closed chain: the tool (ball) point of every sample sits in its socket.

    ``socket`` ``(N,)`` integer socket index per sample; ``distances``: ``[(a, b, metres), …]``
    known distances between sockets (without any, one length is pinned to its nominal value —
    see ``result.identifiability.fixed``). ``method``: ``closed_chain`` (least squares, socket
    centres estimated), ``closed_chain_nominal_mean`` (thesis baseline) or ``pso``.
    """
    model = _model(robot)
    options = _compliance_options(model, options)
    socket = np.asarray(socket, int)
    names = tuple(socket_names or (f"S{i}" for i in range(int(socket.max()) + 1)))
    meas = Measurements(np.asarray(q, float), socket=socket, socket_names=names,
                        distances=tuple((int(a), int(b), float(d)) for a, b, d in distances))
    fn = {"closed_chain": identify, "closed_chain_nominal_mean": fit_nominal_mean, "pso": identify_pso}[method]
    return fn(model, meas, **options)


def evaluate_mocap(model, q, points, *, register: bool = False) -> dict:
    """Position-error statistics (m) of ``model`` against measured points; ``register`` first
    fits the model's base to the data (6 dof)."""
    e = mocap_errors(_model(model), np.asarray(q, float), np.asarray(points, float), align=register)
    return {**error_stats(e), "errors": e}


def evaluate_closed_chain(model, q, socket, distances=()) -> dict:
    """Spread (m) of the model's predicted ball positions around each socket's centre; with
    ``distances`` ``[(a, b, metres), ...]`` also each known distance against the one between the
    model's socket centres (``distances``: a, b, known, predicted, error)."""
    m, q, socket = _model(model), np.asarray(q, float), np.asarray(socket, int)
    e = closed_chain_errors(m, q, socket)
    centres = socket_centres(predicted_points(m, q)[:, 0], socket)
    return {**error_stats(e), "errors": e, "distances": distance_errors(centres, distances)}


def prediction_sigmas(res: Identification, q, *, socket=None) -> np.ndarray:
    """``(N, k)`` the 1σ (m) of ``res.model``'s predicted tool points at the joints ``q``: its
    posterior covariance (every free parameter, compliances included) propagated linearly
    (:func:`cobot_calib.identify.uncertainty.posterior_point_sigmas`). ``socket`` ``(N,)``: each socket's
    mean displacement removed (what the spread about a socket's predicted centre sees)."""
    from cobot_calib.identify.uncertainty import posterior_point_sigmas

    return posterior_point_sigmas(res.model, list(res.free), res.free_std(), res.correlation, np.asarray(q, float),
                                  groups=None if socket is None else np.asarray(socket))
