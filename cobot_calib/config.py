"""Pydantic models of the YAML files; unknown keys and wrong types are errors that name the
file and the key (DESIGN.md §2). :func:`load_yaml` is the one way YAML enters the program."""
from __future__ import annotations

import difflib
import typing
from pathlib import Path
from typing import Literal, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from cobot_calib.errors import InputError

M = TypeVar("M", bound=BaseModel)


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)   # libyaml: ~10× faster, same results


def read_yaml(path: str | Path) -> object:
    """Parse a YAML file; syntax errors become :class:`InputError` with the line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("file not found", file=path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the file: {exc}", file=path) from None
    try:
        return yaml.load(text, Loader=_SAFE_LOADER)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        row = mark.line + 1 if mark is not None else None
        raise InputError(f"invalid YAML: {getattr(exc, 'problem', exc)}", file=path, row=row) from None


def _model_at(root: type[BaseModel], loc: tuple) -> type[BaseModel] | None:
    """The pydantic model class that owns the last key of an error location under ``root``."""
    model: type[BaseModel] | None = root
    for part in loc[:-1]:
        if model is None:
            break
        if isinstance(part, int) or part not in model.model_fields:
            continue                       # a list index or a dict key (datasets.<name>)
        stack = [model.model_fields[part].annotation]
        model = None
        while stack:
            ann = stack.pop()
            if isinstance(ann, type) and issubclass(ann, BaseModel):
                model = ann
                break
            stack.extend(typing.get_args(ann))
    return model


def validation_error(path: str | Path, exc: ValidationError, model: type[BaseModel] | None = None) -> InputError:
    """Every pydantic error in one :class:`InputError` naming the file and the first key path
    (the others appended). An unknown key gets the closest allowed key of its section ("did you
    mean"), or the list of allowed keys, when ``model`` (the file's root model) is given."""
    parts = []
    for err in exc.errors():
        key = ".".join(str(p) for p in err["loc"])
        msg = err["msg"].removeprefix("Value error, ")     # our own validators' messages
        msg = msg[0].lower() + msg[1:]
        if err["type"] == "extra_forbidden":
            msg = f"unknown key (typo?): {msg}"
            owner = _model_at(model, err["loc"]) if model is not None else None
            if owner is not None:
                close = difflib.get_close_matches(str(err["loc"][-1]), list(owner.model_fields), 1)
                msg += f"; did you mean '{close[0]}'?" if close else f"; allowed keys: {', '.join(owner.model_fields)}"
        parts.append((key, msg))
    (key, msg), rest = parts[0], parts[1:]
    msg += "".join(f"; also key '{k or '<top level>'}': {m}" for k, m in rest)
    return InputError(msg, file=path, key=key or "<top level>")


def parse(model: type[M], data: object, path: str | Path) -> M:
    """Validate already-parsed data against ``model``; errors name ``path`` and the key."""
    if data is None:
        raise InputError("file is empty", file=path, expected=f"a {model.__name__} mapping")
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise validation_error(path, exc, model) from None


def load_yaml(model: type[M], path: str | Path, expected: str | None = None) -> M:
    """Read and validate a YAML file with a strict model; ``expected``: what the top level must
    hold, said when it is not a mapping (the model's validation names every bad key)."""
    data = read_yaml(path)
    if expected is not None and not isinstance(data, dict):
        raise InputError("the file must be a mapping of keys", file=path, expected=expected)
    return parse(model, data, path)


class Box(Strict):
    """An axis-aligned box (m): ``min`` below ``max`` on every axis."""

    min: tuple[float, float, float]
    max: tuple[float, float, float]

    @model_validator(mode="after")
    def _ordered(self):
        if any(lo >= hi for lo, hi in zip(self.min, self.max)):
            raise ValueError(f"box min {list(self.min)} must be below max {list(self.max)} on every axis")
        return self


# --------------------------------------------------------------------------- robot / model
Matrix4 = list[list[float]]


class InertialSpec(Strict):
    """The body a joint moves, in DH frame i of the file's convention (URDF export only)."""

    mass: float = Field(gt=0)                                   # kg
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)           # m
    inertia: tuple[float, float, float, float, float, float]    # kg·m²: ixx ixy ixz iyy iyz izz


class JointSpec(Strict):
    name: str
    type: Literal["revolute", "prismatic"] = "revolute"
    a: float
    alpha: float
    d: float
    theta: float = 0.0
    limits: tuple[float, float] | None = None
    max_velocity: float | None = Field(default=None, gt=0)
    effort: float | None = Field(default=None, gt=0)        # N·m (revolute) / N (prismatic)
    inertial: InertialSpec | None = None

    @field_validator("limits")
    @classmethod
    def _ordered(cls, v):
        if v is not None and v[0] > v[1]:
            raise ValueError(f"limits must be [min, max], got {list(v)}")
        return v


class UrdfSource(Strict):
    file: str
    base_link: str
    tip_link: str


def _check_matrix4(v):
    if v is not None:
        if len(v) != 4 or any(len(r) != 4 for r in v):
            raise ValueError("expected a 4×4 matrix (4 rows of 4 numbers)")
        if [float(x) for x in v[3]] != [0.0, 0.0, 0.0, 1.0]:
            raise ValueError("last row of a homogeneous transform must be [0, 0, 0, 1]")
    return v


class StdSpec(Strict):
    joints: list[dict[str, float | None]] | None = None
    tool_points: list[list[float | None]] | None = None
    T_world_base: dict[str, float | None] | None = None
    compliance: list[float | None] | None = None


class BodyInertial(Strict):
    """The body a joint moves (everything it carries), for gravity torques: mass and centre of
    mass in the robot's world frame (a URDF's root link) with every joint at q = 0."""

    mass: float = Field(ge=0)                                   # kg
    com: tuple[float, float, float]                             # m


class Payload(Strict):
    """A tool on the flange, for gravity torques: mass and centre in the last joint frame."""

    mass: float = Field(ge=0)                                   # kg
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)           # m


class ModelFile(Strict):
    """Robot config (``configs/robots/*.yaml``) and calibrated model (``model.yaml``) — one
    schema, so any model.yaml can be used wherever a robot is expected."""

    robot: str
    convention: Literal["standard_dh", "modified_dh"] = "standard_dh"
    description: str | None = None
    joints: list[JointSpec] | None = None
    urdf: UrdfSource | None = None
    tool_points: list[tuple[float, float, float]] | None = None
    tool_frame: Matrix4 | None = None
    T_world_base: Matrix4 | None = None
    std: StdSpec | None = None
    source: dict[str, object] | None = None
    # joint compliance under gravity (METHOD.md §5): c_i rad/N·m per joint (model.yaml), the
    # bodies' inertials where the URDF / the joints give none, a tool payload, gravity (m/s²)
    # in the base frame (DH frame 0; default −z of the file's world frame)
    compliance: list[float] | None = None
    inertials: dict[str, BodyInertial] | None = None
    payload: Payload | None = None
    gravity: tuple[float, float, float] | None = None

    _m4_tool = field_validator("tool_frame")(classmethod(lambda cls, v: _check_matrix4(v)))
    _m4_base = field_validator("T_world_base")(classmethod(lambda cls, v: _check_matrix4(v)))

    @model_validator(mode="after")
    def _one_source(self):
        if (self.joints is None) == (self.urdf is None):
            raise ValueError("give exactly one of 'joints' (a DH table) or 'urdf' (a URDF chain)")
        return self


# --------------------------------------------------------------------------- raw session (contract)
class JointsSource(Strict):
    """Joint log of a session: ``csv`` | ``configs`` | ``rosbag`` | ``libfranka_csv``."""

    file: str
    format: Literal["csv", "configs", "rosbag", "libfranka_csv"] = "csv"
    topic: str | None = None            # rosbag: JointState topic (default: the only one)
    names: list[str] | None = None      # joint names in the log, when they differ from the robot's


class MocapSource(Strict):
    """OptiTrack Motive CSV export of a session."""

    file: str
    up_axis: Literal["y", "z"] = "y"
    tool_body: str | None = None                 # rigid body on the flange …
    tool_markers: list[str] | None = None        # … or its markers by name
    base_markers: dict[str, str] | None = None   # M1..M6 -> column names in the export
    base_body: str | None = None                 # auxiliary rigid body of the base markers [3.6–3.8]
    base_offset: float = 0.0                     # b: base origin offset from the holes along x0 (m)


class StaticTable(Strict):
    """``kind: static``: a table of static poses (joint columns + x1,y1,z1[,x2,…])."""

    file: str
    frame: Literal["base", "world"] = "base"
    joint_columns: list[str] | None = None      # default: the robot's joint names
    units: Literal["m", "mm"] = "m"


class SessionFile(Strict):
    """``raw/<session>/session.yaml`` (DESIGN.md §4)."""

    robot: str = "panda"
    kind: Literal["circle", "random", "grid", "sphere", "static"]
    point: str | None = None
    repetition: int | None = None
    tool: list[float] | list[list[float]] | None = None     # m: [x, y, z] or [[x, y, z], …]
    external: bool = False              # files may lie outside raw/<session>/ (declared, never by accident)
    joints: JointsSource | None = None
    mocap: MocapSource | None = None
    table: StaticTable | None = None
    description: str | None = None

    @field_validator("tool")
    @classmethod
    def _points(cls, v):
        points = v if v and isinstance(v[0], list) else [v] if v is not None else []
        for k, p in enumerate(points):
            if len(p) != 3:
                which = f"tool point {k + 1} of {len(points)}" if len(points) > 1 else "the tool point"
                raise ValueError(f"{which} has {len(p)} coordinate(s), not 3: expected [x, y, z] "
                                 f"(m) or a list of points [[x, y, z], …]")
        return v

    @field_validator("joints", "mocap", "table")
    @classmethod
    def _inside(cls, v, info):
        """A file outside ``raw/<session>/`` only with ``external: true`` (an absolute path or
        one that climbs out with ``..``; decided on the text, symbolic links are followed)."""
        if v is not None and not info.data.get("external") and _leaves_folder(v.file):
            raise ValueError(f"file '{v.file}' lies outside the session folder; a session that "
                             f"names files elsewhere says so with 'external: true'")
        return v

    @model_validator(mode="after")
    def _consistent(self):
        if self.kind == "static":
            if self.table is None:
                raise ValueError("kind 'static' needs a 'table' entry")
        elif self.joints is None:
            raise ValueError(f"kind '{self.kind}' needs a 'joints' entry")
        if self.kind == "sphere" and self.point is None:
            raise ValueError("kind 'sphere' needs 'point' (the socket id)")
        if self.mocap is not None and self.mocap.tool_body is None and self.mocap.tool_markers is None \
                and self.kind != "sphere":
            raise ValueError("mocap needs 'tool_body' or 'tool_markers'")
        return self


def _leaves_folder(path: str) -> bool:
    """Whether a relative file name climbs out of its folder (or is absolute), by its text."""
    if path.startswith(("/", "\\")) or path[1:2] == ":":
        return True
    depth = 0
    for part in path.replace("\\", "/").split("/"):
        depth += -1 if part == ".." else 0 if part in ("", ".") else 1
        if depth < 0:
            return True
    return False


# --------------------------------------------------------------------------- pipeline config (contract)
class Distance(Strict):
    points: tuple[str, str]
    value: float = Field(gt=0)          # m


class Prior(Strict):
    """A Gaussian prior around the nominal model (MAP identification, METHOD.md §5): the 1σ
    manufacturing tolerance of the DH lengths (m) and angles (rad), optionally of the tool point
    (m). Keeps weakly covered datasets from sliding far from nominal; well covered ones barely
    notice it (docs/benchmarks_accuracy.md)."""

    length: float = Field(gt=0)          # m, every a_i, d_i
    angle: float = Field(gt=0)           # rad, every α_i, θ_i
    tool: float | None = Field(default=None, gt=0)   # m, every tool-point coordinate (None: no prior)


class DatasetSpec(Strict):
    method: Literal["geometric", "mocap", "closed_chain", "closed_chain_nominal_mean", "pso", "dualbase"]
    sessions: list[str] = Field(default_factory=list)
    repeat_by: Literal["repetition"] | None = None
    distances: list[Distance] = Field(default_factory=list)
    fix: list[str] | dict[str, str] = Field(default_factory=list)  # held at nominal (optionally name: reason)
    rtol: float = Field(default=1e-4, gt=0, lt=1)    # relative pivot below which a parameter is not identified
    validation_align: Literal["auto", "never", "always"] = "auto"  # re-register validation data (6 dof)?
    loss: Literal["linear", "soft_l1", "huber", "cauchy"] = "linear"
    max_samples: int | None = Field(default=None, gt=0)
    # closed_chain / mocap: MAP with this prior around nominal, or "evidence": its 1σ (DH lengths,
    # twists, joint offsets, compliances) chosen by the training data's evidence (identify/evidence.py)
    prior: Prior | Literal["evidence"] | None = None
    # closed_chain / mocap: joint compliance under gravity (true: every joint; or joint names)
    compliance: bool | list[str] = False
    # closed_chain / mocap: choose the model by grouped K-fold cross-validation on the training data
    select: Literal["cv"] | None = None
    cv_folds: int = Field(default=5, ge=2)
    # mocap with a tool rigid body: fit its orientation too (e_R [4.4], 1σ orientation_sigma rad)
    orientation: bool = False
    orientation_sigma: float = Field(default=8.7e-4, gt=0)    # rad (0.05°)
    description: str | None = None
    dualbase_config: str | None = None   # method dualbase: its YAML (relative to this file)
    table: str | None = None             # method dualbase: the measurement CSV (default: the YAML's)

    @model_validator(mode="after")
    def _sessions(self):
        if self.method != "dualbase" and not self.sessions:
            raise ValueError(f"method '{self.method}' needs at least one session in 'sessions'")
        if self.prior is not None and self.method not in ("closed_chain", "mocap"):
            raise ValueError(f"'prior' applies to methods closed_chain and mocap, not '{self.method}'")
        for key in ("compliance", "select"):
            if getattr(self, key) and self.method not in ("closed_chain", "mocap"):
                raise ValueError(f"'{key}' applies to methods closed_chain and mocap, not '{self.method}'")
        if self.orientation and self.method != "mocap":
            raise ValueError(f"'orientation' applies to method mocap (a tool rigid body), not '{self.method}'")
        if self.method == "dualbase" and not self.dualbase_config:
            raise ValueError("method 'dualbase' needs 'dualbase_config' (the dualbase YAML)")
        return self


class PipelineFile(Strict):
    """``configs/pipeline.yaml`` (DESIGN.md §5)."""

    robot: str = "panda"
    datasets: dict[str, DatasetSpec] = Field(default_factory=dict)
    validation: list[str] = Field(default_factory=list)

    def keys_naming(self, session: str) -> list[str]:
        """The keys of this file that name ``session`` (``datasets.P1.sessions[2]``,
        ``validation[1]``), for an error about that session."""
        keys = [f"datasets.{n}.sessions[{i}]" for n, d in self.datasets.items()
                for i, s in enumerate(d.sessions) if s == session]
        return keys + [f"validation[{i}]" for i, v in enumerate(self.validation) if v == session]


def missing_session_error(session: str, session_yaml: Path, known: list[str],
                          config: Path | None = None) -> InputError:
    """The error for a session whose ``session.yaml`` does not exist: it names the key of the
    pipeline config (``config``, when given and readable) that asks for the session, and the
    file that is missing."""
    keys: list[str] = []
    if config is not None and Path(config).is_file():
        try:
            keys = load_yaml(PipelineFile, config).keys_naming(session)
        except InputError:
            keys = []
    what = f"session '{session}' not found: there is no {session_yaml}"
    expected = f"one of the sessions in {session_yaml.parent.parent}/: {', '.join(known) or 'none'}"
    if keys:
        more = f" (also {', '.join(keys[1:])})" if len(keys) > 1 else ""
        return InputError(what + more, file=config, key=keys[0], expected=expected)
    return InputError(what, file=session_yaml, expected=expected)
