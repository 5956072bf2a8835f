"""``pipeline compensate``: joint configurations with which the *calibrated* robot reaches
Cartesian targets, or a corrected joint program (issue 16; docs/compensate.md).

:func:`compensate` is the Python API (models and a :class:`Targets` table in, an
:class:`~cobot_calib.kinematics.ik.IKResult` out); :func:`run` is what the command does (files in,
``corrected.csv`` + ``corrected.parquet`` out, unreachable targets an
:class:`~cobot_calib.errors.InputError` naming the rows). The maths is
:mod:`cobot_calib.kinematics.ik`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from cobot_calib.apps.compensate.targets import Targets, corrected_frame, read_targets, write_corrected
from cobot_calib.errors import InputError
from cobot_calib.kinematics.ik import IKResult, JointMap, correct_program, solve_ik
from cobot_calib.kinematics.model import RobotModel

MAX_LISTED = 10


def compensate(model: RobotModel, targets: Targets, *, nominal: RobotModel | None = None,
               point: int = 0, frame: str = "base", tool: str = "calibrated",
               joint_map: JointMap | None = None, tol_pos: float = 1e-6, tol_rot: float = 1e-5,
               **kwargs) -> IKResult:
    """Solve a targets table on the calibrated ``model`` (tool point ``point``, 0-based).

    - Cartesian targets: :func:`~cobot_calib.kinematics.ik.solve_ik` seeded from the table's joint
      columns; without them, from the ``nominal`` model's IK when a nominal is given (the
      configuration the nominal controller would use, refined on the calibrated model), else
      from the solver's own starts (AUBO closed form, middle of the ranges, restarts).
    - A joint program (``targets.is_program``): :func:`~cobot_calib.kinematics.ik.correct_program`
      with ``nominal`` (required) — orientation included — and ``tool`` (whose tool defines the
      intended pose).
    ``joint_map``: ``q → q_eff`` of a compliant model (FK at ``q_eff``); ``kwargs`` go to the
    solver (``max_iter``, ``restarts``, ``joint_map_jacobian``…). A model with a joint
    compliance (``model.compliance``) gets its own map by default,
    :func:`~cobot_calib.kinematics.gravity.effective_joints`.
    """
    if joint_map is None and model.compliance is not None and np.any(model.compliance):
        from cobot_calib.kinematics.gravity import effective_joints

        def joint_map(q, _m=model):
            return effective_joints(_m, q)
    kw = dict(tol_pos=tol_pos, tol_rot=tol_rot, joint_map=joint_map, **kwargs)
    if targets.is_program:
        if nominal is None:
            raise InputError("a joint program needs the nominal model it was taught with",
                             file=targets.path, key="--nominal", expected="a robot name or YAML")
        return correct_program(nominal, model, targets.joints, point=point, tool=tool,
                               frame="world" if frame == "world" else "base", **kw)
    seed = targets.joints
    if seed is None and nominal is not None:
        nom = nominal.replace(tool_points=model.tool_points, T_last_tool=model.T_last_tool) \
            if tool == "calibrated" else nominal
        # frame "base": the same numbers in the nominal's own base frame
        plain = {k: v for k, v in kw.items() if k != "joint_map"}
        first = solve_ik(nom, targets.position, targets.rotation, point=point, frame=frame, **plain)
        seed = first.q
    return solve_ik(model, targets.position, targets.rotation, seed, point=point, frame=frame, **kw)


def unsolved_message(result: IKResult, targets: Targets, tol_pos: float, tol_rot: float) -> tuple[str, int]:
    """The error text listing the unsolved rows (line, residuals in mm / deg) and the first line."""
    bad = np.flatnonzero(~result.solved)
    parts = []
    for i in bad[:MAX_LISTED]:
        rr = result.rot_residual[i]
        rot = "" if np.isnan(rr) else f", {np.degrees(rr):.3g}°"
        lim = "" if np.isfinite(result.q[i]).all() else " (no configuration)"
        parts.append(f"row {int(targets.lines[i])}: {1e3 * result.pos_residual[i]:.3g} mm{rot}{lim}")
    more = f", … ({bad.size - MAX_LISTED} more)" if bad.size > MAX_LISTED else ""
    text = (f"{bad.size} of {len(targets)} target(s) not reachable by the calibrated model within "
            f"the joint limits ({1e3 * tol_pos:g} mm / {np.degrees(tol_rot):.3g}°): best residual "
            + "; ".join(parts) + more)
    return text, int(targets.lines[bad[0]])


def run(model_path: str | Path, targets_path: str | Path, out: str | Path, *, point: int = 1,
        frame: str = "base", nominal: str | Path | None = None, tool: str = "calibrated",
        tol_pos: float = 1e-6, tol_rot: float = 1e-5, partial: bool = False,
        joint_map: JointMap | None = None) -> dict:
    """Read the model and the targets, solve, write ``out`` (CSV) and its Parquet twin.

    ``point``: the tool point, 1-based (as ``tool_point_<k>`` in the URDFs). ``nominal``: the
    nominal robot (name or YAML); default, for a joint program, the robot named in the model
    file. Unsolved targets raise :class:`InputError` naming their rows and nothing is written,
    unless ``partial`` (then every row is written, unsolved ones with ``solved = false``).
    Returns a summary dict (counts, worst residuals, output paths)."""
    from cobot_calib.io.models import load_model

    model = load_model(model_path)
    if not 1 <= point <= model.n_tool_points:
        raise InputError(f"point {point}: the model has {model.n_tool_points} tool point(s)",
                         file=model_path, key="--point", expected=f"1 … {model.n_tool_points}")
    limits = (model.q_min, model.q_max, model.prismatic)
    targets = read_targets(targets_path, model.joint_names, limits)
    nom = None
    if nominal is not None:
        nom = load_model(nominal)
    elif targets.is_program:
        try:
            nom = load_model(model.name)
        except InputError:
            raise InputError(f"a joint program needs the nominal model; robot '{model.name}' of the "
                             "model file is not a known robot", file=model_path, key="--nominal",
                             expected="--nominal ROBOT (name in configs/robots/ or a YAML)") from None
    if nom is not None and tuple(nom.joint_names) != tuple(model.joint_names):
        raise InputError(f"nominal joints {list(nom.joint_names)} differ from the model's "
                         f"{list(model.joint_names)}", file=nominal or model_path, key="--nominal")
    result = compensate(model, targets, nominal=nom, point=point - 1, frame=frame, tool=tool,
                        joint_map=joint_map, tol_pos=tol_pos, tol_rot=tol_rot)
    if not result.solved.all() and not partial:
        text, line = unsolved_message(result, targets, tol_pos, tol_rot)
        raise InputError(text, file=targets.path, row=line,
                         expected="targets inside the calibrated workspace (or --partial)")
    df = corrected_frame(model.joint_names, result.q, result.pos_residual, result.rot_residual,
                         result.solved)
    joint_units = {nm: ("m" if t == "prismatic" else "rad")
                   for nm, t in zip(model.joint_names, model.joint_types)}
    paths = write_corrected(df, out, joint_units=joint_units, model=str(model_path),
                            targets=str(targets_path), point=point, frame=frame,
                            mode="program" if targets.is_program else "targets",
                            tol_pos_m=tol_pos, tol_rot_rad=tol_rot)
    rr = result.rot_residual
    return {"rows": len(targets), "solved": int(result.solved.sum()),
            "mode": "program" if targets.is_program else "targets",
            "max_pos_residual_m": float(result.pos_residual.max()),
            "max_rot_residual_rad": None if np.isnan(rr).all() else float(np.nanmax(rr)),
            "csv": paths[0], "parquet": paths[1],
            "unsolved": None if result.solved.all() else unsolved_message(result, targets, tol_pos, tol_rot)[0]}
