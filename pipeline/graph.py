"""Declares the task graph from ``configs/pipeline.yaml``: per session ingest → sync → clean →
base → segment (mocap sessions), per dataset identify → validate, then the reports."""
from __future__ import annotations

from pipeline import datasets as D
from pipeline.dag import Context, Task
from pipeline.errors import InputError
from pipeline.stages import mocap_chain
from pipeline.stages import session as S

MOCAP_STAGES = ("sync", "clean", "base", "segment")


def session_tasks(ctx: Context, session: str) -> tuple[dict[str, Task], str]:
    """Tasks of one session and the key of its last stage."""
    cat = ctx.catalog
    spec = S.load_session(cat, session)
    key = f"session/{session}/ingest"
    outs = [cat.stage_file(session, "static" if spec.kind == "static" else "joints")]
    if spec.mocap is not None:
        outs.append(cat.stage_file(session, "mocap"))
    tasks = {key: Task(key, S.ingest, [], S.session_inputs(cat, session, spec),
                       {"session": session}, outs, "stage")}
    last = key
    if spec.mocap is not None:
        for stage in MOCAP_STAGES:
            k = f"session/{session}/{stage}"
            tasks[k] = Task(k, getattr(mocap_chain, stage), [last], [], {"session": session},
                            [cat.stage_file(session, stage)], "stage")
            last = k
    return tasks, last


def build(ctx: Context, only: str | None = None) -> dict[str, Task]:
    """All tasks (or those needed for ``only``: a dataset or a session name)."""
    cfg = ctx.config
    cat = ctx.catalog
    wanted_datasets = list(cfg.datasets)
    if only is not None:
        if only in cfg.datasets:
            wanted_datasets = [only]
        elif only in cat.sessions():
            wanted_datasets = []
        else:
            raise InputError(f"--only '{only}' is neither a dataset nor a session", file=cat.config,
                             expected=f"one of datasets {list(cfg.datasets)} or sessions {cat.sessions()}")
    sessions: list[str] = []
    for name in wanted_datasets:
        sessions += cfg.datasets[name].sessions
    if wanted_datasets:
        for entry in cfg.validation:
            sessions += D.validation_sessions(ctx, entry)
    if only is not None and only not in cfg.datasets:
        sessions.append(only)
    sessions = list(dict.fromkeys(sessions))
    tasks: dict[str, Task] = {}
    last: dict[str, str] = {}
    for s in sessions:
        t, last[s] = session_tasks(ctx, s)
        tasks.update(t)
    val_deps = [last[s] for entry in cfg.validation for s in D.validation_sessions(ctx, entry)] if wanted_datasets else []
    validations = []
    val_params = D.validate_params(cfg)
    for name in wanted_datasets:
        spec = cfg.datasets[name]
        if spec.method in ("geometric", "dualbase"):
            from pipeline import datasets_extra
            t = datasets_extra.tasks(ctx, name, spec, last, val_deps)
            tasks.update(t)
            validations += [k for k, v in t.items() if v.kind == "validation"]
            continue
        ik = f"dataset/{name}/identify"
        tasks[ik] = Task(ik, D.identify_dataset, [last[s] for s in spec.sessions], [cat.config],
                         {"dataset": name, "spec": spec.model_dump()}, D.dataset_report_outputs(cat, name, spec),
                         "dataset")
        vk = f"dataset/{name}/validate"
        tasks[vk] = Task(vk, D.validate, [ik] + val_deps, [], {"dataset": name, **val_params},
                         [cat.results_file(f"{name}_validation")], "validation")
        validations.append(vk)
    if wanted_datasets and cfg.validation:
        vk = "dataset/nominal/validate"
        tasks[vk] = Task(vk, D.validate, val_deps, [], {"dataset": "nominal", **val_params},
                         [cat.results_file("nominal_validation")], "validation")
        validations.append(vk)
    if validations:
        from pipeline.report import summary
        rk = "report/summary"
        tasks[rk] = Task(rk, summary.write_reports, validations, [], {"datasets": wanted_datasets},
                         [cat.summary_file()], "report")
        from pipeline.report import rerun_rec
        tasks["report/rerun"] = Task("report/rerun", rerun_rec.write_recordings, validations + [rk], [],
                                     {"datasets": wanted_datasets},
                                     rerun_rec.outputs(cat, cfg, wanted_datasets), "report")
    return tasks
