"""A small job end to end (issue 17 item 4): a 500-pose static calibration through
``python -m cobot_calib run`` in a fresh project folder — target ≤ 3 s wall on this 2-core
machine, cold (nothing cached: fresh ``processed/`` and ``reports/``), and the same run again
with everything cached.

The project: one static-table session ``cal`` (``kind: static``, ``frame: world``: 500 random
Panda poses inside the limits, three markers on the flange, measured on a seeded perturbed
Panda — 0.5 mm / 0.05° DH errors, ``tests/synthetic.perturbed`` — seen from an unknown world
frame with 0.1 mm noise), one static validation session ``val`` (200 poses), and a
``pipeline.yaml`` with one ``mocap`` dataset ``S`` validated on ``val``.

Options: ``--repeat N`` (cold runs, the best is reported), ``--keep DIR`` (copy the project
after the cold run, to compare outputs before / after a change), ``--compare DIR`` (sha256 of
every produced file against a kept project; ``.rrd`` files only by presence: their row ids
are time-based, so their bytes and even size differ from run to run — docs/reliability.md),
``--no-json`` (print only).
"""
from _common import ROOT, print_table, write_json

import argparse
import hashlib
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(ROOT / "tests"))
from synthetic import perturbed  # noqa: E402

from cobot_calib.io.models import load_model  # noqa: E402
from cobot_calib.kinematics import tool_points  # noqa: E402

TARGETS = {"cold_s": 3.0, "cached_s": 3.0}
N_CAL, N_VAL = 500, 200
TOOL = [[0.0, 0.0, 0.107], [0.06, 0.0, 0.12], [0.0, 0.07, 0.13]]   # markers in the flange frame, m
NOISE = 1e-4                                                         # m, per coordinate
JOINTS = [f"joint{i}" for i in range(1, 8)]


def _world() -> np.ndarray:
    """The unknown world frame of the measurements (a rotation about z and an offset)."""
    c, s = np.cos(0.7), np.sin(0.7)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = [2.0, -1.0, 0.4]
    return T


def write_session(raw: Path, name: str, truth, n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    q = truth.random_configurations(n, rng=rng, margin=0.1)
    T = _world()
    pts = tool_points(truth, q) @ T[:3, :3].T + T[:3, 3]
    pts = pts + rng.normal(0.0, NOISE, pts.shape)
    cols = [*JOINTS] + [f"{c}{k + 1}" for k in range(pts.shape[1]) for c in "xyz"]
    table = np.hstack([q, pts.reshape(n, -1)])
    d = raw / name
    d.mkdir(parents=True)
    np.savetxt(d / "poses.csv", table, delimiter=",", header=",".join(cols), comments="", fmt="%.9f")
    spec = {"robot": "panda", "kind": "static", "tool": TOOL,
            "table": {"file": "poses.csv", "frame": "world", "units": "m"}}
    (d / "session.yaml").write_text(yaml.safe_dump(spec, sort_keys=False))


def make_project(folder: Path) -> None:
    """configs/ (the shipped robots, a one-dataset pipeline.yaml) and raw/ with two sessions."""
    (folder / "configs").mkdir(parents=True)
    # robot names resolve in the packaged robots (cobot_calib/data/robots) when configs/robots is absent
    cfg = {"robot": "panda", "datasets": {"S": {"method": "mocap", "sessions": ["cal"]}},
           "validation": ["val"]}
    (folder / "configs" / "pipeline.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    truth = perturbed(load_model("panda").with_tool_points(TOOL), seed=17)
    write_session(folder / "raw", "cal", truth, N_CAL, seed=1)
    write_session(folder / "raw", "val", truth, N_VAL, seed=2)


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run(folder: Path, *args: str) -> tuple[float, int, str, float]:
    """Wall time, exit code, stdout and CPU time (user + sys of the run and its children)."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
           "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT)}
    env.pop("NO_COLOR", None)
    c0, t0 = _children_cpu(), time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "cobot_calib", "run", *args], cwd=folder, env=env,
                         capture_output=True, text=True)
    dt, cpu = time.perf_counter() - t0, _children_cpu() - c0
    if out.returncode:
        print(out.stdout[-3000:], out.stderr[-3000:])
    return dt, out.returncode, out.stdout, cpu


def produced(folder: Path) -> dict[str, str]:
    """``{relative path: sha256}`` of every file under processed/ and reports/ (``.rrd``: present)."""
    out = {}
    for sub in ("processed", "reports"):
        for p in sorted((folder / sub).rglob("*")):
            if not p.is_file() or p.name.startswith(".") or "_manifest" in p.parts:
                continue
            rel = p.relative_to(folder).as_posix()
            out[rel] = ("present" if p.suffix == ".rrd"
                        else hashlib.sha256(p.read_bytes()).hexdigest())
    return out


def compare(folder: Path, kept: Path) -> list[str]:
    a, b = produced(kept), produced(folder)
    diffs = [f"only in {kept}: {k}" for k in sorted(set(a) - set(b))]
    diffs += [f"only in this run: {k}" for k in sorted(set(b) - set(a))]
    diffs += [f"differs: {k} ({a[k][:16]} vs {b[k][:16]})" for k in sorted(set(a) & set(b)) if a[k] != b[k]]
    return diffs


def task_lines(stdout: str) -> list[str]:
    return [line.strip() for line in stdout.splitlines() if line.lstrip().startswith("[")]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--keep", type=Path, default=None)
    ap.add_argument("--compare", type=Path, default=None)
    ap.add_argument("--no-json", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="pipeline-small-") as tmp:
        folder = Path(tmp) / "project"
        make_project(folder)
        colds, cpus, code1, out1 = [], [], 0, ""
        for i in range(max(1, args.repeat)):
            for sub in ("processed", "reports"):
                shutil.rmtree(folder / sub, ignore_errors=True)
            dt, c, out, cpu = run(folder)
            colds.append(dt)
            cpus.append(cpu)
            code1, out1 = max(code1, c), (out if i == 0 else out1)
        cached, code2, out2, cached_cpu = run(folder)
        diffs = compare(folder, args.compare) if args.compare else None
        if args.keep:
            shutil.rmtree(args.keep, ignore_errors=True)
            shutil.copytree(folder, args.keep, symlinks=True)
    res = {"cold_s": min(colds), "cached_s": cached}
    rows = [{"measure": k, "value": f"{v:.2f}", "target": TARGETS[k], "ok": "yes" if v <= TARGETS[k] else "NO"}
            for k, v in res.items()]
    rows.append({"measure": "cold CPU s (all processes)", "value": f"{min(cpus):.2f}", "target": "—", "ok": ""})
    rows.append({"measure": "cached CPU s", "value": f"{cached_cpu:.2f}", "target": "—", "ok": ""})
    rows.append({"measure": "exit codes", "value": f"{code1}, {code2}", "target": "0, 0",
                 "ok": "yes" if code1 == code2 == 0 else "NO"})
    if diffs is not None:
        rows.append({"measure": f"outputs vs {args.compare}", "value": f"{len(diffs)} differ", "target": 0,
                     "ok": "yes" if not diffs else "NO"})
    print(f"`python -m cobot_calib run`: {N_CAL}-pose static calibration, {N_VAL}-pose validation, "
          f"fresh processed/ and reports/ (cold: best of {len(colds)}: {', '.join(f'{c:.2f}' for c in colds)} s)")
    print_table(rows, ["measure", "value", "target", "ok"])
    print("cold run's tasks:", *task_lines(out1), sep="\n  ")
    for d in diffs or []:
        print("  " + d)
    if not args.no_json:
        write_json("small_job", {"results": res, "cold_runs_s": colds, "cold_cpu_s": cpus, "cached_cpu_s": cached_cpu,
                                 "load_average": os.getloadavg(), "targets": TARGETS,
                                 "exit_codes": [code1, code2], "tasks_cold": task_lines(out1),
                                 "met": code1 == code2 == 0 and all(res[k] <= v for k, v in TARGETS.items())})


if __name__ == "__main__":
    main()
