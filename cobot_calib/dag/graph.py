"""The only place that declares tasks: from ``configs/pipeline.yaml``, per session ingest → sync
→ clean → base → segment (mocap sessions), per dataset identify → validate, then the reports.

Each task gets the **slice** of the config it uses as its ``params`` (and so in its fingerprint):
a session task its session name, an identification its dataset entry, a validation the
validation sets (with their sessions and known distances), the reports the scope of the run.
A comment in ``pipeline.yaml`` or an edit of another dataset's entry changes no fingerprint.
Every file a task reads is one of its ``inputs``: a session's files and its robot config (with
the URDF it names), a dualbase dataset's YAML and table.
"""
from __future__ import annotations

from cobot_calib.dag.runner import Context, Task
from cobot_calib.errors import InputError
from cobot_calib.tasks import identify as I
from cobot_calib.tasks import methods
from cobot_calib.tasks import mocap
from cobot_calib.tasks import sessions as S
from cobot_calib.tasks import validate as V
from cobot_calib.tasks.scope import Scope

MOCAP_STAGES = ("sync", "clean", "base", "segment")


def _broken(ctx, task, *_):
    """Stands in for a session whose session.yaml cannot be read: fails with that error, so
    only what depends on the session is skipped."""
    raise task.params["error"]


def session_tasks(ctx: Context, session: str) -> tuple[dict[str, Task], str]:
    """Tasks of one session and the key of its last stage."""
    cat = ctx.catalog
    key = f"session/{session}/ingest"
    try:
        spec = S.load_session(cat, session)
        inputs = S.session_inputs(cat, session, spec)
    except InputError as exc:
        files = [cat.session_yaml(session)]
        return {key: Task(key, _broken, [], files, {"session": session, "error": exc}, [], "stage")}, key
    outs = [cat.stage_file(session, "static" if spec.kind == "static" else "joints")]
    if spec.mocap is not None:
        outs.append(cat.stage_file(session, "mocap"))
    tasks = {key: Task(key, S.ingest, [], inputs, {"session": session}, outs, "stage")}
    last = key
    if spec.mocap is not None:
        for stage in MOCAP_STAGES:
            k = f"session/{session}/{stage}"
            tasks[k] = Task(k, getattr(mocap, stage), [last], [], {"session": session},
                            [cat.stage_file(session, stage)], "stage")
            last = k
    return tasks, last


def _dataset_tasks(ctx: Context, name: str, spec, last: dict[str, str], scope: Scope,
                   val_deps: list[str]) -> dict[str, Task]:
    cat = ctx.catalog
    method = methods.get(spec.method)
    inputs = method.inputs(cat, spec)
    ik = f"dataset/{name}/{method.task}"
    deps = [last[s] for s in spec.sessions]
    tasks = {ik: Task(ik, I.identify_dataset, deps, inputs,
                      {"dataset": name, "spec": spec.model_dump(), "root": str(cat.config.parent)},
                      method.outputs(cat, name, spec), "dataset")}
    if method.validated:
        vk = f"dataset/{name}/validate"
        tasks[vk] = Task(vk, V.validate, [ik] + val_deps, [],
                         {"dataset": name, **scope.validation_scope().to_params()},
                         V.outputs(cat, name), "validation", needs=[ik])
    return tasks


def build(ctx: Context, cfg, only: str | None = None) -> dict[str, Task]:
    """All tasks (or those needed for ``only``: a dataset or a session name)."""
    cat = ctx.catalog
    wanted = list(cfg.datasets)
    if only is not None:
        if only in cfg.datasets:
            wanted = [only]
        elif only in cat.sessions():
            wanted = []
        else:
            raise InputError(f"--only '{only}' is neither a dataset nor a session", file=cat.config,
                             expected=f"one of datasets {list(cfg.datasets)} or sessions {cat.sessions()}")
    scope = Scope.from_config(cfg, wanted)
    sessions: list[str] = []
    for name in wanted:
        sessions += cfg.datasets[name].sessions
    val_sessions = [s for e in scope.validation for s in scope.validation_sessions(e)] if wanted else []
    sessions += val_sessions
    if only is not None and only not in cfg.datasets:
        sessions.append(only)
    tasks: dict[str, Task] = {}
    last: dict[str, str] = {}
    for s in dict.fromkeys(sessions):
        t, last[s] = session_tasks(ctx, s)
        tasks.update(t)
    val_deps = list(dict.fromkeys(last[s] for s in val_sessions))
    validations = []
    for name in wanted:
        t = _dataset_tasks(ctx, name, cfg.datasets[name], last, scope, val_deps)
        tasks.update(t)
        validations += [k for k, v in t.items() if v.kind == "validation"]
    if wanted and scope.validation:
        vk = "dataset/nominal/validate"
        tasks[vk] = Task(vk, V.validate, val_deps, [], {"dataset": "nominal", **scope.validation_scope().to_params()},
                         V.outputs(cat, "nominal"), "validation", needs=[])
        validations.append(vk)
    if wanted:
        from cobot_calib.report import rerun_rec, summary
        params = {"order": wanted, **scope.to_params()}
        rk = "report/summary"
        tasks[rk] = Task(rk, summary.write_reports, validations, [], params,
                         [cat.summary_file()], "report", needs=[])
        recorded = [n for n in wanted if methods.get(cfg.datasets[n].method).validated]
        tasks["report/rerun"] = Task("report/rerun", rerun_rec.write_recordings, validations + [rk], [],
                                     params, [cat.rerun_file(n) for n in recorded], "report", needs=[])
    return tasks
