"""The identify task of a dataset (the shell around :mod:`cobot_calib.identify`): run the dataset's
method (:mod:`cobot_calib.tasks.methods`), export every model (``model.yaml``, ``model.urdf``, and
``calibrated.urdf`` for a robot that came from a URDF) and the parameter table, and return the
models' records (METHOD.md §5, DESIGN.md §5–§6)."""
from __future__ import annotations

import pandas as pd

from cobot_calib.config import DatasetSpec
from cobot_calib.io.models import export_model
from cobot_calib.io.parquet import write_parquet
from cobot_calib.io.urdf import export_calibrated_urdf
from cobot_calib.tasks import methods
from cobot_calib.tasks.sessions import load_session


def identify_dataset(ctx, task, *upstream):
    """Identify the dataset's model(s); write model.yaml/model.urdf and the parameter table."""
    cat = ctx.catalog
    name = task.params["dataset"]
    spec = DatasetSpec(**task.params["spec"])
    method = methods.get(spec.method)
    fitted = method.fit(cat, name, spec, task.params.get("root"))
    if not fitted:
        return {"dataset": name, "method": spec.method, "models": []}
    robot = load_session(cat, spec.sessions[0]).robot
    models, files = [], []
    for f in fitted:
        out_dir = cat.report_dir(name) if f.label == "pooled" else cat.report_dir(name) / f.label
        y, u = export_model(f.model, out_dir, std=f.std, source=f.source)
        # a robot that came from a URDF also gets the drop-in copy of that URDF (its base stays
        # the robot's: a base identified here is the measurement frame's, not the robot's)
        drop_in = export_calibrated_urdf(robot, f.model, out_dir / "calibrated.urdf", keep_base=True)
        files += [str(drop_in)] if drop_in else []
        models.append(f.record.replace(model_yaml=str(y), model_urdf=str(u)).to_dict())
        for table, (df, units) in f.tables.items():
            write_parquet(df, cat.results_file(table), units=units, dataset=name)
    write_parquet(pd.concat([f.parameters for f in fitted], ignore_index=True), cat.results_file(f"{name}_parameters"),
                  units=methods.PARAMETER_UNITS, dataset=name, method=spec.method)
    return {"dataset": name, "method": spec.method, "models": models, "files": files}
